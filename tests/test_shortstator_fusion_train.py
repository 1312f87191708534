"""TrainFusion of every levitation point of the train: at a crawl with a stop, the 30
points' crossings come often enough that the fused position stays within 0.05 m (p99)
outside the restart windows, where a 10-point subset does not."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.suite_shortstator import restart_windows
from maglev_spd.shortstator.fusion import TrainFusion, event_inputs
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

from signals import map_events

VEHICLE, LINE = VehicleConfig(), LineConfig()
#: the 10-point subset of bench/compare_shortstator.py's fusion runs
TEN_POINTS = [1, 2, 5, 6, 11, 12, 19, 20, 29, 30]


@pytest.fixture(scope="module")
def crawl():
    """Stop-and-go at 8 km/h, every point recorded, and its lsq + map events."""
    sc = ShortStatorScenario(
        motion="stop-and-go", speed_kmh=8.0, distance_m=30.0, seed=31, line_length_m=400.0
    )
    sim = simulate_shortstator(VEHICLE, LINE, sc)
    return sim, map_events(sim, VEHICLE, LINE)


def _fused_errors(sim, ev, points):
    """Fused position error and σ outside the restart windows, from ``points``' events."""
    keep = np.isin(ev["point"], points)
    sub = {k: np.asarray(v)[keep] for k, v in ev.items()}
    c = sim.recording.columns
    fusion = TrainFusion(output_rate_hz=200.0, n_points=len(VEHICLE.levitation_points))
    tr = fusion.process(c["t"], *event_inputs(sub, VEHICLE.gap_sensor.probe_offsets_mm))
    ok = np.isfinite(tr["position_m"])
    tt = tr["t"][ok]
    err = tr["position_m"][ok] - np.interp(tt, c["t"], c["truth_position_m"])
    rw = restart_windows(tt, c["t"], c["truth_speed_mps"], sub["t"], sub["t_emit"])
    return err[~rw], tr["position_std_m"][ok][~rw]


def test_the_whole_train_fused_at_a_crawl_is_within_5_cm(crawl):
    sim, ev = crawl
    assert set(np.unique(ev["point"])) == set(range(1, 31))
    err, std = _fused_errors(sim, ev, list(range(1, 31)))
    assert len(err) > 2000
    assert np.percentile(np.abs(err), 99) <= 0.05
    assert np.mean(np.abs(err) <= 2.0 * std) >= 0.95


def test_fusing_every_point_beats_a_ten_point_subset_at_a_crawl(crawl):
    sim, ev = crawl
    err_all, _ = _fused_errors(sim, ev, list(range(1, 31)))
    err_ten, _ = _fused_errors(sim, ev, TEN_POINTS)
    p99_all = np.percentile(np.abs(err_all), 99)
    p99_ten = np.percentile(np.abs(err_ten), 99)
    assert p99_all < 0.5 * p99_ten
