"""Position from the joint events: integrate speed, correct to standard panel lengths, accumulate
(paper B §1.2.3–1.2.4).

At each joint event ``k`` (time ``t_k``, speed ``V_k``) the distance since the previous joint
is integrated with the speed taken linear between the two updates (paper B step 2,
``D_temp = ∫ V dt``): ``ΔD_temp = ½(V_{k−1} + V_k)(t_k − t_{k−1})``. It is replaced by the
nearest standard panel length ``D_n`` (step 3, ``ΔD`` = the smallest ``|ΔD_temp − D_n|``),
signed by the direction of travel, and accumulated (step 4, ``D = Σ(D_temp ± ΔD)``).

The first joint after the start is not a whole panel away, so its distance is integrated
and not corrected: from ``initial_position_m`` at ``t0_s`` with the first measured speed held
(or ramped from ``initial_speed_mps`` when given). An event without speed (alarm) is
integrated with the last valid speed. When the line's joint map is known
(``joint_positions_m`` of this rail side), every joint is instead matched to the nearest map
joint (beyond the paper), and the event's ``map_joint`` is that joint's index.

Position refers to the train reference point: a joint at ``J`` under probe 1 of a point
``offset_m`` behind the reference means the reference is at ``J + offset_m``.

Examples
--------
>>> import numpy as np
>>> pos = PanelPositioner(panel_lengths_m=(12.0, 6.0), offset_m=0.0, initial_position_m=0.0)
>>> out = pos.process(np.array([1.2, 2.41, 3.59]), np.full(3, 10.0))
>>> out["position_m"].tolist()
[12.0, 24.0, 36.0]
"""

from __future__ import annotations

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["PanelPositioner"]


class PanelPositioner(Stage):
    """Paper B's positioning for one levitation point.

    Parameters
    ----------
    panel_lengths_m
        Standard rail-panel lengths ``D_1..D_n`` [m].
    offset_m
        Offset of the point's probe 1 behind the train reference point [m].
    initial_position_m
        Train reference position at ``t0_s`` [m] (e.g. the station stop).
    t0_s
        Time of ``initial_position_m`` [s].
    initial_speed_mps
        Speed at ``t0_s`` [m/s]; ``None`` = hold the first measured speed back to ``t0_s``.
    joint_positions_m, joint_ids
        This rail side's joint map (positions [m] and their indices); ``None`` = unknown.

    Inputs ``t`` [s] and ``speed_mps`` [m/s] of the joint events; outputs ``position_m``
    (train reference at ``t``) [m] and ``map_joint`` (index on the map, −1 without one).
    Latency 0 events.
    """

    latency_samples = 0

    def __init__(
        self,
        panel_lengths_m: tuple[float, ...] = (12.0, 9.0, 6.0),
        offset_m: float = 0.0,
        initial_position_m: float | None = 0.0,
        t0_s: float = 0.0,
        initial_speed_mps: float | None = None,
        joint_positions_m: tuple[float, ...] | None = None,
        joint_ids: tuple[int, ...] | None = None,
    ) -> None:
        if initial_position_m is None:
            raise InputError(
                "PanelPositioner needs initial_position_m (paper B starts from a known position)"
            )
        lengths = np.asarray(panel_lengths_m, dtype=np.float64)
        if lengths.ndim != 1 or len(lengths) == 0 or np.any(lengths <= 0):
            raise InputError(f"panel_lengths_m={panel_lengths_m!r} must be positive lengths [m]")
        self.panel_lengths_m = tuple(float(x) for x in lengths)
        self.offset_m = offset_m
        self.initial_position_m = initial_position_m
        self.t0_s = t0_s
        self.initial_speed_mps = initial_speed_mps
        self.joint_positions_m = (
            None if joint_positions_m is None else tuple(float(x) for x in joint_positions_m)
        )
        self.joint_ids = None if joint_ids is None else tuple(int(i) for i in joint_ids)
        if self.joint_positions_m is not None:
            jp = np.asarray(self.joint_positions_m)
            if np.any(np.diff(jp) <= 0):
                raise InputError("joint_positions_m must be strictly increasing [m]")
            ids = self.joint_ids if self.joint_ids is not None else range(len(jp))
            self._map_ids = np.asarray(ids, dtype=np.int64)
            if len(self._map_ids) != len(jp):
                raise InputError("joint_ids and joint_positions_m differ in length")
            self._jp = jp
            self._jp.setflags(write=False)
        self._lengths = lengths
        self._lengths.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        # last t, last valid speed, probe-1 position D, events seen
        x0 = float(self.initial_position_m)  # not None: checked in __init__
        self._state = {"st": np.array([self.t0_s, np.nan, x0 - self.offset_m, 0.0])}

    def process(self, t: np.ndarray, speed_mps: np.ndarray) -> Outputs:  # type: ignore[override]
        """Position at each joint event."""
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(speed_mps, dtype=np.float64)
        if t.shape != v.shape:
            raise InputError(f"t and speed_mps differ in shape: {t.shape} vs {v.shape}")
        st = self._state["st"]
        pos = np.empty(len(t))
        mj = np.full(len(t), -1, dtype=np.int64)
        for k in range(len(t)):
            vk = v[k] if np.isfinite(v[k]) else st[1]
            first = st[3] == 0
            if not np.isfinite(vk):
                vk = 0.0
            if first:
                v0 = vk if self.initial_speed_mps is None else self.initial_speed_mps
                d_temp = 0.5 * (v0 + vk) * (t[k] - st[0])
                step = d_temp
            else:
                vprev = st[1] if np.isfinite(st[1]) else vk
                d_temp = 0.5 * (vprev + vk) * (t[k] - st[0])
                i = int(np.argmin(np.abs(np.abs(d_temp) - self._lengths)))
                step = float(np.sign(d_temp)) * self._lengths[i]
            d = st[2] + step
            if self.joint_positions_m is not None:
                est = st[2] + d_temp
                i = int(np.argmin(np.abs(self._jp - est)))
                d = self._jp[i]
                mj[k] = self._map_ids[i]
            st[2] = d
            st[0] = t[k]
            if np.isfinite(v[k]):
                st[1] = v[k]
            st[3] += 1
            pos[k] = d + self.offset_m
        return {"position_m": pos, "map_joint": mj}
