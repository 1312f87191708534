"""Probe fault judgement from the gap signals alone (paper B §1.2.2, step 3).

Every probe of one levitation point gets a fault code per sample:

==== ========= ================================================================
code name      rule (all thresholds are constructor parameters)
==== ========= ================================================================
0    ok
1    dead      reads at/below the range minimum or NaN, or at/above the maximum,
               for longer than ``dead_s``
2    stuck     raw reading exactly unchanged for longer than ``stuck_s``
3    noisy     running mean |second difference| above ``noisy_mm`` and above
               ``noisy_ratio`` × the quietest other probe's (a majority of noisy
               probes is noisy too)
4    drift     running mean of (reading − median of all probes), clipped to ±5 mm,
               beyond ±``drift_mm`` from the probe's own offset (that mean three
               ``drift_tau_s`` after its first valid reading: a calibration offset or
               gain is no drift; no drift is judged before)
5    dropout   a low (≤ minimum or NaN) reading within the last ``hold_s``
==== ========= ================================================================

Dead and stuck stay marked for ``hold_s`` after the condition ends. A high (saturated)
reading shorter than ``dead_s`` is a clipped joint bump, not a fault.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> ok = 8.0 + rng.normal(0, 0.02, 3000)
>>> mon = ProbeFaultMonitor(n_probes=4, sample_rate_hz=5000.0)
>>> codes = mon.process(ok, ok + 0.01, ok - 0.01, np.zeros(3000))
>>> int(codes["fault1"][-1]), int(codes["fault4"][-1])
(0, 1)
"""

from __future__ import annotations

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.shortstator.kernel import FAULTS, WRITE_CODES, run_kernel
from maglev_spd.stage import Outputs, Stage

__all__ = ["FAULT_NAMES", "ProbeFaultMonitor"]

FAULT_NAMES = ("ok", "dead", "stuck", "noisy", "drift", "dropout")


class ProbeFaultMonitor(Stage):
    """Judge and mark probe faults per sample from the raw readings (paper B step 3).

    Parameters
    ----------
    n_probes
        Probes of the levitation point [-].
    sample_rate_hz
        Sample rate [Hz].
    range_min_mm, range_max_mm, margin_mm
        Sensor range; readings within ``margin_mm`` of an end count as clipped [mm].
    dead_s
        An out-of-range run longer than this is a dead probe [s] (default 0.1 s; the
        longest clipped bump peak is a few ms).
    stuck_s
        An unchanged raw reading for longer than this is a stuck probe [s] (default 0.05 s:
        250 samples, impossible for a live probe with noise above the ADC step).
    hold_s
        Dead/stuck/dropout stay marked this long after the condition ends [s].
    noisy_tau_s, noisy_mm, noisy_ratio
        Time constant [s] of the running mean |second difference|, its absolute threshold
        [mm] and its ratio to the quietest other probe's [-].
    drift_tau_s, drift_mm
        Time constant [s] and threshold [mm] of the running offset from the probes' median.

    Outputs ``fault{j}`` (int8 code, see the module table). Latency 0 samples (a fault is
    marked at the first sample its rule fires; the rules themselves need ``dead_s``,
    ``stuck_s`` or about one time constant to fire).

    Examples
    --------
    >>> m = ProbeFaultMonitor(n_probes=2)
    >>> m.process(np.full(5, 8.0), np.array([8.0, 0.0, 8.0, 8.0, 8.0]))["fault2"].tolist()
    [0, 5, 5, 5, 5]
    """

    latency_samples = 0

    def __init__(
        self,
        n_probes: int = 4,
        sample_rate_hz: float = 5000.0,
        range_min_mm: float = 0.0,
        range_max_mm: float = 30.0,
        margin_mm: float = 0.05,
        dead_s: float = 0.1,
        stuck_s: float = 0.05,
        hold_s: float = 1.0,
        noisy_tau_s: float = 0.2,
        noisy_mm: float = 0.4,
        noisy_ratio: float = 4.0,
        drift_tau_s: float = 1.0,
        drift_mm: float = 2.5,
    ) -> None:
        if n_probes < 1:
            raise InputError(f"{n_probes=} must be >= 1")
        for name, val in (
            ("dead_s", dead_s),
            ("stuck_s", stuck_s),
            ("hold_s", hold_s),
            ("noisy_tau_s", noisy_tau_s),
            ("drift_tau_s", drift_tau_s),
        ):
            if not val > 0:
                raise InputError(f"{name}={val!r} must be > 0 s")
        self.n_probes = n_probes
        self.sample_rate_hz = sample_rate_hz
        self.range_min_mm = range_min_mm
        self.range_max_mm = range_max_mm
        self.margin_mm = margin_mm
        self.dead_s = dead_s
        self.stuck_s = stuck_s
        self.hold_s = hold_s
        self.noisy_tau_s = noisy_tau_s
        self.noisy_mm = noisy_mm
        self.noisy_ratio = noisy_ratio
        self.drift_tau_s = drift_tau_s
        self.drift_mm = drift_mm
        fs = sample_rate_hz
        self._par = np.array(
            [
                range_min_mm + margin_mm,
                range_max_mm - margin_mm,
                dead_s * fs,
                stuck_s * fs,
                hold_s * fs,
                1.0 - np.exp(-1.0 / (noisy_tau_s * fs)),
                noisy_mm,
                noisy_ratio,
                1.0 - np.exp(-1.0 / (drift_tau_s * fs)),
                drift_mm,
            ]
        )
        self._par.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        st = np.zeros((self.n_probes, 12))
        st[:, 1] = 1e12  # no dropout seen
        st[:, 4] = 1e12  # not dead
        st[:, 10] = 1e12  # not stuck
        st[:, 3] = np.nan
        st[:, 11] = np.nan  # the probe's own offset from the others, not yet known
        self._state = {"st": st}

    def process(self, *gaps: np.ndarray) -> Outputs:
        """Mark faults for one block of raw readings [mm], probe 1 first."""
        if len(gaps) != self.n_probes:
            raise InputError(f"expected {self.n_probes} probe arrays, got {len(gaps)}")
        x = np.vstack([np.asarray(g, dtype=np.float64) for g in gaps]) if gaps else None
        if x is None or x.shape[1] == 0:
            return {f"fault{j + 1}": np.zeros(0, dtype=np.int8) for j in range(self.n_probes)}
        codes = np.zeros(x.shape, dtype=np.int8)
        run_kernel(FAULTS | WRITE_CODES, None, self, None, np.zeros(0), x, code_out=codes)
        return {f"fault{j + 1}": codes[j] for j in range(self.n_probes)}
