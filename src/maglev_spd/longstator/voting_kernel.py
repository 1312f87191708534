"""The voting switcher's compiled kernel: one block, sample by sample.

:func:`vote_kernel` runs the voting rule (module docstring of
:mod:`maglev_spd.longstator.voting`) as a sequence of named steps, each an
``inline="always"`` numba function of its own module: start-up
(:mod:`~maglev_spd.longstator.voting_start`), gap zones and the vote
(:mod:`~maglev_spd.longstator.voting_gap`), the output and the motion prediction
(:mod:`~maglev_spd.longstator.voting_output`), coasting and re-admission
(:mod:`~maglev_spd.longstator.voting_coast`), over the state laid out in
:mod:`~maglev_spd.longstator.voting_state`. Inlining makes the steps cost nothing at run
time.

numba's on-disk cache (``cache=True``) keys a compiled function on its own source file
only: after editing a step module, clear ``NUMBA_CACHE_DIR`` (or the ``__pycache__``
next to the sources) so the kernel is compiled again with the edited step.
:class:`~maglev_spd.longstator.voting.VotingSwitcher` is the stage around it.

Examples
--------
>>> from maglev_spd.longstator.voting import VotingSwitcher
>>> import numpy as np
>>> k = np.arange(100)
>>> out = VotingSwitcher().process(k % 60.0, k // 60, k % 60.0, k // 60 - 3)
>>> bool(out["alarm"][-1]), int(out["active"][-1])  # trailing sensor 2 once they agree
(False, 2)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.longstator._kernels import NO_REFCOUNT, emit
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.voting_coast import (
    coast_output,
    pair_overrules,
    readmit_against_output,
    readmit_in_coast,
)
from maglev_spd.longstator.voting_gap import choose_sensor, lead_sensor, mask_inconsistent
from maglev_spd.longstator.voting_output import (
    sensor_output,
    update_local,
    update_track,
    write_output,
)
from maglev_spd.longstator.voting_start import (
    edge_spike_at_start,
    edge_spike_consensus,
    first_sample,
    offset_unknown,
    open_start,
    plausibility,
    readmit_before_consensus,
    refer,
    step_limits,
)
from maglev_spd.longstator.voting_state import (
    EARLY_HOLD_SAMPLES,
    EMI_MASK_SAMPLES,
    G_ALPHA,
    G_ALPHA_LONE,
    G_BETA,
    G_DV_MAX,
    G_SIGMA_A,
    LOCAL_WARMUP_SAMPLES,
    SF_D_VAR,
    SF_TRACK_V,
    SF_TRACK_X,
    ST_ACTIVE,
    ST_AMBIGUOUS,
    ST_COAST_RUN,
    ST_CONSENSUS,
    ST_EMI_HOLD_RUN,
    ST_EXCURSION,
    ST_INDEX,
    ST_LOCAL_RUN,
    ST_MASKED,
    ST_MASKED_AT,
    ST_PAIR_RUN,
    ST_STARTED,
    ST_TRACK_FIRST_AT,
    ST_TRACK_UPDATES,
    ST_WARM_ONCE,
    WARMUP_SAMPLES,
)

__all__ = ["vote_kernel"]


# NO_REFCOUNT: the kernel allocates nothing, and without numba's reference counting the
# state and output arrays its inlined helpers take cost nothing to pass. With it, numba
# increfs and decrefs each array argument at every inlined call, and LLVM's refcount
# pruning leaves about 30 such atomic pairs per sample in place (2.3x the run time).
@njit(cache=True, **NO_REFCOUNT)  # type: ignore[call-overload]  # (numba's stubs omit _nrt)
def vote_kernel(
    u1: np.ndarray,
    u2: np.ndarray,
    off2: np.ndarray,
    off_known: np.ndarray,
    n1: np.ndarray,
    n2: np.ndarray,
    open1: np.ndarray,
    open2: np.ndarray,
    band1: np.ndarray,
    band2: np.ndarray,
    phase0: np.ndarray,
    edge_window: float,
    spacing: int,
    modulus: int,
    readmit: int,
    confirm: int,
    max_coast: int,
    gate_deg: float,
    k_sigma: float,
    tol_min: float,
    tol_max: float,
    step_max_arr: np.ndarray,
    step_cap: float,
    gains: np.ndarray,
    st: np.ndarray,
    sf: np.ndarray,
    out_r: np.ndarray,
    out_active: np.ndarray,
    out_alarm: np.ndarray,
    out_dev1: np.ndarray,
    out_dev2: np.ndarray,
    out_masked: np.ndarray,
    ev: np.ndarray,
    n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The voting rule (module docstring) over one block, sample by sample, one helper
    per step of the rule.

    ``st`` (int64) and ``sf`` (float64) are the switcher's state, laid out by
    ``ST_FIELDS`` and ``SF_FIELDS`` (name, slots, meaning: the legend);
    ``gains`` holds the ``GAIN_NAMES``; ``band1``/``band2`` are each sensor's count-edge
    reach from its phase wrap at each sample [deg] (learnt, or the configured prior),
    ``phase0`` the two sensors' first phases of the recording [deg].
    Outputs go to ``out_*``, events to ``ev`` (their number in ``n_ev[0]``).
    """
    alpha, alpha_lone, beta = gains[G_ALPHA], gains[G_ALPHA_LONE], gains[G_BETA]
    dv_max, sig_a = gains[G_DV_MAX], gains[G_SIGMA_A]
    spac = 60.0 * spacing
    for s in range(u1.shape[0]):
        n = st[ST_INDEX]
        step_max, travel = step_limits(st, step_max_arr[s], step_cap, tol_min)
        if off_known[s] == 0 and st[ST_STARTED] == 0:
            offset_unknown(
                st, s, n, u1[s], u2[s], off2[s], spacing,
                out_r, out_active, out_alarm, out_dev1, out_dev2, out_masked, ev, n_ev,
            )  # fmt: skip
            continue
        start_open = open_start(
            st, sf, n, u1[s], u2[s], off2[s], open1[s], open2[s], spacing, band1[s],
            band2[s], phase0, travel, tol_min,
        )  # fmt: skip
        first = st[ST_STARTED] == 0  # the first sample (of a fresh start)
        if first:
            first_sample(st, sf, u1[s], u2[s], spacing, modulus, tol_min, k_sigma)
        had_consensus = st[ST_CONSENSUS] == 1  # the previous output was trusted
        r1, r2 = refer(st, u1[s], u2[s], off2[s], spacing)
        r = (r1, r2)
        # an open start that stayed at the edge, the two a period apart: the edge rule
        # tells which one is the spike
        ambiguous = st[ST_AMBIGUOUS] == 1 and abs(r1 - r2) < 0.5 * 60.0
        # the track's prediction r̂ = x + v, the adaptive tolerance
        # tol = clip(k_sigma σ_d, tol_min, tol_max), and the gate (none until the track
        # has learnt the speed from agreeing sensors: it is no reference before)
        pred = sf[SF_TRACK_X] + sf[SF_TRACK_V]
        tol = min(max(k_sigma * np.sqrt(sf[SF_D_VAR]), tol_min), tol_max)
        gate = gate_deg if st[ST_TRACK_UPDATES] >= WARMUP_SAMPLES else np.inf
        plausible1, plausible2, jerk1, jerk2 = plausibility(
            st, sf, r1, r2, n, first, travel, tol_min
        )
        if st[ST_CONSENSUS] == 0 and edge_spike_at_start(
            u1[s], u2[s], n1[s], n2[s], spacing, st, edge_window, tol, off2[s]
        ):
            pred = edge_spike_consensus(st, sf, r, n, readmit, ev, n_ev)
        elif st[ST_CONSENSUS] == 0 and st[ST_MASKED] + st[ST_MASKED + 1] == 1 and not first:
            readmit_before_consensus(st, r1, r2, n, tol, plausible1, plausible2, readmit, ev, n_ev)
        ok1 = st[ST_MASKED] == 0
        ok2 = st[ST_MASKED + 1] == 0
        active = st[ST_ACTIVE]
        after_emi_hold = st[ST_EMI_HOLD_RUN] > 0  # held over an EMI hit last sample
        lead = lead_sensor(st, sf, pred, spac)
        chosen, agree, emi_hold = choose_sensor(
            st, sf, r, ok1, ok2, pred, tol, gate, tol_min, lead, active, n, sig_a, gate_deg, spac
        )
        mask_inconsistent(st, sf, r, chosen, emi_hold, pred, tol, gate, n, readmit, ev, n_ev)
        snap = False
        if chosen != 0:
            y, held, snap = sensor_output(
                st, sf, r, chosen, active, agree, emi_hold, after_emi_hold, pred, tol,
                tol_min, tol_max, gate_deg, jerk1, jerk2, n,
            )  # fmt: skip
            if chosen != active:
                # between two agreeing sensors it is a planned hand-over, not a switch
                kind = EventKind.HANDOVER if agree and active != 0 else EventKind.SWITCH
                emit(ev, n_ev, n, kind, chosen, active)
            active = chosen
            st[ST_COAST_RUN] = 0
            st[ST_PAIR_RUN] = 0
            readmit_against_output(
                st, sf, r, (u1[s], u2[s]), (n1[s], n2[s]), y, pred, tol, n, readmit,
                confirm, spac, ev, n_ev,
            )  # fmt: skip
        else:
            held = False
            y, active = coast_output(st, sf, pred, active, max_coast, n, ev, n_ev)
            readmit_in_coast(
                st, sf, r, (u1[s], u2[s]), (n1[s], n2[s]), pred, tol, n, readmit, confirm,
                max_coast, dv_max, spac, ev, n_ev,
            )  # fmt: skip
            r1, r2, pred, y, active = pair_overrules(
                st, sf, r1, r2, u1[s], u2[s], pred, y, active, tol, n, readmit, confirm,
                max_coast, dv_max, edge_window, spac, gate_deg, ev, n_ev,
            )  # fmt: skip
        update_track(st, sf, r, chosen, agree, held, y, pred, n, alpha, alpha_lone, beta, dv_max)
        if agree:
            st[ST_CONSENSUS] = 1
        # no consensus yet since the start: nothing is trusted (shown as active 0)
        shown = active if st[ST_CONSENSUS] == 1 else 0
        alarm = shown == 0
        # a lone sensor with nothing to check it against yet (the track has fewer than
        # EARLY_HOLD_SAMPLES agreeing samples, the local predictor is not warm), the
        # other one masked after they agreed, so fast that the lone one reaches the
        # place of that mask (a gap's, if it is one) one spacing on before the mask can
        # have told an EMI hit (readmit + EMI_MASK_SAMPLES samples)
        masked_i = 0 if st[ST_MASKED] == 1 else 1
        unchecked = (
            chosen != 0
            and st[ST_MASKED] + st[ST_MASKED + 1] == 1
            and st[ST_MASKED_AT + masked_i] > st[ST_TRACK_FIRST_AT]
            and spac < (readmit + EMI_MASK_SAMPLES) * abs(sf[SF_TRACK_V])
            and st[ST_WARM_ONCE] == 0
            and st[ST_TRACK_UPDATES] < EARLY_HOLD_SAMPLES
            and st[ST_LOCAL_RUN] < LOCAL_WARMUP_SAMPLES
        )
        update_local(st, sf, y, snap, had_consensus, alarm, n, step_max, tol_min, sig_a)
        if st[ST_EXCURSION] == 1 or start_open or ambiguous or unchecked:
            shown = 0
            alarm = True
        write_output(
            st, sf, s, n, y, r1, r2, ok1 and ok2, active, shown, alarm,
            out_r, out_active, out_alarm, out_dev1, out_dev2, out_masked, ev, n_ev,
        )  # fmt: skip
