"""Bit-exactness harness for refactoring the long-stator switching kernels.

Not part of the test suite: it pins *every* output bit of today's code, which a test must
not do (style.md: pin outputs with tolerances). Use it around a change that must not
change behaviour (a refactor): record the golden outputs from the unchanged code, then
check after every step.

It runs the voting switcher (from the vehicle's config, with its class defaults, and with
a known pair offset) and the paper's switchers (which share the converter, NLMS, SWT and
event kernels) over

- suite cases: every scenario × noise level × distortion mode, a few seeds;
- randomised pairs as ``bench/random_longstator.py`` draws them (``random``, ``holdout``
  and the ``fast`` 60-360 km/h suite), with :class:`PairImperfections.random`;
- the field sample ``../shared/foreign/longstator/*/recording.parquet``;
- every call of ``VotingSwitcher.process`` made by ``tests/test_longstator_voting.py``
  (its constructed start-up, edge, coast and overrule cases reach branches the
  recordings do not; the hypothesis-driven tests are left out, their examples vary);

each in one block and in 20 ms blocks (``run_switching(block_size=40)``), and compares
every output key with ``np.array_equal`` (exact; NaN equals NaN), dtype and shape too.

How (from the repository root)::

    python tools/voting_golden.py record /tmp/voting_golden.npz   # on the unchanged code
    python tools/voting_golden.py check /tmp/voting_golden.npz    # after each step

``--tests DIR`` takes the voting tests from another checkout (the unchanged code's).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from maglev_spd.config import VehicleConfig, load_vehicle
from maglev_spd.evaluation.suite_longstator import parse_case, simulate_case
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.longstator.voting import VotingSwitcher
from maglev_spd.recording import read_recording
from maglev_spd.simulation.longstator import (
    DISTORTIONS,
    NOISE_LEVELS,
    SCENARIOS,
)
from maglev_spd.stage import Stage

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from random_longstator import draw_pair  # noqa: E402

FOREIGN = ROOT / "../shared/foreign/longstator"
CHANNELS = ("s1_phase", "s1_count", "s2_phase", "s2_count")
PAPER = ("prediction", "full", "simplified")


def suite_case_names() -> list[str]:
    """Every scenario × distortion (noise cycling), plus every scenario × noise level."""
    names = []
    for i, s in enumerate(SCENARIOS):
        for j, d in enumerate(DISTORTIONS):
            names.append(f"{s}/{NOISE_LEVELS[(i + j) % 3]}/{d}/seed{i + j}")
        for j, z in enumerate(NOISE_LEVELS):
            names.append(f"{s}/{z}/mixed/seed{10 + 3 * i + j}")
    return names


def recordings() -> Iterator[tuple[str, dict[str, np.ndarray], VehicleConfig]]:
    v = VehicleConfig()
    for name in suite_case_names():
        yield f"suite:{name}", simulate_case(parse_case(name), v).columns, v
    for suite, seeds, fast in (
        ("random", range(1000, 1010), False),
        ("holdout", range(9000, 9004), False),
        ("fast", range(2000, 2008), True),
    ):
        for seed in seeds:
            case = draw_pair(seed, fast)
            yield f"{suite}:seed{seed}", case.recording.columns, case.vehicle
    for folder in sorted(FOREIGN.iterdir()) if FOREIGN.is_dir() else []:
        if (folder / "recording.parquet").exists():
            rec = read_recording(folder / "recording.parquet")
            yield f"foreign:{folder.name}", rec.columns, load_vehicle(folder / "vehicle.toml")


def switchers(rec: str, v: VehicleConfig) -> Iterator[tuple[str, Stage]]:
    sensors, switching = v.longstator, v.switching
    yield "voting", switcher_from_config(sensors, switching, "voting")
    if rec.startswith("suite:"):
        yield "voting-defaults", VotingSwitcher()
        yield "voting-offset0", VotingSwitcher(pair_offset_deg=0.0)
    for name in PAPER:
        yield name, switcher_from_config(sensors, switching, name)


def outputs() -> dict[str, np.ndarray]:
    res: dict[str, np.ndarray] = {}
    for rec, cols, v in recordings():
        arrays = [np.asarray(cols[c]) for c in CHANNELS]
        for alg, sw in switchers(rec, v):
            for key, val in sw.process(*arrays).items():
                res[f"{rec}|{alg}|whole|{key}"] = np.asarray(val)
            for attr in ("pair_offset_estimate_deg", "pair_offset_std_deg"):
                if hasattr(sw, attr):
                    res[f"{rec}|{alg}|whole|{attr}"] = np.asarray(getattr(sw, attr))
        for alg, sw in switchers(rec, v):
            run = run_switching(
                cols,
                sw,
                block_size=40,
                tooth_slot_period_mm=v.longstator.tooth_slot_period_mm,
                sample_period_s=v.longstator.sample_period_s,
            )
            for key, val in run.output.items():
                res[f"{rec}|{alg}|blocks|{key}"] = np.asarray(val)
            for key, val in run.events.items():
                val = np.asarray(val)
                res[f"{rec}|{alg}|events|{key}"] = val.astype(str) if val.dtype == object else val
            for i, val in enumerate(run.statistics):
                res[f"{rec}|{alg}|blocks|statistic{i + 1}"] = np.asarray(val)
    return res


#: the voting tests whose inputs vary between runs (hypothesis), or that test the layout
_SKIP_TESTS = "not chunked and not near_a_wrap and not legend"


def test_outputs(tests: Path) -> dict[str, np.ndarray]:
    """The outputs of every ``VotingSwitcher.process`` call the voting tests make, by test
    and call."""
    import pytest

    res: dict[str, np.ndarray] = {}
    test, calls = [""], [0]  # the running test and its calls so far
    process = VotingSwitcher.process

    def recording_process(self: VotingSwitcher, *arrays: np.ndarray) -> dict[str, np.ndarray]:
        out = process(self, *arrays)
        key = f"test:{test[0]}|call{calls[0]}"
        calls[0] += 1
        for k, v in out.items():
            res[f"{key}|{k}"] = np.array(v, copy=True)
        return out

    class Plugin:
        @pytest.hookimpl(hookwrapper=True)
        def pytest_runtest_call(self, item: pytest.Item) -> Iterator[None]:
            test[0], calls[0] = item.name, 0
            yield

    VotingSwitcher.process = recording_process  # type: ignore[method-assign]
    try:
        args = [str(tests / "test_longstator_voting.py"), "-q", "-p", "no:cacheprovider"]
        code = pytest.main([*args, "-k", _SKIP_TESTS], plugins=[Plugin()])
    finally:
        VotingSwitcher.process = process  # type: ignore[method-assign]
    if code != 0:
        raise SystemExit(f"the voting tests failed (pytest exit code {code})")
    return res


def same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("record", "check"))
    ap.add_argument("path")
    ap.add_argument("--tests", type=Path, default=ROOT / "tests")
    args = ap.parse_args()
    res = {**outputs(), **test_outputs(args.tests)}
    n_rec = len({k.split("|")[0] for k in res})
    if args.mode == "record":
        np.savez_compressed(args.path, **res)  # type: ignore[arg-type]
        print(f"recorded {len(res)} arrays from {n_rec} recordings to {args.path}")
        return 0
    with np.load(args.path) as gold:
        golden = {k: gold[k] for k in gold.files}
    missing = sorted(set(golden) - set(res))
    extra = sorted(set(res) - set(golden))
    differ = sorted(k for k in set(golden) & set(res) if not same(golden[k], res[k]))
    for title, keys in (("missing", missing), ("new", extra), ("DIFFERENT", differ)):
        for k in keys[:20]:
            print(f"{title}: {k}")
    n_ev = sum(len(v) for k, v in res.items() if k.endswith("|events|kind"))
    print(
        f"{len(golden)} golden arrays, {n_rec} recordings, {n_ev} events (20 ms blocks): "
        f"{len(differ)} different, {len(missing)} missing, {len(extra)} new"
    )
    return 1 if differ or missing or extra else 0


if __name__ == "__main__":
    sys.exit(main())
