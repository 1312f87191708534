"""The public namespace ``maglev_spd`` and the example of docs/api.md."""

import runpy
import sys
from pathlib import Path

import pytest

import maglev_spd

EXAMPLE = Path(__file__).parents[1] / "docs" / "examples" / "api_example.py"


def test_every_public_name_resolves() -> None:
    for name in maglev_spd.__all__:
        assert getattr(maglev_spd, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        maglev_spd.nope  # noqa: B018


def test_import_is_cheap() -> None:
    """``import maglev_spd`` alone loads neither numba nor pyarrow (in a fresh process)."""
    import subprocess

    code = "import sys, maglev_spd; print('numba' in sys.modules, 'pyarrow' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_api_example_runs_as_documented(capsys: pytest.CaptureFixture[str]) -> None:
    runpy.run_path(str(EXAMPLE), run_name="__main__")
    out = capsys.readouterr().out
    doc = (EXAMPLE.parents[1] / "api.md").read_text()
    assert out.strip() in doc  # the output shown in docs/api.md is this run's
