"""Validated configuration: ``vehicle.toml`` (sensor geometry, algorithm parameters) and
``line.toml`` (stator gaps, rail panels, joint map).

Every key has a unit in its name, a documented default and an allowed range. Unknown keys
and out-of-range values raise :class:`~maglev_spd.errors.ConfigError` naming the file, the
key, the value received and what is allowed.

Examples
--------
>>> v = VehicleConfig()
>>> v.longstator.tooth_slot_period_mm
86.0
>>> v2 = vehicle_from_toml_text("[longstator]\\nsample_period_s = 0.00025\\n")
>>> v2.longstator.sample_period_s
0.00025
>>> vehicle_from_toml_text("[longstator]\\nsample_period = 1\\n")
Traceback (most recent call last):
...
maglev_spd.errors.ConfigError: <text>: key longstator.sample_period = 1: unknown key (allowed: ...)
"""

from __future__ import annotations

import itertools
import tomllib
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from maglev_spd.errors import ConfigError

if TYPE_CHECKING:
    from maglev_spd.recording import Recording

__all__ = [
    "MOVED_VOTING_KEYS",
    "PAPER_A_DEFAULTS",
    "FusionConfig",
    "GapSensorConfig",
    "LevitationPoint",
    "LineConfig",
    "LongStatorLineConfig",
    "LongStatorSensorConfig",
    "PositioningConfig",
    "ShortStatorLineConfig",
    "SwitchingConfig",
    "VehicleConfig",
    "VotingConfig",
    "fusion_default",
    "line_from_toml_text",
    "load_line",
    "load_vehicle",
    "positioning_default",
    "recording_configs",
    "shortstator_line_default",
    "switching_default",
    "to_toml_text",
    "vehicle_from_toml_text",
    "voting_default",
]


