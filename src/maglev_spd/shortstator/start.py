"""The start position of a short-stator run: one named default for library, CLI and live.

No joint sees the train before its first joint, so the chain must be told where the train
reference was at the first sample, or find it on a joint map. A real recording does not
carry that position, so nothing is assumed that the data cannot support:

- given (``--initial-position-m X``, ``initial_position_m=X``): used as is;
- not given, with a joint map: unknown (``None``). The map positioner finds the start by
  matching the joint intervals to the map; until the pattern is unique its events are
  flagged (``position_std_m`` > 0, map id withheld);
- not given, without a joint map: :data:`DEFAULT_INITIAL_POSITION_M` (0 m). ``position_m``
  is then the distance travelled from where the train reference was at the first sample,
  not a position on the line.

A simulated recording starts where its scenario says (60 m for our simulator): pass that
start explicitly to reproduce its truth without a map.

Examples
--------
>>> resolve_initial_position_m(None, joint_map=None)
0.0
>>> resolve_initial_position_m(None, joint_map={"position_m": [0.0, 12.0]}) is None
True
>>> resolve_initial_position_m(60.0, joint_map={"position_m": [0.0, 12.0]})
60.0
"""

from __future__ import annotations

from maglev_spd.errors import InputError

__all__ = ["DEFAULT_INITIAL_POSITION_M", "resolve_initial_position_m"]

#: Train reference position at the first sample [m] assumed when none is given and no
#: joint map can find it: 0, so ``position_m`` is the distance travelled since the first
#: sample (relative, not on the line). Library stages, ``maglev-spd gaps``/``fuse``/
#: ``report`` and ``live`` all use it.
DEFAULT_INITIAL_POSITION_M: float = 0.0


def resolve_initial_position_m(
    initial_position_m: float | None,
    joint_map: object | None,
    *,
    unknown_start: bool = False,
) -> float | None:
    """The start position the chain runs with (see the module docstring).

    Parameters
    ----------
    initial_position_m
        The user's start [m], or ``None`` when not given.
    joint_map
        The line's joint table, or ``None``.
    unknown_start
        Ask explicitly for an unknown start (needs a joint map; refuses a given position).

    Returns
    -------
    float or None
        The start [m]; ``None`` = unknown, to be found on ``joint_map``.

    Examples
    --------
    >>> resolve_initial_position_m(12.5, None)
    12.5
    >>> try:
    ...     resolve_initial_position_m(None, None, unknown_start=True)
    ... except InputError as exc:
    ...     print(exc)
    an unknown start (--unknown-start) is found only on a joint map: give --joint-map
    """
    if unknown_start:
        if initial_position_m is not None:
            raise InputError(
                "--unknown-start and --initial-position-m contradict each other: give one"
            )
        if joint_map is None:
            raise InputError(
                "an unknown start (--unknown-start) is found only on a joint map: give --joint-map"
            )
        return None
    if initial_position_m is not None:
        return float(initial_position_m)
    return None if joint_map is not None else DEFAULT_INITIAL_POSITION_M
