"""maglev-spd: speed and position detection for maglev trains from onboard sensor signals.

The public Python API, one name per job (each is documented where it is defined, with an
example; ``docs/api.md`` shows them used together):

=====================================  ==================================================
one call, pandas in and out            :func:`switch` (long-stator), :func:`gaps`,
                                       :func:`fuse` (short-stator), :class:`Switched`
configuration                          :class:`VehicleConfig`, :class:`LineConfig`,
                                       :func:`load_vehicle`, :func:`load_line`
recordings (Parquet, CSV)              :class:`Recording`, :func:`read_recording`,
                                       :func:`write_recording`, :func:`read_table`,
                                       :func:`write_table`
long-stator switching                  :func:`switcher_from_config`, :class:`VotingSwitcher`,
                                       :class:`PaperSwitcher`, :func:`run_switching`,
                                       :class:`PairOffsetEstimator`, :class:`PhaseConverter`,
                                       :func:`calibrate_longstator`
short-stator joints, speed, position   :func:`analyze_gaps`, :class:`GapPointPipeline`,
                                       :class:`TrainFusion`
simulators (recording plus truth)      :func:`simulate_longstator`,
                                       :class:`PairImperfections`,
                                       :func:`simulate_shortstator`,
                                       :class:`ShortStatorScenario`
scoring against truth                  :func:`evaluate_switching`,
                                       :func:`evaluate_switching_contract`,
                                       :func:`evaluate_joint_events_contract`
errors                                 :class:`SpdError` and its subclasses
=====================================  ==================================================

Names are imported on first use, so ``import maglev_spd`` stays cheap (no numba, no
pyarrow until a name that needs them is touched).

Examples
--------
>>> import maglev_spd as ms
>>> rec = ms.simulate_longstator("constant", seed=1, duration_s=0.5)
>>> samples, events = ms.switch(rec)           # pandas DataFrames
>>> list(samples.columns[:3])
['t', 'phase_deg', 'count']
>>> ms.VehicleConfig().longstator.tooth_slot_period_mm
86.0
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "VehicleConfig": "maglev_spd.config",
    "LineConfig": "maglev_spd.config",
    "load_vehicle": "maglev_spd.config",
    "load_line": "maglev_spd.config",
    "Recording": "maglev_spd.recording",
    "read_recording": "maglev_spd.recording",
    "write_recording": "maglev_spd.recording",
    "read_table": "maglev_spd.recording",
    "write_table": "maglev_spd.recording",
    "switcher_from_config": "maglev_spd.longstator.switching",
    "PaperSwitcher": "maglev_spd.longstator.switching",
    "VotingSwitcher": "maglev_spd.longstator.voting",
    "run_switching": "maglev_spd.longstator.run",
    "PairOffsetEstimator": "maglev_spd.longstator.pair_offset",
    "PhaseConverter": "maglev_spd.longstator.preprocess",
    "calibrate_longstator": "maglev_spd.longstator.calibration",
    "simulate_longstator": "maglev_spd.simulation.longstator",
    "PairImperfections": "maglev_spd.simulation.longstator",
    "analyze_gaps": "maglev_spd.shortstator.pipeline",
    "GapPointPipeline": "maglev_spd.shortstator.pipeline",
    "TrainFusion": "maglev_spd.shortstator.fusion",
    "simulate_shortstator": "maglev_spd.simulation.shortstator",
    "ShortStatorScenario": "maglev_spd.simulation.shortstator",
    "evaluate_switching": "maglev_spd.evaluation.longstator",
    "evaluate_switching_contract": "maglev_spd.evaluation.longstator_contract",
    "evaluate_joint_events_contract": "maglev_spd.evaluation.contract_shortstator",
    "switch": "maglev_spd.api",
    "gaps": "maglev_spd.api",
    "fuse": "maglev_spd.api",
    "Switched": "maglev_spd.api",
    "SpdError": "maglev_spd.errors",
    "InputError": "maglev_spd.errors",
    "ConfigError": "maglev_spd.errors",
    "RecordingError": "maglev_spd.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import a public name from its module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'maglev_spd' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
