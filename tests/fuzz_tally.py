"""The fuzz suite's tally of cases per class, printed at the end of the run.

``tests/test_cli_fuzz.py`` counts every case it runs here (class -> exit codes);
``tests/conftest.py`` prints the table in pytest's terminal summary, merging the
tallies of all xdist workers.
"""

from __future__ import annotations

from collections import Counter

#: case class -> counts of cases and of their exit codes
TALLY: dict[str, Counter[str]] = {}


def merge(into: dict[str, Counter[str]], tally: dict[str, dict[str, int]]) -> None:
    """Add ``tally`` (as sent by a worker) to ``into``."""
    for case_class, counts in tally.items():
        into.setdefault(case_class, Counter()).update(counts)


def table(tally: dict[str, Counter[str]]) -> list[str]:
    """One line per case class: the number of cases and their exit codes."""
    return [
        f"{k:40s} {v['cases']:5d}  "
        + ", ".join(f"{c} x{n}" for c, n in sorted(v.items()) if c != "cases")
        for k, v in sorted(tally.items())
    ]
