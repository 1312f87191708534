"""docs/config.md is what tools/config_reference.py writes from the config models, and
``defaults --comments`` is a loadable, commented configuration."""

import itertools
import runpy
import tempfile
from pathlib import Path

import pytest

from cli_run import run_cli

ROOT = Path(__file__).parents[1]


def test_config_reference_is_up_to_date() -> None:
    render = runpy.run_path(str(ROOT / "tools" / "config_reference.py"))["render"]
    text = render()
    assert "`pair_offset_deg`" in text and "`panel_lengths_m`" in text
    assert (ROOT / "docs" / "config.md").read_text() == text, (
        "docs/config.md is stale: run tools/config_reference.py"
    )


def test_commented_configuration_is_up_to_date() -> None:
    render = runpy.run_path(str(ROOT / "tools" / "config_reference.py"))["render_commented"]
    assert (ROOT / "docs" / "configuration.md").read_text() == render(), (
        "docs/configuration.md is stale: run tools/config_reference.py"
    )


@pytest.mark.parametrize("which", ["vehicle", "line"])
def test_defaults_with_comments_read_back_as_the_defaults(which: str) -> None:
    """``defaults --comments`` is a complete, loadable file: every key commented with its
    meaning and default, and read back it is the default configuration."""
    import tomllib

    from maglev_spd.config import LineConfig, VehicleConfig, load_line, load_vehicle

    code, out, err = run_cli(["defaults", which, "--comments"])
    assert code == 0, err
    model = VehicleConfig() if which == "vehicle" else LineConfig()
    assert tomllib.loads(out) == model.model_dump(mode="json", exclude_none=True)
    keys = [ln.split(" = ")[0] for ln in out.splitlines() if " = " in ln and ln[0] != "#"]
    lines = out.splitlines()
    commented = [
        ln.split(" = ")[0]
        for prev, ln in itertools.pairwise(lines)
        if " = " in ln and ln[0] != "#" and prev.startswith("# ")
    ]
    assert keys and commented == keys
    joined = out.replace("\n# ", " ")  # the comments unwrapped
    assert joined.count("; default ") + joined.count("(default ") + joined.count(
        "required)"
    ) >= len(keys)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"{which}.toml"
        path.write_text(out)
        assert (load_vehicle if which == "vehicle" else load_line)(path) == model
