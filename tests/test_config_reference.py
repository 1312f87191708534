"""docs/config.md is what tools/config_reference.py writes from the config models."""

import runpy
from pathlib import Path

ROOT = Path(__file__).parents[1]


def test_config_reference_is_up_to_date() -> None:
    render = runpy.run_path(str(ROOT / "tools" / "config_reference.py"))["render"]
    text = render()
    assert "`pair_offset_deg`" in text and "`panel_lengths_m`" in text
    assert (ROOT / "docs" / "config.md").read_text() == text, (
        "docs/config.md is stale: run tools/config_reference.py"
    )
