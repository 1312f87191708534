import os

os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import HealthCheck, settings

settings.register_profile(
    "default", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
# `make fuzz`: the same tests with ten times the examples (tests/test_cli_fuzz.py scales its
# per-test counts by the profile's max_examples)
settings.register_profile(
    "fuzz", max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("default")
