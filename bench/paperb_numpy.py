"""Paper B's speed and position algorithm as a user would write it in plain numpy / scipy:
the reference the short-stator benchmark measures this project's chains against (issue 5,
"a plain numpy/Python implementation of paper B").

Offline, one recording at a time, vectorised wherever the work is not sequential:

1. filter each probe (scipy's 2nd-order Butterworth at 1 kHz, started at the first value);
2. differentiate (``np.gradient``);
3. mark faults per sample: a reading at the measuring range's limits, not finite, or
   unchanged for ``stuck_s`` (a stuck probe);
4. a probe is over a joint where its reading exceeds the median of the four by more than
   ``off_mm`` for at least ``min_samples`` and by ``on_mm`` at the peak; the crossing time
   is where the derivative changes sign inside that stretch (linear interpolation), and
   the probe pair follows the fault rules (healthy: 1–3; 1 or 2 faulty: 3–4; 3 or 4
   faulty: 1–2; 1 and 3, or three or more: no speed);
5. ``V = L / t`` between the pair's crossings of one joint (the crossings within 0.5 s of
   each crossing of probe 1: enough for the benchmark's healthy recordings);
6. position: the distance between consecutive joints, ∫V dt of the speeds (trapezoid),
   corrected to the nearest standard panel length, accumulated.

It is not streaming (the whole recording in memory) and holds no state between calls: a
user's script, not a stage. Its events are compared with the truth by the benchmark, so
the ratio is against a working implementation.
"""

from __future__ import annotations

import numpy as np
from scipy import signal


def paper_b_numpy(
    t: np.ndarray,
    gaps_mm: np.ndarray,
    probe_offsets_mm: np.ndarray,
    panel_lengths_m: tuple[float, ...],
    initial_position_m: float,
    sample_rate_hz: float = 5000.0,
    range_mm: tuple[float, float] = (0.0, 30.0),
    on_mm: float = 5.0,
    off_mm: float = 1.5,
    min_samples: int = 3,
    stuck_s: float = 0.05,
) -> dict[str, np.ndarray]:
    """Joint events ``t``, ``speed_mps``, ``position_m`` of one levitation point.

    ``gaps_mm`` is (4, n): the four probes' readings [mm]; ``probe_offsets_mm`` their
    positions along the rail [mm]; ``initial_position_m`` the position at the first joint.
    """
    b, a = signal.butter(2, 1000.0 / (sample_rate_hz / 2))
    zi = signal.lfilter_zi(b, a)
    s = np.vstack([signal.lfilter(b, a, g, zi=zi * g[0])[0] for g in gaps_mm])
    ds = np.gradient(s, axis=1)
    # faults: at the range limits, not finite, or flat for stuck_s
    lo, hi = range_mm
    bad = ~np.isfinite(gaps_mm) | (gaps_mm <= lo + 0.05) | (gaps_mm >= hi - 0.05)
    flat = np.zeros_like(bad)
    flat[:, 1:] = np.diff(gaps_mm, axis=1) == 0.0
    run = max(1, int(stuck_s * sample_rate_hz))
    kernel = np.ones(run)
    flat_run = np.vstack([np.convolve(f, kernel)[: f.size] >= run for f in flat.astype(float)])
    faulty = bad | flat_run
    # bumps: excess over the probes' median
    excess = s - np.median(s, axis=0)
    crossings = []
    for j in range(4):
        above = excess[j] > off_mm
        edges = np.flatnonzero(np.diff(above.astype(np.int8)))
        starts, ends = edges[::2] + 1, edges[1::2] + 1
        if above[0]:
            starts, ends = np.r_[0, starts], ends
        n = min(len(starts), len(ends))
        tj, fj = [], []
        for i0, i1 in zip(starts[:n], ends[:n], strict=True):
            if i1 - i0 < min_samples or excess[j, i0:i1].max() < on_mm:
                continue
            d = ds[j, i0:i1]
            k = np.flatnonzero((d[:-1] > 0) & (d[1:] <= 0))
            if len(k) == 0:
                continue
            k0 = int(k[np.argmax(s[j, i0 + k])])  # the highest sign change
            frac = d[k0] / (d[k0] - d[k0 + 1])
            i = i0 + k0
            tj.append(t[i] + frac * (t[i + 1] - t[i]))
            fj.append(bool(faulty[j, i0:i1].any()))
        crossings.append((np.array(tj), np.array(fj, bool)))
    # speed: pair by the fault rules, per crossing of the leading probe of the pair
    ev_t, ev_v = [], []
    window_s = 0.5
    for tc in crossings[0][0]:  # one joint per crossing of probe 1 (no faults in the bench)
        near = []
        for tj, fj in crossings:
            m = np.flatnonzero(np.abs(tj - tc) < window_s)
            near.append((tj[m[0]], fj[m[0]]) if len(m) else (np.nan, True))
        fault = [f for _, f in near]
        if (fault[0] and fault[2]) or sum(fault) >= 3:
            continue  # paper B: stop and alarm
        if not any(fault):
            pa, pb = 0, 2
        elif fault[0] or fault[1]:
            pa, pb = 2, 3
        else:
            pa, pb = 0, 1
        dt = near[pb][0] - near[pa][0]
        if not np.isfinite(dt) or dt == 0.0:
            continue
        ev_t.append(near[pa][0])
        ev_v.append((probe_offsets_mm[pb] - probe_offsets_mm[pa]) * 1e-3 / dt)
    ev_t_a, ev_v_a = np.array(ev_t), np.array(ev_v)
    # position: integrate the speeds between joints, snap each distance to a panel length
    steps = 0.5 * (ev_v_a[1:] + ev_v_a[:-1]) * np.diff(ev_t_a)
    panels = np.asarray(panel_lengths_m)
    snapped = np.array(
        [np.sign(d) * panels[np.argmin(np.abs(abs(d) - panels))] for d in steps], float
    )
    position = initial_position_m + np.r_[0.0, np.cumsum(snapped)]
    return {"t": ev_t_a, "speed_mps": ev_v_a, "position_m": position[: len(ev_t_a)]}
