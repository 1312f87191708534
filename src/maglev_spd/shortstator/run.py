"""The short-stator chain on a recording: joint events (:func:`run_gaps` on a whole
recording, :func:`stream_gaps` batch by batch from a file) and the fused train track
(:func:`run_fusion`, :func:`fuse_track`), restarting at every hole in ``t``.

These are what ``maglev-spd gaps`` and ``fuse`` run; the fleet batch, the benches and
the tests call them too.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from maglev_spd.config import recording_configs
from maglev_spd.errors import RecordingError

if TYPE_CHECKING:
    import numpy as np

    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.recording import Recording

__all__ = [
    "fuse_track",
    "gap_channels",
    "read_events",
    "run_fusion",
    "run_gaps",
    "segment_spans",
    "stream_gaps",
]


def gap_channels(rec: Recording, vehicle: VehicleConfig) -> dict[int, list[np.ndarray]]:
    """Point → probe arrays; errors name the missing column or the bad value's row."""
    import numpy as np

    from maglev_spd.recording import shortstator_channels

    chans = shortstator_channels(rec)
    if not chans:
        raise RecordingError(
            f"no gap channels point{{p}}_gap{{j}} found (have: {', '.join(rec.columns)})",
            path=rec.path,
        )
    n_probes = len(vehicle.gap_sensor.probe_offsets_mm)
    out: dict[int, list[np.ndarray]] = {}
    for p, names in chans.items():
        want = [f"point{p}_gap{j}" for j in range(1, n_probes + 1)]
        missing = [w for w in want if w not in names]
        if missing:
            raise RecordingError(
                f"point {p} has {len(names)} probe channel(s); the gap sensor "
                f"has {n_probes}: missing",
                path=rec.path,
                column=missing[0],
            )
        if p > len(vehicle.levitation_points):
            raise RecordingError(
                f"point {p} is not in the vehicle configuration (it has "
                f"{len(vehicle.levitation_points)} levitation points)",
                path=rec.path,
                column=want[0],
            )
        arrs = []
        for w in want:
            col = np.asarray(rec.columns[w])
            if col.dtype == np.bool_ or not np.issubdtype(col.dtype, np.number):
                raise RecordingError(
                    f"expected millimetres, got {col.dtype}", path=rec.path, column=w
                )
            arrs.append(col.astype(np.float64))
        out[p] = arrs
    return out


def run_gaps(
    rec: Recording,
    vehicle: VehicleConfig,
    line: LineConfig,
    *,
    initial_position_m: float | None,
    joint_map: dict[str, np.ndarray] | None = None,
    initial_speed_mps: float | None = None,
    block_s: float | None = None,
    speed: str = "lsq",
    position: str | None = None,
    train_check: bool | None = None,
) -> dict[str, np.ndarray]:
    """Joint events of a recording (design.md §2 columns, sorted by time); a recording
    whose sample rate is not the vehicle's ``gap_sensor.sample_rate_hz`` (within 1 %) is
    refused (:func:`~maglev_spd.recording.check_sample_rate`). ``initial_position_m`` has
    no default: the caller says it (:func:`~maglev_spd.shortstator.start.
    resolve_initial_position_m` gives the CLI's rule); ``None`` is an unknown start, found
    on ``joint_map``."""
    from maglev_spd.recording import check_sample_rate
    from maglev_spd.shortstator.pipeline import analyze_gaps

    if len(rec) < 2:
        raise RecordingError(
            f"{len(rec)} sample(s): a recording needs at least 2", path=rec.path, column="t"
        )
    chans = gap_channels(rec, vehicle)
    check_sample_rate(rec.t, vehicle.gap_sensor.sample_rate_hz, rec.path)
    block = None if block_s is None else max(int(block_s * vehicle.gap_sensor.sample_rate_hz), 1)
    ev = analyze_gaps(
        rec.t,
        chans,
        vehicle,
        line,
        initial_position_m=initial_position_m,
        initial_speed_mps=initial_speed_mps,
        joint_map=joint_map,
        block_size=block,
        speed=speed,
        position=position,
        train_check=train_check,
    )
    return ev


