"""Safe writing of output files: never destroy or half-write a user's file.

Every writer of the package (tables, recordings, joint tables, CAN logs, JSON, figures)
writes through :func:`atomic_path`: the data goes to a temporary file in the target's own
folder (``.NAME.XXXX.partial.SUFFIX``), is flushed to disk with ``fsync`` and then takes the
target's name with :func:`os.replace`, so a reader sees the old file or the whole new one,
never a cut-off one.

Inside :func:`output_set` (the command line opens one around every command) the renames
wait until the block ends without an error: all outputs of one command (result and
events, recording and joint table, ...) become visible together, or, on an error, an
interrupt or a full disk, none do and the temporary files are removed. An output that
resolves to an input of the command, or to another of its outputs, is refused by
:func:`check_outputs` before anything runs.

Examples
--------
>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> with output_set():
...     with atomic_path(folder / "a.txt") as tmp:
...         _ = tmp.write_text("new")
...     (folder / "a.txt").exists()  # staged: not visible until the set commits
False
>>> (folder / "a.txt").read_text()
'new'
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import secrets
import signal
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from maglev_spd.errors import OutputError

__all__ = [
    "OutputSet",
    "atomic_path",
    "check_outputs",
    "output_set",
    "save_figure",
    "write_text",
]

_CURRENT: contextvars.ContextVar[OutputSet | None] = contextvars.ContextVar(
    "maglev_spd_output_set", default=None
)
PARTIAL_MARK = ".partial"


def _real(path: str | Path) -> str:
    return os.path.realpath(os.fspath(path))


def _same(a: str | Path, b: str | Path) -> bool:
    if _real(a) == _real(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def os_error_message(exc: OSError, path: str | Path | None = None) -> str:
    """One line for an :class:`OSError` of a file operation: the file and the reason."""
    name = path if path is not None else (exc.filename or "")
    reason = exc.strerror or type(exc).__name__
    hint = {
        errno.ENOSPC: " (disk full: nothing was replaced)",
        errno.EDQUOT: " (disk quota exceeded: nothing was replaced)",
        errno.EROFS: " (read-only file system)",
        errno.EACCES: " (no permission to write there)",
    }.get(exc.errno or 0, "")
    return f"{name}: cannot write: {reason}{hint}" if name else f"cannot write: {reason}{hint}"


@dataclass
class OutputSet:
    """The outputs of one command, staged as temporary files until :meth:`commit`.

    Use :func:`output_set` rather than this class directly.
    """

    staged: list[tuple[Path, Path]] = field(default_factory=list)
    inputs: list[Path] = field(default_factory=list)
    created_dirs: list[Path] = field(default_factory=list)

    def add_inputs(self, paths: Iterable[str | Path | None]) -> None:
        """Register files the command reads: no output may replace them."""
        self.inputs.extend(Path(p) for p in paths if p is not None)

    def check_target(self, target: Path) -> None:
        """Refuse a target that is one of the registered inputs or already staged."""
        for inp in self.inputs:
            if inp.exists() and _same(target, inp):
                raise OutputError(
                    "is also an input of this command; refusing to overwrite it",
                    path=str(target),
                )
        for done, _ in self.staged:
            if _real(done) == _real(target):
                raise OutputError(
                    "is written twice by this command (two outputs resolve to it)",
                    path=str(target),
                )

    def stage(self, target: Path, tmp: Path) -> None:
        """Remember ``tmp`` to be renamed to ``target`` at :meth:`commit`."""
        self.staged.append((target, tmp))

    def commit(self) -> None:
        """Rename every staged file to its target (signals held back meanwhile)."""
        with _signals_held():
            folders = set()
            for target, tmp in self.staged:
                try:
                    os.replace(tmp, target)
                except OSError as exc:
                    raise OutputError(os_error_message(exc, target)) from None
                folders.add(target.parent)
            self.staged.clear()
            for folder in folders:
                _fsync_dir(folder)

    def rollback(self) -> None:
        """Remove every staged temporary file and the folders created for them (if empty)."""
        for _, tmp in self.staged:
            with contextlib.suppress(OSError):
                tmp.unlink()
        self.staged.clear()
        for folder in reversed(self.created_dirs):
            with contextlib.suppress(OSError):
                folder.rmdir()
        self.created_dirs.clear()


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back (main thread, POSIX) so no rename set is cut in half."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    can = hasattr(signal, "pthread_sigmask")
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs) if can else None
    except (OSError, ValueError):  # pragma: no cover - not on the main thread
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. a platform without directory handles
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def output_set(inputs: Iterable[str | Path | None] = ()) -> Iterator[OutputSet]:
    """Stage every :func:`atomic_path` write inside the block; commit them all at its end.

    On any exception (an error, ``KeyboardInterrupt``, ``SystemExit``) the temporary files
    are removed and the old outputs stay as they were. Nested blocks join the outer one.

    Parameters
    ----------
    inputs
        Files the block reads; a write that resolves to one of them is refused.
    """
    outer = _CURRENT.get()
    if outer is not None:
        outer.add_inputs(inputs)
        yield outer
        return
    oset = OutputSet()
    oset.add_inputs(inputs)
    token = _CURRENT.set(oset)
    try:
        yield oset
    except BaseException:
        oset.rollback()
        raise
    else:
        try:
            oset.commit()
        except BaseException:
            oset.rollback()
            raise
    finally:
        _CURRENT.reset(token)


def _make_parent(path: Path, oset: OutputSet | None) -> None:
    parent = path.parent
    if parent.is_dir():
        return
    missing = []
    p = parent
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    if p.exists() and not p.is_dir():
        raise OutputError(f"cannot create the folder: {p} is not a directory", path=str(path))
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(os_error_message(exc, parent)) from None
    if oset is not None:
        oset.created_dirs.extend(reversed(missing))


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; it becomes ``path`` when done.

    The temporary name keeps ``path``'s suffix (writers that choose the format by suffix
    still work); a symlink is followed (the file it points to is replaced, the link stays).
    When the block ends without an error the file is ``fsync``-ed and renamed to ``path``
    (inside :func:`output_set`: when the set commits); on an error it is removed. An
    :class:`OSError` (disk full, no permission, ...) becomes an
    :class:`~maglev_spd.errors.OutputError` naming the file.
    """
    target = Path(path)
    if target.is_symlink():  # write where the link points: the link itself stays
        target = Path(_real(target))
    oset = _CURRENT.get()
    if target.is_dir():
        raise OutputError("is a directory (expected a file name)", path=str(target))
    if oset is not None:
        oset.check_target(target)
    _make_parent(target, oset)
    tmp = target.with_name(f".{target.stem}.{secrets.token_hex(4)}{PARTIAL_MARK}{target.suffix}")
    try:
        yield tmp
        _fsync_file(tmp)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OutputError) or not isinstance(exc, OSError):
            raise
        raise OutputError(os_error_message(exc, target)) from None
    if oset is not None:
        oset.stage(target, tmp)
        return
    try:
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OutputError(os_error_message(exc, target)) from None
    _fsync_dir(target.parent)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_text(path: str | Path, text: str) -> None:
    """Write a text file (JSON, Markdown, HTML) through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def check_outputs(
    outputs: Iterable[str | Path | None],
    inputs: Iterable[str | Path | None] = (),
    *,
    out_dirs: Iterable[str | Path | None] = (),
) -> None:
    """Refuse, before anything runs, outputs that would destroy an input or each other.

    Checks that each output file is not a directory, that its nearest existing folder is
    a writable directory, that no output resolves (symlinks followed, ``samefile``) to an
    input or to another output, and that each output folder in ``out_dirs`` is not a file.
    The inputs are registered with the active :func:`output_set` (every later write is
    checked against them too).

    Raises
    ------
    OutputError
        Naming the output and the reason.
    """
    outs = [Path(p) for p in outputs if p is not None]
    ins = [Path(p) for p in inputs if p is not None]
    oset = _CURRENT.get()
    if oset is not None:
        oset.add_inputs(ins)
    for i, out in enumerate(outs):
        if out.is_dir():
            raise OutputError("is a directory (expected a file name)", path=str(out))
        _check_folder(out.parent, out)
        for inp in ins:
            if _same(out, inp):
                raise OutputError(
                    f"is also an input of this command ({inp}); refusing to overwrite it",
                    path=str(out),
                )
        for other in outs[:i]:
            if _same(out, other):
                raise OutputError(
                    f"two outputs of this command resolve to the same file ({other})",
                    path=str(out),
                )
    for d in out_dirs:
        if d is None:
            continue
        d = Path(d)
        if d.exists() and not d.is_dir():
            raise OutputError("is a file (expected a folder for the outputs)", path=str(d))
        _check_folder(d, d)


def _check_folder(folder: Path, out: Path) -> None:
    p = folder
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise OutputError(f"cannot write here: {p} is not a directory", path=str(out))
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write here: folder {p} is not writable", path=str(out))


def save_figure(fig: Any, path: str | Path, **kwargs: Any) -> None:
    """``fig.savefig(path, **kwargs)`` through :func:`atomic_path` (format from the suffix)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **kwargs)
