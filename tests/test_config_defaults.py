"""Class defaults are the configuration's defaults: a stage built in a notebook with its
defaults runs what ``maglev-spd switch``, ``gaps`` and ``fuse`` run (config.py is the one
source); every ``[switching]``, ``[switching.voting]``, ``[positioning]`` and ``[fusion]``
key reaches its stage, and the command line's options override them."""

import inspect

import numpy as np
import pytest

from maglev_spd.config import (
    MOVED_VOTING_KEYS,
    PAPER_A_DEFAULTS,
    FusionConfig,
    LineConfig,
    PositioningConfig,
    SwitchingConfig,
    VehicleConfig,
    VotingConfig,
    to_toml_text,
    vehicle_from_toml_text,
)
from maglev_spd.longstator.detectors import FullDetector, PredictionDetector, SimplifiedDetector
from maglev_spd.longstator.switching import ALGORITHMS, PaperSwitcher, switcher_from_config
from maglev_spd.longstator.voting import VotingSwitcher
from maglev_spd.shortstator.consistency import TrainConsistencyCheck
from maglev_spd.shortstator.fusion import TrainFusion, event_inputs, fusion_from_config
from maglev_spd.shortstator.pipeline import (
    POSITIONING_KEYS,
    GapPointPipeline,
    analyze_gaps,
    point_pipeline,
    train_check_from_config,
)
from maglev_spd.shortstator.position_map import MapMatcher, SnapPositioner, interval_distance
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

V = VehicleConfig()
LS, SW = V.longstator, V.switching
PO, FU = V.positioning, V.fusion
#: the positioners' rail-feature density: the line's, per metre
SPURIOUS_PER_M = LineConfig().shortstator.spurious_features_per_km / 1000.0
# class -> {constructor parameter: its configuration value}
MAPPING = {
    VotingSwitcher: {
        "sensor_spacing_periods": LS.sensor_spacing_periods,
        "count_modulus": LS.count_modulus,
        "tooth_slot_period_mm": LS.tooth_slot_period_mm,
        "sample_period_s": LS.sample_period_s,
        "pair_offset_deg": LS.pair_offset_deg,
        "spike_tolerance_deg": SW.spike_tolerance_deg,
        "spike_edge_window_deg": SW.spike_edge_window_deg,
        **dict(SW.voting),
    },
    PaperSwitcher: {
        "sensor_spacing_periods": LS.sensor_spacing_periods,
        "count_modulus": LS.count_modulus,
        "recovery_samples": SW.recovery_samples,
        "agreement_tolerance_deg": SW.agreement_tolerance_deg,
        "spike_tolerance_deg": SW.spike_tolerance_deg,
        "spike_edge_window_deg": SW.spike_edge_window_deg,
    },
    PredictionDetector: {
        "threshold": SW.prediction_threshold_deg,
        "order": SW.nlms_order,
        "eps": SW.nlms_eps,
    },
    FullDetector: {
        "threshold": SW.prediction_threshold_deg,
        "wavelet": SW.wavelet,
        "levels": SW.levels,
        "c": SW.product_offset_c,
        "product_threshold": SW.product_threshold,
        "order": SW.nlms_order,
        "eps": SW.nlms_eps,
    },
    SimplifiedDetector: {
        "threshold": SW.product_threshold,
        "wavelet": SW.wavelet,
        "levels": SW.levels,
        "c": SW.product_offset_c,
    },
    TrainFusion: dict(FU),
    SnapPositioner: {
        **{k: getattr(PO, k) for k in POSITIONING_KEYS["snap"]},
        "spurious_per_m": SPURIOUS_PER_M,
    },
    MapMatcher: {
        **{k: getattr(PO, k) for k in POSITIONING_KEYS["map"]},
        "spurious_per_m": SPURIOUS_PER_M,
    },
    GapPointPipeline: {"spurious_per_m": SPURIOUS_PER_M},
    TrainConsistencyCheck: {
        "horizon_s": PO.train_check_horizon_s,
        "tol_m": PO.train_check_tol_m,
        "accel_max_mps2": PO.train_check_accel_max_mps2,
    },
}
#: constructor parameters that are inputs (from the vehicle, the line, the run or the
#: command), not tunables
INPUTS = {
    VotingSwitcher: set(),
    PaperSwitcher: {"detector", "detector_params"},
    PredictionDetector: set(),
    FullDetector: set(),
    SimplifiedDetector: set(),
    TrainFusion: {"n_points", "store_history"},
    SnapPositioner: {
        "panel_lengths_m",
        "offset_m",
        "initial_position_m",
        "t0_s",
        "initial_speed_mps",
        "joint_positions_m",
        "joint_ids",
        "spurious_per_m",
    },
    TrainConsistencyCheck: {"n_points"},
}
INPUTS[MapMatcher] = INPUTS[SnapPositioner]


