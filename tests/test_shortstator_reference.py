"""Short-stator joint events pinned to a stored reference.

``data/shortstator_reference.npz`` holds the joint events table of :func:`analyze_gaps` for
seeded runs with probe faults, NaN readings, misplaced probes and spurious/missed joints, for
paper B's chain and the improved ones. Only outputs are pinned: ids, points, joints, probes,
statuses, directions and crossing counts exactly; each float column within ``RTOL`` plus an
absolute tolerance in the column's unit (:data:`ATOL_BY_COLUMN`) — above the rounding of
another numpy/BLAS/libm, far below any change of algorithm. The stages' internal state is not
pinned here; ``stage_contract.py`` checks it for every stage.

An intended change of outputs regenerates the file with ``tools/regenerate_reference.py``
(see ``docs/testing.md``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import ProbeFault, ShortStatorScenario, simulate_shortstator

REFERENCE = Path(__file__).parent / "data" / "shortstator_reference.npz"

RTOL = 1e-9  # relative: rounding amplified by a difference quotient stays below it
TIME_ATOL_S = 1e-12
SPEED_ATOL_MPS = 1e-9
ACCEL_ATOL_MPS2 = 1e-9
POSITION_ATOL_M = 1e-9
LENGTH_ATOL_MM = 1e-6
#: float column -> its absolute tolerance (in the column's unit)
ATOL_BY_COLUMN = {
    "t": TIME_ATOL_S,
    "t_emit": TIME_ATOL_S,
    "speed_mps": SPEED_ATOL_MPS,
    "accel_mps2": ACCEL_ATOL_MPS2,
    "position_m": POSITION_ATOL_M,
    "position_std_m": POSITION_ATOL_M,
    "width_mm": LENGTH_ATOL_MM,
    "step_mm": LENGTH_ATOL_MM,
}
#: columns compared exactly
EXACT_COLUMNS = ("point", "joint", "probes", "status", "direction", "n_crossings")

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
    perturb_mm: float = 0.0, chains: tuple[str, ...] = tuple(CHAINS)
) -> dict[str, np.ndarray]:
    """Event columns of every scenario × chain, keyed ``scenario/chain/column``;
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
    return out


def assert_matches(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> None:
    """``got`` equals ``ref`` on ``got``'s keys: :data:`EXACT_COLUMNS` exactly, float columns
    within ``RTOL`` and the column's :data:`ATOL_BY_COLUMN` (NaN where the reference has NaN)."""
    for key, have in got.items():
        want = ref[key]
        column = key.rsplit("/", 1)[-1]
        assert have.dtype == want.dtype or want.dtype.kind == have.dtype.kind == "U", key
        if column in ATOL_BY_COLUMN:
            np.testing.assert_allclose(
                have, want, rtol=RTOL, atol=ATOL_BY_COLUMN[column], err_msg=key
            )
        elif column in EXACT_COLUMNS:
            np.testing.assert_array_equal(have, want, err_msg=key)
        else:
            raise AssertionError(f"{key}: column {column!r} has no tolerance; add it above")


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE) as f:
        return {k: f[k] for k in f.files}


def test_outputs_equal_the_reference(reference: dict[str, np.ndarray]) -> None:
    assert sum(len(reference[f"{s}/pair+panel/t"]) for s in SCENARIOS) >= 60
    statuses = np.concatenate([reference[f"{s}/{c}/status"] for s in SCENARIOS for c in CHAINS])
    # the reference exercises the rules, not only healthy passages
    for word in ("ok", "degraded", "fault", "set aside"):
        assert any(word in s for s in statuses), word
    got = compute()
    assert sorted(got) == sorted(reference)
    assert_matches(got, reference)


def test_the_reference_comparison_can_fail(reference: dict[str, np.ndarray]) -> None:
    # a ten-thousandth of a millimetre (1 % of the CAN frames' gap resolution) on one probe
    # moves paper B's speeds by far more than their tolerance: the comparison sees it
    assert_matches(compute(chains=("pair+panel",)), reference)
    got = compute(perturb_mm=1e-4, chains=("pair+panel",))
    with pytest.raises(AssertionError, match="/(t|speed_mps|position_m|width_mm)"):
        assert_matches(got, reference)


@pytest.mark.parametrize("column", sorted(set(ATOL_BY_COLUMN) - {"accel_mps2"}))
def test_a_float_column_fails_just_outside_its_tolerance(
    reference: dict[str, np.ndarray], column: str
) -> None:
    key = f"faults/lsq+map/{column}"
    want = reference[key]
    i = int(np.flatnonzero(np.isfinite(want))[0])
    bound = ATOL_BY_COLUMN[column] + RTOL * abs(want[i])
    inside, outside = want.copy(), want.copy()
    inside[i] += 0.5 * bound
    outside[i] += 2.0 * bound
    assert_matches({key: inside}, reference)
    with pytest.raises(AssertionError, match=re.escape(key)):
        assert_matches({key: outside}, reference)


def test_a_number_where_the_reference_has_nan_fails(reference: dict[str, np.ndarray]) -> None:
    # accel_mps2 is NaN throughout: these chains fit no acceleration
    key = "faults/lsq+map/accel_mps2"
    assert np.isnan(reference[key][0])
    changed = reference[key].copy()
    changed[0] = 0.0
    with pytest.raises(AssertionError, match=re.escape(key)):
        assert_matches({key: changed}, reference)


@pytest.mark.parametrize("column", EXACT_COLUMNS)
def test_an_exact_column_fails_on_any_change(reference: dict[str, np.ndarray], column: str) -> None:
    key = f"faults/lsq+map/{column}"
    changed = reference[key].copy()
    if changed.dtype.kind == "U":  # one character wider, so the appended one is kept
        changed = changed.astype(f"U{changed.dtype.itemsize // 4 + 1}")
    changed[0] = changed[0] + ("x" if changed.dtype.kind == "U" else 1)
    with pytest.raises(AssertionError, match=re.escape(key)):
        assert_matches({key: changed}, reference)


def test_a_column_without_a_tolerance_is_an_error() -> None:
    new = {"faults/lsq+map/new_column": np.zeros(1)}
    with pytest.raises(AssertionError, match="no tolerance"):
        assert_matches(new, new)
