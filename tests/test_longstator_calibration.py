"""``maglev-spd calibrate`` on randomised simulated pairs, against their truth
(longstator/calibration.py, cli/calibrate.py)."""

from pathlib import Path

import numpy as np
import pytest

from maglev_spd.cli import main
from maglev_spd.config import load_vehicle
from maglev_spd.evaluation.longstator_contract import evaluate_switching_contract
from maglev_spd.longstator.calibration import calibrate_longstator
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import write_recording
from maglev_spd.simulation.longstator import PairImperfections, simulate_longstator

# the offset's truth here is the mounting offset and the phase zeros only; the sensors' own
# static phase errors (quadrature, gain mismatch) add a few hundredths of a degree
OFFSET_TOL_DEG = 0.2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_calibrate_recovers_the_pair_offset_lags_and_sample_period(seed: int) -> None:
    imp = PairImperfections.random(np.random.default_rng(100 + seed))
    rec = simulate_longstator("accelerate", seed=seed, imperfections=imp)
    cal = calibrate_longstator(rec.columns)
    true = imp.pair_offset_mm * 60.0 / 86.0 + imp.phase_zero_deg[0] - imp.phase_zero_deg[1]
    assert abs(cal.pair_offset_deg - true) < OFFSET_TOL_DEG
    assert cal.sample_period_s == pytest.approx(5e-4, rel=1e-9)
    assert all(e.count_steps >= 20 for e in cal.edges)
    # each register lag to the nearest sample (the accelerating run tells lag from edge)
    lags = [round(e.register_lag_samples) for e in cal.edges]
    assert lags == list(imp.register_lag_samples)


def test_a_recording_too_still_is_refused(tmp_path: Path) -> None:
    rec = simulate_longstator("constant", seed=1, speed_kmh=0.05, duration_s=0.5)
    path = tmp_path / "still.parquet"
    write_recording(rec, path)
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", str(path), "-o", str(tmp_path / "v.toml")])
    assert exc.value.code == 2 and not (tmp_path / "v.toml").exists()


def test_switch_with_the_calibrated_vehicle_is_no_worse(tmp_path: Path) -> None:
    """The calibrated vehicle.toml loads, carries the estimate with its evidence, and
    switching with it is no worse than with the online estimate (no acquisition alarm)."""
    imp = PairImperfections.random(np.random.default_rng(7))
    rec = simulate_longstator("stop-and-go", seed=7, imperfections=imp, noise="high")
    path = tmp_path / "rec.parquet"
    write_recording(rec, path)
    main(["calibrate", str(path), "-o", str(tmp_path / "vehicle.toml")])
    text = (tmp_path / "vehicle.toml").read_text()
    assert "pair_offset_deg = " in text and "from " in text and "count steps" in text
    scores = {}
    for name, v in (("online", None), ("calibrated", load_vehicle(tmp_path / "vehicle.toml"))):
        vehicle = v or load_vehicle(None)
        sw = switcher_from_config(vehicle.longstator, vehicle.switching, "voting")
        run = run_switching(rec.columns, sw)
        scores[name] = evaluate_switching_contract(run.output, rec.columns)
    on, cal = scores["online"], scores["calibrated"]
    assert cal.count_slips <= on.count_slips == 0
    assert cal.silent_samples <= on.silent_samples
    assert cal.alarm_samples < on.alarm_samples  # no acquisition window
