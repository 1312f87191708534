"""The ``maglev-spd`` root command: the typer app, the options and messages the
subcommands share, and :func:`main` (exit codes, signals, staged outputs).

Each subcommand is a thin layer: it reads files, builds the stages from validated
configuration, runs them with a progress bar, writes files and prints a rich summary.
User mistakes end with one line on stderr and exit code 2, never a traceback; Ctrl-C and
SIGTERM with exit code 130 and 143 and the line ``aborted``. A command's outputs are staged
and appear together only when it succeeds (:mod:`maglev_spd.outputs`).

Start-up: this module and the subcommand modules (importing :mod:`maglev_spd.cli` registers
them) import at their top only what typer needs to build the commands (typer, rich's
console, the errors and the output set).
numpy, pyarrow, the configs, rich tables and every algorithm, evaluation, figure and live
module are imported inside the commands that use them, so ``--help`` or a short command does
not pay for the others; ``tests/test_startup.py`` checks it.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.console import Console
from rich.text import Text

from maglev_spd.errors import ConfigError, SpdError
from maglev_spd.outputs import output_set
from maglev_spd.pandas_guard import pandas_hidden_for

if TYPE_CHECKING:
    from maglev_spd.recording import Recording

app = typer.Typer(
    name="maglev-spd",
    help="Speed and position detection for maglev trains from raw onboard sensor signals.\n\n"
    "Units: time in seconds, phase in electrical degrees (0-60 per 86 mm tooth-slot period), "
    "positions in metres, joint widths and gaps in millimetres, speeds in m/s (km/h in "
    "summaries).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
simulate_app = typer.Typer(
    help="Simulate a recording with truth (seeded).", no_args_is_help=True, rich_markup_mode=None
)
app.add_typer(simulate_app, name="simulate")

console = Console()
err_console = Console(stderr=True)


def _print_version(value: bool) -> None:
    if value:
        from maglev_spd import __version__

        typer.echo(f"maglev-spd {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Speed and position detection for maglev trains from raw onboard sensor signals."""


def warn_time_holes(rec: Recording) -> None:
    """A WARNING line on stderr when the recording's ``t`` has holes
    (:func:`~maglev_spd.recording.describe_time_holes`): never dead-reckon across one
    silently."""
    from maglev_spd.recording import describe_time_holes

    text = describe_time_holes(rec)
    if text is not None:
        err_console.print(f"[bold yellow]WARNING[/]: {text}", highlight=False, soft_wrap=True)


def number_check(
    option: str,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    unit: str = "",
) -> Callable[[Any], Any]:
    """A typer option callback refusing, at parse time, a value that is not finite or is
    out of range: :class:`~maglev_spd.errors.ConfigError` naming the option, the value and
    the allowed range (one line, exit code 2). ``None`` (option not given) passes.

    Examples
    --------
    >>> check = number_check("--block-s", ge=0, unit="s")
    >>> check(20.0)
    20.0
    >>> try:
    ...     check(float("nan"))
    ... except ConfigError as exc:
    ...     print(exc)
    --block-s nan: allowed a finite number >= 0 s
    """
    bounds = []
    if ge is not None:
        bounds.append(f">= {ge:g}")
    if gt is not None:
        bounds.append(f"> {gt:g}")
    if le is not None:
        bounds.append(f"<= {le:g}")
    if lt is not None:
        bounds.append(f"< {lt:g}")
    allowed = "a finite number" + (" " + " and ".join(bounds) if bounds else "")
    allowed += f" {unit}" if unit else ""

    def callback(value: Any) -> Any:
        if value is None:
            return value
        v = float(value)
        ok = (
            math.isfinite(v)
            and (ge is None or v >= ge)
            and (gt is None or v > gt)
            and (le is None or v <= le)
            and (lt is None or v < lt)
        )
        if not ok:
            raise ConfigError(f"{option} {value!r}: allowed {allowed}")
        return value

    return callback


def deprecated_option(old: str, new: str, old_value: Any, new_value: Any) -> Any:
    """The value of option ``new``, or of its hidden deprecated spelling ``old`` when that
    was given (with a WARNING line on stderr naming the new spelling). Old spellings are
    kept for one release.

    Examples
    --------
    >>> deprecated_option("--speed", "--rate", None, 2.0)
    2.0
    """
    if old_value is None:
        return new_value
    err_console.print(
        f"[bold yellow]WARNING[/]: {old} is deprecated and goes in the next release; use {new}",
        highlight=False,
        soft_wrap=True,
    )
    return old_value


