"""Short-stator outputs pinned to a stored reference (issue 5: the speed stages and the
compiled kernel were restructured for speed; their outputs must not change).

``data/shortstator_reference.npz`` holds the joint events of seeded runs with probe faults,
NaN readings, misplaced probes and spurious/missed joints, for paper B's chain and the
improved ones, plus the final state of every sub-stage, as computed by commit 7a5b368 (before
the restructuring). On the machine it was made the current code reproduces it bit for bit;
the floats are compared here within ``RTOL`` so that another BLAS/libm does not fail it.
Regenerate (only for an intended change of outputs, with a note in the commit):
``PYTHONPATH=src python tests/test_shortstator_reference.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.pipeline import GapPointPipeline, analyze_gaps
from maglev_spd.shortstator.simulate import ProbeFault, ShortStatorScenario, simulate_shortstator

REFERENCE = Path(__file__).parent / "data" / "shortstator_reference.npz"
RTOL = 1e-12  # rounding of another BLAS/libm, far below any change of algorithm
V, L = VehicleConfig(), LineConfig()
_FAULTS = (
    ProbeFault(1, 2, "dropout", 0.3),
    ProbeFault(2, 4, "noisy", 0.6),
    ProbeFault(3, 1, "dead", 1.0),
    ProbeFault(4, 3, "stuck", 0.5),
    ProbeFault(5, 2, "drift", 0.2),
    ProbeFault(6, 1, "dead", 0.5),
    ProbeFault(6, 3, "noisy", 1.0),
)
SCENARIOS = {
    "faults": ShortStatorScenario(
        speed_kmh=40.0,
        distance_m=70.0,
        points=[1, 2, 3, 4, 5, 6],
        seed=5,
        faults=_FAULTS,
        missed_fraction=0.1,
        spurious_per_km=20.0,
        spacing_tol_mm=1.0,
        probe_gain_spread=0.05,
    ),
    # probes far off their nominal offsets: the pair rule's consistency check drops probes
    "misplaced": ShortStatorScenario(
        speed_kmh=50.0, distance_m=70.0, points=[1, 2, 3], seed=12, spacing_tol_mm=25.0
    ),
}
CHAINS = {  # name: (speed, position, with the joint map)
    "pair+panel": ("pair", "panel", False),
    "pair+panel+map": ("pair", "panel", True),
    "lsq+snap": ("lsq", "snap", False),
    "lsq+map": ("lsq", "map", True),
}


def compute(
    perturb_mm: float = 0.0, chains: tuple[str, ...] = tuple(CHAINS), states: bool = True
) -> dict[str, np.ndarray]:
    """Events of every scenario × chain and the final sub-stage states, flattened;
    ``perturb_mm`` is added to point 1 probe 2's readings (a deliberately changed input)."""
    out: dict[str, np.ndarray] = {}
    for name, sc in SCENARIOS.items():
        sim = simulate_shortstator(V, L, sc)
        c = sim.recording.columns
        chans = {p: [c[f"point{p}_gap{j}"].copy() for j in range(1, 5)] for p in sim.points}
        chans[1][0][::97] = np.nan
        chans[1][1] += perturb_mm
        x0 = float(c["truth_position_m"][0])
        for chain in chains:
            sp, pos, with_map = CHAINS[chain]
            ev = analyze_gaps(
                c["t"],
                chans,
                V,
                L,
                initial_position_m=x0,
                speed=sp,
                position=pos,
                joint_map=sim.joints if with_map else None,
                train_check=False,  # the per-point stages (the train check has its tests)
            )
            out.update({f"{name}/{chain}/{k}": a for k, a in ev.items()})
        for p in sim.points if states else ():
            pipe = GapPointPipeline(V, initial_position_m=x0, t0_s=float(c["t"][0]))
            for i in range(0, len(c["t"]), 1000):
                pipe.process(c["t"][i : i + 1000], *[g[i : i + 1000] for g in chans[p]])
            pipe.flush()
            out.update({f"{name}/state/{p}/{k}": a for k, a in pipe.snapshot().items()})
    return out


def assert_matches(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> None:
    """``got`` equals ``ref`` on ``got``'s keys (floats within ``RTOL``)."""
    for key, have in got.items():
        want = ref[key]
        assert have.dtype == want.dtype or want.dtype.kind == have.dtype.kind == "U", key
        if want.dtype.kind == "f":
            np.testing.assert_allclose(have, want, rtol=RTOL, atol=0, err_msg=key)
        else:
            np.testing.assert_array_equal(have, want, err_msg=key)


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE) as f:
        return {k: f[k] for k in f.files}


def test_outputs_equal_the_reference(reference):
    assert sum(len(reference[f"{s}/pair+panel/t"]) for s in SCENARIOS) >= 60
    statuses = np.concatenate([reference[f"{s}/{c}/status"] for s in SCENARIOS for c in CHAINS])
    # the reference exercises the rules, not only healthy passages
    for word in ("ok", "degraded", "fault", "inconsistent"):
        assert any(word in s for s in statuses), word
    got = compute()
    assert sorted(got) == sorted(reference)
    assert_matches(got, reference)


def test_the_reference_comparison_can_fail(reference):
    # a millionth of a millimetre on one probe moves its crossing times: the comparison sees it
    got = compute(perturb_mm=1e-6, chains=("lsq+snap",), states=False)
    assert_matches(compute(chains=("lsq+snap",), states=False), reference)
    with pytest.raises(AssertionError, match="t_cross|/t|speed_mps|width_mm"):
        assert_matches(got, reference)


if __name__ == "__main__":
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, **compute())
    print(f"wrote {REFERENCE}")