@pytest.mark.parametrize("cls", list(MAPPING), ids=lambda c: c.__name__)
def test_class_defaults_are_the_config_defaults(cls: type) -> None:
    params = inspect.signature(cls.__init__).parameters
    for name, value in MAPPING[cls].items():
        assert params[name].default == value, f"{cls.__name__}({name}=...)"


def test_the_interval_model_assumes_the_configured_restart_acceleration() -> None:
    params = inspect.signature(interval_distance).parameters
    assert params["accel_nominal_mps2"].default == PO.accel_nominal_mps2


@pytest.mark.parametrize("cls", list(INPUTS), ids=lambda c: c.__name__)
def test_every_tunable_is_a_config_key(cls: type) -> None:
    # every constructor parameter but the inputs is in MAPPING (a config key), and the
    # config keys of the stage are exactly those
    params = set(inspect.signature(cls.__init__).parameters) - {"self"}
    assert params - INPUTS[cls] == set(MAPPING[cls]) - INPUTS[cls]


def test_every_config_key_reaches_a_stage() -> None:
    assert set(FusionConfig.model_fields) == set(MAPPING[TrainFusion])
    used = {*POSITIONING_KEYS["snap"], *POSITIONING_KEYS["map"]}
    used |= {f"train_check_{k}" for k in MAPPING[TrainConsistencyCheck]}
    assert set(PositioningConfig.model_fields) == used
    assert POSITIONING_KEYS["panel"] == ()


def _changed(cfg: object, key: str) -> object:
    """A value of ``cfg.key`` other than its default, within its range (and its model's
    checks across keys): 1.5 times the default, else 0.75 times it."""
    value = getattr(cfg, key)
    if isinstance(value, str):
        return {"wavelet": "db2"}[key]
    if isinstance(value, int):
        return value + 1
    if not value:
        return 0.0625
    for factor in (1.5, 0.75):
        try:
            changed = type(cfg).model_validate({**cfg.model_dump(), key: value * factor})  # type: ignore[attr-defined]
            if isinstance(changed, VotingConfig):  # checked against [switching] too
                SwitchingConfig(voting=changed)
        except ValueError:
            continue
        return value * factor
    raise AssertionError(f"no value of {key} other than its default passes its checks")


@pytest.mark.parametrize("key", list(PositioningConfig.model_fields))
def test_a_positioning_key_reaches_its_stage(key: str) -> None:
    vehicle = VehicleConfig(positioning=PositioningConfig(**{key: _changed(PO, key)}))
    want = getattr(vehicle.positioning, key)
    if key.startswith("train_check_"):
        check = train_check_from_config(vehicle)
        assert getattr(check, key.removeprefix("train_check_")) == want
        return
    jm = {"side": np.array([0, 0, 0]), "position_m": np.array([12.0, 24.0, 33.0])}
    jm["joint"] = np.arange(3)
    for position, joint_map in (("snap", None), ("map", jm)):
        if key not in POSITIONING_KEYS[position]:
            continue
        pipe = point_pipeline(
            vehicle,
            LineConfig(),
            1,
            initial_position_m=0.0,
            initial_speed_mps=None,
            t0_s=0.0,
            joint_map=joint_map,
        )
        assert pipe.position == position
        assert getattr(pipe.positioner, key) == want, (position, key)


@pytest.mark.parametrize("key", list(VotingConfig.model_fields))
def test_a_voting_key_reaches_the_voting_switcher(key: str) -> None:
    voting = VotingConfig(**{key: _changed(SW.voting, key)})
    switching = SwitchingConfig(voting=voting)
    sw = switcher_from_config(LS, switching, "voting")
    assert isinstance(sw, VotingSwitcher)
    assert getattr(sw, key) == getattr(voting, key) != getattr(VotingSwitcher(), key)