@app.command()
def info(
    path: Annotated[Path, typer.Argument(help="Recording (.parquet or .csv).")],
) -> None:
    """Summarise a recording: duration [s], sample rate [Hz], channels, time gaps, truth.

    A joint table (``joint, position_m, width_mm, step_mm, side``) or an events table
    (``index, kind, ...``) is summarised as such.

    Example: maglev-spd info rec.parquet
    """
    import numpy as np
    from rich.table import Table

    from maglev_spd.recording import read_recording, read_table, summarize

    names = _column_names(path)
    if "t" not in names and {"joint", "position_m", "side"} <= names:
        _info_joint_table(path)
        return
    if {"index", "kind"} <= names:
        cols, _ = read_table(path, allow_text=True, allow_nan=True)
        table = Table(title=f"{path}: events", show_header=False)
        kinds, counts = np.unique(np.asarray(cols["kind"]).astype(str), return_counts=True)
        table.add_row("events", str(len(cols["index"])))
        for k, c in zip(kinds, counts, strict=True):
            table.add_row(k, str(int(c)))
        console.print(table)
        return
    rec = read_recording(path)
    s = summarize(rec)
    table = Table(title=f"{path}", show_header=False)
    for key in (
        "kind",
        "rows",
        "duration_s",
        "sample_rate_hz",
        "time_gaps",
        "largest_time_gap_s",
        "embedded_config",
    ):
        val = s[key]
        table.add_row(key, f"{val:.6g}" if isinstance(val, float) else str(val))
    table.add_row("channels", ", ".join(s["channels"]) or "none")  # type: ignore[arg-type]
    table.add_row("truth", ", ".join(s["truth"]) or "none")  # type: ignore[arg-type]
    console.print(table)


def _column_names(path: Path) -> set[str]:
    """The column names of a Parquet or CSV table without reading its rows (empty for
    another format or an unreadable file: the readers then say what is wrong)."""
    try:
        if path.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            return set(pq.read_schema(path).names)
        if path.suffix.lower() == ".csv":
            with open(path, encoding="utf-8", errors="replace") as f:
                return {c.strip() for c in f.readline().split(",")}
    except Exception:  # an unreadable or non-Parquet file: the readers report it
        return set()
    return set()


def _info_joint_table(path: Path) -> None:
    """Summarise a joint table: joints per side, their span [m], widths and steps [mm]."""
    import numpy as np
    from rich.table import Table

    from maglev_spd.shortstator.joint_table import read_joint_table

    j = read_joint_table(path)
    table = Table(title=f"{path}: joint table", show_header=False)
    pos = np.asarray(j["position_m"], float)
    table.add_row("joints", f"{len(pos)} ({int((j['side'] == 0).sum())} left, "
                  f"{int((j['side'] == 1).sum())} right)")  # fmt: skip
    if len(pos):
        table.add_row("position_m", f"{pos.min():.6g} .. {pos.max():.6g}")
        for key in ("width_mm", "step_mm"):
            v = np.asarray(j[key], float)
            table.add_row(key, f"{np.nanmin(v):.3g} .. {np.nanmax(v):.3g}")
    console.print(table)


@app.command()
def defaults(
    which: Annotated[str, typer.Argument(help="vehicle or line")] = "vehicle",
    comments: Annotated[
        bool,
        typer.Option(
            "--comments",
            help="Precede every key with its meaning, unit, allowed range and default.",
        ),
    ] = False,
) -> None:
    """Print the default vehicle.toml or line.toml (every key, with its default value).

    Example: maglev-spd defaults vehicle --comments > vehicle.toml
    """
    from maglev_spd.config import LineConfig, VehicleConfig, to_toml_text
    from maglev_spd.errors import ConfigError

    if which not in ("vehicle", "line"):
        raise ConfigError(f"defaults {which!r}: choose vehicle or line")
    model = VehicleConfig() if which == "vehicle" else LineConfig()
    if comments:
        from maglev_spd.config_comments import commented_toml_text

        typer.echo(commented_toml_text(model), nl=False)
        return
    typer.echo(to_toml_text(model), nl=False)


#: Signals received during the current command (SIGINT, SIGTERM), in order.
_SIGNALS: list[int] = []
INTERNAL_ERROR_HINT = (
    "internal error in maglev-spd (a bug, not a problem with your input): please report it "
    "with the command line and the traceback above"
)


