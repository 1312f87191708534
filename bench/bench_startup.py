"""Start-up cost of the ``maglev-spd`` command line: whole-process wall time of the offline
commands on small recordings, the import time of :mod:`maglev_spd.cli` with every
subcommand registered, what ``switch`` imports (``python -X importtime``), and ``switch``
against the I/O floor.

Usage: ``python bench/bench_startup.py [--runs N] [--json FILE] [--long-s 600]`` (about
1 min without ``--long-s``). Each figure is the median of ``--runs`` fresh processes after
one warm-up run (which also fills the numba cache). On recordings this small almost all
of a command's time is start-up: imports and the numba cache load.

The *I/O floor* of ``switch`` on a recording is a process that only reads the recording
with pyarrow (row-group batches) and writes a table of the result's shape (the result's
schema, as many rows), :data:`FLOOR`. ``--long-s D`` also simulates a ``D``-second
long-stator recording and times, in interleaved rounds, ``switch`` on it (whole process),
its I/O floor, and the pywt + padasip assembly of paper A's full algorithm
(``bench_longstator.pywt_padasip_full``, sensor 1, 20 ms blocks) in a process that reads
and writes the same: the ratios are of medians measured in one run. The figures are
reported, not asserted; they depend on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-m", "maglev_spd.cli"]
IMPORT_ONLY = "import maglev_spd.cli"
HERE = Path(__file__).resolve().parent

#: read the recording (argv[1]) in batches, write argv[3] with the schema and row count of
#: the table argv[2] (a switch result); optionally run a per-batch function on the way
FLOOR = """
import sys
class NoPandas:  # as the CLI does (maglev_spd.pandas_guard): pyarrow without pandas
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name.split(".")[0] == "pandas":
            raise ImportError(name)
sys.meta_path.insert(0, NoPandas)
import numpy as np, pyarrow as pa, pyarrow.parquet as pq
src, like, dst = sys.argv[1:4]
work = None
if len(sys.argv) > 4:
    sys.path.insert(0, sys.argv[4])
    from bench_longstator import pywt_padasip_full
    work = pywt_padasip_full
schema = pq.ParquetFile(like).schema_arrow
with pq.ParquetFile(src, pre_buffer=False) as f, pq.ParquetWriter(dst, schema) as w:
    for b in f.iter_batches(batch_size=1 << 16):
        cols = {n: b.column(n).to_numpy(zero_copy_only=False) for n in b.schema.names}
        if work is not None:
            work([cols["s1_phase"], cols["s1_count"].astype(float)], 40)
        n = b.num_rows
        zeros = pa.array(np.zeros(n))
        w.write_table(pa.table({f.name: zeros.cast(f.type) for f in schema}, schema=schema),
                      row_group_size=n)