class _Strict(BaseModel):
    """Base: unknown keys are errors, values are validated on assignment too."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


# --------------------------------------------------------------------------- vehicle


class LongStatorSensorConfig(_Strict):
    """Geometry of the two redundant long-stator positioning sensors (paper A §1, §6)."""

    tooth_slot_period_mm: float = Field(
        86.0, ge=10.0, le=500.0, description="Tooth-slot period τ of the long stator [mm]."
    )
    sensor_spacing_periods: int = Field(
        3,
        ge=1,
        le=50,
        description="Distance between sensor 1 and sensor 2 in tooth-slot periods; sensor 1 "
        "leads in the forward direction, so n1 - n2 = this calibrated offset [periods].",
    )
    sample_period_s: float = Field(
        0.0005, ge=1e-5, le=0.01, description="Sensor sample period [s] (paper A: 500 µs)."
    )
    count_modulus: int = Field(
        65536,
        ge=16,
        le=2**32,
        description="Modulus at which the firmware's tooth-slot counter wraps [counts].",
    )

    pair_offset_deg: float | None = Field(
        None,
        ge=-30.0,
        lt=30.0,
        description="Optional starting value of the pair's fractional phase offset: sensor 2 "
        "plus 60 x sensor_spacing_periods plus this reads sensor 1 on healthy track (mounting "
        "tolerance and the sensors' own phase-zero calibration; 1 deg = tau/60 = 1.43 mm). "
        "Not required: the voting switcher learns and tracks it online either way, and "
        "`maglev-spd calibrate` estimates it; with it, the vote needs no acquisition at "
        "the start [deg].",
    )

    @property
    def sensor_spacing_mm(self) -> float:
        """Sensor spacing [mm] = periods × τ (258 mm by default)."""
        return self.sensor_spacing_periods * self.tooth_slot_period_mm


class VotingConfig(_Strict):
    """Parameters of the voting switcher (:class:`~maglev_spd.longstator.voting.
    VotingSwitcher`), ``[switching.voting]`` in ``vehicle.toml``.

    The sensors' geometry and timing (spacing, counter modulus, τ, sample period, the
    pair offset) come from ``[longstator]``, the converter's edge-spike removal from
    ``[switching]`` (``spike_tolerance_deg``, ``spike_edge_window_deg``, shared with paper
    A's switcher). Paper A has no voting switcher, so no published values differ from
    these.

    Examples
    --------
    >>> VotingConfig().readmit_samples
    8
    """

    gate_deg: float = Field(
        6.0,
        gt=0.0,
        le=30.0,
        description="A sensor matches the motion prediction within this [deg].",
    )
    k_sigma: float = Field(
        6.0,
        gt=0.0,
        le=100.0,
        description="Agreement tolerance tol = clip(k_sigma x sigma_d, tol_min_deg, "
        "tol_max_deg), sigma_d the running RMS of the successive differences of the two "
        "healthy sensors' disagreement [-].",
    )
    tol_min_deg: float = Field(
        1.5,
        gt=0.0,
        le=30.0,
        description="Smallest agreement tolerance; at most tol_max_deg [deg].",
    )
    tol_max_deg: float = Field(
        5.0, gt=0.0, le=30.0, description="Largest agreement tolerance [deg]."
    )
    readmit_samples: int = Field(
        8,
        ge=1,
        le=100000,
        description="Agreeing samples before a masked sensor is "
        "re-admitted (its count re-synchronised) [samples].",
    )
    confirm_samples: int = Field(
        3,
        ge=1,
        le=100000,
        description="During a short coast (and after a short EMI hit), samples a masked "
        "sensor must agree with the prediction to end the coast or be re-admitted [samples].",
    )
    max_coast_samples: int = Field(
        10,
        ge=0,
        le=10000,
        description="Samples of coasting on the prediction before the alarm [samples].",
    )
    track_alpha: float = Field(
        0.3,
        gt=0.0,
        le=1.0,
        description="Position gain of the motion track while both sensors agree [-].",
    )
    track_alpha_lone: float = Field(
        0.02,
        gt=0.0,
        le=1.0,
        description="Position gain of the motion track fed by a lone healthy sensor (small, "
        "so a slowly stalling lone sensor drifts away from it) [-].",
    )
    track_beta: float = Field(
        0.02, gt=0.0, le=1.0, description="Velocity gain of the motion track [-]."
    )
    max_accel_mps2: float = Field(
        3.0,
        gt=0.0,
        le=20.0,
        description="Largest acceleration the motion track may follow (a train cannot "
        "follow a sensor whose phase stalls) [m/s²].",
    )
    max_speed_mps: float | None = Field(
        None,
        gt=0.0,
        le=500.0,
        description="Largest speed of use; faster is an alarm (event over-speed), and "
        "at start-up a step of the output larger than this speed's travel in one sample plus "
        "twice the agreement tolerance is a common-mode EMI hit. Default (unset): what the "
        "sample period allows, 0.6 tooth-slot periods per sample (103 m/s at 86 mm, 500 us) "
        "[m/s].",
    )
    count_edge_misalignment_deg: float = Field(
        8.0,
        gt=0.0,
        le=30.0,
        description="How far from its phase wrap a sensor's count edge may lie "
        "(misalignment of phase and count edges plus hysteresis), until each sensor's own "
        "is learnt from its count steps; the default covers a ±6° edge offset plus about "
        "2° of hysteresis. A recording that starts "
        "with both phases this close to the edge raises the alarm until a phase has left "
        "it, since both counts may be a period off the same way. Must be below "
        "[switching] spike_edge_window_deg [deg].",
    )

    @model_validator(mode="after")
    def _check(self) -> VotingConfig:
        if not self.tol_min_deg <= self.tol_max_deg:
            raise ValueError(
                f"tol_min_deg must be at most tol_max_deg, got {self.tol_min_deg} > "
                f"{self.tol_max_deg}"
            )
        return self


def voting_default(key: str) -> Any:
    """The default of ``[switching.voting] key`` - the one value
    :class:`~maglev_spd.longstator.voting.VotingSwitcher`'s defaults read.

    Examples
    --------
    >>> voting_default("gate_deg")
    6.0
    """
    return VotingConfig.model_fields[key].default


#: the voting keys that sat in ``[switching]`` as ``voting_<key>``: they still load
#: (with a FutureWarning) into ``[switching.voting] <key>``
MOVED_VOTING_KEYS: dict[str, str] = {
    f"voting_{k}": k
    for k in (
        "gate_deg",
        "readmit_samples",
        "max_coast_samples",
        "max_speed_mps",
        "count_edge_misalignment_deg",
    )
}


class SwitchingConfig(_Strict):
    """Parameters of paper A's switching algorithms (§2–§6) and of their preprocessing."""

    algorithm: Literal["prediction", "full", "simplified", "voting"] = Field(
        "voting",
        description="Switcher: paper A's switching with the decision statistic 'prediction' "
        "(NLMS error of p_ha, §3), 'full' (wavelet denoising then prediction, §4) or "
        "'simplified' (multiscale product, §5); or 'voting' (two sensors and a motion "
        "prediction vote, zero delay; beyond the paper).",
    )
    nlms_order: int = Field(2, ge=1, le=64, description="NLMS predictor length m [samples].")
    nlms_eps: float = Field(
        1e-6, ge=0.0, le=1e3, description="Regularisation of μ = 1/(ε + ‖p‖²) [deg²]."
    )
    wavelet: str = Field("haar", description="Orthogonal wavelet name from pywt (e.g. haar, db2).")
    levels: int = Field(2, ge=2, le=6, description="SWT levels J (the product uses J-1 and J).")
    product_offset_c: float = Field(
        0.5, ge=0.0, le=1.0, description="c of Eq. 12, k' = k + int(c(2^{j+1}N - 1)) [-]."
    )
    product_threshold: float = Field(
        40.0,
        gt=0.0,
        le=1e6,
        description="Threshold T on the multiscale product [deg²]. Paper A uses 10 for its "
        "sensor; on ours T = 10 is crossed by noise and motion (`maglev-spd evaluate --suite "
        "standard` shows both)",
    )
    prediction_threshold_deg: float = Field(
        8.0,
        gt=0.0,
        le=360.0,
        description="Threshold on |prediction error| for 'prediction' and 'full' (paper A gives "
        "none; end-face jumps are 10-24 deg) [deg].",
    )
    spike_tolerance_deg: float = Field(
        12.0,
        ge=0.0,
        le=30.0,
        description="A jump of 60 ± this between samples is a phase/count edge spike (§2) [deg].",
    )
    spike_edge_window_deg: float = Field(
        12.0,
        ge=0.0,
        le=30.0,
        description="Spikes are only removed while the raw phase lies "
        "within this distance of the period boundary 0/60 [deg].",
    )
    recovery_samples: int = Field(
        4,
        ge=1,
        le=100000,
        description="Paper switcher: a distorted sensor is compared again after its detector "
        "stayed quiet this long, and re-admitted after agreeing this long; must be shorter "
        "than the travel between the two sensors' gap zones (about 40 mm = 7 samples at "
        "20 km/h) [samples].",
    )
    agreement_tolerance_deg: float = Field(
        10.0,
        gt=0.0,
        le=30.0,
        description="Two sensors agree when their referred phases differ by less than this [deg].",
    )

    voting: VotingConfig = Field(
        default_factory=VotingConfig,
        description="The voting switcher's parameters ([switching.voting]).",
    )

    @model_validator(mode="before")
    @classmethod
    def _moved_voting_keys(cls, data: Any) -> Any:
        """Load the voting keys that used to sit in ``[switching]`` as ``voting_<key>``
        into ``[switching.voting] <key>``, with a FutureWarning naming the new key."""
        if not isinstance(data, dict):
            return data
        old = [k for k in data if k in MOVED_VOTING_KEYS]
        if not old:
            return data
        data = dict(data)
        given = data.get("voting")
        if isinstance(given, VotingConfig):
            voting = given.model_dump(exclude_unset=True)
        else:
            voting = dict(given or {})
        for key in old:
            new = MOVED_VOTING_KEYS[key]
            value = data.pop(key)
            if new in voting and voting[new] != value:
                raise ValueError(
                    f"{key} = {value!r} and voting.{new} = {voting[new]!r} disagree: {key} is "
                    f"the deprecated spelling of [switching.voting] {new}; give only that"
                )
            voting[new] = value
            warnings.warn(
                f"[switching] {key} is deprecated: it is [switching.voting] {new} (the old "
                "key still loads, for now)",
                FutureWarning,
                stacklevel=2,
            )
        data["voting"] = voting
        return data

    @model_validator(mode="after")
    def _check(self) -> SwitchingConfig:
        edge = self.voting.count_edge_misalignment_deg
        if not edge < self.spike_edge_window_deg:
            raise ValueError(
                "voting.count_edge_misalignment_deg must be below spike_edge_window_deg, got "
                f"{edge} >= {self.spike_edge_window_deg}"
            )
        return self


#: paper A's published values where they differ from ours (select them with
#: ``SwitchingConfig(**PAPER_A_DEFAULTS)``): the multiscale-product threshold T = 10 of
#: §4 (Eq. 12). Paper A gives no prediction-error threshold and no recovery time.
PAPER_A_DEFAULTS: dict[str, Any] = {"product_threshold": 10.0}


def switching_default(key: str) -> Any:
    """The default of ``[switching] key`` - the one value every class default reads.

    Examples
    --------
    >>> switching_default("product_threshold")
    40.0
    """
    return SwitchingConfig.model_fields[key].default


class GapSensorConfig(_Strict):
    """Four-probe eddy-current levitation gap sensor of one levitation point (paper B §1.1).

    Defaults and why:

    - ``probe_offsets_mm = [0, 80, 160, 240]``: four probes in one housing about a quarter
      metre long, 80 mm apart, so that two probes are never over the same 10–40 mm joint at
      once (a bump spans ``probe_diameter_mm + 2·probe_fringe_mm + width`` ≤ 80 mm) and the
      1–3 baseline (paper B's pair for healthy probes) is 160 mm. Closer and uneven probes
      (2–8 of them, any strictly increasing offsets) are served too: the crossing detector
      takes the probes within a bump's reach of each other out of each other's reference
      while one of them is in a bump (:class:`~maglev_spd.shortstator.joints.
      CrossingDetector`), so their overlapping bumps are timed each on its own.
    - ``sample_rate_hz = 5000``: at 100 km/h (27.8 m/s) the narrowest bump (30 + 10 + 10 mm)
      lasts 1.8 ms = 9 samples, enough to locate its centroid to a fraction of a sample, and
      the 1–3 interval is 5.8 ms = 29 samples. A 30-point train then yields 0.6 M readings/s,
      which keeps kilometre-long recordings to a few hundred MB.

    Examples
    --------
    >>> GapSensorConfig().probe_offsets_mm
    [0.0, 80.0, 160.0, 240.0]
    """

    probe_offsets_mm: list[float] = Field(
        default_factory=lambda: [0.0, 80.0, 160.0, 240.0],
        min_length=2,
        max_length=8,
        description="Probe centre positions along the rail, probe 1 first (leading when moving "
        "forward) [mm].",
    )
    probe_diameter_mm: float = Field(
        30.0, ge=1.0, le=200.0, description="Sensing footprint of one probe along the rail [mm]."
    )
    probe_fringe_mm: float = Field(
        5.0,
        ge=0.0,
        le=100.0,
        description="Fringe field beyond the probe edge on each side: the "
        "reading starts rising this far before the probe edge reaches the joint [mm].",
    )
    sample_rate_hz: float = Field(
        5000.0, ge=100.0, le=1e6, description="Gap sensor sample rate [Hz]."
    )
    range_min_mm: float = Field(0.0, ge=-10.0, le=50.0, description="Lower clip of reading [mm].")
    range_max_mm: float = Field(30.0, ge=1.0, le=100.0, description="Upper clip of reading [mm].")
    footprint_model: Literal["cylinder", "gaussian"] | None = Field(
        None,
        description="Measured shape of the probe's sensitivity along the rail (``maglev-spd "
        "calibrate``): ``cylinder`` (uniform over probe_diameter_mm, a linear fringe of "
        "probe_fringe_mm each side) or ``gaussian`` (probe_diameter_mm is its full width at "
        "half maximum, probe_fringe_mm reaches 5 % sensitivity beyond it); unset: not measured.",
    )
    probe_gain: list[float] | None = Field(
        None,
        description="Each probe's gain relative to the probes' mean reading: probe j reads "
        "probe_gain[j] times the mean plus probe_baseline_mm[j] (``maglev-spd calibrate``) [-]; "
        "unset: not measured.",
    )
    probe_baseline_mm: list[float] | None = Field(
        None,
        description="Each probe's baseline offset relative to the probes' mean reading (see "
        "probe_gain) [mm]; unset: not measured.",
    )
    probe_lag_s: list[float] | None = Field(
        None,
        description="Each probe's first-order lag time constant, as the sampled lag "
        "y_k = y_(k-1) + (1 - exp(-h/tau))(x_k - y_(k-1)) at the sample period h (mean delay "
        "h/(exp(h/tau) - 1)) (``maglev-spd calibrate``) [s]; unset: not measured.",
    )

    @model_validator(mode="after")
    def _check(self) -> GapSensorConfig:
        offs = self.probe_offsets_mm
        if any(b <= a for a, b in itertools.pairwise(offs)):
            raise ValueError(f"probe_offsets_mm must be strictly increasing, got {offs}")
        if self.range_max_mm <= self.range_min_mm:
            raise ValueError("range_max_mm must be greater than range_min_mm")
        for name in ("probe_gain", "probe_baseline_mm", "probe_lag_s"):
            vals = getattr(self, name)
            if vals is not None and len(vals) != len(offs):
                raise ValueError(f"{name} needs one value per probe ({len(offs)}), got {vals}")
        if self.probe_gain is not None and any(not 0.1 <= g <= 10.0 for g in self.probe_gain):
            raise ValueError(f"probe_gain must lie in [0.1, 10], got {self.probe_gain}")
        if self.probe_lag_s is not None and any(not 0.0 < x <= 0.1 for x in self.probe_lag_s):
            raise ValueError(f"probe_lag_s must lie in (0, 0.1] s, got {self.probe_lag_s}")
        return self

    @property
    def footprint_mm(self) -> float:
        """Effective footprint ``probe_diameter_mm + 2·probe_fringe_mm`` [mm]."""
        return self.probe_diameter_mm + 2.0 * self.probe_fringe_mm


class LevitationPoint(_Strict):
    """One levitation point (one gap sensor) on the train."""

    offset_m: float = Field(
        ...,
        ge=-500.0,
        le=500.0,
        description="Longitudinal offset of probe 1 behind the train "
        "reference point (positive = towards the rear) [m].",
    )
    side: Literal["left", "right"] = Field(..., description="Rail side.")


def _default_points() -> list[LevitationPoint]:
    """Default train: 3 cars, 5 levitation modules per car and side, one gap sensor per module.

    Cars are 15.5 m apart (car body about 15 m, as on medium-low-speed short-stator trains);
    modules sit at a 2.7 m pitch starting 1.0 m behind the car front. Points are numbered car
    by car, module by module, left then right: 30 points, the train reference point is the
    front of car 1.
    """
    points = []
    for car in range(3):
        for module in range(5):
            for side in ("left", "right"):
                offset = car * 15.5 + 1.0 + module * 2.7
                points.append(LevitationPoint(offset_m=round(offset, 3), side=side))
    return points


class FusionConfig(_Strict):
    """Parameters of the train-level fusion (:class:`~maglev_spd.shortstator.fusion.
    TrainFusion`): its output rate, the constant-acceleration model's noise, the joint
    events' noise model, the gates and the priors about stops and manoeuvres.

    They sit in ``vehicle.toml``, with the other algorithm parameters; ``line.toml`` keeps
    what is on the track (its layout and its rail features). Two of them are priors about
    how the line is operated, ``stand_release_s`` (the shortest dwell) and
    ``cruise_accel_mps2``; they trade the track's σ against its robustness and are set with
    the fusion, not with the track's drawings. The number of levitation points and whether
    the filter steps are kept for the smoother are not tunables: they come from
    ``[[levitation_points]]`` and from the command (``fuse --smooth``).

    Examples
    --------
    >>> FusionConfig().output_rate_hz
    200.0
    """

    output_rate_hz: float = Field(
        200.0, gt=0.0, le=10000.0, description="Rate of the fused output track [Hz]."
    )
    jerk_psd: float = Field(
        0.15,
        gt=0.0,
        le=1000.0,
        description="Spectral density q of the white jerk of the constant-acceleration "
        "model; chosen so that the track's std covers 95 % of its errors [m²/s⁵].",
    )
    sigma_position_m: float = Field(
        0.001, gt=0.0, le=10.0, description="Position noise of a joint event (map error) [m]."
    )
    sigma_time_s: float = Field(
        3e-5,
        ge=0.0,
        le=0.1,
        description="Event-time jitter; times |v| it adds to the position noise [s].",
    )
    sigma_speed_mps: float = Field(
        0.008,
        gt=0.0,
        le=10.0,
        description="Speed noise of a joint event, sqrt(σ_v² + (ρ_v·|v|)²): σ_v [m/s].",
    )
    sigma_speed_rel: float = Field(
        5e-4, ge=0.0, le=1.0, description="... and its part that grows with |v|, ρ_v [-]."
    )
    speed_lever_m: float = Field(
        0.089,
        ge=-10.0,
        le=10.0,
        description="Distance behind probe 1 that an event's line-fit speed refers to, for "
        "events without their own lever (the events table's probes give each its own: the "
        "centroid of the fitted probes) [m].",
    )
    event_delay_s: float = Field(
        2.2e-4,
        ge=0.0,
        le=0.1,
        description="How much the event times lag the crossings: the probe filter's group "
        "delay (2nd-order Butterworth at 1 kHz: 0.225 ms) [s].",
    )
    gate_chi2: float = Field(
        16.0,
        gt=0.0,
        le=10000.0,
        description="Normalised-innovation gate, 2 degrees of freedom (16: 99.97 %) [-].",
    )
    point_gate_after: int = Field(
        3,
        ge=1,
        le=1000,
        description="A point whose events the gate rejects this many times in a row is "
        "ignored for point_hold_s [events].",
    )
    point_hold_s: float = Field(
        2.0, ge=0.0, le=3600.0, description="How long such a point is ignored [s]."
    )
    restart_accel_std_mps2: float = Field(
        1.0,
        gt=0.0,
        le=10.0,
        description="Std of the acceleration when a stopped train starts again and at "
        "initialisation [m/s²].",
    )
    accel_max_mps2: float = Field(
        2.5,
        gt=0.0,
        le=20.0,
        description="Largest acceleration of a restart that is accepted as one [m/s²].",
    )
    manoeuvre_accel_std_mps2: float = Field(
        1.0,
        gt=0.0,
        le=10.0,
        description="An event outside the gate is tried again with the acceleration allowed "
        "to have stepped by this std since the last update (braking starts, acceleration "
        "ends) [m/s²].",
    )
    sigma_event_accel_mps2: float = Field(
        0.01,
        gt=0.0,
        le=10.0,
        description="Noise of an event's own acceleration fit with the probes exactly at "
        "their configured offsets [m/s²].",
    )
    sigma_event_accel_v2_per_m: float = Field(
        0.04,
        ge=0.0,
        le=10.0,
        description="Growth of that noise with the speed squared, k_a: σ = sqrt(σ_a² + "
        "(k_a·v²)²); probes a little off their configured offsets bend the crossing times "
        "like an acceleration; 0 turns it off (`fuse --accel-fit-noise-v2` overrides it) "
        "[1/m].",
    )
    stand_release_s: float = Field(
        0.0,
        ge=0.0,
        description="Dwell after a predicted stop after which the output allows a restart; "
        "0 from the stop on, inf never. Set it to the line's shortest possible dwell to keep "
        "σ small at stops [s].",
    )
    departure_accel_std_mps2: float = Field(
        1.0,
        ge=0.0,
        le=10.0,
        description="Std of the acceleration of a departure the events have not yet told "
        "of [m/s²].",
    )
    cruise_accel_mps2: float = Field(
        0.0,
        ge=0.0,
        le=10.0,
        description="An update whose acceleration is within ± this finds the train cruising; "
        "a later speed-up below that speed is extrapolated only up to it. A prior that "
        "trains speed up again to the speed they last cruised at (0.1 for a line whose "
        "trains do); 0 turns it off [m/s²].",
    )
    flagged_position_std_m: float = Field(
        0.3,
        ge=0.0,
        le=1000.0,
        description="Position noise added (in quadrature) to an event the per-point stages "
        "flagged (degraded or fault) where the prediction cannot check it [m].",
    )
    flagged_check_std_m: float = Field(
        1.0,
        ge=0.0,
        le=1000.0,
        description="... namely where the predicted position's std is above this; below it "
        "the gate checks such an event and it counts in full [m].",
    )
    unseen_manoeuvre_accel_std_mps2: float = Field(
        0.5,
        ge=0.0,
        le=10.0,
        description="The output's std allows an acceleration step of this std since the "
        "last update, which no event has told of yet; output only, the track does not "
        "change; 0 turns it off (`fuse --unseen-manoeuvre-accel` overrides it) [m/s²].",
    )


def fusion_default(key: str) -> Any:
    """The default of ``[fusion] key`` - the one value :class:`~maglev_spd.shortstator.
    fusion.TrainFusion`'s defaults read.

    Examples
    --------
    >>> fusion_default("jerk_psd")
    0.15
    """
    return FusionConfig.model_fields[key].default


class PositioningConfig(_Strict):
    """Parameters of the per-point positioners (:class:`~maglev_spd.shortstator.
    position_map.SnapPositioner`, :class:`~maglev_spd.shortstator.position_map.
    MapMatcher`) and of the train-level position check (:class:`~maglev_spd.shortstator.
    consistency.TrainConsistencyCheck`, keys ``train_check_*``).

    They sit in ``vehicle.toml`` with the other algorithm parameters. What belongs to the
    line comes from ``line.toml``: the panel lengths (``shortstator.panel_lengths_m``), the
    joint map and the rail features that look like joints
    (``shortstator.spurious_features_per_km``, the positioners' ``spurious_per_m``). What
    belongs to a run (the start position and speed, the point's offset on the train) comes
    from the run and ``[[levitation_points]]``. Paper B's ``panel`` positioner has no
    tunables. ``ambiguity_margin`` is one key for both positioners.

    Examples
    --------
    >>> PositioningConfig().gate_m
    0.15
    """

    accel_nominal_mps2: float = Field(
        1.0,
        ge=0.1,
        le=2.5,
        description="Restart acceleration assumed after a stop until the next event "
        "measures it (snap, map) [m/s²].",
    )
    skip_penalty: float = Field(
        6.0,
        ge=0.0,
        le=1000.0,
        description="Score of every joint a candidate skips (a missed joint), in squared "
        "standard deviations (6 = -2 ln 0.05: one joint in 20 missed) (snap, map) [-].",
    )
    slow_penalty: float = Field(
        7.0,
        ge=0.0,
        le=1000.0,
        description="Score of explaining a distance by an unseen slow-down or stop "
        "(snap, map) [-].",
    )
    max_panels: int = Field(
        2,
        ge=1,
        le=6,
        description="Largest number of panels one interval may span (2: one missed joint in "
        "a row) (snap) [panels].",
    )
    snap_tol_m: float = Field(
        0.6,
        ge=0.0,
        le=10.0,
        description="Smallest gate: an interval within this of a candidate is always "
        "snapped (snap) [m].",
    )
    remember_joints: int = Field(
        8,
        ge=1,
        le=1000,
        description="Crossed joints kept as exact candidates for a reversal (snap) [joints].",
    )
    length_penalty: float = Field(
        3.0,
        ge=0.0,
        le=1000.0,
        description="Score of a single panel of another length than the standard one (the "
        "first of shortstator.panel_lengths_m; 3: the standard length about 4.5x as common) "
        "(snap) [-].",
    )
    ambiguity_margin: float = Field(
        8.0,
        ge=0.0,
        le=1000.0,
        description="Another candidate joint that scores within this of the best makes the "
        "decision ambiguous (8: the alternative at least 1/55 as likely): the map matcher "
        "withholds the joint ids until the events tell, the snap positioner flags the "
        "positions; 0: never (snap, map) [-].",
    )
    gate_m: float = Field(
        0.15,
        ge=0.0,
        le=10.0,
        description="Smallest map gate: an event matches a map joint within gate_m + "
        "gate_fraction x distance since the last matched joint (at most 0.4 x the smallest "
        "map interval), or within 3σ of that distance when larger (map) [m].",
    )
    gate_fraction: float = Field(
        0.01, ge=0.0, le=1.0, description="... the gate's growth with that distance (map) [-]."
    )
    relock_after: int = Field(
        4,
        ge=1,
        le=1000,
        description="Consecutive unmatched events after which the matcher re-acquires "
        "(map) [events].",
    )
    buffer_events: int = Field(
        48,
        ge=2,
        le=10000,
        description="Events kept for acquiring an unknown start (map) [events].",
    )
    min_events: int = Field(
        8,
        ge=1,
        le=10000,
        description="Fewest events to lock on the map; at most buffer_events (map) [events].",
    )
    lock_margin: int = Field(
        3,
        ge=0,
        le=1000,
        description="How many more events the best alignment must explain than the "
        "runner-up to lock (map) [events].",
    )
    slip_joints: int = Field(
        4,
        ge=0,
        le=100,
        description="Once locked, alignments up to this many map joints either way are "
        "scored on the recent events to heal a slip (map) [joints].",
    )
    slip_margin: int = Field(
        2,
        ge=0,
        le=1000,
        description="An alignment explaining this many events more than the current one "
        "replaces it (map) [events].",
    )
    slip_events: int = Field(
        5,
        ge=1,
        le=10000,
        description="Fewest recent events a slip is scored on (since the last stop or crawl "
        "the odometer cannot bridge, at least this many) (map) [events].",
    )
    resolve_margin: int = Field(
        1,
        ge=0,
        le=1000,
        description="An open ambiguity is resolved by the alignment that explains this many "
        "events more than every other since it arose (map) [events].",
    )
    train_check_horizon_s: float = Field(
        1.0,
        gt=0.0,
        le=3600.0,
        description="Train check: an event is compared with another point's trusted event "
        "at most this far in time [s].",
    )
    train_check_tol_m: float = Field(
        0.3,
        gt=0.0,
        le=1000.0,
        description="Train check: allowed distance outside the range the two events' speeds "
        "allow; beyond it the event is flagged inconsistent and its joint id withheld [m].",
    )
    train_check_accel_max_mps2: float = Field(
        2.5,
        gt=0.0,
        le=20.0,
        description="Train check: largest |acceleration| of the train between the two "
        "events [m/s²].",
    )

    @model_validator(mode="after")
    def _check(self) -> PositioningConfig:
        if self.min_events > self.buffer_events:
            raise ValueError(
                f"min_events must be at most buffer_events, got {self.min_events} > "
                f"{self.buffer_events}"
            )
        return self


def positioning_default(key: str) -> Any:
    """The default of ``[positioning] key`` - the one value the positioners' and the train
    check's defaults read.

    Examples
    --------
    >>> positioning_default("ambiguity_margin")
    8.0
    """
    return PositioningConfig.model_fields[key].default


class VehicleConfig(_Strict):
    """Everything that belongs to the vehicle: sensors and algorithm parameters."""

    longstator: LongStatorSensorConfig = Field(default_factory=LongStatorSensorConfig)
    switching: SwitchingConfig = Field(default_factory=SwitchingConfig)
    gap_sensor: GapSensorConfig = Field(default_factory=GapSensorConfig)
    positioning: PositioningConfig = Field(default_factory=PositioningConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    levitation_points: list[LevitationPoint] = Field(
        default_factory=_default_points,
        min_length=1,
        description="The train's levitation points (at least one), point 1 first.",
    )


# --------------------------------------------------------------------------- line


class LongStatorLineConfig(_Strict):
    """Large joint gaps between long-stator sections (paper A Fig. 3)."""

    gap_length_mm: float = Field(
        129.0,
        ge=1.0,
        le=2000.0,
        description=(
            "Length of a large joint gap [mm]. Paper A says 'about 2τ' (172 mm), but the two "
            "sensors 3τ = 258 mm apart must be distorted one after another (paper A Fig. 12): "
            "sensor 1 must be clear of a gap before sensor 2 reaches it, i.e. gap + sensor "
            "footprint (≥ 3τ/4 + coil window ≈ 77–90 mm) + fringe + margin < 258 mm. At 172 mm "
            "even the minimal one-pair sensor overlaps by ~25 mm, so the default is 1.5τ = "
            "129 mm, which leaves ≥ 15 mm of travel between the two sensors' affected zones."
        ),
    )
    gap_spacing_m: float = Field(
        24.768, ge=1.0, le=10000.0, description="Distance between gaps (girder length 288τ) [m]."
    )
    first_gap_m: float = Field(
        12.0, ge=0.0, le=1e6, description="Position of the first gap's start [m]."
    )
    gap_positions_m: list[float] | None = Field(
        None, description="Explicit gap start positions [m]; overrides spacing when given."
    )

    def gap_starts_m(self, start_m: float, stop_m: float) -> list[float]:
        """Gap start positions within ``[start_m, stop_m]`` [m]."""
        if self.gap_positions_m is not None:
            return sorted(g for g in self.gap_positions_m if start_m <= g <= stop_m)
        out = []
        g = self.first_gap_m
        while g <= stop_m:
            if g >= start_m:
                out.append(g)
            g += self.gap_spacing_m
        if start_m < self.first_gap_m:
            g = self.first_gap_m - self.gap_spacing_m
            while g >= start_m:
                out.append(g)
                g -= self.gap_spacing_m
        return sorted(out)


class ShortStatorLineConfig(_Strict):
    """Rail panels of a short-stator line (paper B §1.2.3).

    Default panel lengths ``[12.0, 9.0, 6.0]`` m: a 12 m standard F-rail track panel with
    shorter 9 m and 6 m closure panels (placeholders; replace them with the line's own list).
    They are 3 m apart, far more than the distance integrated between two joints can be wrong
    by (speed error × panel length ≈ cm), so paper B's nearest-length correction is
    unambiguous.

    Examples
    --------
    >>> ShortStatorLineConfig().panel_lengths_m
    [12.0, 9.0, 6.0]
    """

    panel_lengths_m: list[float] = Field(
        default_factory=lambda: [12.0, 9.0, 6.0],
        min_length=1,
        description="Standard rail-panel lengths D_1..D_n [m].",
    )
    joint_map: str | None = Field(
        None, description="Path of the joint map (joints.csv/.parquet) of the line, if known."
    )
    spurious_features_per_km: float = Field(
        2.0,
        ge=0.0,
        lt=1000.0,
        description="Joint-like rail features (not joints) per km and rail side that the "
        "positioners weigh a match against: a match a feature explains about as well is "
        "flagged and its map id withheld. 2 per km: the service run's 1.7; set the line's "
        "own rate (the simulator's missed-spurious condition has 4) [1/km].",
    )

    @model_validator(mode="after")
    def _check_lengths(self) -> ShortStatorLineConfig:
        bad = [x for x in self.panel_lengths_m if not 0.5 <= x <= 1000.0]
        if bad:
            raise ValueError(f"panel_lengths_m must lie in [0.5, 1000] m, got {bad}")
        return self


def shortstator_line_default(key: str) -> Any:
    """The default of ``line.toml``'s ``[shortstator] key`` (the positioners'
    ``spurious_per_m`` default is ``spurious_features_per_km`` / 1000 of it).

    Examples
    --------
    >>> shortstator_line_default("spurious_features_per_km")
    2.0
    """
    return ShortStatorLineConfig.model_fields[key].default


class LineConfig(_Strict):
    """Everything that belongs to the line."""

    longstator: LongStatorLineConfig = Field(default_factory=LongStatorLineConfig)
    shortstator: ShortStatorLineConfig = Field(default_factory=ShortStatorLineConfig)


# --------------------------------------------------------------------------- I/O

M = TypeVar("M", bound=BaseModel)


def _field_hint(model: type[BaseModel], loc: tuple[Any, ...]) -> str:
    """Allowed keys or range of the field at ``loc`` (best effort, for messages)."""
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(current, "model_fields", None)
        if fields is None or part not in fields:
            names = ", ".join(sorted(fields)) if fields else "none"
            return f"allowed: {names}"
        info = fields[part]
        ann = info.annotation
        inner = getattr(ann, "__args__", None)
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            current = ann
        elif inner and isinstance(inner[0], type) and issubclass(inner[0], BaseModel):
            current = inner[0]
        else:
            bounds = []
            for meta in info.metadata:
                for key, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
                    val = getattr(meta, key, None)
                    if val is not None:
                        bounds.append(f"{sym} {val}")
            desc = info.description or ""
            rng = " and ".join(bounds)
            return f"allowed: {rng}; {desc}" if rng else f"expected: {desc}"
    return ""


def _validate(model: type[M], data: dict[str, Any], source: str) -> M:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        key = ".".join(str(p) for p in loc) or "<root>"
        value = err.get("input")
        if err["type"] == "extra_forbidden":
            hint = _field_hint(model, (*loc[:-1], "\x00"))
            msg = f"unknown key ({hint})"
        else:
            hint = _field_hint(model, loc)
            msg = f"{err['msg']} ({hint})" if hint else err["msg"]
        raise ConfigError(f"{source}: key {key} = {value!r}: {msg}") from None


def _parse(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    except ValueError as exc:  # e.g. a NUL character: TOML text cannot hold it
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None


def vehicle_from_toml_text(text: str, source: str = "<text>") -> VehicleConfig:
    """Parse and validate ``vehicle.toml`` text."""
    return _validate(VehicleConfig, _parse(text, source), source)


def line_from_toml_text(text: str, source: str = "<text>") -> LineConfig:
    """Parse and validate ``line.toml`` text."""
    return _validate(LineConfig, _parse(text, source), source)


def _read(path: str | Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not a TOML text file (byte {exc.start} is not UTF-8 text)"
        ) from None


def load_vehicle(path: str | Path | None) -> VehicleConfig:
    """Load ``vehicle.toml`` (defaults when ``path`` is None)."""
    return VehicleConfig() if path is None else vehicle_from_toml_text(_read(path), str(path))


def load_line(path: str | Path | None) -> LineConfig:
    """Load ``line.toml`` (defaults when ``path`` is None)."""
    return LineConfig() if path is None else line_from_toml_text(_read(path), str(path))


def to_toml_text(config: BaseModel) -> str:
    """Serialise a configuration to TOML (``None`` values are omitted)."""
    return tomli_w.dumps(config.model_dump(mode="json", exclude_none=True))


def recording_configs(
    rec: Recording, vehicle: Path | None, line: Path | None
) -> tuple[VehicleConfig, LineConfig]:
    """The configs a command uses: files given as options, else the recording's embedded
    TOML, else the defaults.

    Examples
    --------
    >>> from maglev_spd.recording import Recording
    >>> rec = Recording({"t": [0.0, 5e-4]}, vehicle_toml="[longstator]\\ncount_modulus = 4096")
    >>> recording_configs(rec, None, None)[0].longstator.count_modulus
    4096
    """
    src = rec.path or "<recording>"
    if vehicle is not None:
        v = load_vehicle(vehicle)
    elif rec.vehicle_toml:
        v = vehicle_from_toml_text(rec.vehicle_toml, f"{src} (embedded vehicle.toml)")
    else:
        v = VehicleConfig()
    if line is not None:
        ln = load_line(line)
    elif rec.line_toml:
        ln = line_from_toml_text(rec.line_toml, f"{src} (embedded line.toml)")
    else:
        ln = LineConfig()
    return v, ln
