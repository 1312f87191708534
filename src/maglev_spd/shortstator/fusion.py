"""Train-level fusion of every levitation point's joint events (paper B's future work).

Every levitation point crosses every joint of its rail side at its own time, at a known
offset on the train; each joint event (from
:class:`~maglev_spd.shortstator.pipeline.GapPointPipeline`) already refers its position to
the train reference point. :class:`TrainFusion` fuses all of them into one constant-
acceleration Kalman filter, state ``x = [position, speed, acceleration]``:

    x_k = F x_{k−1} + w,   F = [[1, Δ, Δ²/2], [0, 1, Δ], [0, 0, 1]],
    Q = q·[[Δ⁵/20, Δ⁴/8, Δ³/6], [Δ⁴/8, Δ³/3, Δ²/2], [Δ³/6, Δ²/2, Δ]]   (white jerk, density q)

with measurements ``z = [position_m, speed_mps]`` of each event at its time ``t``
(``R = diag(σ_x² + (|v|·σ_t)², (σ_v + ρ_v·|v|)²)``; an event without speed updates the
position only). An event whose normalised innovation ``yᵀS⁻¹y`` exceeds ``gate_chi2`` is
rejected; a point rejected ``point_gate_after`` times in a row is gated out for
``point_hold_s`` (an inconsistent point: wrong map joint, bad probes). Points that drop out
simply stop contributing. A predicted speed that crosses zero is held at standstill (a
braking train stops; without joints there is no measurement while it stands), and eight
rejections in a row from any points restart the filter from the next event (divergence).

Events are taken in order of *emission* (``t_emit``, when the pipeline produced them) and
applied at their own time ``t`` (predicting forward) — or, when an event is older than the
filter's state, shifted to the state's time along the current speed and acceleration. The
track is output on a fixed grid ``k / output_rate_hz`` up to the last sample of each block,
predicted from the latest state: its latency is zero samples beyond the events' own
detection latency, i.e. less than one processing block. Because only events emitted by the
grid time are used, any split of the input into blocks gives the same track.

The filter is hand-written over state arrays in one numba kernel (3 states; filterpy is
not a dependency, and a jitted kernel over explicit arrays is what makes the stage
snapshottable and fast at 100+ Hz for a whole train).

Examples
--------
>>> import numpy as np
>>> f = TrainFusion(output_rate_hz=100.0)
>>> te = np.arange(1, 40) * 0.05            # events every 50 ms at 20 m/s
>>> out = f.process(np.array([0.0, 2.0]), te, te + 0.004, np.ones(39, int), 20.0 * te,
...                 np.full(39, 20.0))
>>> len(out["t"]), round(float(out["speed_mps"][-1]), 3), round(float(out["position_m"][-1]), 2)
(201, 20.0, 40.0)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["TRACK_COLUMNS", "TrainFusion"]

TRACK_COLUMNS = ("t", "position_m", "speed_mps", "accel_mps2", "position_std_m", "speed_std_mps")


@njit(cache=True)
def _predict(x: np.ndarray, p: np.ndarray, dt: float, q: float) -> None:  # pragma: no cover
    f = np.eye(3)
    f[0, 1] = dt
    f[0, 2] = 0.5 * dt * dt
    f[1, 2] = dt
    d2 = dt * dt
    d3 = d2 * dt
    qm = q * np.array(
        [
            [d3 * d2 / 20.0, d2 * d2 / 8.0, d3 / 6.0],
            [d2 * d2 / 8.0, d3 / 3.0, d2 / 2.0],
            [d3 / 6.0, d2 / 2.0, dt],
        ]
    )
    v0 = x[1]
    x[:] = f @ x
    p[:, :] = f @ p @ f.T + qm
    if v0 * x[1] < 0.0:
        # a braking train stops, it does not reverse by itself: hold at standstill
        x[0] -= 0.5 * x[1] * x[1] / x[2] if x[2] != 0.0 else 0.0
        x[1] = 0.0
        x[2] = 0.0


@njit(cache=True)
def _fusion_kernel(
    grid: np.ndarray,
    ev_t: np.ndarray,
    ev_te: np.ndarray,
    ev_pt: np.ndarray,
    ev_pos: np.ndarray,
    ev_v: np.ndarray,
    par: np.ndarray,
    x: np.ndarray,
    p: np.ndarray,
    misc: np.ndarray,
    pts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    # par: 0 q, 1 σx, 2 σt, 3 σv, 4 ρv, 5 gate χ², 6 point gate count, 7 point hold [s],
    #      8 initial σ of acceleration
    # misc: 0 t of state, 1 initialised, 2 updates, 3 consecutive rejections (all points);
    # pts[point]: 0 consecutive rejections, 1 gated until [s]
    q, sx, st, sv, rv, gate, pgate, phold, sa0 = (
        par[0],
        par[1],
        par[2],
        par[3],
        par[4],
        par[5],
        par[6],
        par[7],
        par[8],
    )
    ng = len(grid)
    ne = len(ev_t)
    out = np.full((ng, 5), np.nan)
    used = np.zeros(ne, dtype=np.int8)  # 1 accepted, 2 rejected by the gate, 3 point gated
    e = 0
    for gi in range(ng + 1):
        tg = grid[gi] if gi < ng else np.inf
        while e < ne and ev_te[e] <= tg:
            tm = ev_t[e]
            zp = ev_pos[e]
            zv = ev_v[e]
            pt = ev_pt[e]
            e += 1
            if not np.isfinite(tm) or (not np.isfinite(zp) and not np.isfinite(zv)):
                continue
            if tm < pts[pt, 1]:
                used[e - 1] = 3
                continue
            vabs = abs(zv) if np.isfinite(zv) else abs(x[1])
            r_p = sx * sx + (vabs * st) ** 2
            r_v = (sv + rv * vabs) ** 2
            if misc[1] == 0.0:
                if not np.isfinite(zp):
                    continue
                x[0] = zp
                x[1] = zv if np.isfinite(zv) else 0.0
                x[2] = 0.0
                p[:, :] = 0.0
                p[0, 0] = r_p
                p[1, 1] = r_v if np.isfinite(zv) else 100.0
                p[2, 2] = sa0 * sa0
                misc[0] = tm
                misc[1] = 1.0
                misc[2] = 1.0
                used[e - 1] = 1
                continue
            if tm >= misc[0]:
                _predict(x, p, tm - misc[0], q)
                misc[0] = tm
            else:
                # older than the state: move the measurement to the state's time
                dt = misc[0] - tm
                if np.isfinite(zp):
                    zp += x[1] * dt + 0.5 * x[2] * dt * dt
                if np.isfinite(zv):
                    zv += x[2] * dt
                r_p += (np.sqrt(p[1, 1]) * dt) ** 2
                r_v += (np.sqrt(p[2, 2]) * dt) ** 2
            rows = np.zeros(2, dtype=np.int64)
            m = 0
            if np.isfinite(zp):
                rows[m] = 0
                m += 1
            if np.isfinite(zv):
                rows[m] = 1
                m += 1
            h = np.zeros((m, 3))
            z = np.zeros(m)
            r = np.zeros((m, m))
            for i in range(m):
                h[i, rows[i]] = 1.0
                z[i] = zp if rows[i] == 0 else zv
                r[i, i] = r_p if rows[i] == 0 else r_v
            y = z - h @ x
            s = h @ p @ h.T + r
            si = np.linalg.inv(s)
            d2 = y @ si @ y
            if d2 > gate:
                used[e - 1] = 2
                misc[3] += 1.0
                if misc[3] >= 8.0 and np.isfinite(ev_pos[e - 1]):
                    # every point disagrees with the filter: it has diverged (or started on
                    # a bad event); restart from this one
                    x[0] = ev_pos[e - 1]
                    x[1] = ev_v[e - 1] if np.isfinite(ev_v[e - 1]) else x[1]
                    x[2] = 0.0
                    p[:, :] = 0.0
                    p[0, 0] = r_p
                    p[1, 1] = r_v
                    p[2, 2] = sa0 * sa0
                    misc[0] = tm
                    misc[3] = 0.0
                    used[e - 1] = 1
                    continue
                pts[pt, 0] += 1.0
                if pts[pt, 0] >= pgate:
                    pts[pt, 1] = tm + phold
                    pts[pt, 0] = 0.0
                continue
            pts[pt, 0] = 0.0
            misc[3] = 0.0
            k = p @ h.T @ si
            x[:] = x + k @ y
            ikh = np.eye(3) - k @ h
            # P = (I − KH) P (I − KH)ᵀ + K R Kᵀ — Joseph form, stays symmetric positive
            p[:, :] = ikh @ p @ ikh.T + k @ r @ k.T
            misc[2] += 1.0
            used[e - 1] = 1
        if gi < ng and misc[1] == 1.0:
            xx = x.copy()
            pp = p.copy()
            dt = tg - misc[0]
            if dt > 0:
                _predict(xx, pp, dt, q)
            out[gi, 0] = xx[0]
            out[gi, 1] = xx[1]
            out[gi, 2] = xx[2]
            out[gi, 3] = np.sqrt(pp[0, 0])
            out[gi, 4] = np.sqrt(pp[1, 1])
    return out, used


class TrainFusion(Stage):
    """Fuse all levitation points' joint events into one track at a fixed rate.

    Parameters
    ----------
    output_rate_hz
        Rate of the output track [Hz] (≥ 100 Hz per design).
    n_points
        Largest levitation point number (size of the per-point gating state) [-].
    jerk_psd
        Spectral density ``q`` of the white jerk of the constant-acceleration model
        [m²/s⁵]; a train's jerk is limited to about 1 m/s³ for comfort.
    sigma_position_m, sigma_time_s
        Position noise of a joint event: map/snap error and the event-time error (times
        ``|v|``) [m], [s].
    sigma_speed_mps, sigma_speed_rel
        Speed noise of a joint event: ``σ_v + ρ_v·|v|`` [m/s], [-].
    gate_chi2
        Normalised-innovation gate (2 degrees of freedom; 16 ≈ 99.97 %) [-].
    point_gate_after, point_hold_s
        A point rejected this many times in a row is ignored for ``point_hold_s`` [s].

    Inputs: ``t`` (the block's sample times, the clock) [s], and the block's joint events
    ``ev_t`` [s], ``ev_t_emit`` [s], ``ev_point``, ``ev_position_m`` (train reference) [m],
    ``ev_speed_mps`` [m/s] (NaN allowed). Outputs the track :data:`TRACK_COLUMNS` on the grid
    (NaN before the first event) and, per event, ``used`` (1 accepted, 2 rejected by the
    gate, 3 point gated out, 0 not usable). Latency 0 samples.

    Examples
    --------
    >>> TrainFusion(output_rate_hz=200.0).latency_samples
    0
    """

    latency_samples = 0

    def __init__(
        self,
        output_rate_hz: float = 200.0,
        n_points: int = 64,
        jerk_psd: float = 0.5,
        sigma_position_m: float = 0.003,
        sigma_time_s: float = 3e-5,
        sigma_speed_mps: float = 0.002,
        sigma_speed_rel: float = 5e-4,
        gate_chi2: float = 16.0,
        point_gate_after: int = 3,
        point_hold_s: float = 2.0,
    ) -> None:
        if not output_rate_hz > 0:
            raise InputError(f"{output_rate_hz=} must be > 0 Hz")
        if n_points < 1:
            raise InputError(f"{n_points=} must be >= 1")
        self.output_rate_hz = output_rate_hz
        self.n_points = n_points
        self.jerk_psd = jerk_psd
        self.sigma_position_m = sigma_position_m
        self.sigma_time_s = sigma_time_s
        self.sigma_speed_mps = sigma_speed_mps
        self.sigma_speed_rel = sigma_speed_rel
        self.gate_chi2 = gate_chi2
        self.point_gate_after = point_gate_after
        self.point_hold_s = point_hold_s
        self._par = np.array(
            [
                jerk_psd,
                sigma_position_m,
                sigma_time_s,
                sigma_speed_mps,
                sigma_speed_rel,
                gate_chi2,
                float(point_gate_after),
                point_hold_s,
                1.0,
            ]
        )
        self._par.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        self._state = {
            "x": np.zeros(3),
            "p": np.zeros((3, 3)),
            "misc": np.zeros(4),
            "pts": np.zeros((self.n_points + 1, 2)),
            "next_k": np.full(1, np.nan),
        }  # next grid index (NaN: from t[0])

    def process(  # type: ignore[override]
        self,
        t: np.ndarray,
        ev_t: np.ndarray,
        ev_t_emit: np.ndarray,
        ev_point: np.ndarray,
        ev_position_m: np.ndarray,
        ev_speed_mps: np.ndarray,
    ) -> Outputs:
        """Fuse one block's events; track samples up to the block's last sample time."""
        t = np.asarray(t, dtype=np.float64)
        evs = [
            np.asarray(a, dtype=np.float64) for a in (ev_t, ev_t_emit, ev_position_m, ev_speed_mps)
        ]
        pt = np.asarray(ev_point, dtype=np.int64)
        if any(len(a) != len(pt) for a in evs):
            raise InputError("event arrays differ in length")
        if len(pt) and (pt.min() < 0 or pt.max() > self.n_points):
            raise InputError(f"event point {int(pt.max())} outside 0..{self.n_points}")
        st = self._state
        rate = self.output_rate_hz
        if len(t) and not np.isfinite(st["next_k"][0]):
            st["next_k"][0] = np.ceil(t[0] * rate - 1e-9)
        if len(t):
            k1 = np.floor(t[-1] * rate + 1e-9)
            k0 = st["next_k"][0]
            grid = np.arange(k0, k1 + 1) / rate if k1 >= k0 else np.zeros(0)
            st["next_k"][0] = max(k0, k1 + 1)
        else:
            grid = np.zeros(0)
        order = np.lexsort((pt, evs[0], evs[1]))  # by t_emit, then t, then point
        out, used = _fusion_kernel(
            grid,
            evs[0][order],
            evs[1][order],
            pt[order],
            evs[2][order],
            evs[3][order],
            self._par,
            st["x"],
            st["p"],
            st["misc"],
            st["pts"],
        )
        used_in = np.zeros(len(pt), dtype=np.int8)
        used_in[order] = used
        return {
            "t": grid,
            "position_m": out[:, 0],
            "speed_mps": out[:, 1],
            "accel_mps2": out[:, 2],
            "position_std_m": out[:, 3],
            "speed_std_mps": out[:, 4],
            "used": used_in,
        }
