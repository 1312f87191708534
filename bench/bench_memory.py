"""Peak memory (RSS) of the offline commands against the recording's length.

Each command runs in its own child process (``python -m maglev_spd.cli ...``) under a
small wrapper process that reports the child's peak resident set size
(:func:`resource.getrusage` ``RUSAGE_CHILDREN``, ``ru_maxrss``) and wall time. The
recordings are made once into ``--work``: the simulator's for the durations it writes,
longer ones by tiling a simulated recording end to end (written row group by row group,
``t`` continuous, the counts carried on), which is all a memory measurement needs.

Usage::

    python bench/bench_memory.py --durations 60,600,3600 --json bench/memory.json
    python bench/bench_memory.py --src /path/to/other/checkout/src   # another version
    python bench/bench_memory.py --commands simulate --durations 60,600,3600

``simulate`` measures ``simulate longstator --duration-s D`` itself (a failure, e.g. a
version that refuses the duration, is reported and the bench goes on). ``evaluate``
measures scoring a ``switch`` result (made first, not measured) against its long-stator
recording: ``evaluate RESULT --truth REC``.

``--src`` is put first on ``PYTHONPATH`` for the measured commands (default: this
checkout's ``src``); the recordings are made with this checkout's simulator either way.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

HERE = Path(__file__).resolve().parent
SRC = HERE.parent / "src"
SIM_MAX_S = 600.0  # the simulator's longest recording here (longer ones are tiled)
SS_SPEED_KMH = 60.0

WRAPPER = """
import resource, subprocess, sys, time
t0 = time.perf_counter()
code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE).returncode
wall = time.perf_counter() - t0
peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print(code, peak_kb, wall)
"""


def run_cli(args: list[str], src: Path, *, quiet: bool = True) -> None:
    env = {**os.environ, "PYTHONPATH": str(src), "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, "-m", "maglev_spd.cli", *args], env=env, capture_output=quiet, text=True
    )
    if out.returncode != 0:
        raise SystemExit(f"failed: {' '.join(args)}\n{out.stderr}")


def measure(args: list[str], src: Path, numba_cache: Path) -> tuple[float, float]:
    """Peak RSS [MB] and wall time [s] of ``maglev-spd args`` run with ``src``."""
    env = {
        **os.environ,
        "PYTHONPATH": str(src),
        "MPLBACKEND": "Agg",
        "NUMBA_CACHE_DIR": str(numba_cache),
    }
    cmd = [sys.executable, "-c", WRAPPER, sys.executable, "-m", "maglev_spd.cli", *args]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    code, peak_kb, wall = out.stdout.split()
    if int(code) != 0:
        raise CommandFailed(f"exit {code}")
    return int(peak_kb) / 1024.0, float(wall)


class CommandFailed(Exception):
    """The measured command exited non-zero (e.g. a version refusing a long ``simulate``)."""


def tile(src_path: Path, dst: Path, duration_s: float, carry: tuple[str, ...]) -> None:
    """``dst``: ``src_path`` repeated end to end until ``duration_s`` (``t`` continued; the
    columns in ``carry`` continued from their last value, modulo 65536 for counts)."""
    f = pq.ParquetFile(src_path)
    meta = f.schema_arrow.metadata
    first = f.read_row_group(0, columns=["t"]).column("t").to_numpy()
    period = float(first[1] - first[0])
    t_all_last = None
    shift = {c: 0 for c in carry}
    with pq.ParquetWriter(dst, f.schema_arrow.with_metadata(meta)) as w:
        t_offset = 0.0
        done = False
        while not done:
            last_vals: dict[str, int] = {}
            first_vals: dict[str, int] = {}
            for batch in f.iter_batches(batch_size=1 << 16):
                cols = {
                    n: batch.column(n).to_numpy(zero_copy_only=False) for n in batch.schema.names
                }
                t = cols["t"] + t_offset
                keep = t <= duration_s
                for c in carry:
                    v = cols[c].astype(np.int64)
                    first_vals.setdefault(c, int(v[0]))
                    cols[c] = ((v + shift[c]) % 65536).astype(cols[c].dtype)
                    last_vals[c] = int(v[-1])
                cols["t"] = t
                if not keep.all():
                    cols = {k: v[keep] for k, v in cols.items()}
                    done = True
                if len(cols["t"]):
                    w.write_table(
                        pa.table(cols, schema=f.schema_arrow), row_group_size=len(cols["t"])
                    )
                    t_all_last = float(cols["t"][-1])
                if done:
                    break
            assert t_all_last is not None
            t_offset = t_all_last + period
            for c in carry:
                shift[c] += last_vals[c] - first_vals[c] + 1


def make_recordings(work: Path, durations: list[float], src: Path) -> dict[str, dict[float, Path]]:
    work.mkdir(parents=True, exist_ok=True)
    recs: dict[str, dict[float, Path]] = {"longstator": {}, "shortstator": {}}
    for d in durations:
        ls = work / f"ls_{d:g}.parquet"
        ss = work / f"ss_{d:g}.parquet"
        sim_d = min(d, SIM_MAX_S)
        base_ls = work / f"ls_{sim_d:g}.parquet"
        base_ss = work / f"ss_{sim_d:g}.parquet"
        if not base_ls.exists():
            run_cli(
                ["simulate", "longstator", "-o", str(base_ls), "--duration-s", f"{sim_d:g}"], src
            )
        if not base_ss.exists():
            dist = SS_SPEED_KMH / 3.6 * sim_d
            run_cli(
                ["simulate", "shortstator", "-o", str(base_ss), "--distance-m", f"{dist:.0f}",
                 "--line-length-m", f"{dist + 300:.0f}", "--speed-kmh", f"{SS_SPEED_KMH:g}",
                 "--points", "1,2"],
                src,
            )  # fmt: skip
        if d > SIM_MAX_S:
            if not ls.exists():
                tile(base_ls, ls, d, ("s1_count", "s2_count"))
            if not ss.exists():
                tile(base_ss, ss, d, ())
        recs["longstator"][d] = ls
        recs["shortstator"][d] = ss
    return recs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="60,600", help="seconds, comma-separated")
    ap.add_argument("--src", type=Path, default=SRC, help="sources of the measured version")
    ap.add_argument("--work", type=Path, default=Path("out/bench_memory"))
    ap.add_argument("--commands", default="switch,gaps,fuse,evaluate", help="also: simulate")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    durations = [float(x) for x in a.durations.split(",")]
    commands = a.commands.split(",")
    need = any(c != "simulate" for c in commands)
    recs = make_recordings(a.work, durations, SRC) if need else {}
    rows = []
    for cmd in commands:
        for d in durations:
            out = a.work / f"out_{cmd}_{d:g}.parquet"
            if cmd == "switch":
                args = ["switch", str(recs["longstator"][d]), "-o", str(out)]
            elif cmd == "evaluate":
                rec = recs["longstator"][d]
                result = a.work / f"result_{d:g}.parquet"
                if not result.exists():
                    run_cli(["switch", str(rec), "-o", str(result)], a.src)
                args = ["evaluate", str(result), "--truth", str(rec)]
            elif cmd == "simulate":
                out.unlink(missing_ok=True)
                args = ["simulate", "longstator", "-o", str(out), "--duration-s", f"{d:g}"]
            else:
                rec = recs["shortstator"][d]
                args = [cmd, str(rec), "-o", str(out)]
            # one numba cache per measured version, in the work folder (a warm-up run
            # first, so no measurement includes compiling)
            cache = a.work / f".numba-cache-{a.src.resolve().parent.name}"
            warm = cache / f".warm-{cmd}"
            try:
                if not warm.exists():
                    measure(args, a.src, cache)
                    warm.touch()
                    out.unlink(missing_ok=True)
                peak_mb, wall = measure(args, a.src, cache)
            except CommandFailed as exc:
                rows.append({"command": cmd, "duration_s": d, "failed": str(exc)})
                print(f"{cmd:8s} {d:7g} s  failed ({exc})", flush=True)
                continue
            rows.append({"command": cmd, "duration_s": d, "peak_rss_mb": round(peak_mb, 1),
                         "wall_s": round(wall, 2)})  # fmt: skip
            print(f"{cmd:8s} {d:7g} s  peak RSS {peak_mb:8.1f} MB  wall {wall:7.2f} s", flush=True)
    if a.json is not None:
        a.json.write_text(json.dumps({"src": str(a.src), "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
