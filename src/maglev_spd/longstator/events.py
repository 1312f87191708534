"""Event kinds of the long-stator switchers.

A switcher's ``event_kind`` output holds these codes; an events table (``run_switching``,
the ``switch`` command's ``*.events`` file) holds their names (:attr:`EventKind.label`),
which are the stable interface: codes may be renumbered, names are not.

Examples
--------
>>> EventKind.COUNT_CORRECTION.label, EVENT_CODES["masked"] == EventKind.MASKED
('count-correction', True)
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["EVENT_CODES", "EVENT_KINDS", "EventKind"]


class EventKind(IntEnum):
    """What a switcher's event says; the event's ``sensor`` and ``value`` columns by kind."""

    #: the output moved to another sensor (sensor: the new one, 0: none; value: the old one)
    SWITCH = 1
    #: a sensor's count corrected by whole periods (value: the correction [periods])
    COUNT_CORRECTION = 2
    #: no trusted output from here (sensor: the paper switcher's active one; the voter's: 0)
    ALARM_ON = 3
    #: a trusted output again (sensor: the active one)
    ALARM_OFF = 4
    #: the paper switcher's guard sends a disagreeing sensor back to recovering (value: the
    #: whole periods it was off)
    DISAGREEMENT = 5
    #: a detector flagged the sensor (paper switcher)
    DISTORTION = 6
    #: a masked or distorted sensor is trusted again
    READMITTED = 7
    #: both sensors re-admitted together with no reference (value 0)
    READMIT_UNREFERENCED = 8
    #: the voter masked the sensor
    MASKED = 9
    #: the voter's output coasts on its motion prediction
    COAST = 10
    #: the output moved between two agreeing sensors (sensor: the new one; value: the old)
    HANDOVER = 11
    #: the pair's offset was acquired (sensor 2; value: the offset [millidegrees])
    PAIR_OFFSET_ACQUIRED = 12
    #: the pair's offset was acquired anew (sensor 2; value: the offset [millidegrees])
    PAIR_OFFSET_REACQUIRED = 13
    #: faster than the largest speed of use: alarm, no active sensor
    OVER_SPEED = 14

    @property
    def label(self) -> str:
        """The kind's name in events tables (``COUNT_CORRECTION`` -> ``count-correction``)."""
        return self.name.lower().replace("_", "-")


#: event code -> name
EVENT_KINDS: dict[int, str] = {int(k): k.label for k in EventKind}
#: event name -> code
EVENT_CODES: dict[str, int] = {name: code for code, name in EVENT_KINDS.items()}
