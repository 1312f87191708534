"""Metrics, scenario suites and figures."""
