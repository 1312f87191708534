import json
import os
from collections import Counter

import pytest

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


# ---- the fuzz suite's table of cases by class, in the terminal summary (under xdist the
# workers send their tallies to the controller through ``workeroutput``)
_WORKER_TALLIES: list[dict[str, dict[str, int]]] = []


def pytest_sessionfinish(session: pytest.Session) -> None:
    from fuzz_tally import TALLY

    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:
        workeroutput["fuzz_tally"] = json.dumps({k: dict(v) for k, v in TALLY.items()})


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: object, error: object) -> None:
    sent = getattr(node, "workeroutput", {}).get("fuzz_tally")
    if sent:
        _WORKER_TALLIES.append(json.loads(sent))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    from fuzz_tally import TALLY, merge, table

    tally = {k: Counter(v) for k, v in TALLY.items()}
    for sent in _WORKER_TALLIES:
        merge(tally, sent)
    if tally:
        terminalreporter.write_sep("-", "CLI fuzz cases by class")
        for line in table(tally):
            terminalreporter.write_line(line)