"""


def wall_s(cmd: list[str], runs: int) -> float:
    """Median whole-process wall time [s] of ``runs`` runs of ``cmd``, after one warm-up."""
    subprocess.run(cmd, check=True, capture_output=True)
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def import_s(runs: int) -> float:
    """Median time [s] to import :mod:`maglev_spd.cli` and register the subcommands, measured
    inside fresh interpreters (the interpreter's own start-up excluded)."""
    code = f"import time; t0 = time.perf_counter(); {IMPORT_ONLY}; print(time.perf_counter() - t0)"
    out = []
    for _ in range(runs + 1):
        res = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
        out.append(float(res.stdout.decode().split()[-1]))
    return statistics.median(out[1:])


def floor_cmd(src: str, like: str, dst: Path, assembly: bool = False) -> list[str]:
    """The I/O floor's command (``assembly``: with the pywt + padasip work per batch)."""
    return [sys.executable, "-c", FLOOR, src, like, str(dst), *([str(HERE)] if assembly else [])]


def importtime(argv: list[str]) -> dict:
    """``python -X importtime`` of ``maglev-spd argv``: the total of the modules' own
    import times [s] and the slowest top-level imports (cumulative) [s]."""
    res = subprocess.run(
        [sys.executable, "-X", "importtime", *CLI[1:], *argv], capture_output=True, text=True
    )
    total, top = 0.0, []
    for line in res.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        parts = line.split("|")
        self_us, cum_us = parts[0].split(":")[1].strip(), parts[1].strip()
        total += int(self_us) * 1e-6
        raw = parts[2]
        if not raw.startswith("  "):  # a top-level import
            top.append((raw.strip(), int(cum_us) * 1e-6))
    top.sort(key=lambda x: -x[1])
    return {"total_s": total, "top": top[:12]}


def long_run(d: Path, duration_s: float, runs: int) -> dict:
    """``switch`` on a ``duration_s`` recording, its I/O floor and the pywt + padasip
    assembly: interleaved rounds, medians [s] and ratios."""
    rec = d / "long.parquet"
    sim = ["simulate", "longstator", "-o", str(rec), "--seed", "2", "--duration-s"]
    subprocess.run([*CLI, *sim, f"{duration_s:g}"], check=True, capture_output=True)
    out = d / "long_out.parquet"
    cmds = {
        "switch": [*CLI, "switch", str(rec), "-o", str(out)],
        "floor": floor_cmd(str(rec), str(out), d / "long_floor.parquet"),
        "pywt_padasip": floor_cmd(str(rec), str(out), d / "long_ref.parquet", assembly=True),
    }
    subprocess.run(cmds["switch"], check=True, capture_output=True)  # warm-up, and `out`
    times: dict[str, list[float]] = {k: [] for k in cmds}
    for _ in range(runs):
        for name, cmd in cmds.items():
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "duration_s": duration_s,
        "switch_s": med["switch"],
        "floor_s": med["floor"],
        "pywt_padasip_s": med["pywt_padasip"],
        "switch_over_floor": med["switch"] / med["floor"],
        "pywt_padasip_over_switch": med["pywt_padasip"] / med["switch"],
        "all_s": times,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="processes per figure (median)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument(
        "--long-s", type=float, default=0.0, help="also time switch on a recording this long"
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        ls, ss = str(d / "ls.parquet"), str(d / "ss.parquet")
        simulate = {
            "longstator": ["-o", ls, "--seed", "1", "--duration-s", "1"],
            "shortstator": [
                "-o",
                ss,
                "--seed",
                "1",
                "--distance-m",
                "20",
                "--line-length-m",
                "200",
            ],
        }
        for system, argv in simulate.items():
            subprocess.run([*CLI, "simulate", system, *argv], check=True, capture_output=True)
        commands = {
            "help": ["--help"],
            "info": ["info", ls],
            "switch": ["switch", ls, "-o", str(d / "switch.parquet")],
            "gaps": ["gaps", ss, "-o", str(d / "gaps.parquet")],
        }
        python_s = wall_s([sys.executable, "-c", "pass"], args.runs)
        cli_s = import_s(args.runs)
        walls = {name: wall_s([*CLI, *argv], args.runs) for name, argv in commands.items()}
        floor_small = wall_s(floor_cmd(ls, str(d / "switch.parquet"), d / "f.parquet"), args.runs)
        imports = importtime([*commands["switch"][:2], "-o", str(d / "imp.parquet")])
        long = long_run(d, args.long_s, args.runs) if args.long_s > 0 else None
    print(f"python -c pass           {python_s * 1e3:7.0f} ms")
    print(f"import maglev_spd.cli    {cli_s * 1e3:7.0f} ms (subcommands registered)")
    for name, s in walls.items():
        print(f"maglev-spd {name:<13} {s * 1e3:7.0f} ms (whole process)")
    print(
        f"I/O floor of switch      {floor_small * 1e3:7.0f} ms (1 s recording): switch spends "
        f"{(walls['switch'] - floor_small) * 1e3:.0f} ms more"
    )
    print(f"switch imports: {imports['total_s'] * 1e3:.0f} ms in all (-X importtime, self)")
    for name, cum in imports["top"]:
        print(f"  {name:<40} {cum * 1e3:7.0f} ms")
    if long is not None:
        print(
            f"{args.long_s:g} s recording, medians of {args.runs}: "
            f"switch {long['switch_s']:.2f} s, "
            f"I/O floor {long['floor_s']:.2f} s (ratio {long['switch_over_floor']:.2f}), "
            f"pywt+padasip assembly {long['pywt_padasip_s']:.2f} s "
            f"(ratio {long['pywt_padasip_over_switch']:.2f} of switch)"
        )
    result = {
        "runs": args.runs,
        "python": platform.python_version(),
        "python_startup_s": python_s,
        "import_cli_s": cli_s,
        "wall_s": walls,
        "switch_floor_1s_s": floor_small,
        "switch_imports": imports,
        "long": long,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
