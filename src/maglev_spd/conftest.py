"""Doctest set-up: an example that needs a missing optional extra is skipped, not failed.

:data:`DOCTEST_EXTRAS` maps a module or documented object (every doctest whose name is it or
starts with it and a dot) to the extras its examples need; :data:`EXTRA_PACKAGES` names the
packages that make an extra present (as in ``pyproject.toml``).
"""

from __future__ import annotations

import importlib.util

import pytest

EXTRA_PACKAGES: dict[str, tuple[str, ...]] = {
    "can": ("can", "cantools"),
    "mdf": ("asammdf",),
    "live": ("starlette", "uvicorn", "websockets"),
    "cluster": ("distributed",),
    "track": ("duckdb",),
}
DOCTEST_EXTRAS: dict[str, tuple[str, ...]] = {
    "maglev_spd.io.can": ("can",),
    "maglev_spd.io.mdf": ("mdf",),
    "maglev_spd.live.pipeline.LiveProcessor": ("can",),
    "maglev_spd.live.web": ("can", "live"),
}


def missing_packages(extras: tuple[str, ...]) -> list[str]:
    """The packages of ``extras`` that are not installed."""
    return [
        pkg
        for extra in extras
        for pkg in EXTRA_PACKAGES[extra]
        if importlib.util.find_spec(pkg) is None
    ]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if not isinstance(item, pytest.DoctestItem):
            continue
        for prefix, extras in DOCTEST_EXTRAS.items():
            if item.name != prefix and not item.name.startswith(prefix + "."):
                continue
            missing = missing_packages(extras)
            if missing:
                names = " and ".join(f"'{e}'" for e in extras)
                noun = "extras" if len(extras) > 1 else "extra"
                reason = f"needs the {names} {noun} ({', '.join(missing)} not installed)"
                item.add_marker(pytest.mark.skip(reason=reason))
