"""Short-stator SPD from the four-probe levitation gap sensor (paper B).

Stages (one levitation point each): :class:`~maglev_spd.dsp.shortstator_filters.ProbeFilter`
(step 1–2), :class:`~maglev_spd.shortstator.faults.ProbeFaultMonitor` (step 3),
:class:`~maglev_spd.shortstator.joints.CrossingDetector` (step 4, crossing times),
:class:`~maglev_spd.shortstator.speed.PairSpeedEstimator` (step 4 pair choice, step 5 V = L/t),
:class:`~maglev_spd.shortstator.position.PanelPositioner` (§1.2.3–1.2.4);
:func:`~maglev_spd.shortstator.pipeline.analyze_gaps` runs them all over a recording's arrays.
"""
