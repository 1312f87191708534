"""Joint-crossing times of each probe and height steps between probes (paper B step 4).

A probe passing a rail joint reads a bump of 10–20 mm (paper B Fig. 2). All probes of a
levitation point see the same magnet gap, so the bump of probe ``j`` is isolated as its
*excess* over the median of the healthy probes, ``e_j = s_j − median_i s_i − o_j`` (which
removes the gap's fluctuation and the controller's reaction; ``o_j`` is the probe's slow
offset from the others, tracked between bumps, which removes calibration offsets and
drift). A bump starts when ``e_j`` exceeds ``off_mm``, ends when it falls below it, and
counts when its peak reached ``on_mm`` and it lasted at least ``min_samples``. Its
crossing time is the centroid of ``e_j − off_mm`` over the bump — the instant the
derivative (paper B step 2) changes sign for a symmetric bump, but using every sample of
the bump, to a fraction of a sample.

Close probes: probes closer along the rail than a bump's reach (``reach_mm``, the
footprint plus the widest joint) can be over one joint at once, their bumps overlapping in
time. While one of them is in a bump, the median of all would take up its neighbours'
rising or falling readings and cut the overlapping parts of their bumps, moving the
centroids apart; the reference is then the median of the offset-corrected readings
``s_i − o_i`` of the healthy probes out of reach of every bump in progress (the same level
from any subset). With no probe within reach of another (the default 80 mm spacing) this
changes nothing unless two probes are in a bump at the same time.

Height steps as track features: a probe that has crossed onto a panel a few mm higher reads
that much above the probes still on the old one, and its excess would stay above
``off_mm`` until they follow — a "bump" as long as the sensor, its centroid far off
(a 3 mm step once made all four probes of a passage look faulty). A bump that has fallen
from ``on_mm`` and stays above ``off_mm`` for twice its rise time (plus three samples for
the lag's tail) after it was last at ``on_mm`` has ended on a new level: its crossing is
the centroid of its symmetric part, and the level becomes the probe's *panel level*,
subtracted from its readings for the reference and the excess (so the median of the
readings less their levels stays the common gap while the others cross). Only once the
probe's offset has been tracked for ``offset_tau_s`` (before, a level cannot be told from
it). A step down is not taken up: a transient below the others after a bump cannot be told
from it here; up to twice ``off_mm`` it moves no bump with four probes, a larger one starts
the trailing probes' bumps early (the speed stage sets them aside or calls them
inconsistent). With steps below ``off_mm`` nothing of this applies.

The height step between panels is measured on every probe pair ``(a, b)`` from the
difference ``s_a − s_b`` (free of the common gap): its mean before the leading probe's
bump, and between the end of that bump and the start of the trailing probe's bump; the
step (forward convention: gap after the joint minus before, seen in the direction of
increasing position) is ``after − before`` whichever probe leads.

Examples
--------
>>> import numpy as np
>>> fs = 5000.0
>>> t = np.arange(2000) / fs
>>> bump = lambda tc: 12.0 * np.exp(-0.5 * ((t - tc) / 0.001) ** 2)
>>> s = [8.0 + bump(0.1 + 0.01 * j) for j in range(4)]
>>> det = CrossingDetector(n_probes=4, sample_rate_hz=fs)
>>> ev = det.process(t, *s, *[np.zeros(2000, np.int8)] * 4)
>>> ev["probe"].tolist()
[1, 2, 3, 4]
>>> np.round(ev["t_cross"], 4).tolist()
[0.1, 0.11, 0.12, 0.13]
"""

from __future__ import annotations

import itertools

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.shortstator.kernel import CROSSINGS, run_kernel
from maglev_spd.stage import Outputs, Stage

__all__ = ["DEFAULT_REACH_MM", "MAX_JOINT_WIDTH_MM", "CrossingDetector", "near_masks"]

