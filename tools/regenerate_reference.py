"""Rewrite ``tests/data/shortstator_reference.npz``, the short-stator golden events.

When: only after an intended change of the short-stator outputs (a new rule, a fixed bug)
makes ``tests/test_shortstator_reference.py`` fail. Never to make a rounding difference go
away: that is what the test's tolerances are for. Commit the new file on its own, saying which
keys changed and why; this tool prints them.

How (from the repository root, with the package installed, e.g. by ``make install``)::

    .venv/bin/python tools/regenerate_reference.py

It runs the scenarios and chains defined in the test module (the one place they are
defined), compares the result with the stored file using the test's tolerances, lists the
keys that differ and writes the new file; when nothing differs it leaves the file as it is,
so the pinned values stay those of the commit that last changed them.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

TESTS = Path(__file__).resolve().parent.parent / "tests"
sys.path.insert(0, str(TESTS))

from test_shortstator_reference import REFERENCE, assert_matches, compute  # noqa: E402


def changed_keys(new: dict[str, np.ndarray], old: dict[str, np.ndarray]) -> list[str]:
    """Keys of ``new`` that are missing from ``old`` or differ beyond the test's tolerances."""
    changed = []
    for key, value in new.items():
        if key not in old:
            changed.append(key)
            continue
        try:
            assert_matches({key: value}, old)
        except AssertionError:
            changed.append(key)
    return changed


def main() -> None:
    new = compute()
    old: dict[str, np.ndarray] = {}
    if REFERENCE.exists():
        with np.load(REFERENCE) as f:
            old = {k: f[k] for k in f.files}
    changed = changed_keys(new, old)
    dropped = sorted(set(old) - set(new))
    for key in changed:
        print(f"changed: {key}")
    for key in dropped:
        print(f"dropped: {key}")
    if not changed and not dropped:
        print(f"{REFERENCE} left as it is: equal within the test's tolerances")
        return
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(REFERENCE, **new)
    print(f"wrote {REFERENCE}")


if __name__ == "__main__":
    main()
