"""What the MAVLink vehicle tells the control loop (`VehicleEvent`), and what its parts hand back.

Events (what changed; the loop reacts on the next iteration), one per cause:
* `ArmedChanged(armed)`, `ModeChanged(mode, previous)`.
* `MissionStart(first, last)`: fly items first..last from where the vehicle is now.
* `CurrentItemSet(seq)`: a ground station jumped to item seq (MISSION_SET_CURRENT or
  DO_SET_MISSION_CURRENT). In AUTO, fly from seq now; otherwise it is where AUTO will start.
* `MissionReplaced(mission)`: a new (or cleared) mission (autopilot/mission_protocol.py); in
  AUTO the vehicle also goes to POSHOLD, and the new mission is flown only after a new start.
* `SpeedChange(speed)`: DO_CHANGE_SPEED command, speed [m/s] or None = back to NAV_SPEED.
* `ManualInput(x, y, z, r, buttons, time)`: MANUAL_CONTROL.
* `ParamChanged(name, value)`: read `vehicle.params.gains()` / `config()` again.

`Outbox` is where the sans-IO parts (autopilot/mavlink/flight.py, commands.py) put what they
decided: events for the loop, STATUSTEXT for the operator, messages to send at once; the vehicle
(autopilot/mavlink/vehicle.py) delivers it. `Refused` is a refusal with its MAV_RESULT.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import Mission
from autopilot.modes import Mode


@dataclass(frozen=True)
class ArmedChanged:
    """The vehicle was armed (True) or disarmed (False)."""

    armed: bool


@dataclass(frozen=True)
class ModeChanged:
    """The mode is now `mode`; it was `previous`."""

    mode: Mode
    previous: Mode


@dataclass(frozen=True)
class MissionStart:
    """Fly mission items first..last (inclusive) from the vehicle's current position, now
    if armed, else as soon as it is armed (generic identity only; ardusub needs arming first).
    """

    first: int
    last: int


@dataclass(frozen=True)
class CurrentItemSet:
    """A ground station made `seq` the current item (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT)."""

    seq: int


@dataclass(frozen=True)
class MissionReplaced:
    """A new mission is active (uploaded, or cleared when empty)."""

    mission: Mission


@dataclass(frozen=True)
class SpeedChange:
    """DO_CHANGE_SPEED command: desired resultant speed [m/s]; None = back to NAV_SPEED."""

    speed: float | None


@dataclass(frozen=True)
class ManualInput:
    """MANUAL_CONTROL: x, y, r in [-1000, 1000], z in [0, 1000] (500 neutral), buttons mask.

    time [s] on the vehicle's clock when it arrived.
    """

    x: int
    y: int
    z: int
    r: int
    buttons: int
    time: float


@dataclass(frozen=True)
class ParamChanged:
    """Parameter `name` now holds `value` (saved)."""

    name: str
    value: float


VehicleEvent = (ArmedChanged | ModeChanged | MissionStart | CurrentItemSet | MissionReplaced
                | SpeedChange | ManualInput | ParamChanged)


@dataclass
class Outbox:
    """What a part decided, in order: `events` for the loop, `texts` (MAV_SEVERITY_*, text) for
    every ground station (through the STATUSTEXT rate limit), and `urgent`: message ids to send
    to every ground station at once (an extra HEARTBEAT or MISSION_CURRENT after a change)."""

    events: list[VehicleEvent] = field(default_factory=list)
    texts: list[tuple[int, str]] = field(default_factory=list)
    urgent: dict[int, None] = field(default_factory=dict)

    def say(self, severity: int, text: str) -> None:
        self.texts.append((severity, text))

    def send_now(self, msg_id: int) -> None:
        self.urgent[msg_id] = None

    def take_events(self) -> list[VehicleEvent]:
        events, self.events = self.events, []
        return events


class Refused(Exception):
    """A request refused with `result` (DENIED by default); str() is told to the operator."""

    def __init__(self, text: str, result: int = mavlink.MAV_RESULT_DENIED) -> None:
        super().__init__(text)
        self.result = result
