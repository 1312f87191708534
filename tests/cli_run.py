"""Run the command line in this process, for the tests: one helper for every test file."""

from __future__ import annotations

import contextlib
import io

from maglev_spd.cli import main


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """Run ``maglev-spd argv`` in this process; ``(exit code, stdout, stderr)``."""
    out, err = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main(argv)
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()