def _on_signal(signum: int, frame: object) -> None:
    # Ctrl-C and SIGTERM both unwind as KeyboardInterrupt: every ``finally`` and the output
    # set's rollback run, and code that stops on Ctrl-C (``live``) stops on SIGTERM too.
    _SIGNALS.append(signum)
    raise KeyboardInterrupt


def acknowledge_interrupt() -> None:
    """Tell :func:`main` that the command handled the interrupt as a normal stop (``live``
    ends on Ctrl-C and writes its results): it then commits the outputs and exits 0."""
    _SIGNALS.clear()


@contextlib.contextmanager
def _signal_handlers() -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _abort_code() -> int:
    return 128 + (_SIGNALS[0] if _SIGNALS else int(signal.SIGINT))


def _quiet_stdout() -> None:
    """Flush stdout; if that fails (``> /dev/full``, a closed pipe), point it at /dev/null so
    the interpreter's own flush at exit prints nothing either."""
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        with contextlib.suppress(OSError, ValueError, AttributeError):
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())


def _error_line(message: str) -> None:
    with contextlib.suppress(OSError, ValueError):
        # the message is text, not markup: a config section such as "[switching]" or an
        # extra such as "maglev-spd[cluster]" must come out as written
        err_console.print(
            Text.assemble(("error:", "bold red"), " ", message), highlight=False, soft_wrap=True
        )


def _os_error_text(exc: OSError) -> str:
    name = exc.filename or ("standard output" if exc.errno in (errno.ENOSPC, errno.EPIPE) else "")
    reason = exc.strerror or str(exc) or type(exc).__name__
    return f"{name}: {reason}" if name else reason


def main(argv: list[str] | None = None) -> None:
    """Entry point: run one command with its outputs staged (:func:`~maglev_spd.outputs.
    output_set`), committed only when it succeeds.

    Exit codes: 0 success; 2 a user mistake (one line on stderr naming the file, row, column
    or option and the reason); 130 (Ctrl-C) or 143 (SIGTERM) an interrupt ("aborted", no
    output replaced, temporary files removed); 1 an internal error (traceback and a request
    to report it).
    """
    _SIGNALS.clear()
    code, aborted = 0, False
    try:
        with _signal_handlers(), output_set(), pandas_hidden_for(argv):
            rv = app(args=argv, standalone_mode=False)
            # typer turns a KeyboardInterrupt into a returned 130 and any typer.Exit into
            # its code: neither may commit the outputs.
            if _SIGNALS or rv == 130:
                raise KeyboardInterrupt
            if isinstance(rv, int) and rv != 0:
                code = rv
                raise typer.Exit(rv)
    except typer.Exit as exc:
        code = exc.exit_code
    except (KeyboardInterrupt, typer.Abort):
        code, aborted = _abort_code(), True
    except BaseException as exc:
        aborted = bool(_SIGNALS)
        code = _classify(exc)
    if aborted:
        with contextlib.suppress(OSError, ValueError):
            err_console.print("aborted")
    _quiet_stdout()
    if code:
        sys.exit(code)


def _classify(exc: BaseException) -> int:
    """Report an exception that ended a command; return the exit code."""
    if _SIGNALS:  # an interrupt that surfaced as another error (e.g. inside a numba kernel)
        return _abort_code()
    if isinstance(exc, SystemExit):
        return int(exc.code) if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    if isinstance(exc, SpdError):
        _error_line(str(exc))
        return 2
    if isinstance(exc, OSError):
        _error_line(_os_error_text(exc))
        return 2
    if isinstance(exc, MemoryError):
        _error_line("out of memory: the input or the options ask for more than this machine has")
        return 2
    show = getattr(exc, "show", None)
    if callable(show) and hasattr(exc, "exit_code"):
        # typer's (vendored click) usage errors: the help text when no arguments were
        # given, else one line naming the option and the command's --help.
        if type(exc).__name__ == "NoArgsIsHelpError":
            show()
            return 2
        ctx = getattr(exc, "ctx", None)
        where = f" (see {ctx.command_path} --help)" if ctx is not None else ""
        fmt = getattr(exc, "format_message", None)
        text = fmt() if callable(fmt) else str(exc)
        _error_line(" ".join(str(text).split()) + where)
        return 2
    import traceback

    traceback.print_exception(exc)
    _error_line(INTERNAL_ERROR_HINT)
    return 1
