"""``maglev-spd calibrate`` on randomised simulated gap sensors, against their truth
(shortstator/bumps.py, calibration.py, footprint_fit.py, commissioning.py, cli/calibrate.py)."""

from pathlib import Path

import numpy as np
import pytest

from maglev_spd.cli import main
from maglev_spd.config import (
    GapSensorConfig,
    LevitationPoint,
    LineConfig,
    ShortStatorLineConfig,
    VehicleConfig,
    load_vehicle,
    to_toml_text,
)
from maglev_spd.errors import RecordingError
from maglev_spd.recording import write_recording
from maglev_spd.shortstator.calibration import delay_from_k3
from maglev_spd.shortstator.commissioning import calibrate_shortstator
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import (
    SensorImperfections,
    ShortStatorScenario,
    simulate_shortstator,
)

# tolerances of the estimates against the simulator's truth (bench/calibrate_shortstator.py
# measures their spread over the development suite)
OFFSET_TOL_MM = 0.6
DELAY_TOL_S = 30e-6
GAIN_TOL = 0.01
BASELINE_TOL_MM = 0.1
FOOTPRINT_TOL_MM = 4.0

LINE = LineConfig(shortstator=ShortStatorLineConfig(panel_lengths_m=[6.1, 4.4, 3.3]))


def _case(seed: int, motion: str = "brake", offsets: list[float] | None = None):
    """A one-point recording of a random sensor on an uneven layout, and its truth."""
    rng = np.random.default_rng(seed)
    if offsets is None:
        offsets = [0.0, *np.round(np.cumsum(rng.uniform(20.0, 100.0, 3)), 1).tolist()]
    vehicle = VehicleConfig(
        gap_sensor=GapSensorConfig(probe_offsets_mm=offsets),
        levitation_points=[LevitationPoint(offset_m=1.0, side="left")],
    )
    imp = SensorImperfections.random(rng, n_probes=4)
    sc = ShortStatorScenario(
        motion=motion,  # type: ignore[arg-type]
        speed_kmh=float(rng.uniform(60.0, 90.0)),
        distance_m=60.0,
        decel_mps2=2.0,
        line_length_m=400.0,
        start_position_m=20.0,
        seed=seed,
        sensor=imp,
        laying_tol_mm=4.0,
        stagger_m=0.05,
    )
    return vehicle, imp, simulate_shortstator(vehicle, LINE, sc)


def _true_delay_s(imp: SensorImperfections, h: float = 2e-4) -> np.ndarray:
    q = np.exp(-h / np.asarray(imp.lag_s))
    return q / (1 - q) * h


def test_delay_from_k3_inverts_the_sampled_lag() -> None:
    for lag in (60e-6, 120e-6, 200e-6):
        q = np.exp(-2e-4 / lag)
        k3 = q * (1 + q) / (1 - q) ** 3
        assert delay_from_k3(k3) == pytest.approx(q / (1 - q), abs=0.01)
    assert delay_from_k3(-1.0) == 0.0


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_calibrate_recovers_a_random_sensor(seed: int) -> None:
    vehicle, imp, sim = _case(seed)
    cal = calibrate_shortstator(sim.recording.columns, vehicle, LINE)
    (pc,) = cal.points
    tm = pc.timing
    assert tm.separable  # braking: the speed varies
    est = np.array([p.offset_mm for p in tm.probes])
    assert np.abs(est - vehicle.gap_sensor.probe_offsets_mm).max() < OFFSET_TOL_MM
    delay = np.array([p.delay_s for p in tm.probes])
    assert np.abs(delay - _true_delay_s(imp)).max() < DELAY_TOL_S
    # the lag differences, from the timing alone, are tighter
    true_diff = _true_delay_s(imp) - _true_delay_s(imp)[0]
    diff = np.array([p.delay_difference_s for p in tm.probes])
    assert np.abs(diff - true_diff).max() < 15e-6
    g, b = np.asarray(imp.gain), np.asarray(imp.offset_mm)
    g_rel = g / g.mean()
    assert np.abs(pc.relative.gain - g_rel).max() < GAIN_TOL
    assert np.abs(pc.relative.baseline_mm - (b - g_rel * b.mean())).max() < BASELINE_TOL_MM
    fp = pc.footprint
    assert fp is not None and fp.model == imp.footprint
    size = fp.fwhm_mm if fp.model == "gaussian" else fp.diameter_mm
    assert abs(size - imp.diameter_mm) < FOOTPRINT_TOL_MM


