"""Seeded simulators that return a recording plus its truth (like ``ruptures.datasets``).

- :mod:`~maglev_spd.simulation.longstator`: the two long-stator positioning sensors at the
  coil level over a line with large joint gaps (:func:`simulate_longstator`,
  :func:`write_longstator` block by block);
- :mod:`~maglev_spd.simulation.shortstator`: a short-stator line, train and four-probe
  levitation gap sensors (:func:`simulate_shortstator`, :class:`ShortStatorBlocks`).

The algorithm packages (:mod:`maglev_spd.longstator`, :mod:`maglev_spd.shortstator`) never
import them; the evaluation suites, the benches, the tests and ``maglev-spd simulate`` do.
"""
