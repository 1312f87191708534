"""Start-up cost of the ``maglev-spd`` command line: whole-process wall time of the offline
commands on small recordings, and the import time of :mod:`maglev_spd.cli` with every
subcommand registered.

Usage: ``python bench/bench_startup.py [--runs N] [--json FILE]`` (about 1 min). Each figure
is the median of ``--runs`` fresh processes after one warm-up run (which also fills the numba
cache). On recordings this small almost all of a command's time is start-up: imports and the
numba cache load. The figures are reported, not asserted; they depend on the machine's load.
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="processes per figure (median)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        ls, ss = str(d / "ls.parquet"), str(d / "ss.parquet")
        simulate = {
            "longstator": ["-o", ls, "--seed", "1", "--duration-s", "0.5"],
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
    print(f"python -c pass           {python_s * 1e3:7.0f} ms")
    print(f"import maglev_spd.cli    {cli_s * 1e3:7.0f} ms (subcommands registered)")
    for name, s in walls.items():
        print(f"maglev-spd {name:<13} {s * 1e3:7.0f} ms (whole process)")
    result = {
        "runs": args.runs,
        "python": platform.python_version(),
        "python_startup_s": python_s,
        "import_cli_s": cli_s,
        "wall_s": walls,
    }
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