#: Widest rail joint the detector expects (design.md §4: joints of 10–40 mm) [mm].
MAX_JOINT_WIDTH_MM = 40.0
#: Reach of a bump for the default footprint (30 mm probe + 2 × 5 mm fringe) [mm].
DEFAULT_REACH_MM = 40.0 + MAX_JOINT_WIDTH_MM

_CROSS_FIELDS = (
    "probe",
    "t_cross",
    "peak_mm",
    "area_mm_s",
    "duration_s",
    "code",
    "fault_mask",
    "t_emit",
)
_STEP_FIELDS = ("step_t", "step_a", "step_b", "step_mm")
# the kernel writes N_CROSS_FIELDS / N_STEP_FIELDS columns in these orders


def events_to_outputs(ev: np.ndarray, sv: np.ndarray) -> Outputs:
    """Crossing rows (``_CROSS_FIELDS``) and step rows (``_STEP_FIELDS``) → output dict."""
    out: Outputs = {}
    for i, name in enumerate(_CROSS_FIELDS):
        col = ev[:, i]
        out[name] = col.astype(np.int64) if name in ("probe", "code", "fault_mask") else col
    for i, name in enumerate(_STEP_FIELDS):
        col = sv[:, i]
        out[name] = col.astype(np.int64) if name in ("step_a", "step_b") else col
    return out


def near_masks(
    probe_offsets_mm: tuple[float, ...] | None, n_probes: int, reach_mm: float
) -> np.ndarray:
    """Per probe, the bit mask of the probes closer than ``reach_mm`` along the rail
    (itself included): the probes that can be over one joint with it.

    Examples
    --------
    >>> near_masks((0.0, 38.0, 104.0, 147.0), 4, 60.0).tolist()
    [3, 3, 12, 12]
    >>> near_masks(None, 3, 80.0).tolist()
    [1, 2, 4]
    """
    if probe_offsets_mm is None:
        return np.array([1 << j for j in range(n_probes)], dtype=np.int64)
    x = np.asarray(probe_offsets_mm, dtype=np.float64)
    if x.shape != (n_probes,):
        raise InputError(f"probe_offsets_mm={probe_offsets_mm!r}: expected {n_probes} offsets [mm]")
    close = np.abs(x[:, None] - x[None, :]) < reach_mm
    return (close * (1 << np.arange(n_probes))).sum(axis=1).astype(np.int64)


