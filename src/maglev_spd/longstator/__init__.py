"""Long-stator (high-speed) redundant positioning: simulation, preprocessing, detectors,
switching."""
