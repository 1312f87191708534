"""Throughput of ``maglev-spd batch``: recordings per second on a local dask cluster of 1
and of 2 worker processes.

Usage: ``python bench/bench_batch.py [--recordings N] [--duration-s S] [--json FILE]``
(about a minute). Writes N small simulated recordings, half long-stator (S seconds at
2 kHz), half short-stator (two levitation points over the distance covered in S seconds
at 60 km/h), into a temporary folder, then for each worker count:

- ``end_to_end``: :func:`~maglev_spd.fleet.cluster.run_batch` as the command runs it,
  cluster start-up included (``--force``: every recording is processed);
- ``steady``: the same on a cluster started and warmed up beforehand (each worker has
  processed one recording, so imports and the numba cache load are paid), handed to
  ``run_batch`` as an existing scheduler: the throughput a long batch settles at.

The ratio 2 workers / 1 worker is reported beside them. The figures are reported, not
asserted: they depend on the machine's load (cores shared with other processes lower
the 2-worker figure most).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

from maglev_spd.fleet.batch import process_recording
from maglev_spd.fleet.cluster import run_batch
from maglev_spd.fleet.manifest import ManifestEntry


def write_fleet(folder: Path, n: int, duration_s: float) -> list[ManifestEntry]:
    """``n`` recordings, alternately long- and short-stator, in ``folder``."""
    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.recording import write_recording
    from maglev_spd.shortstator.joint_table import write_joint_table
    from maglev_spd.simulation.longstator import simulate_longstator
    from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

    entries = []
    for i in range(n):
        path = folder / f"rec{i:03d}.parquet"
        if i % 2 == 0:
            write_recording(simulate_longstator("constant", seed=i, duration_s=duration_s), path)
            entries.append(ManifestEntry(path, train="T01", date="2026-03-01"))
        else:
            distance = 60.0 / 3.6 * duration_s
            sc = ShortStatorScenario(
                speed_kmh=60.0, distance_m=distance, line_length_m=distance + 200.0,
                points=[1, 2], seed=i,
            )  # fmt: skip
            sim = simulate_shortstator(VehicleConfig(), LineConfig(), sc)
            write_recording(sim.recording, path)
            jm = folder / f"rec{i:03d}.joints.parquet"
            write_joint_table(sim.joints, jm)
            entries.append(ManifestEntry(path, train="T02", date="2026-03-01", joint_map=jm))
    return entries


def _warm(entry: ManifestEntry, dataset: str) -> str:
    return process_recording(entry, dataset).status


def measure(entries: list[ManifestEntry], workers: int, work: Path) -> dict[str, Any]:
    """End-to-end and steady throughput [recordings/s] with ``workers`` processes."""
    from distributed import Client, LocalCluster

    n = len(entries)
    t0 = time.perf_counter()
    summary = run_batch(entries, work / f"e2e{workers}", workers=workers, force=True)
    e2e = time.perf_counter() - t0
    assert not summary.failed, [r.error for r in summary.failed]
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        # one long- and one short-stator recording on every worker: imports, numba cache
        for addr in client.scheduler_info()["workers"]:
            for e in entries[:2]:
                client.submit(_warm, e, str(work / "warm"), workers=[addr], pure=False).result()
        t0 = time.perf_counter()
        summary = run_batch(
            entries, work / f"steady{workers}", scheduler=cluster.scheduler_address, force=True
        )
        steady = time.perf_counter() - t0
    assert not summary.failed, [r.error for r in summary.failed]
    busy = sum(r.run_s for r in summary.ran)
    return {
        "workers": workers,
        "recordings": n,
        "end_to_end_s": round(e2e, 3),
        "end_to_end_recordings_per_s": round(n / e2e, 3),
        "steady_s": round(steady, 3),
        "steady_recordings_per_s": round(n / steady, 3),
        "mean_task_s": round(busy / n, 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", type=int, default=20)
    ap.add_argument("--duration-s", type=float, default=5.0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        (work / "in").mkdir()
        entries = write_fleet(work / "in", args.recordings, args.duration_s)
        rows = [measure(entries, w, work) for w in (1, 2)]
    ratio = {
        key: round(rows[1][key] / rows[0][key], 3)
        for key in ("end_to_end_recordings_per_s", "steady_recordings_per_s")
    }
    result = {
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}",
        "recording_duration_s": args.duration_s,
        "runs": rows,
        "ratio_2_over_1": ratio,
    }
    for r in rows:
        print(
            f"{r['workers']} worker(s): {r['recordings']} recordings, end to end "
            f"{r['end_to_end_s']:.2f} s ({r['end_to_end_recordings_per_s']:.2f}/s), steady "
            f"{r['steady_s']:.2f} s ({r['steady_recordings_per_s']:.2f}/s), mean task "
            f"{r['mean_task_s']:.3f} s"
        )
    print(f"2 workers / 1 worker: {ratio} ({result['machine']})")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
