"""docs/validation.md and the README's results block are what tools/validation_report.py
writes from the bench outputs (``make report``)."""

import runpy
from pathlib import Path

ROOT = Path(__file__).parents[1]
TOOL = runpy.run_path(str(ROOT / "tools" / "validation_report.py"))


def test_validation_report_is_up_to_date() -> None:
    text = TOOL["validation_text"]()
    assert "## Metrics" in text and "| holdout | voting |" in text
    assert (ROOT / "docs" / "validation.md").read_text() == text, (
        "docs/validation.md is stale: run `make report`"
    )


def test_readme_results_are_up_to_date() -> None:
    readme = (ROOT / "README.md").read_text()
    assert TOOL["readme_with_summary"](readme) == readme, (
        "README.md's results block is stale: run `make report`"
    )


def test_readme_summary_fits_80_columns() -> None:
    summary = TOOL["readme_summary"]()
    assert max(len(line) for line in summary.splitlines() if line.startswith("|")) <= 80
