"""``live --log F --web`` keeps its page up after the log until Ctrl-C; a virtual bus is
not silently used across processes."""

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

import maglev_spd as ms
from maglev_spd.recording import write_recording

from cli_run import run_cli

pytest.importorskip("can")
pytest.importorskip("uvicorn")


@pytest.fixture
def blf(tmp_path: Path) -> Path:
    rec = ms.simulate_longstator("constant", seed=1, duration_s=0.5)
    write_recording(rec, tmp_path / "rec.parquet")
    out = tmp_path / "rec.blf"
    assert run_cli(["replay", str(tmp_path / "rec.parquet"), "-o", str(out)])[0] == 0
    return out


def test_log_display_stays_up_until_ctrl_c(blf: Path, tmp_path: Path) -> None:
    out = tmp_path / "res.parquet"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200"}
    cmd = [sys.executable, "-m", "maglev_spd.cli", "live", "--log", str(blf), "--web"]
    proc = subprocess.Popen(
        [*cmd, "--port", "0", "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    try:
        url = None
        deadline = time.monotonic() + 120
        assert proc.stdout is not None
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            m = re.search(r"stays up on (\S+) until Ctrl-C", line)
            url = m.group(1) if m else None
        assert url is not None, proc.stderr.read() if proc.stderr else ""
        for _ in range(2):  # still served after the log has ended
            with urllib.request.urlopen(url, timeout=10) as page:
                assert page.status == 200
            time.sleep(1.0)
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        rest, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out.exists() and f"wrote {out}" in rest


def test_replay_refuses_a_virtual_bus(tmp_path: Path) -> None:
    rec = ms.simulate_longstator("constant", seed=1, duration_s=0.2)
    write_recording(rec, tmp_path / "rec.parquet")
    code, _, err = run_cli(["replay", str(tmp_path / "rec.parquet"), "--bus", "virtual:x"])
    assert code == 2 and "reach nobody" in err and "udp_multicast:" in err
    assert len(err.strip().splitlines()) == 1


def test_live_on_a_virtual_bus_says_it_is_in_process(tmp_path: Path) -> None:
    out = tmp_path / "o.parquet"
    code, text, err = run_cli(
        ["live", "--bus", "virtual:alone", "--idle-exit", "0.2", "-o", str(out)]
    )
    assert code == 2 and "in-process bus" in text and "udp_multicast:" in err