def run_fusion(
    rec: Recording,
    ev: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    rate_hz: float | None = None,
    smooth: bool = False,
    down_weight_flagged: bool = False,
    unseen_manoeuvre_accel_std_mps2: float | None = None,
    sigma_event_accel_v2_per_m: float | None = None,
) -> dict[str, np.ndarray]:
    """Fused train track (design.md §2) from a recording's joint events, by the vehicle's
    ``[fusion]`` (:func:`~maglev_spd.shortstator.fusion.fusion_from_config`); with
    ``smooth`` the offline Rauch–Tung–Striebel smoothed track on the same grid; with
    ``down_weight_flagged`` the events whose ``status`` is degraded or fault are flagged
    to the fusion (:func:`~maglev_spd.shortstator.fusion.flagged_events`). ``rate_hz``
    [Hz], ``unseen_manoeuvre_accel_std_mps2`` [m/s²] and ``sigma_event_accel_v2_per_m``
    [1/m] override ``[fusion]`` ``output_rate_hz``, ``unseen_manoeuvre_accel_std_mps2``
    and ``sigma_event_accel_v2_per_m`` (``None``: the configuration's). The filter
    restarts at every hole in ``t`` (:mod:`maglev_spd.holes`, :func:`fuse_track`)."""
    import numpy as np

    from maglev_spd.holes import find_time_holes

    t = np.asarray(rec.t, np.float64)
    holes = find_time_holes(t, 1.0 / vehicle.gap_sensor.sample_rate_hz)
    return fuse_track(
        segment_spans(float(t[0]), float(t[-1]), holes),
        ev,
        vehicle,
        rate_hz,
        smooth=smooth,
        down_weight_flagged=down_weight_flagged,
        unseen_manoeuvre_accel_std_mps2=unseen_manoeuvre_accel_std_mps2,
        sigma_event_accel_v2_per_m=sigma_event_accel_v2_per_m,
    )


def segment_spans(t_first_s: float, t_last_s: float, holes: list[Any]) -> list[tuple[float, float]]:
    """``(first, last)`` sample time [s] of each segment between the holes in ``t``.

    Examples
    --------
    >>> from maglev_spd.holes import TimeHole
    >>> segment_spans(0.0, 9.0, [TimeHole(10, 2.0, 5.0)])
    [(0.0, 2.0), (5.0, 9.0)]
    """
    edges = [t_first_s]
    for h in holes:
        edges += [h.t_before_s, h.t_after_s]
    edges.append(t_last_s)
    return [(edges[i], edges[i + 1]) for i in range(0, len(edges), 2)]


def fuse_track(
    spans: list[tuple[float, float]],
    ev: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    rate_hz: float | None = None,
    *,
    smooth: bool = False,
    down_weight_flagged: bool = False,
    unseen_manoeuvre_accel_std_mps2: float | None = None,
    sigma_event_accel_v2_per_m: float | None = None,
) -> dict[str, np.ndarray]:
    """The fused track of :func:`run_fusion` from the segments' time spans (the filter
    needs only the first and last sample time of each): a fresh filter per segment, so no
    track sample lies inside a hole in ``t`` and none after it is carried across it. The
    filter is the vehicle's ``[fusion]``; the options given (not ``None``) override it."""
    import numpy as np

    from maglev_spd.shortstator.fusion import TRACK_COLUMNS, event_inputs, fusion_from_config

    overrides = {
        "output_rate_hz": rate_hz,
        "unseen_manoeuvre_accel_std_mps2": unseen_manoeuvre_accel_std_mps2,
        "sigma_event_accel_v2_per_m": sigma_event_accel_v2_per_m,
    }
    given = {k: val for k, val in overrides.items() if val is not None}
    ev_t = np.asarray(ev["t"], np.float64)
    parts = []
    for t_lo, t_hi in spans:
        fus = fusion_from_config(vehicle, store_history=smooth, **given)
        inside = (ev_t >= t_lo) & (ev_t <= t_hi)
        seg = {k: np.asarray(val)[inside] for k, val in ev.items()}
        # each event's speed lever from the probes its speed was fitted on (where the
        # events table has them)
        ins = event_inputs(seg, vehicle.gap_sensor.probe_offsets_mm, flags=down_weight_flagged)
        tr = fus.process(np.array([t_lo, t_hi]), *ins)
        if smooth:
            tr = fus.smoothed(tr["t"])
        parts.append({k: np.asarray(tr[k]) for k in TRACK_COLUMNS})
    return {k: np.concatenate([p[k] for p in parts]) for k in TRACK_COLUMNS}


