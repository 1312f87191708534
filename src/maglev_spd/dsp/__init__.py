"""Generic signal-processing building blocks (filters, detectors, transforms)."""
