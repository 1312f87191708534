"""The ``maglev-spd`` command line: thin layers that parse the options, call the library,
write the files and print a summary.

- :mod:`~maglev_spd.cli.root`: the root app, the options and messages the subcommands
  share, :func:`main` (exit codes, signals, staged outputs), ``info`` and ``defaults``;
- :mod:`~maglev_spd.cli.longstator`: ``simulate longstator``, ``switch``, ``evaluate``,
  ``report``;
- :mod:`~maglev_spd.cli.shortstator`: ``simulate shortstator``, ``gaps``, ``fuse``,
  ``evaluate-gaps``, ``report-gaps``;
- :mod:`~maglev_spd.cli.calibrate`, :mod:`~maglev_spd.cli.demo`,
  :mod:`~maglev_spd.cli.live` (``replay``, ``live``), :mod:`~maglev_spd.cli.fleet`
  (``batch``, ``track``).

Importing this package registers every subcommand on the root app. The subcommand modules
import :mod:`~maglev_spd.cli.root`, the library and, inside a command, another subcommand
module's presentation helpers; never this package (``tests/test_layout.py``: no cycle), and
nothing outside ``cli/`` imports them. The console entry point and
``python -m maglev_spd.cli`` run :func:`main`.
"""

from maglev_spd.cli import calibrate, demo, fleet, live, longstator, shortstator
from maglev_spd.cli.root import app, main

__all__ = ["app", "calibrate", "demo", "fleet", "live", "longstator", "main", "shortstator"]
