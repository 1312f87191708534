"""Metrics, scenario suites and figures that score algorithms against simulator truth."""
