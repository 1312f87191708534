"""Per-sample cost of the long-stator switchers in block mode, against the 500 µs sampling
period, and (for reference) a pywt + padasip assembly of paper A's full algorithm.

Usage: ``python bench/bench_longstator.py [--samples N] [--json FILE]``. All ratios are
measured in one run on this machine; absolute numbers depend on the machine's load. Every
figure is the best of ``ROUNDS`` rounds that time each stage and the reference in turn.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from maglev_spd.longstator.switching import PaperSwitcher
from maglev_spd.longstator.voting import VotingSwitcher

SAMPLE_PERIOD_S = 5e-4
ROUNDS = 5


def two_sensor_signal(n: int, seed: int = 0) -> list[np.ndarray]:
    """Two sensors 3 periods apart moving at ~15 km/h, each losing a count every 24.768 m."""
    rng = np.random.default_rng(seed)
    true = 60.0 * 1000 + 1.45 * np.arange(n) + rng.normal(0, 0.2, n)
    out = []
    for lag, first in ((0.0, 20000), (180.0, 20090)):
        x = true - lag
        loss = np.zeros(n)
        for k in range(first, n, 34200):
            loss[k:] -= 60.0
        x = x + loss
        count = np.floor(x / 60.0).astype(np.int64)
        out += [x - 60.0 * count, np.mod(count, 65536)]
    return out


def clocks() -> np.ndarray:
    """Wall clock and this process's CPU time [s]. Real time is judged by the wall clock;
    on a machine shared with other jobs the CPU time is the steadier measure of cost."""
    return np.array([time.perf_counter(), time.process_time()])


def time_blocks(make, arrays: list[np.ndarray], block: int, repeat: int = 3) -> np.ndarray:
    """Best (wall, CPU) time over ``repeat`` runs of the whole signal in blocks [s]."""
    best = np.full(2, np.inf)
    n = len(arrays[0])
    for _ in range(repeat):
        stage = make()
        t0 = clocks()
        for lo in range(0, n, block):
            stage.process(*[a[lo : lo + block] for a in arrays])
        best = np.minimum(best, clocks() - t0)
    return best


def pywt_padasip_full(arrays: list[np.ndarray], block: int) -> np.ndarray:
    """Paper A's full algorithm, sensor 1 only, as an engineer would assemble it from
    pywt.swt (on a sliding window per block) and padasip (sample by sample): (wall, CPU)
    time [s]."""
    import padasip
    import pywt

    x = arrays[0] + 60.0 * arrays[1]
    window = 64
    f = padasip.filters.FilterNLMS(n=2, mu=1.0, eps=1e-6, w=np.array([1.0, 0.0]))
    hist = np.zeros(2)
    t0 = clocks()
    for lo in range(window, len(x), block):
        seg = x[lo - window : lo + block]
        seg = seg[: len(seg) - len(seg) % 4]
        coeffs = pywt.swt(seg, "haar", level=2, trim_approx=False)
        (a2, d2), (a1, d1) = coeffs
        prod = np.roll(d1, -1) * d2
        d2 = np.where(prod < 10.0, 0.0, d2)
        d1 = np.where(np.roll(prod, 1) < 10.0, 0.0, d1)
        rec = pywt.iswt([(a2, d2), (a1, d1)], "haar")
        for v in rec[-block:]:
            y = f.predict(hist)
            f.adapt(v, hist)
            hist = np.array([v, hist[0]])
            _ = v - y
    return clocks() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    arrays = two_sensor_signal(args.samples)
    # warm up (numba compile / cache load)
    PaperSwitcher("simplified").process(*[a[:1000] for a in arrays])
    PaperSwitcher("full").process(*[a[:1000] for a in arrays])
    PaperSwitcher("prediction").process(*[a[:1000] for a in arrays])
    VotingSwitcher().process(*[a[:1000] for a in arrays])
    rows = []
    block = round(0.02 / SAMPLE_PERIOD_S)  # 20 ms blocks = 40 samples
    makers = {
        f"PaperSwitcher({d})": (lambda d=d: PaperSwitcher(d))
        for d in ("simplified", "full", "prediction")
    }
    makers["VotingSwitcher()"] = VotingSwitcher
    n_ref = min(args.samples, 20_000)
    ref = [a[:n_ref] for a in arrays]
    modes = ((block, "20 ms blocks"), (args.samples, "one block"))
    # best of ROUNDS rounds, each timing every stage and the reference once: interleaved, a
    # burst of load on a shared machine hits both sides of a ratio alike
    best = {(name, label): np.full(2, np.inf) for name in makers for _blk, label in modes}
    dt_ref = np.full(2, np.inf)
    for _ in range(ROUNDS):
        for name, make in makers.items():
            for blk, label in modes:
                dt = time_blocks(make, arrays, blk, repeat=1)
                best[name, label] = np.minimum(best[name, label], dt)
        dt_ref = np.minimum(dt_ref, pywt_padasip_full(ref, block))
    for (name, label), dt in best.items():
        ns, cpu_ns = dt / args.samples * 1e9
        rows.append(
            {
                "stage": name,
                "mode": label,
                "ns_per_sample": ns,
                "cpu_ns_per_sample": cpu_ns,
                "fraction_of_500us_budget": ns * 1e-9 / SAMPLE_PERIOD_S,
            }
        )
    ns_ref, cpu_ns_ref = dt_ref / n_ref * 1e9 * 2  # two sensors
    rows.append(
        {
            "stage": "pywt+padasip full algorithm (2 sensors)",
            "mode": "20 ms blocks",
            "ns_per_sample": ns_ref,
            "cpu_ns_per_sample": cpu_ns_ref,
            "fraction_of_500us_budget": ns_ref * 1e-9 / 5e-4,
        }
    )
    in_blocks = {r["stage"]: r for r in rows if r["mode"] == "20 ms blocks"}
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} "
        f"python {platform.python_version()}"
    )
    print(
        f"{'stage':45s} {'mode':14s} {'ns/sample':>10s} {'of 500 µs':>10s} {'µs/block':>9s} "
        f"{'CPU ns/sample':>13s}"
    )
    for r in rows:
        per_block = (
            f"{r['ns_per_sample'] * block * 1e-3:.1f}" if r["mode"] == "20 ms blocks" else ""
        )
        print(
            f"{r['stage']:45s} {r['mode']:14s} {r['ns_per_sample']:10.0f} "
            f"{r['fraction_of_500us_budget']:10.2e} {per_block:>9s} {r['cpu_ns_per_sample']:13.0f}"
        )
    detectors = ("simplified", "full", "prediction")
    speedups, cpu_speedups = (
        {d: ref_ns / in_blocks[f"PaperSwitcher({d})"][key] for d in detectors}
        for key, ref_ns in (("ns_per_sample", ns_ref), ("cpu_ns_per_sample", cpu_ns_ref))
    )
    ratio = speedups["simplified"]
    for clock, sp in (("wall clock", speedups), ("CPU time", cpu_speedups)):
        print(
            f"{clock}: simplified switcher is {sp['simplified']:.0f}x faster than the "
            f"pywt+padasip assembly in 20 ms blocks (same run; full {sp['full']:.0f}x, "
            f"prediction {sp['prediction']:.0f}x)"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                {
                    "rows": rows,
                    "speedup_vs_pywt_padasip": ratio,
                    "speedup_vs_pywt_padasip_by_detector": speedups,
                    "speedup_vs_pywt_padasip_cpu_time": cpu_speedups,
                    "machine": platform.platform(),
                },
                fh,
                indent=1,
            )


if __name__ == "__main__":
    main()
