"""The Python API in one page: docs/api.md shows this file and its output."""

import numpy as np

import maglev_spd as ms

# long-stator: simulate a pair (or read_recording("your.parquet")), switch, score
rec = ms.simulate_longstator(
    "stop-in-gap", seed=3, imperfections=ms.PairImperfections(pair_offset_mm=4.0)
)
vehicle = ms.VehicleConfig()  # or ms.load_vehicle("vehicle.toml")
switcher = ms.switcher_from_config(vehicle.longstator, vehicle.switching)  # voting
run = ms.run_switching(rec.columns, switcher, tooth_slot_period_mm=86.0, sample_period_s=5e-4)
print(sorted(run.output))  # t, phase_deg, count, ..., position_m, speed_mps
print(f"pair offset {switcher.pair_offset_estimate_deg:+.2f} deg")
print(ms.evaluate_switching_contract(run.output, rec.columns).count_slips)

# streaming: the same stage, fed 20 ms blocks, gives the same output
live = switcher.clone()
cols = [rec.columns[c] for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")]
blocks = [live.process(*[a[i : i + 40] for a in cols]) for i in range(0, len(cols[0]), 40)]
same = np.array_equal(
    np.concatenate([b["phase_unwrapped_deg"] for b in blocks]), run.output["phase_unwrapped_deg"]
)
print("chunked == whole:", same)

# short-stator: simulate a run, joint events per levitation point
scenario = ms.ShortStatorScenario(speed_kmh=40.0, distance_m=60.0, points=[1, 2])
sim = ms.simulate_shortstator(vehicle, ms.LineConfig(), scenario)
c = sim.recording.columns
channels = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
events = ms.analyze_gaps(c["t"], channels, vehicle, ms.LineConfig())
print(len(events["t"]), "joint events; first speeds [m/s]:", np.round(events["speed_mps"][:3], 2))
