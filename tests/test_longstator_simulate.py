"""Tests of the long-stator sensor simulator (design.md §4, paper A §2)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from maglev_spd.config import LineConfig, LongStatorLineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.recording import Recording, check_longstator
from maglev_spd.simulation.longstator import (
    DISTORTIONS,
    NOISE_LEVELS,
    SCENARIOS,
    SensorModel,
    simulate_longstator,
)

MODULUS = 65536
SPACING = 3
TAU_M = 0.086
HEALTHY_P99_DEG = 2.0  # circular phase error of a healthy sensor, EMI samples excluded
EDGE_GUARD_DEG = 3.0  # count edges may lag/lead the phase wrap by up to this [deg]


def circ_err_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Signed circular difference a - b on the 60° circle [deg]."""
    return np.mod(a - b + 30.0, 60.0) - 30.0


def count_error(rec: Recording, sensor: int) -> np.ndarray:
    """Unwrapped count of ``sensor`` minus its truth count (0 = no loss)."""
    c = rec.columns
    truth = c["truth_count"] - (SPACING if sensor == 2 else 0)
    diff = c[f"s{sensor}_count"].astype(np.int64) - truth
    return np.mod(diff + MODULUS // 2, MODULUS) - MODULUS // 2


def away_from_edges(rec: Recording) -> np.ndarray:
    p = rec.columns["truth_phase_deg"]
    return (p > EDGE_GUARD_DEG) & (p < 60.0 - EDGE_GUARD_DEG)


def invalid_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) indices of each run of False."""
    bad = np.concatenate([[False], ~valid, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(bad))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_every_scenario_returns_valid_columns(scenario: str) -> None:
    rec = simulate_longstator(scenario, seed=0)
    check_longstator(rec)
    c = rec.columns
    assert rec.kind == "longstator"
    assert "[longstator]" in rec.vehicle_toml and "[longstator]" in rec.line_toml
    assert np.allclose(np.diff(c["t"]), 5e-4)
    for i in (1, 2):
        assert c[f"s{i}_phase"].dtype == np.float64
        assert c[f"s{i}_count"].dtype == np.int64
        assert ((c[f"s{i}_count"] >= 0) & (c[f"s{i}_count"] < MODULUS)).all()
        assert c[f"truth_s{i}_valid"].dtype == np.bool_
        assert not c[f"truth_s{i}_valid"].all(), "every scenario crosses a gap"
    assert c["truth_count"].dtype == np.int64
    assert ((c["truth_phase_deg"] >= 0) & (c["truth_phase_deg"] < 60)).all()
    assert 0.5 < c["t"][-1] < 15.0


def test_seeding_is_deterministic() -> None:
    a = simulate_longstator("stop-and-go", seed=7)
    b = simulate_longstator("stop-and-go", seed=7)
    other = simulate_longstator("stop-and-go", seed=8)
    assert a.columns.keys() == b.columns.keys()
    for name in a.columns:
        np.testing.assert_array_equal(a.columns[name], b.columns[name])
    n = min(len(a), len(other))
    assert not np.array_equal(a.columns["s1_phase"][:n], other.columns["s1_phase"][:n])


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("seed", [0, 1])
def test_healthy_sensor_tracks_truth(scenario: str, seed: int) -> None:
    rec = simulate_longstator(scenario, seed=seed, noise="nominal")
    c = rec.columns
    for i in (1, 2):
        ok = c[f"truth_s{i}_valid"] & ~c[f"truth_s{i}_emi"]
        err = circ_err_deg(c[f"s{i}_phase"], c["truth_phase_deg"])[ok]
        assert np.percentile(np.abs(err), 99) < HEALTHY_P99_DEG, (i, np.abs(err).max())
    # Before either sensor meets a gap the counters differ by the calibrated 3 periods.
    first_bad = min(
        np.flatnonzero(~c["truth_s1_valid"])[0], np.flatnonzero(~c["truth_s2_valid"])[0]
    )
    keep = away_from_edges(rec)[:first_bad] & ~(c["truth_s1_emi"] | c["truth_s2_emi"])[:first_bad]
    diff = np.mod(c["s1_count"] - c["s2_count"], MODULUS)[:first_bad][keep]
    assert keep.sum() > 100
    assert (diff == SPACING).all()
    for i in (1, 2):
        assert (count_error(rec, i)[:first_bad][keep] == 0).all()


def _crossing_losses(scenario: str, seeds: range, distortion: str = "gradual") -> list[int]:
    """Count error of each sensor at the end of each run (after it left every gap)."""
    out = []
    for seed in seeds:
        rec = simulate_longstator(scenario, seed=seed, distortion=distortion)
        keep = away_from_edges(rec)
        c = rec.columns
        for i in (1, 2):
            assert c[f"truth_s{i}_valid"][-1]
            last = np.flatnonzero(keep & ~c[f"truth_s{i}_emi"])[-1]
            out.append(int(count_error(rec, i)[last]))
    return out


def test_forward_gap_crossing_loses_one_count() -> None:
    losses = _crossing_losses("constant", range(10))
    assert all(e <= 0 for e in losses), losses
    assert sum(e == -1 for e in losses) >= 0.7 * len(losses), losses


def test_reverse_gap_crossing_gains_one_count() -> None:
    losses = _crossing_losses("reverse", range(10))
    assert all(e >= 0 for e in losses), losses
    assert sum(e == 1 for e in losses) >= 0.7 * len(losses), losses


def test_count_loss_persists_after_the_gap() -> None:
    rec = simulate_longstator("constant", seed=2, speed_kmh=8.0, distortion="gradual")
    c = rec.columns
    keep = away_from_edges(rec) & ~(c["truth_s1_emi"] | c["truth_s2_emi"])
    for i in (1, 2):
        _, last_bad = invalid_runs(c[f"truth_s{i}_valid"])[-1]
        after = count_error(rec, i)[last_bad + 1 :][keep[last_bad + 1 :]]
        assert len(after) > 100
        assert after[0] != 0 and (after == after[0]).all()


def test_gap_free_line_loses_no_count() -> None:
    # A test that can fail: the same runs on a line without gaps must never lose a count.
    line = LineConfig(longstator=LongStatorLineConfig(gap_positions_m=[]))
    for scenario in ("constant", "reverse", "stop-in-gap"):
        for seed in range(3):
            rec = simulate_longstator(scenario, seed=seed, line=line)
            c = rec.columns
            assert c["truth_s1_valid"].all() and c["truth_s2_valid"].all()
            keep = away_from_edges(rec) & ~(c["truth_s1_emi"] | c["truth_s2_emi"])
            for i in (1, 2):
                assert (count_error(rec, i)[keep] == 0).all()
                err = circ_err_deg(c[f"s{i}_phase"], c["truth_phase_deg"])[~c[f"truth_s{i}_emi"]]
                assert np.abs(err).max() < 5.0


@pytest.mark.parametrize("scenario", ["constant", "reverse"])
def test_validity_flags_follow_the_sensor_order(scenario: str) -> None:
    rec = simulate_longstator(scenario, seed=4)
    c = rec.columns
    x = c["truth_position_m"]
    ((a1, b1),) = invalid_runs(c["truth_s1_valid"])
    ((a2, b2),) = invalid_runs(c["truth_s2_valid"])
    step_m = np.abs(np.diff(x)).max()
    if scenario == "constant":
        assert a1 < a2 and b1 < b2
        assert abs((x[a2] - x[a1]) - SPACING * TAU_M) <= 2 * step_m
        assert abs((x[b2] - x[b1]) - SPACING * TAU_M) <= 2 * step_m
    else:
        assert a2 < a1 and b2 < b1
        assert abs((x[a2] - x[a1]) - SPACING * TAU_M) <= 2 * step_m
    # the flagged zone covers the whole visible distortion of each sensor
    for i in (1, 2):
        ok = c[f"truth_s{i}_valid"] & ~c[f"truth_s{i}_emi"]
        err = circ_err_deg(c[f"s{i}_phase"], c["truth_phase_deg"])
        assert np.abs(err[ok]).max() < 5.0
        assert np.abs(err[~c[f"truth_s{i}_valid"]]).max() > 10.0


def test_reverse_moves_backwards() -> None:
    rec = simulate_longstator("reverse", seed=1)
    assert (rec.columns["truth_speed_mps"] < 0).all()
    assert np.diff(rec.columns["truth_position_m"]).max() < 0


def test_stop_in_gap_stands_with_one_sensor_invalid() -> None:
    for seed in range(4):
        rec = simulate_longstator("stop-in-gap", seed=seed)
        c = rec.columns
        stopped = c["truth_speed_mps"] == 0.0
        assert stopped.sum() * 5e-4 >= 0.5
        one_bad = c["truth_s1_valid"] ^ c["truth_s2_valid"]
        assert one_bad[stopped].all()
        assert c["truth_speed_mps"][-1] > 0  # it continues


def test_brake_to_stop_and_stop_and_go_profiles() -> None:
    rec = simulate_longstator("brake-to-stop", seed=0)
    v = rec.columns["truth_speed_mps"]
    assert v[0] > 2.0 and v[-1] == 0.0 and (np.diff(v) <= 1e-12).all()
    rec = simulate_longstator("stop-and-go", seed=0)
    c = rec.columns
    stopped = c["truth_speed_mps"] == 0.0
    assert stopped.any() and c["truth_speed_mps"][-1] > 0
    assert (c["truth_s1_valid"] & c["truth_s2_valid"])[stopped].all()
    rec = simulate_longstator("accelerate", seed=0)
    v = rec.columns["truth_speed_mps"]
    assert v[0] < 1.0 and v.max() > 4.0
    assert len(invalid_runs(rec.columns["truth_s1_valid"])) == 2


def test_emi_throws_a_healthy_sensor_off() -> None:
    rec = simulate_longstator("constant", seed=0, noise="high", duration_s=6.0, speed_kmh=10)
    c = rec.columns
    hits = c["truth_s1_emi"] & c["truth_s1_valid"]
    assert hits.any()
    err = np.abs(circ_err_deg(c["s1_phase"], c["truth_phase_deg"]))
    assert err[hits].max() > 10.0


def test_noise_levels_scale_the_phase_noise() -> None:
    sensor = SensorModel.ideal()
    spread = []
    for noise in NOISE_LEVELS:
        rec = simulate_longstator("constant", seed=5, noise=noise, sensor=sensor)
        c = rec.columns
        ok = c["truth_s1_valid"] & ~c["truth_s1_emi"]
        err = circ_err_deg(c["s1_phase"], c["truth_phase_deg"])[ok]
        spread.append(float(np.std(np.diff(err))))
    assert spread[0] < spread[1] < spread[2]


def test_counter_wraps_at_the_modulus() -> None:
    vehicle = VehicleConfig()
    vehicle.longstator.count_modulus = 16
    rec = simulate_longstator("constant", seed=3, vehicle=vehicle, speed_kmh=15.0)
    c = rec.columns
    check_longstator(rec)
    assert c["s1_count"].max() < 16 and c["s2_count"].max() < 16
    assert (np.diff(c["s1_count"]) < -8).any()  # it wrapped
    first_bad = np.flatnonzero(~c["truth_s1_valid"])[0]
    keep = away_from_edges(rec)[:first_bad] & ~(c["truth_s1_emi"] | c["truth_s2_emi"])[:first_bad]
    assert (np.mod(c["s1_count"] - c["s2_count"], 16)[:first_bad][keep] == SPACING).all()
    assert (np.mod(c["truth_count"], 16)[:first_bad][keep] == c["s1_count"][:first_bad][keep]).all()


def test_sensor_model_is_validated_and_varies() -> None:
    rng = np.random.default_rng(0)
    models = [SensorModel.random(rng) for _ in range(20)]
    assert {m.coil_count for m in models} == {1}
    assert all(75.0 <= m.footprint_mm <= 91.0 for m in models)
    assert len({round(m.footprint_mm, 3) for m in models}) == 20
    assert all(m.hysteresis[0] != m.hysteresis[1] for m in models)
    long = [SensorModel.random(rng, family="long") for _ in range(20)]
    assert {m.coil_count for m in long} == {2, 3}
    assert all(150.0 <= m.footprint_mm <= 300.0 for m in long)
    with pytest.raises(InputError, match="compact, long"):
        SensorModel.random(rng, family="tiny")
    with pytest.raises(InputError, match="hysteresis"):
        SensorModel(hysteresis=(0.1, 0.9))
    with pytest.raises(InputError, match="footprint_mm"):
        simulate_longstator(sensor=dataclasses.replace(SensorModel.ideal(), footprint_mm=500.0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scenario": "teleport"}, "constant, accelerate"),
        ({"noise": "loud"}, "low, nominal, high"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"speed_kmh": float("nan")}, "speed_kmh"),
    ],
)
def test_bad_arguments_name_the_problem(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(InputError, match=match):
        simulate_longstator(**kwargs)  # type: ignore[arg-type]


def test_thirty_thousand_samples_are_fast() -> None:
    simulate_longstator("constant", seed=0, duration_s=0.1)  # compile / warm up
    start = time.perf_counter()
    rec = simulate_longstator("constant", seed=0, duration_s=15.0, speed_kmh=20.0)
    elapsed = time.perf_counter() - start
    assert len(rec) == 30001
    assert elapsed < 1.0


# --------------------------------------------------------------------------- gap zones

ZONE_SEEDS = range(30)
MIN_ZONE_MARGIN_MM = 15.0  # travel between sensor 1 leaving its zone and sensor 2 entering


@pytest.fixture(scope="module", params=DISTORTIONS)
def mode_runs(request) -> tuple[str, dict[tuple[str, int], Recording]]:
    return request.param, {
        (sc, seed): simulate_longstator(sc, seed=seed, distortion=request.param)
        for sc in SCENARIOS
        for seed in ZONE_SEEDS
    }


@pytest.fixture(scope="module")
def default_runs(mode_runs) -> dict[tuple[str, int], Recording]:
    return mode_runs[1]


def travel_mm(rec: Recording) -> np.ndarray:
    x = rec.columns["truth_position_m"]
    return 1e3 * np.concatenate([[0.0], np.cumsum(np.abs(np.diff(x)))])


def zone_margin_mm(rec: Recording) -> float:
    """Least travel between any invalid run of sensor 1 and any invalid run of sensor 2."""
    d = travel_mm(rec)
    c = rec.columns
    margin = np.inf
    for a1, b1 in invalid_runs(c["truth_s1_valid"]):
        for a2, b2 in invalid_runs(c["truth_s2_valid"]):
            margin = min(margin, max(d[a2] - d[b1], d[a1] - d[b2]))
    return float(margin)


def test_default_sensors_are_distorted_one_after_another(default_runs) -> None:
    # Paper A Fig. 12: at a gap the two sensors are distorted one after another, never both.
    margins = {}
    for key, rec in default_runs.items():
        c = rec.columns
        assert not (~c["truth_s1_valid"] & ~c["truth_s2_valid"]).any(), key
        margins[key] = zone_margin_mm(rec)
    worst = min(margins, key=margins.get)
    assert margins[worst] >= MIN_ZONE_MARGIN_MM, (worst, margins[worst])


def test_forward_and_reverse_order_of_the_zones(default_runs) -> None:
    for (sc, _), rec in default_runs.items():
        c = rec.columns
        first1 = np.flatnonzero(~c["truth_s1_valid"])[0]
        first2 = np.flatnonzero(~c["truth_s2_valid"])[0]
        assert (first2 < first1) if sc == "reverse" else (first1 < first2)


# Share of crossings that lose (forward) or gain (reverse) at least one count. The end faces
# shielding pulses make the comparators see spurious edges that often win the count back.
MIN_LOSS_SHARE = {"gradual": 0.9, "mixed": 0.55, "abrupt": 0.3}


def test_count_loss_emerges_in_the_default_family(mode_runs) -> None:
    mode, runs = mode_runs
    per_crossing = []
    for (sc, _), rec in runs.items():
        c = rec.columns
        keep = away_from_edges(rec)
        for i in (1, 2):
            crossings = len(invalid_runs(c[f"truth_s{i}_valid"]))
            last = np.flatnonzero(keep & ~c[f"truth_s{i}_emi"])[-1]
            err = int(count_error(rec, i)[last])
            assert (err >= 0) if sc == "reverse" else (err <= 0), (sc, err)
            per_crossing.append(abs(err) / crossings)
    lost = np.array(per_crossing)
    assert (lost <= 2.0).all()
    assert (lost >= 1.0).mean() >= MIN_LOSS_SHARE[mode], np.unique(lost, return_counts=True)


def test_truth_valid_covers_every_noise_free_distortion(monkeypatch) -> None:
    from maglev_spd.simulation import longstator as sim

    quiet = sim.NoiseLevel(channel_noise=0.0, emi_rate_hz=0.0, vibration_mm=0.0)
    monkeypatch.setattr(sim, "_NOISE", dict.fromkeys(NOISE_LEVELS, quiet))
    gap_mm = LongStatorLineConfig().gap_length_mm
    for sc in SCENARIOS:
        for seed in range(5):
            rec = simulate_longstator(sc, seed=seed)
            c = rec.columns
            sensor = SensorModel.random(
                np.random.default_rng(seed).spawn(6)[0]
            )  # the run's own draw
            d = travel_mm(rec)
            for i in (1, 2):
                valid = c[f"truth_s{i}_valid"]
                assert not c[f"truth_s{i}_emi"].any()
                err = np.abs(circ_err_deg(c[f"s{i}_phase"], c["truth_phase_deg"]))
                # 0.1° allowance for the ADC quantisation of the recorded phase
                assert (err[valid] <= 2.1).all(), (sc, seed, i, err[valid].max())
                step = np.diff(d).max()
                for a, b in invalid_runs(valid):
                    # the gap under the footprint is always inside, plus 2 x 10 mm dilation
                    # (1 mm: the quadrature error moves the c coils by up to 0.7 mm; each edge
                    # of the geometric run and of the dilation may fall one sample short)
                    if 0 < a and b < len(valid) - 1:
                        assert d[b] - d[a] >= gap_mm + sensor.footprint_mm + 19.0 - 4 * step


def test_long_family_zones_overlap() -> None:
    # The hard case: gap + a 176-297 mm sensor exceeds the 258 mm spacing, so for part of
    # every crossing neither sensor is healthy and switching cannot avoid the distortion.
    for seed in range(5):
        rec = simulate_longstator("constant", seed=seed, sensor_family="long")
        c = rec.columns
        assert (~c["truth_s1_valid"] & ~c["truth_s2_valid"]).sum() > 20
        assert zone_margin_mm(rec) < 0.0


# --------------------------------------------------------------------------- distortion shapes

JUMP_SEEDS = range(6)
DISTORTED_DEG = 5.0  # a distorted zone starts where the phase error first exceeds this
MIN_ABRUPT_JUMP_DEG = 10.0  # every abrupt crossing starts with at least this jump
BIG_JUMP_DEG = 20.0


def first_jumps(
    distortion: str, seeds: range = JUMP_SEEDS, speeds: tuple[float | None, ...] = (None,)
) -> list[float]:
    """Largest phase change over <= 2 samples at the first distorted sample of every zone."""
    out = []
    for sc in SCENARIOS:
        for seed in seeds:
            for speed in speeds:
                rec = simulate_longstator(
                    sc, seed=seed, noise="low", distortion=distortion, speed_kmh=speed
                )
                c = rec.columns
                for i in (1, 2):
                    err = np.abs(circ_err_deg(c[f"s{i}_phase"], c["truth_phase_deg"]))
                    emi = c[f"truth_s{i}_emi"]
                    for a, b in invalid_runs(c[f"truth_s{i}_valid"]):
                        hit = np.flatnonzero((err[a : b + 1] > DISTORTED_DEG) & ~emi[a : b + 1])
                        assert len(hit), (sc, seed, i)
                        k = a + int(hit[0])
                        if a == 0 or k < 2:
                            continue  # the run starts inside the zone: no onset to look at
                        # phase change within <= 2 samples, from sample k-2 or k-1 to sample
                        # k, k+1 or k+2 (the demodulator lag spreads a jump over 2 samples)
                        ph = c[f"s{i}_phase"]
                        out.append(
                            max(
                                float(np.abs(circ_err_deg(ph[j : j + 3][1:], ph[j])).max())
                                for j in (k - 2, k - 1, k)
                            )
                        )
    return out


def test_abrupt_crossings_start_with_a_jump() -> None:
    jumps = np.array(first_jumps("abrupt", speeds=(None, 1.0, 20.0)))
    assert jumps.min() >= MIN_ABRUPT_JUMP_DEG, np.sort(jumps)[:5]
    assert (jumps >= BIG_JUMP_DEG).any()


def test_gradual_crossings_have_no_jump() -> None:
    jumps = np.array(first_jumps("gradual", speeds=(None, 1.0, 20.0)))
    assert jumps.max() < 5.0, np.sort(jumps)[-5:]


def test_mixed_gives_both_shapes() -> None:
    jumps = np.array(first_jumps("mixed", seeds=range(10)))
    assert (jumps >= MIN_ABRUPT_JUMP_DEG).sum() >= 0.2 * len(jumps)
    assert (jumps < 5.0).sum() >= 0.2 * len(jumps)


@pytest.mark.parametrize("distortion", DISTORTIONS)
def test_distortion_is_deterministic_and_validated(distortion: str) -> None:
    a = simulate_longstator("constant", seed=3, distortion=distortion)
    b = simulate_longstator("constant", seed=3, distortion=distortion)
    for name in a.columns:
        np.testing.assert_array_equal(a.columns[name], b.columns[name])
    with pytest.raises(InputError, match="gradual, abrupt, mixed"):
        simulate_longstator(distortion="sudden")


def test_gradual_keeps_the_previous_physics() -> None:
    # the end faces draw from their own stream: gradual runs see the same sensor, motion and
    # noise as the other modes; abrupt only changes the samples near the gap
    g = simulate_longstator("constant", seed=1, distortion="gradual").columns
    a = simulate_longstator("constant", seed=1, distortion="abrupt").columns
    assert len(g["t"]) == len(a["t"])
    both = g["truth_s1_valid"] & a["truth_s1_valid"]
    np.testing.assert_array_equal(g["s1_phase"][both], a["s1_phase"][both])
    assert not np.array_equal(g["s1_phase"], a["s1_phase"])
