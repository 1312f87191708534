"""A short-stator recording's probe channels, the segments between its holes in ``t``,
and the fused train track over them: the library side of ``maglev-spd gaps``/``fuse`` and
of :func:`maglev_spd.api.fuse`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from maglev_spd.errors import RecordingError

if TYPE_CHECKING:
    from maglev_spd.config import VehicleConfig
    from maglev_spd.recording import Recording

__all__ = ["fuse_track", "gap_channels", "segment_spans"]


def gap_channels(rec: Recording, vehicle: VehicleConfig) -> dict[int, list[np.ndarray]]:
    """Point → probe arrays; errors name the missing column or the bad value's row."""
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
