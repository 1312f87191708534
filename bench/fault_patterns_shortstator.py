"""Every 1-, 2-, 3- and 4-probe pattern of dead probes on one levitation point, measured.

For each pattern (15 of 4 probes) and each sensor (``default``: probes 0/80/160/240 mm and
the default probe; ``close``: 0/38/104/147 mm with a randomised sensor, as the foreign
sample's), the probes die at 1 s into a constant run at 20, 60 and 100 km/h (joint map
known, start known). Per chain (``lsq``, paper B's ``pair``):

- *crossings after onset*: the joints point 1 truly crossed (probe 1 and probe 4 both
  passed) after the onset;
- *correct*: the share of them with an event whose speed is within max(0.5 km/h, 5 %) of
  the truth, and the share within 0.2 km/h (the issue's speed acceptance);
- *silently wrong*: events after the onset with a speed off by more than that and an
  ``ok`` status;
- *alarm rows*: fault rows of point 1 after the onset (events with a ``fault`` status);
  *first alarm* its time after the onset [s];
- *alarm standing*: whether the same pattern raises a fault row while the train stands
  (landed, no joint seen for 3 s after the onset).

Usage: ``python bench/fault_patterns_shortstator.py [--json F]``
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np

from maglev_spd.config import GapSensorConfig, LevitationPoint, LineConfig, VehicleConfig
from maglev_spd.evaluation.shortstator import match_events
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import (
    ProbeFault,
    SensorImperfections,
    ShortStatorScenario,
    simulate_shortstator,
)

ONSET_S = 1.0
PATTERNS = [c for k in (1, 2, 3, 4) for c in itertools.combinations(range(1, 5), k)]
POINTS = [LevitationPoint(offset_m=1.75, side="left"), LevitationPoint(offset_m=1.75, side="right")]
SENSORS: dict[str, tuple[VehicleConfig, SensorImperfections | None]] = {
    "default": (VehicleConfig(levitation_points=POINTS), None),
    "close": (
        VehicleConfig(
            gap_sensor=GapSensorConfig(probe_offsets_mm=[0.0, 38.0, 104.0, 147.0]),
            levitation_points=POINTS,
        ),
        SensorImperfections.random(np.random.default_rng(7), 4),
    ),
}


def _run(vehicle, sensor, pattern, speed, kmh, motion, seed):  # type: ignore[no-untyped-def]
    line = LineConfig()
    sc = ShortStatorScenario(
        motion=motion,
        speed_kmh=kmh,
        distance_m=120.0 if kmh > 30 else 50.0,
        duration_s=4.0 if motion == "landed" else None,
        faults=tuple(ProbeFault(1, p, "dead", ONSET_S) for p in pattern),
        seed=seed,
        sensor=sensor,
    )
    sim = simulate_shortstator(vehicle, line, sc)
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(
        c["t"],
        chans,
        vehicle,
        line,
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]),
        joint_map=sim.joints,
        speed=speed,
        position="map" if speed == "lsq" else "panel",
    )
    return sim, c, ev


def measure(sensor_name: str, pattern: tuple[int, ...], speed: str) -> dict[str, Any]:
    vehicle, sensor = SENSORS[sensor_name]
    crossings = correct = precise = silent = alarms = 0
    first_alarm = np.inf
    for kmh in (20.0, 60.0, 100.0):
        sim, c, ev = _run(vehicle, sensor, pattern, speed, kmh, "constant", int(kmh))
        t0 = float(c["t"][0])
        p1 = (np.asarray(ev["point"]) == 1) & (np.asarray(ev["t"]) >= t0 + ONSET_S)
        ev1 = {k: np.asarray(v)[p1] for k, v in ev.items()}
        # the joints point 1 crossed after the onset (probe 1 and probe 4 both passed)
        xt = np.asarray(c["truth_position_m"]) - vehicle.levitation_points[0].offset_m
        after = np.asarray(c["t"]) >= t0 + ONSET_S
        span = vehicle.gap_sensor.probe_offsets_mm[-1] / 1000.0
        lo, hi = xt[after].min() + span, xt[after].max()
        left = np.asarray(sim.joints["side"]) == 0
        jids = set(
            np.asarray(sim.joints["joint"])[
                left
                & (np.asarray(sim.joints["position_m"]) > lo)
                & (np.asarray(sim.joints["position_m"]) < hi)
            ].tolist()
        )
        crossings += len(jids)
        status = ev1["status"].astype(str)
        vt = np.interp(ev1["t"], c["t"], c["truth_speed_mps"])
        err = np.abs(ev1["speed_mps"] - vt) * 3.6
        tol = np.maximum(0.5, 0.05 * np.abs(vt) * 3.6)
        good = np.isfinite(err) & (err <= tol)
        if len(ev1["t"]):
            m = match_events(ev1, c, sim.joints, vehicle)
            correct += len({int(j) for j, g in zip(m["joint_true"], good, strict=True) if g} & jids)
            fine = np.isfinite(err) & (err <= 0.2)
            precise += len({int(j) for j, g in zip(m["joint_true"], fine, strict=True) if g} & jids)
        silent += int(np.sum(np.isfinite(err) & (err > tol) & np.char.startswith(status, "ok")))
        is_alarm = np.char.startswith(status, "fault")
        alarms += int(is_alarm.sum())
        if is_alarm.any():
            first_alarm = min(first_alarm, float(ev1["t"][is_alarm][0] - t0 - ONSET_S))
    _, c, ev = _run(vehicle, sensor, pattern, speed, 20.0, "landed", 5)
    st = np.asarray(ev["status"]).astype(str)
    standing = bool(
        np.any(
            (np.asarray(ev["point"]) == 1)
            & np.char.startswith(st, "fault")
            & (np.asarray(ev["t"]) >= float(c["t"][0]) + ONSET_S)
        )
    )
    return {
        "sensor": sensor_name,
        "pattern": "+".join(map(str, pattern)),
        "chain": speed,
        "crossings_after_onset": crossings,
        "correct_share": correct / crossings if crossings else float("nan"),
        "within_0_2kmh_share": precise / crossings if crossings else float("nan"),
        "silently_wrong": silent,
        "alarm_rows": alarms,
        "first_alarm_s": first_alarm if np.isfinite(first_alarm) else None,
        "alarm_standing": standing,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--sensors", default="default,close")
    args = ap.parse_args()
    rows = []
    print(
        "| sensor | dead probes | chain | crossings after onset | correct speed | within 0.2 km/h"
        " | silently wrong"
        " | fault rows | first fault row after onset [s] | fault row while standing |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in args.sensors.split(","):
        for pattern in PATTERNS:
            for speed in ("lsq", "pair"):
                r = measure(name, pattern, speed)
                rows.append(r)
                fa = "-" if r["first_alarm_s"] is None else f"{r['first_alarm_s']:.3f}"
                print(
                    f"| {name} | {r['pattern']} | {speed} | {r['crossings_after_onset']} |"
                    f" {100 * r['correct_share']:.0f} % | {100 * r['within_0_2kmh_share']:.0f} % |"
                    f" {r['silently_wrong']} |"
                    f" {r['alarm_rows']} | {fa} | {'yes' if r['alarm_standing'] else 'no'} |",
                    flush=True,
                )
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
