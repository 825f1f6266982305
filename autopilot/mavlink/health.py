"""Health conditions, sans-IO: what the vehicle cannot do now, and who has been told (docs/health.md).

A condition (`key`: MAV_SEVERITY_*, operator's text) is announced when it becomes active or its
severity changes: STATUSTEXT at that severity, an extra HEARTBEAT and SYS_STATUS (whose
system_status and health bits follow the active conditions: autopilot/mavlink/telemetry.py).
A ground station heard for the first time is told what is wrong now, as it missed that.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import Outbox
from link.mavlink.transport import MAX_PEERS

MAX_GREETED = 4 * MAX_PEERS  # stations remembered as told; more, and they are told again
GREETING_INTERVAL = 1.0  # s: at most one greeting this often


class Health:
    """The active conditions and the storage `problems` (a list kept by its owner)."""

    def __init__(self, outbox: Outbox, problems: list[str]) -> None:
        self.outbox = outbox
        self.problems = problems
        self.conditions: dict[str, tuple[int, str]] = {}
        self._greeted: set[Any] = set()  # stations already told
        self._greeted_at = -math.inf

    def set(self, key: str, severity: int, text: str) -> bool:
        """Condition `key` holds; True if that is news (announced)."""
        if not 0 <= severity <= mavlink.MAV_SEVERITY_DEBUG:
            raise ValueError(f"condition {key!r}: severity {severity!r} is not a MAV_SEVERITY_* (0..7)")
        previous = self.conditions.get(key)
        self.conditions[key] = (severity, text)
        if previous is not None and previous[0] == severity:
            return False
        self._announce(severity, text)
        return True

    def clear(self, key: str, text: str) -> bool:
        """Condition `key` no longer holds; True if it was active: the recovery is announced
        (MAV_SEVERITY_NOTICE, `text`) the same way."""
        if self.conditions.pop(key, None) is None:
            return False
        self._announce(mavlink.MAV_SEVERITY_NOTICE, text)
        return True

    def _announce(self, severity: int, text: str) -> None:
        self.outbox.send_now(mavlink.MAVLINK_MSG_ID_HEARTBEAT)
        self.outbox.send_now(mavlink.MAVLINK_MSG_ID_SYS_STATUS)
        self.outbox.say(severity, text)

    def greet(self, station: Any, now: float) -> None:
        """A ground station's HEARTBEAT: the first from `station` (at most one greeting a second)
        is told the storage problems and the active conditions."""
        if station in self._greeted or now - self._greeted_at < GREETING_INTERVAL:
            return
        if len(self._greeted) >= MAX_GREETED:
            self._greeted.clear()
        self._greeted.add(station)
        self._greeted_at = now
        for problem in self.problems:
            self.outbox.say(mavlink.MAV_SEVERITY_WARNING, problem)
        for severity, text in self.conditions.values():
            self.outbox.say(severity, text)
