"""The suite pages carry date, version, command, configuration, the metrics' definitions
and one small plot per worst case."""

import re
from pathlib import Path

from maglev_spd import __version__

from cli_run import run_cli


def _check_page(page: str, out: Path, command: str) -> None:
    assert re.search(r"Made \d{4}-\d\d-\d\d \d\d:\d\d UTC", page)
    assert f"maglev-spd {__version__}" in page and command in page
    assert "Configuration used (vehicle.toml" in page and "[longstator]" in page
    assert "<h2>Metrics</h2>" in page
    plots = re.findall(r"<img src='(worst_\d+\.png)'", page)
    assert plots and all((out / p).stat().st_size > 0 for p in plots)


def test_longstator_suite_page(tmp_path: Path) -> None:
    out = tmp_path / "ls"
    code, _, err = run_cli(["evaluate", "--suite", "quick", "--workers", "1", "-o", str(out)])
    assert code == 0, err
    page = (out / "report.html").read_text()
    _check_page(page, out, "maglev-spd evaluate --suite quick --distortion mixed")
    assert "<em>count slips</em>" in page  # the scorer's own definitions


def test_shortstator_suite_page(tmp_path: Path) -> None:
    out = tmp_path / "ss"
    args = ["evaluate", "--suite", "quick", "--system", "shortstator", "--workers", "1"]
    code, _, err = run_cli([*args, "-o", str(out)])
    assert code == 0, err
    page = (out / "report.html").read_text()
    _check_page(page, out, "maglev-spd evaluate --suite quick --system shortstator")
    assert "Recall = crossings with an event" in page
