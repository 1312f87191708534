"""A fleet's recordings at scale: a manifest of recordings, ``batch`` processing on
dask.distributed into a partitioned Parquet dataset, and a track-condition history of the
joints in DuckDB (``docs/fleet.md``).

Modules: :mod:`~maglev_spd.fleet.manifest` (which recordings, with which train, date and
configuration), :mod:`~maglev_spd.fleet.batch` (one recording's processing and the
dataset's layout), :mod:`~maglev_spd.fleet.cluster` (running them on a dask cluster) and
:mod:`~maglev_spd.fleet.track_history` (joint observations in DuckDB).
"""