@pytest.mark.parametrize(
    "key", [k for k in SwitchingConfig.model_fields if k not in ("algorithm", "voting")]
)
def test_a_switching_key_reaches_a_switcher(key: str) -> None:
    # some algorithm's switcher is built differently once the key changes
    changed = SwitchingConfig(**{key: _changed(SW, key)})
    differs = [
        name
        for name in ALGORITHMS
        if repr(switcher_from_config(LS, changed, name)) != repr(switcher_from_config(LS, SW, name))
    ]
    assert differs, key


def test_the_algorithm_key_picks_the_switcher() -> None:
    for name in ALGORITHMS:
        sw = switcher_from_config(LS, SwitchingConfig(algorithm=name))
        assert isinstance(sw, VotingSwitcher) == (name == "voting")
        if name != "voting":
            assert sw.detector == name  # type: ignore[attr-defined]


def test_every_voting_parameter_is_a_voting_key() -> None:
    params = set(inspect.signature(VotingSwitcher.__init__).parameters) - {"self"}
    geometry = {*type(LS).model_fields, "spike_tolerance_deg", "spike_edge_window_deg"}
    assert params - geometry == set(VotingConfig.model_fields)


@pytest.mark.parametrize("old", list(MOVED_VOTING_KEYS))
def test_the_old_voting_keys_still_load(old: str) -> None:
    new = MOVED_VOTING_KEYS[old]
    value = _changed(SW.voting, new)
    with pytest.warns(FutureWarning, match=f"\\[switching\\] {old} is deprecated"):
        v = vehicle_from_toml_text(f"[switching]\n{old} = {value!r}\n")
    assert getattr(v.switching.voting, new) == value
    assert v.switching.voting == VotingConfig(**{new: value})
    # the same value under both spellings loads; different values are an error
    both = f"[switching]\n{old} = {value!r}\n[switching.voting]\n{new} = {value!r}\n"
    with pytest.warns(FutureWarning):
        assert vehicle_from_toml_text(both).switching.voting == v.switching.voting
    other = _changed(v.switching.voting, new)
    clash = f"[switching]\n{old} = {value!r}\n[switching.voting]\n{new} = {other!r}\n"
    with pytest.raises(Exception, match="deprecated spelling"):
        vehicle_from_toml_text(clash)


def test_the_voting_section_is_checked() -> None:
    with pytest.raises(Exception, match="tol_min_deg must be at most tol_max_deg"):
        vehicle_from_toml_text("[switching.voting]\ntol_min_deg = 6.0\n")
    with pytest.raises(Exception, match="switching.voting.gate_deg"):
        vehicle_from_toml_text("[switching.voting]\ngate_deg = 0.0\n")
    with pytest.raises(Exception, match="unknown key"):
        vehicle_from_toml_text("[switching.voting]\ngate = 6.0\n")
    with pytest.raises(Exception, match="below spike_edge_window_deg"):
        vehicle_from_toml_text("[switching]\nspike_edge_window_deg = 2.0\n")


@pytest.mark.parametrize("key", list(FusionConfig.model_fields))
def test_a_fusion_key_reaches_the_fusion(key: str) -> None:
    vehicle = VehicleConfig(fusion=FusionConfig(**{key: _changed(FU, key)}))
    assert getattr(fusion_from_config(vehicle), key) == getattr(vehicle.fusion, key)


def test_the_sections_round_trip_through_toml() -> None:
    v = VehicleConfig(
        fusion=FusionConfig(stand_release_s=float("inf"), output_rate_hz=100.0),
        positioning=PositioningConfig(gate_m=0.2),
        switching=SwitchingConfig(voting=VotingConfig(track_beta=0.03, max_speed_mps=50.0)),
    )
    again = vehicle_from_toml_text(to_toml_text(v))
    assert again == v
    with pytest.raises(Exception, match="min_events must be at most buffer_events"):
        vehicle_from_toml_text("[positioning]\nmin_events = 60\nbuffer_events = 50\n")


