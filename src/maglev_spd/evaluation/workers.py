"""Worker processes of the scenario suites."""

from __future__ import annotations

import signal

__all__ = ["worker_ignores_interrupts"]


def worker_ignores_interrupts() -> None:
    """Worker-process initializer: Ctrl-C reaches the whole process group, and the parent
    alone handles it (drops the queued cases, prints one line ``aborted``); a worker
    ignores it instead of printing its own traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