def test_constant_speed_says_lag_and_offset_are_not_separable(tmp_path: Path) -> None:
    vehicle, imp, sim = _case(14, motion="constant")
    path = tmp_path / "rec.parquet"
    write_recording(sim.recording, path)
    (tmp_path / "line.toml").write_text(to_toml_text(LINE))
    out = tmp_path / "vehicle.toml"
    main(["calibrate", str(path), "-o", str(out), "--line", str(tmp_path / "line.toml")])
    text = out.read_text()
    assert "NOT separable" in text and "effective offsets" in text
    # the written offsets are the effective ones at this speed: D + v Δδ
    v = sim.scenario.speed_kmh / 3.6
    d = _true_delay_s(imp)
    eff = np.asarray(vehicle.gap_sensor.probe_offsets_mm) + 1000.0 * v * (d - d[0])
    (pc,) = calibrate_shortstator(sim.recording.columns, vehicle, LINE).points
    est = np.array([p.offset_mm for p in pc.timing.probes])
    assert not pc.timing.separable and np.abs(est - eff).max() < OFFSET_TOL_MM
    # vehicle.toml gets each estimate, or the drawing's value where they agree within 0.5 mm
    got = np.asarray(load_vehicle(out).gap_sensor.probe_offsets_mm)
    drawn = np.asarray(vehicle.gap_sensor.probe_offsets_mm)
    kept = np.abs(est - drawn) <= 0.5
    assert np.allclose(got[kept], drawn[kept]) and np.allclose(got[~kept], est[~kept], atol=0.01)


@pytest.mark.parametrize("motion", ["landed", "short"])
def test_a_recording_too_short_or_standing_is_refused(tmp_path: Path, motion: str) -> None:
    vehicle = VehicleConfig(levitation_points=[LevitationPoint(offset_m=1.0, side="left")])
    if motion == "landed":
        sc = ShortStatorScenario(motion="landed", duration_s=3.0, seed=1)
    else:
        sc = ShortStatorScenario(motion="constant", speed_kmh=60.0, distance_m=8.0, seed=1)
    sim = simulate_shortstator(vehicle, LineConfig(), sc)
    with pytest.raises(RecordingError, match="too short or too still"):
        calibrate_shortstator(sim.recording.columns, vehicle, LineConfig())
    path = tmp_path / "rec.parquet"
    write_recording(sim.recording, path)
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", str(path), "-o", str(tmp_path / "v.toml")])
    assert exc.value.code == 2 and not (tmp_path / "v.toml").exists()


def test_gaps_with_the_calibrated_vehicle_is_no_worse(tmp_path: Path) -> None:
    """A drawing off by a few millimetres: the calibrated vehicle.toml loads, carries the
    evidence, and `gaps` with it times the speed no worse than with the drawing."""
    true_offsets = [0.0, 41.0, 102.0, 151.0]
    vehicle, _, sim = _case(15, offsets=true_offsets)
    drawing = vehicle.model_copy(
        update={"gap_sensor": GapSensorConfig(probe_offsets_mm=[0.0, 38.0, 104.0, 147.0])}
    )
    rec = tmp_path / "rec.parquet"
    write_recording(sim.recording, rec)
    (tmp_path / "drawing.toml").write_text(to_toml_text(drawing))
    (tmp_path / "line.toml").write_text(to_toml_text(LINE))
    out = tmp_path / "vehicle.toml"
    drawing_toml, line_toml = str(tmp_path / "drawing.toml"), str(tmp_path / "line.toml")
    main(["calibrate", str(rec), "-o", str(out), "--vehicle", drawing_toml, "--line", line_toml])
    text = out.read_text()
    assert "probe_gain = " in text and "joint crossings" in text and "footprint" in text
    c = sim.recording.columns
    chans = {1: [c[f"point1_gap{j}"] for j in range(1, 5)]}
    p99 = {}
    for name, v in (("drawing", drawing), ("calibrated", load_vehicle(out))):
        ev = analyze_gaps(
            c["t"], chans, v, LINE, joint_map=sim.joints, initial_position_m=20.0, speed="lsq"
        )
        ok = np.isfinite(ev["speed_mps"])
        vt = np.interp(ev["t"][ok], c["t"], c["truth_speed_mps"])
        p99[name] = float(np.percentile(np.abs(ev["speed_mps"][ok] - vt), 99))
    assert p99["calibrated"] <= p99["drawing"]
