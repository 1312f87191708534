"""Run every benchmark script in bench/ and collect their JSON results in one file."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(HERE / "results.json"))
    args = ap.parse_args()
    results = {}
    for script in sorted(HERE.glob("bench_*.py")):
        with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as tmp:
            path = tmp.name
        print(f"== {script.name}", flush=True)
        subprocess.run([sys.executable, str(script), "--json", path], check=True)
        results[script.stem] = json.loads(Path(path).read_text())
    Path(args.out).write_text(json.dumps(results, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