def stream_gaps(
    rec_path: Path,
    vehicle: Path | None,
    line: Path | None,
    joint_map: Path | None,
    *,
    initial_position_m: float | None,
    initial_speed_mps: float | None = None,
    block_s: float | None = None,
    speed: str = "lsq",
    position: str | None = None,
    train_check: bool | None = None,
) -> tuple[
    dict[str, np.ndarray], list[tuple[float, float]], list[Any], VehicleConfig, dict[int, Any]
]:
    """Joint events of a recording read in batches (:class:`~maglev_spd.streaming.
    RecordingStream`) through :class:`~maglev_spd.shortstator.driver.GapsDriver`: memory
    for one batch and the events, whatever the recording's length; the same events as
    :func:`run_gaps` on the whole recording (tested). Returns the events, the segments'
    time spans, the holes in ``t``, the vehicle configuration and each point's learned probe
    lags [s] (:attr:`~maglev_spd.shortstator.driver.GapsDriver.probe_lags_s`)."""
    import numpy as np

    from maglev_spd.recording import Recording, check_sample_rate
    from maglev_spd.shortstator.driver import GapsDriver
    from maglev_spd.shortstator.joint_table import read_joint_table
    from maglev_spd.streaming import RecordingStream, rows_offset

    stream = RecordingStream(rec_path)
    head = stream.head()  # one batch of every column: the checks' messages name them all
    head.require(["t"])
    v, ln = recording_configs(head, vehicle, line)
    jm = read_joint_table(joint_map) if joint_map is not None else None
    if len(head) < 2:
        raise RecordingError(
            f"{len(head)} sample(s): a recording needs at least 2", path=head.path, column="t"
        )
    chans = gap_channels(head, v)
    check_sample_rate(head.t, v.gap_sensor.sample_rate_hz, head.path)
    names = ["t", *[f"point{p}_gap{j}" for p, g in chans.items() for j in range(1, len(g) + 1)]]
    driver = GapsDriver(
        v,
        ln,
        list(chans),
        initial_position_m=initial_position_m,
        initial_speed_mps=initial_speed_mps,
        joint_map=jm,
        speed=speed,
        position=position,
        train_check=train_check,
    )
    block = None if block_s is None else max(int(block_s * v.gap_sensor.sample_rate_hz), 1)
    rows = 0
    t_first = t_last = float("nan")
    for cols in stream.batches(names):
        with rows_offset(rows):
            batch = gap_channels(Recording(cols, path=str(rec_path)), v)
        t = np.asarray(cols["t"], np.float64)
        if rows == 0:
            t_first = float(t[0])
        n = len(t)
        step = n if block is None else block
        for lo in range(0, n, step):
            driver.feed(
                t[lo : lo + step], {p: [g[lo : lo + step] for g in gs] for p, gs in batch.items()}
            )
        rows += n
        t_last = float(t[-1])
    ev = driver.finish()
    return ev, segment_spans(t_first, t_last, driver.holes), driver.holes, v, driver.probe_lags_s


def read_events(path: Path) -> dict[str, np.ndarray]:
    """Read a joint-events table written by ``gaps``."""
    import numpy as np

    from maglev_spd.recording import read_table

    cols, _ = read_table(path, allow_text=True, allow_nan=True)
    for need in ("t", "point", "speed_mps", "position_m", "status"):
        if need not in cols:
            raise RecordingError("missing column", path=str(path), column=need)
    cols["status"] = np.asarray(cols["status"]).astype(str)
    return cols
