"""The notebook entry points: a recording (file, :class:`~maglev_spd.recording.Recording`
or :class:`pandas.DataFrame`) in, :class:`pandas.DataFrame` out.

Each function runs what the matching command runs, through the same streaming driver and
the same checks: :func:`switch` is ``maglev-spd switch`` (:class:`~maglev_spd.longstator.
run.SwitchingDriver`), :func:`gaps` is ``maglev-spd gaps`` and :func:`fuse` is
``maglev-spd fuse`` (:class:`~maglev_spd.shortstator.driver.GapsDriver`, then
:func:`~maglev_spd.shortstator.run.fuse_track`). Their results equal the commands' output
tables (tested).

The configuration comes from the ``vehicle``/``line`` argument (a config object or a TOML
path), else from the recording's embedded TOML, else the defaults, as on the command line.
A DataFrame needs a ``t`` column [s] (or an index named ``t``) and the channels the README's
"Your data" lists (``s1_phase`` ... for the long-stator, ``point{p}_gap{j}``
[mm] for the short-stator).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from maglev_spd.config import (
    LineConfig,
    VehicleConfig,
    line_from_toml_text,
    load_line,
    load_vehicle,
    vehicle_from_toml_text,
)
from maglev_spd.errors import InputError
from maglev_spd.recording import Recording, check_time, read_recording

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Switched", "fuse", "gaps", "switch"]

#: what the functions accept as a recording
RecordingLike = Any  # Recording | pandas.DataFrame | str | os.PathLike[str]
#: what they accept as a configuration: the object, a TOML path, or None (embedded/defaults)
VehicleLike = VehicleConfig | str | os.PathLike[str] | None
LineLike = LineConfig | str | os.PathLike[str] | None


class Switched(NamedTuple):
    """The result of :func:`switch`: one row per sample, one row per event."""

    samples: pd.DataFrame
    events: pd.DataFrame


def as_recording(data: RecordingLike) -> Recording:
    """A :class:`~maglev_spd.recording.Recording` from a path, a Recording or a DataFrame
    (its ``t`` checked: finite, strictly increasing).

    Examples
    --------
    >>> import pandas as pd
    >>> len(as_recording(pd.DataFrame({"t": [0.0, 5e-4], "x": [1, 2]})))
    2
    """
    if isinstance(data, Recording):
        check_time(data)
        return data
    if isinstance(data, str | os.PathLike):
        return read_recording(Path(data))
    import pandas as pd

    if not isinstance(data, pd.DataFrame):
        raise InputError(
            f"expected a recording path, a Recording or a pandas.DataFrame, "
            f"got {type(data).__name__}"
        )
    frame = data.reset_index() if data.index.name == "t" else data
    bad = [c for c in frame.columns if not isinstance(c, str)]
    if bad:
        raise InputError(f"DataFrame column {bad[0]!r}: column names must be strings")
    columns = {c: frame[c].to_numpy() for c in frame.columns}
    rec = Recording(columns, path="<DataFrame>")
    check_time(rec)
    return rec


def configs(
    rec: Recording, vehicle: VehicleLike, line: LineLike
) -> tuple[VehicleConfig, LineConfig]:
    """The configs a call uses: the arguments, else the recording's embedded TOML, else
    the defaults (the rule of the command line's ``--vehicle``/``--line``).

    Examples
    --------
    >>> v, ln = configs(Recording({"t": np.zeros(1)}), None, None)
    >>> v == VehicleConfig(), ln == LineConfig()
    (True, True)
    """
    src = rec.path or "<recording>"
    if isinstance(vehicle, VehicleConfig):
        v = vehicle
    elif vehicle is not None:
        v = load_vehicle(Path(vehicle))
    elif rec.vehicle_toml:
        v = vehicle_from_toml_text(rec.vehicle_toml, f"{src} (embedded vehicle.toml)")
    else:
        v = VehicleConfig()
    if isinstance(line, LineConfig):
        ln = line
    elif line is not None:
        ln = load_line(Path(line))
    elif rec.line_toml:
        ln = line_from_toml_text(rec.line_toml, f"{src} (embedded line.toml)")
    else:
        ln = LineConfig()
    return v, ln


def _frame(columns: Mapping[str, np.ndarray]) -> pd.DataFrame:
    import pandas as pd

    return pd.DataFrame({k: np.asarray(v) for k, v in columns.items()})


def switch(
    recording: RecordingLike,
    vehicle: VehicleLike = None,
    *,
    algorithm: str | None = None,
    block_s: float = 5.0,
) -> Switched:
    """One continuous position from the two long-stator sensors (``maglev-spd switch``).

    Parameters
    ----------
    recording
        Long-stator recording: ``t`` [s], ``s1_phase``/``s2_phase`` [deg, 0–60) and
        ``s1_count``/``s2_count`` [tooth-slot periods].
    vehicle
        Vehicle configuration (object or ``vehicle.toml`` path; default: embedded, else
        the defaults).
    algorithm
        ``voting`` (the default of ``switching.algorithm``), ``prediction``, ``full`` or
        ``simplified``.
    block_s
        Block length fed to the streaming stages [s] (0: one block); the result is the
        same for any block.

    Returns
    -------
    Switched
        ``samples``: ``t``, ``phase_deg``, ``count``, ``phase_unwrapped_deg``, ``active``,
        ``alarm``, ``position_m`` (sensor 1 along the stator), ``speed_mps``, ``resync``
        (and ``pair_offset_deg`` for voting); its ``attrs`` hold ``algorithm``,
        ``pair_offset_deg`` (learnt, NaN if not) and ``holes`` (rows after holes in
        ``t``). ``events``: ``t``, ``index``, ``kind``, ``sensor``, ``value``.

    Examples
    --------
    >>> import maglev_spd as ms
    >>> rec = ms.simulate_longstator("constant", seed=1, duration_s=0.5)
    >>> samples, events = ms.switch(rec)
    >>> len(samples) == len(rec), samples.attrs["algorithm"]
    (True, 'voting')
    >>> float(samples["speed_mps"].iloc[-1]) > 0
    True
    """
    from maglev_spd.longstator.run import SwitchingDriver
    from maglev_spd.longstator.switching import ALGORITHMS, switcher_from_config
    from maglev_spd.recording import LONGSTATOR_CHANNELS, check_longstator, check_sample_rate
    from maglev_spd.stage import concat_outputs

    rec = as_recording(recording)
    v, _ = configs(rec, vehicle, None)
    check_longstator(rec, v.longstator.count_modulus)
    check_sample_rate(
        rec.t, 1.0 / v.longstator.sample_period_s, rec.path, key="longstator.sample_period_s"
    )
    if algorithm is not None and algorithm not in ALGORITHMS:
        raise InputError(f"algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    if not block_s >= 0:
        raise InputError(f"block_s={block_s!r}: expected seconds >= 0")
    name = algorithm or v.switching.algorithm
    driver = SwitchingDriver(
        switcher_from_config(v.longstator, v.switching, name),
        tooth_slot_period_mm=v.longstator.tooth_slot_period_mm,
        sample_period_s=v.longstator.sample_period_s,
        count_modulus=v.longstator.count_modulus,
    )
    names = ["t", *LONGSTATOR_CHANNELS]
    cols = [np.asarray(rec.columns[c]) for c in names]
    n = len(cols[0])
    step = max(round(block_s / v.longstator.sample_period_s), 1) if block_s > 0 else n
    parts, events = [], []
    for lo in range(0, n, step):
        res, ev = driver.feed(*[c[lo : lo + step] for c in cols])
        del res["statistic1"], res["statistic2"]
        parts.append(res)
        events.append(ev)
    samples = _frame(concat_outputs(parts))
    offset = getattr(driver.switcher, "pair_offset_estimate_deg", None)
    samples.attrs["algorithm"] = name
    samples.attrs["pair_offset_deg"] = float("nan") if offset is None else float(offset)
    samples.attrs["holes"] = [h.as_dict() for h in driver.holes]
    return Switched(samples, _frame(concat_outputs(events)))


def _gaps_driver_run(
    recording: RecordingLike,
    vehicle: VehicleLike,
    line: LineLike,
    joint_map: Mapping[str, np.ndarray] | str | os.PathLike[str] | pd.DataFrame | None,
    initial_position_m: float | None,
    unknown_start: bool,
    initial_speed_mps: float | None,
    speed_method: str,
    position_method: str | None,
    train_check: bool | None,
    block_s: float | None,
) -> tuple[dict[str, np.ndarray], Recording, VehicleConfig, Any]:
    from maglev_spd.recording import check_sample_rate
    from maglev_spd.shortstator.driver import GapsDriver
    from maglev_spd.shortstator.joint_table import read_joint_table
    from maglev_spd.shortstator.run import gap_channels
    from maglev_spd.shortstator.start import resolve_initial_position_m

    rec = as_recording(recording)
    v, ln = configs(rec, vehicle, line)
    if isinstance(joint_map, str | os.PathLike):
        jm: Mapping[str, np.ndarray] | None = read_joint_table(Path(joint_map))
    elif joint_map is not None:
        jm = _joint_table(joint_map)
    else:
        jm = None
    x0 = resolve_initial_position_m(initial_position_m, jm, unknown_start=unknown_start)
    chans = gap_channels(rec, v)
    check_sample_rate(rec.t, v.gap_sensor.sample_rate_hz, rec.path)
    driver = GapsDriver(
        v,
        ln,
        list(chans),
        initial_position_m=x0,
        initial_speed_mps=initial_speed_mps,
        joint_map=jm,
        speed=speed_method,
        position=position_method,
        train_check=train_check,
    )
    t = np.asarray(rec.t, np.float64)
    n = len(t)
    step = n if block_s is None else max(int(block_s * v.gap_sensor.sample_rate_hz), 1)
    for lo in range(0, n, step):
        driver.feed(
            t[lo : lo + step], {p: [g[lo : lo + step] for g in gs] for p, gs in chans.items()}
        )
    return driver.finish(), rec, v, driver


def _joint_table(table: Any) -> dict[str, np.ndarray]:
    """A joint table given as a DataFrame or a mapping, checked like a file's
    (:func:`~maglev_spd.shortstator.joint_table.check_joint_table`)."""
    from maglev_spd.shortstator.joint_table import JOINT_COLUMNS, check_joint_table

    cols = {c: np.asarray(table[c]) for c in JOINT_COLUMNS if c in table}
    return check_joint_table(cols, "<joint map>")


def gaps(
    recording: RecordingLike,
    vehicle: VehicleLike = None,
    line: LineLike = None,
    *,
    joint_map: Any = None,
    initial_position_m: float | None = None,
    unknown_start: bool = False,
    initial_speed_mps: float | None = None,
    speed_method: str = "lsq",
    position_method: str | None = None,
    train_check: bool | None = None,
    block_s: float | None = None,
) -> pd.DataFrame:
    """Joint events of a short-stator recording (``maglev-spd gaps``).

    Parameters
    ----------
    recording
        ``t`` [s] and ``point{p}_gap{j}`` [mm] (p: levitation point, j: probe, 1-based).
    vehicle, line
        Configurations (objects or TOML paths; default: embedded, else the defaults).
    joint_map
        The line's joint table (path, DataFrame or mapping with ``joint``, ``side``,
        ``position_m``, ``width_mm``, ``step_mm``): joints are matched to it.
    initial_position_m
        Train reference position at the first sample [m]. Default: with a joint map
        unknown (found by matching joint intervals to it), without one 0.
    unknown_start, initial_speed_mps, speed_method, position_method, train_check
        As the command's ``--unknown-start``, ``--initial-speed-mps``,
        ``--speed-method``, ``--position-method``, ``--train-check``.
    block_s
        Process in blocks of this length [s] (default: one block); same result.

    Returns
    -------
    pandas.DataFrame
        One row per joint and point: ``t``, ``point``, ``joint``, ``speed_mps``,
        ``position_m``, ``width_mm``, ``step_mm``, ``probes``, ``status``; ``attrs``:
        ``holes`` and ``probe_lags_s`` (point -> learned lags [s]).

    Examples
    --------
    >>> import maglev_spd as ms
    >>> sim = ms.simulate_shortstator(
    ...     ms.VehicleConfig(), ms.LineConfig(),
    ...     ms.ShortStatorScenario(speed_kmh=40.0, distance_m=30.0, points=[1]))
    >>> ev = ms.gaps(sim.recording, initial_position_m=60.0)
    >>> list(ev.columns[:5])
    ['t', 'point', 'joint', 'speed_mps', 'position_m']
    >>> round(float(ev["speed_mps"].median()) * 3.6)
    40
    """
    from maglev_spd.shortstator.pipeline import EVENTS_COLUMNS

    ev, _, _, driver = _gaps_driver_run(
        recording,
        vehicle,
        line,
        joint_map,
        initial_position_m,
        unknown_start,
        initial_speed_mps,
        speed_method,
        position_method,
        train_check,
        block_s,
    )
    frame = _frame({k: ev[k] for k in EVENTS_COLUMNS})
    frame.attrs["holes"] = [h.as_dict() for h in driver.holes]
    frame.attrs["probe_lags_s"] = {
        int(p): [float(x) for x in a] for p, a in driver.probe_lags_s.items()
    }
    return frame


def fuse(
    recording: RecordingLike,
    vehicle: VehicleLike = None,
    line: LineLike = None,
    *,
    joint_map: Any = None,
    initial_position_m: float | None = None,
    unknown_start: bool = False,
    rate_hz: float | None = None,
    smooth: bool = False,
    down_weight_flagged: bool = False,
    speed_method: str = "lsq",
    position_method: str | None = None,
    block_s: float | None = None,
) -> pd.DataFrame:
    """The fused train track of a short-stator recording (``maglev-spd fuse``).

    Parameters are those of :func:`gaps`, plus ``rate_hz`` (output rate [Hz], default the
    vehicle's ``fusion.output_rate_hz``), ``smooth`` (the offline Rauch–Tung–Striebel
    track) and ``down_weight_flagged`` (as ``--down-weight-flagged``).

    Returns
    -------
    pandas.DataFrame
        ``t``, ``position_m``, ``speed_mps``, ``accel_mps2``, ``position_std_m``,
        ``speed_std_mps`` at the output rate; a fresh filter after each hole in ``t``.

    Examples
    --------
    >>> import maglev_spd as ms
    >>> sim = ms.simulate_shortstator(
    ...     ms.VehicleConfig(), ms.LineConfig(),
    ...     ms.ShortStatorScenario(speed_kmh=40.0, distance_m=30.0, points=[1]))
    >>> track = ms.fuse(sim.recording, initial_position_m=60.0, rate_hz=10.0)
    >>> list(track.columns[:3])
    ['t', 'position_m', 'speed_mps']
    >>> round(float(track["speed_mps"].iloc[-1]) * 3.6)
    40
    """
    from maglev_spd.shortstator.run import fuse_track, segment_spans

    ev, rec, v, driver = _gaps_driver_run(
        recording,
        vehicle,
        line,
        joint_map,
        initial_position_m,
        unknown_start,
        None,
        speed_method,
        position_method,
        None,
        block_s,
    )
    t = np.asarray(rec.t, np.float64)
    spans = segment_spans(float(t[0]), float(t[-1]), driver.holes)
    return _frame(
        fuse_track(spans, ev, v, rate_hz, smooth=smooth, down_weight_flagged=down_weight_flagged)
    )
