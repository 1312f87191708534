"""``report --window T0:T1`` / ``report-gaps --window``: every figure follows the window,
in seconds since the first sample, phases relative to the window's start."""

from pathlib import Path

import numpy as np
import pytest

import maglev_spd as ms
from maglev_spd.evaluation import figures_longstator, figures_shortstator
from maglev_spd.recording import write_recording, write_table

from cli_run import run_cli


def _capture(monkeypatch: pytest.MonkeyPatch, module: object) -> dict[str, list]:
    """Each saved figure's lines as (x, y) arrays, by file name."""
    seen: dict[str, list] = {}
    save = module._save  # type: ignore[attr-defined]

    def spy(fig, path):  # type: ignore[no-untyped-def]
        seen[Path(path).name] = [
            (np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float))
            for ax in fig.axes
            for ln in ax.get_lines()
            if len(ln.get_xdata()) > 2
        ]
        return save(fig, path)

    monkeypatch.setattr(module, "_save", spy)
    return seen


def test_longstator_figures_follow_the_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = ms.simulate_longstator("constant", seed=2, duration_s=3.0)
    seen = _capture(monkeypatch, figures_longstator)
    figures_longstator.write_longstator_figures(
        rec.columns, ms.VehicleConfig(), tmp_path, span_s=(1.5, 2.0)
    )
    assert len(seen) == 7
    for name, lines in seen.items():
        for x, _ in lines:
            assert x.min() >= 1.5 - 1e-9 and x.max() <= 2.0 + 1e-9, name
    x, y = seen["fig05_converted_signal.png"][0]
    assert y[0] == 0.0 and np.abs(y).max() < 60.0 * 200  # travel in the window, not 349,600°


def test_gap_figures_follow_the_window(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sim = ms.simulate_shortstator(
        ms.VehicleConfig(),
        ms.LineConfig(),
        ms.ShortStatorScenario(speed_kmh=40.0, distance_m=30.0, points=[1]),
    )
    ev = ms.gaps(sim.recording, initial_position_m=60.0)
    seen = _capture(monkeypatch, figures_shortstator)
    figures_shortstator.write_gap_figures(
        sim.recording.columns, {c: ev[c].to_numpy() for c in ev}, tmp_path, span_s=(1.0, 2.0)
    )
    truth = seen["fig5_speed.png"][0][0]
    assert truth.min() >= 1.0 - 1e-9 and truth.max() <= 2.0 + 1e-9


def test_report_window_on_own_data_and_bad_windows(tmp_path: Path) -> None:
    rec = ms.simulate_longstator("constant", seed=2, duration_s=2.0)
    own = {k: v for k, v in rec.columns.items() if not k.startswith("truth_")}
    path = tmp_path / "mine.parquet"
    write_recording(ms.Recording(own), path)
    code, _, err = run_cli(["report", str(path), "-o", str(tmp_path / "f"), "--window", "1:1.2"])
    assert code == 0, err
    assert len(list((tmp_path / "f").glob("fig*.png"))) == 7
    for bad, says in (("2:1", "0 <= T0 < T1"), ("5:6", "recording spans 0 to"), ("x", "T0:T1")):
        code, _, err = run_cli(["report", str(path), "-o", str(tmp_path / "g"), "--window", bad])
        assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_report_gaps_window(tmp_path: Path) -> None:
    sim = ms.simulate_shortstator(
        ms.VehicleConfig(),
        ms.LineConfig(),
        ms.ShortStatorScenario(speed_kmh=40.0, distance_m=30.0, points=[1]),
    )
    write_recording(sim.recording, tmp_path / "rec.parquet")
    ev = ms.gaps(sim.recording, initial_position_m=60.0)
    write_table({c: ev[c].to_numpy() for c in ev}, tmp_path / "ev.parquet")
    args = ["report-gaps", str(tmp_path / "rec.parquet"), str(tmp_path / "ev.parquet")]
    code, _, err = run_cli([*args, "-o", str(tmp_path / "f"), "--window", "0.5:1.5"])
    assert code == 0, err
    assert len(list((tmp_path / "f").glob("fig*.png"))) == 3


def test_an_events_csv_with_no_position_yet_is_read(tmp_path: Path) -> None:
    """``gaps`` on an unknown start writes a ``position_m`` of only NaN: its CSV (a column
    of "nan") is read back as floats, not refused."""
    from maglev_spd.recording import read_table

    path = tmp_path / "ev.csv"
    path.write_text('t,position_m,status\n0.1,nan,"degraded: x"\n0.2,nan,"degraded: x"\n')
    cols, _ = read_table(path, allow_text=True, allow_nan=True)
    assert cols["position_m"].dtype == np.float64 and np.isnan(cols["position_m"]).all()
    with pytest.raises(ms.RecordingError, match="empty or NaN value"):
        read_table(path, allow_text=True)
