"""Reading and writing the joint table (``REC.joints.csv``/``.parquet``, design.md §2).

Columns: ``joint`` (index), ``position_m`` [m], ``width_mm`` [mm], ``step_mm`` [mm, gap
after minus before in the forward direction], ``side`` (``left``/``right``). This is I/O at
the edge: algorithm modules take the arrays, never the file.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> tab = {"joint": np.arange(2), "position_m": np.array([12.0, 24.0]),
...        "width_mm": np.array([20.0, 30.0]), "step_mm": np.zeros(2),
...        "side": np.array([0, 1], dtype=np.int8)}
>>> path = pathlib.Path(tempfile.mkdtemp()) / "joints.csv"
>>> write_joint_table(tab, path)
>>> read_joint_table(path)["side"].tolist()
[0, 1]
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from maglev_spd.errors import RecordingError
from maglev_spd.recording import read_parquet, write_table

__all__ = [
    "JOINT_COLUMNS",
    "check_joint_table",
    "find_joint_table",
    "joint_table_path",
    "read_joint_table",
    "write_joint_table",
]

JOINT_COLUMNS = ("joint", "position_m", "width_mm", "step_mm", "side")


def joint_table_path(recording_path: str | Path) -> Path:
    """``REC.joints.<ext>`` beside recording ``REC.<ext>`` (same format as the recording):
    where the simulator writes a recording's joint table, so that two recordings in one
    folder never share one.

    Examples
    --------
    >>> joint_table_path("runs/rec.parquet").as_posix()
    'runs/rec.joints.parquet'
    """
    p = Path(recording_path)
    return p.with_name(p.stem + ".joints" + (p.suffix.lower() or ".parquet"))


def find_joint_table(recording_path: str | Path) -> Path | None:
    """The joint table beside a recording: ``REC.joints.<ext>``, else the older shared name
    ``joints.<ext>`` in the same folder (read as a fallback), else ``None``."""
    own = joint_table_path(recording_path)
    if own.exists():
        return own
    p = Path(recording_path)
    shared = p.with_name("joints" + (p.suffix.lower() or ".parquet"))
    return shared if shared.exists() else None


def write_joint_table(joints: Mapping[str, np.ndarray], path: str | Path) -> None:
    """Write the joint table; ``side`` 0/1 is written as ``left``/``right``."""
    cols = {k: np.asarray(joints[k]) for k in JOINT_COLUMNS}
    cols["side"] = np.where(cols["side"].astype(int) == 0, "left", "right")
    write_table(cols, path)


def read_joint_table(path: str | Path) -> dict[str, np.ndarray]:
    """Read a joint table; ``side`` becomes 0 (left) / 1 (right)."""
    path = Path(path)
    if not path.exists():
        raise RecordingError("joint table does not exist", path=str(path))
    try:
        table = read_parquet(path) if path.suffix.lower() == ".parquet" else pacsv.read_csv(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise RecordingError(f"unreadable joint table ({exc})", path=str(path)) from None
    columns = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    return check_joint_table(columns, str(path))


def check_joint_table(columns: Mapping[str, Any], source: str) -> dict[str, np.ndarray]:
    """A joint table's columns checked and normalised as :func:`read_joint_table` does
    (``side`` 0 left / 1 right, sorted by ``position_m``); errors name ``source``.

    Examples
    --------
    >>> t = check_joint_table({"joint": [2, 1], "side": ["left", "left"],
    ...     "position_m": [20.0, 8.0], "width_mm": [20.0, 20.0], "step_mm": [0.0, 0.0]}, "t")
    >>> t["joint"].tolist(), t["side"].tolist()
    ([1, 2], [0, 0])
    """
    path = Path(source)
    missing = [c for c in JOINT_COLUMNS if c not in columns]
    if missing:
        raise RecordingError(f"missing column(s) {', '.join(missing)}", path=str(path))
    out = {c: np.asarray(columns[c]) for c in JOINT_COLUMNS}
    side = out["side"]
    if side.dtype.kind in "OUS":
        names = np.char.lower(side.astype(str))
        bad = ~np.isin(names, ["left", "right"])
        if bad.any():
            raise RecordingError(
                f"side {side[bad][0]!r} is not left/right",
                path=str(path),
                column="side",
                row=int(np.flatnonzero(bad)[0]),
            )
        out["side"] = (names == "right").astype(np.int8)
    else:
        out["side"] = side.astype(np.int8)
    for c in ("position_m", "width_mm", "step_mm"):
        out[c] = out[c].astype(np.float64)
        bad = ~np.isfinite(out[c])
        if bad.any():
            raise RecordingError(
                "not finite", path=str(path), column=c, row=int(np.flatnonzero(bad)[0])
            )
    out["joint"] = out["joint"].astype(np.int64)
    order = np.argsort(out["position_m"], kind="stable")
    res = {k: v[order] for k, v in out.items()}
    for side_code in (0, 1):
        pos = res["position_m"][res["side"] == side_code]
        dup = np.flatnonzero(np.diff(pos) <= 0)
        if len(dup):
            row = int(order[np.flatnonzero(res["side"] == side_code)[dup[0] + 1]])
            raise RecordingError(
                f"two joints on one side at position_m = {float(pos[dup[0]])!r}",
                path=str(path),
                column="position_m",
                row=row,
            )
    return res