@pytest.fixture(scope="module")
def gap_events() -> tuple:
    """A short run of four points over a known map, and its joint events as ``gaps``
    computes them (a stop and a restart; the map matcher)."""
    sc = ShortStatorScenario(
        speed_kmh=30.0, distance_m=45.0, points=[1, 2, 11, 12], motion="stop-and-go", seed=4
    )
    sim = simulate_shortstator(V, LineConfig(), sc)
    cols = sim.recording.columns
    chans = {p: [cols[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sc.points}
    jm = {k: np.asarray(v) for k, v in sim.joints.items()}
    ev = analyze_gaps(cols["t"], chans, V, LineConfig(), initial_position_m=0.0, joint_map=jm)
    return sim, ev


def test_a_fusion_with_its_defaults_is_what_fuse_runs(gap_events: tuple) -> None:
    from maglev_spd.shortstator.run import run_fusion

    sim, ev = gap_events
    rec = sim.recording
    cli = run_fusion(rec, ev, V)
    ins = event_inputs(ev, V.gap_sensor.probe_offsets_mm)
    mine = TrainFusion(n_points=len(V.levitation_points)).process(rec.columns["t"], *ins)
    assert np.isfinite(cli["position_m"]).sum() > 100
    for key, col in cli.items():
        np.testing.assert_array_equal(mine[key], col, err_msg=key)


def test_fuse_options_override_the_fusion_section(gap_events: tuple) -> None:
    from maglev_spd.shortstator.run import run_fusion

    sim, ev = gap_events
    rec = sim.recording
    slow = VehicleConfig(fusion=FusionConfig(output_rate_hz=50.0, sigma_event_accel_v2_per_m=0))
    grid = run_fusion(rec, ev, slow)["t"]
    np.testing.assert_allclose(np.diff(grid), 1 / 50.0)
    np.testing.assert_allclose(np.diff(run_fusion(rec, ev, slow, rate_hz=100.0)["t"]), 0.01)
    # an option not given leaves the section's value; given, it replaces it
    a = run_fusion(rec, ev, slow, sigma_event_accel_v2_per_m=None)
    b = run_fusion(rec, ev, slow, sigma_event_accel_v2_per_m=0.04)
    assert not np.array_equal(a["speed_mps"], b["speed_mps"], equal_nan=True)
    with pytest.raises(ValueError, match="unknown \\[fusion\\] keys"):
        fusion_from_config(V, rate_hz=100.0)


def test_a_positioner_with_its_defaults_is_what_gaps_runs(gap_events: tuple) -> None:
    sim, ev = gap_events
    one = ev["point"] == 1
    jm = {k: np.asarray(v) for k, v in sim.joints.items()}
    left = jm["side"] == 0
    mm = MapMatcher(
        offset_m=V.levitation_points[0].offset_m,
        initial_position_m=0.0,
        t0_s=float(sim.recording.columns["t"][0]),
        joint_positions_m=tuple(jm["position_m"][left].tolist()),
        joint_ids=tuple(jm["joint"][left].tolist()),
    )
    out = mm.process(ev["t"][one], ev["speed_mps"][one])
    assert one.sum() >= 3
    np.testing.assert_array_equal(out["position_m"], ev["position_m"][one])


@pytest.mark.parametrize("name", ["prediction", "full", "simplified", "voting"])
def test_a_switcher_with_its_defaults_is_what_the_cli_runs(name: str) -> None:
    rec = simulate_longstator("stop-in-gap", seed=2)
    cols = [rec.columns[c] for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")]
    cli = switcher_from_config(LS, SW, name).process(*cols)
    mine = (VotingSwitcher() if name == "voting" else PaperSwitcher(name)).process(*cols)
    for key in ("phase_unwrapped_deg", "active", "alarm"):
        np.testing.assert_array_equal(mine[key], cli[key])


def test_paper_a_values_are_selectable() -> None:
    paper = SwitchingConfig(**PAPER_A_DEFAULTS)
    assert paper.product_threshold == 10.0 != SwitchingConfig().product_threshold
    sw = switcher_from_config(LS, paper, "simplified")
    assert sw.detector_params["threshold"] == 10.0  # type: ignore[attr-defined]


def test_fuse_rate_option_overrides_the_vehicle_file(tmp_path, gap_events: tuple) -> None:
    from maglev_spd.cli import main
    from maglev_spd.recording import read_table, write_recording

    sim, _ = gap_events
    rec = tmp_path / "rec.parquet"
    write_recording(sim.recording, rec)
    vehicle = tmp_path / "vehicle.toml"
    vehicle.write_text(to_toml_text(VehicleConfig(fusion=FusionConfig(output_rate_hz=50.0))))
    steps = {}
    for name, extra in (("file", []), ("option", ["--rate-hz", "20"])):
        out = tmp_path / f"{name}.csv"
        main(["fuse", str(rec), "-o", str(out), "--vehicle", str(vehicle), *extra])
        steps[name] = float(np.median(np.diff(read_table(out, allow_nan=True)[0]["t"])))
    assert steps == pytest.approx({"file": 1 / 50.0, "option": 1 / 20.0})