class CrossingDetector(Stage):
    """Find each probe's joint-crossing time and every pair's height step (paper B step 4).

    Parameters
    ----------
    n_probes
        Probes of the levitation point [-].
    sample_rate_hz
        Sample rate [Hz].
    on_mm
        A bump counts when its excess peak reaches this [mm] (joint bumps are 10–20 mm).
    off_mm
        A bump starts and ends where its excess crosses this [mm]; above the largest height
        step (±1 mm) and the probes' disagreement.
    min_samples
        Shortest bump that counts [samples] (rejects noise spikes; a 100 km/h bump is ≥ 9).
    max_bump_s
        A bump longer than this is abandoned (train standing over a joint) [s]; 1.5 s ≈ the
        90 mm footprint at 0.2 km/h.
    step_tau_s
        Time constant of the pair-difference level before a joint [s].
    offset_tau_s
        Time constant of each probe's slow offset from the others' median (calibration
        offsets, slow drift), tracked outside bumps and removed from the excess [s].
    probe_offsets_mm
        Probe positions along the rail, probe 1 first [mm]; ``None``: no two probes are
        within ``reach_mm`` (the probes' bumps never overlap).
    reach_mm
        Two probes closer than this along the rail can be over one joint at once [mm]: the
        length of the longest bump, the probe footprint plus the widest joint (default
        :data:`DEFAULT_REACH_MM`).

    Inputs ``t`` [s], the filtered readings ``s1..sP`` [mm] and the fault codes
    ``fault1..faultP`` of :class:`~maglev_spd.shortstator.faults.ProbeFaultMonitor`.
    Outputs (events, any length): ``probe``, ``t_cross`` [s], ``peak_mm``, ``area_mm_s``,
    ``duration_s``, ``code`` (largest fault code seen during the bump), ``fault_mask``
    (bit ``j-1`` set when probe ``j`` was marked faulty at the bump's end), ``t_emit`` (time
    of the sample that ended the bump [s]); height steps (``step_t`` is the emission time)
    ``step_t`` [s], ``step_a``, ``step_b``, ``step_mm``. Latency: a crossing is emitted when
    its bump ends, ``H/|v|`` after the crossing time (a few ms; 0.16 s at 1 km/h).

    Examples
    --------
    >>> det = CrossingDetector(n_probes=2)
    >>> sorted(det.process(np.zeros(0), np.zeros(0), np.zeros(0),
    ...        np.zeros(0, np.int8), np.zeros(0, np.int8)))[:3]
    ['area_mm_s', 'code', 'duration_s']
    """

    latency_samples = 0

    def __init__(
        self,
        n_probes: int = 4,
        sample_rate_hz: float = 5000.0,
        on_mm: float = 5.0,
        off_mm: float = 1.5,
        min_samples: int = 3,
        max_bump_s: float = 1.5,
        step_tau_s: float = 0.02,
        offset_tau_s: float = 0.5,
        probe_offsets_mm: tuple[float, ...] | None = None,
        reach_mm: float = DEFAULT_REACH_MM,
    ) -> None:
        if not 0 < off_mm < on_mm:
            raise InputError(f"need 0 < off_mm < on_mm, got {off_mm=}, {on_mm=}")
        if n_probes < 2:
            raise InputError(f"{n_probes=} must be >= 2 (crossing times need a pair)")
        self.n_probes = n_probes
        self.sample_rate_hz = sample_rate_hz
        self.on_mm = on_mm
        self.off_mm = off_mm
        self.min_samples = min_samples
        self.max_bump_s = max_bump_s
        self.step_tau_s = step_tau_s
        self.offset_tau_s = offset_tau_s
        if not reach_mm > 0:
            raise InputError(f"{reach_mm=} must be > 0 mm")
        self.probe_offsets_mm = None if probe_offsets_mm is None else tuple(probe_offsets_mm)
        self.reach_mm = reach_mm
        self._near = near_masks(self.probe_offsets_mm, n_probes, reach_mm)
        self._near.setflags(write=False)
        self._par = np.array(
            [
                on_mm,
                off_mm,
                float(min_samples),
                max_bump_s,
                1.0 - np.exp(-1.0 / (step_tau_s * sample_rate_hz)),
                1.0 / sample_rate_hz,
                1.0 - np.exp(-1.0 / (offset_tau_s * sample_rate_hz)),
            ]
        )
        self._pairs = np.array(list(itertools.combinations(range(n_probes), 2)), dtype=np.int64)
        self._par.setflags(write=False)
        self._pairs.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        self._state = {
            "probes": np.zeros((self.n_probes, 19)),
            "pairs": np.zeros((len(self._pairs), 7)),
        }

    def process(self, t: np.ndarray, *arrays: np.ndarray) -> Outputs:  # type: ignore[override]
        """Process one block: ``t``, ``s1..sP``, ``fault1..faultP``."""
        p = self.n_probes
        if len(arrays) != 2 * p:
            raise InputError(
                f"expected t, {p} readings and {p} fault arrays, got {1 + len(arrays)} arrays"
            )
        t = np.asarray(t, dtype=np.float64)
        n = len(t)
        s = np.vstack([np.asarray(a, dtype=np.float64) for a in arrays[:p]]).reshape(p, n)
        code = np.vstack([np.asarray(a, dtype=np.int8) for a in arrays[p:]]).reshape(p, n)
        ev, sv = run_kernel(CROSSINGS, None, None, self, t, np.zeros((p, 0)), s_in=s, code_in=code)
        return events_to_outputs(ev, sv)
