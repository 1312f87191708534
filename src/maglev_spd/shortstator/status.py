"""The words of a joint event's ``status``: the positioners' caveats, and how they are
folded into the status the speed stage gave.

Examples
--------
>>> position_flagged(merge_position_status(np.array(["ok", "ok"]),
...     np.array(["ok", "degraded: joint id withheld"]))).tolist()
[False, True]
"""

from __future__ import annotations

import numpy as np

__all__ = ["POSITION_FLAG_WORDS", "merge_position_status", "position_flagged"]

#: words of the positioners' reasons in an event's ``status``: the event says its position
#: or joint id is doubtful (such an event is no reference for the train-level check)
POSITION_FLAG_WORDS = (
    "position uncertain",
    "position unknown",
    "position dead-reckoned",
    "position may be off",
    "joint ambiguous",
    "joint id withheld",
)


def position_flagged(status: np.ndarray) -> np.ndarray:
    """Per event: its ``status`` carries a positioner's caveat (:data:`POSITION_FLAG_WORDS`).

    Examples
    --------
    >>> position_flagged(np.array(["ok", "degraded: probe 2 inconsistent",
    ...     "degraded: position uncertain by -3.0..+0.0 m since t=4.000 s"])).tolist()
    [False, False, True]
    """
    st = np.asarray(status).astype(str)
    out = np.zeros(len(st), dtype=bool)
    for w in POSITION_FLAG_WORDS:
        out |= np.char.find(st, w) >= 0
    return out


def merge_position_status(status: np.ndarray, position_status: np.ndarray) -> np.ndarray:
    """The events' ``status`` with the positioner's reasons folded in: an ``ok`` event whose
    position is ``degraded`` (e.g. its map joint withheld as ambiguous) becomes ``degraded:
    <reason>``; a degraded or faulty one keeps its level and gains the reason.

    Examples
    --------
    >>> merge_position_status(np.array(["ok", "ok", "fault: probes 1 and 3"], dtype=object),
    ...     np.array(["ok", "degraded: joint ambiguous", "degraded: joint ambiguous"])).tolist()
    ['ok', 'degraded: joint ambiguous', 'fault: probes 1 and 3; joint ambiguous']
    """
    flagged = np.flatnonzero(np.asarray(position_status) != "ok")
    if not len(flagged):
        return status
    out = [str(s) for s in status]
    for i in flagged:
        reason = str(position_status[i]).removeprefix("degraded: ")
        out[i] = f"degraded: {reason}" if out[i].startswith("ok") else f"{out[i]}; {reason}"
    return np.array(out, dtype=str)  # a string array as before, wide enough for the reasons
