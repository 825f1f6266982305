"""The one owner of armed, mode and mission progress (docs/mavlink-clients.md R2.4, R3, R6).

`FlightState` is sans-IO: requests in (arm, disarm, a mode, a mission start, the loop's mission
events), effects out in its `Outbox` (events for the loop, STATUSTEXT, an extra HEARTBEAT and
MISSION_CURRENT after each change, R1.3). It raises `Refused` for what it will not do; nothing
changes then. The vehicle (autopilot/mavlink/vehicle.py) and the brain read `armed` and `mode`
here and nowhere else.

Rules:
* Arming needs navigation data, the loop's pre-arm checks passed and no failsafe, unless forced.
* AUTO needs a mission with items to fly; under the ardusub identity it also needs the vehicle
  armed, and AUTO is never reported while disarmed (R3.4). Entering AUTO starts the mission at
  the current item (or from its start once it is complete): a `MissionStart` event.
* Disarming leaves AUTO for `DISARM_MODE` under both identities (R3.4) and clears the mission
  progress (NOT_STARTED, current item = the first one flown): arming again and entering AUTO
  flies the mission from its start, from where the vehicle is.
* Leaving AUTO pauses an active mission; the end of the mission, or a mission replaced while in
  AUTO, goes to `MISSION_END_MODE`; the new mission is flown only after a new start.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import ArmedChanged, CurrentItemSet, MissionStart, ModeChanged, Outbox, Refused
from autopilot.mission import Mission
from autopilot.mission_protocol import ACTIVE, COMPLETE, NOT_STARTED, PAUSED, MissionProtocol
from autopilot.modes import Identity, Mode
from autopilot.modes.flight import MODE_CLASSES, arming_refusal

if TYPE_CHECKING:
    from autopilot.mavlink.telemetry import TelemetrySnapshot

MISSION_END_MODE = Mode.POSHOLD  # R3.4: a non-mission mode once the mission is over
DISARM_MODE = Mode.MANUAL
HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MISSION_CURRENT = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT


class FlightState:
    """Armed, mode and mission progress of one vehicle (see the module docstring).

    identity: the MAVLink identity (its AUTO and home-item rules); missions: the mission
    protocol whose progress and current item this owns; outbox: where effects go.
    """

    def __init__(self, identity: Identity, missions: MissionProtocol, outbox: Outbox) -> None:
        self.identity = identity
        self.missions = missions
        self.outbox = outbox
        self._armed = False
        self._mode = Mode.MANUAL

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def mission(self) -> Mission:
        return self.missions.mission

    def flown(self) -> tuple[int, ...]:
        """The seqs of the mission's items that are flown (not home, not commands)."""
        return self.mission.flown_seqs(self.identity.home_is_item0)

    # ----------------------------------------------------------------- arming

    def arm(self, snapshot: TelemetrySnapshot | None, force: bool = False) -> None:
        """Arm, after the checks on the loop's latest `snapshot` unless `force` (R2.4)."""
        if self._armed:
            return
        if not force:
            if snapshot is None:
                raise Refused("arming refused: no navigation data from the control loop yet")
            if not snapshot.prearm_ok:
                raise Refused(f"arming refused: {snapshot.prearm_reason or 'pre-arm checks failed'}")
            if snapshot.failsafe:
                raise Refused(f"arming refused: failsafe active ({snapshot.failsafe})")
            refusal = arming_refusal(self._mode, self.missions.has_flown_items())  # the mode's rules
            if refusal is not None:
                raise Refused(refusal)
        self._set_armed(True)

    def disarm(self) -> None:
        """Disarm: leaves AUTO (R3.4) and clears the mission progress."""
        self._set_armed(False)

    def _set_armed(self, armed: bool) -> None:
        if armed == self._armed:
            return
        self._armed = armed
        self.outbox.events.append(ArmedChanged(armed))
        if not armed:
            if self._mode is Mode.AUTO:
                self._apply_mode(DISARM_MODE)  # R3.4
            # a known state to come back to: the next AUTO flies the mission from its start
            self.missions.progress = NOT_STARTED
            flown = self.flown()
            self.missions.set_current(flown[0] if flown else 0)
            self.outbox.send_now(MISSION_CURRENT)
        self.outbox.send_now(HEARTBEAT)  # R1.3: extra heartbeat on change
        self.outbox.say(mavlink.MAV_SEVERITY_INFO, "armed" if armed else "disarmed")

    # ----------------------------------------------------------------- modes

    def check_auto(self) -> None:
        """Raise Refused if AUTO cannot be entered now."""
        if MODE_CLASSES[Mode.AUTO].requires_mission and not self.missions.has_flown_items():
            raise Refused("AUTO refused: no mission to fly; upload one first")
        if self.identity is Identity.ARDUSUB and not self._armed:
            raise Refused("AUTO refused: arm first (the ardusub identity never shows AUTO "
                          "while disarmed)")

    def request_mode(self, mode: Mode) -> None:
        """Change to `mode` as asked by a ground station or the loop (raises Refused)."""
        if mode is Mode.AUTO:
            self.check_auto()
            if self._mode is not Mode.AUTO:
                first = self.missions.current
                flown = self.flown()
                if self.missions.progress == COMPLETE or first not in flown:
                    first = flown[0]  # restart a finished mission from its start
                self._start_mission(first, len(self.mission) - 1)
            return
        self._apply_mode(mode)

    def _apply_mode(self, mode: Mode) -> None:
        previous = self._mode
        if mode is previous:
            return
        self._mode = mode
        self.missions.in_mission_mode = mode is Mode.AUTO
        if previous is Mode.AUTO and self.missions.progress == ACTIVE:
            self.missions.progress = PAUSED
        self.outbox.events.append(ModeChanged(mode, previous))
        self.outbox.send_now(HEARTBEAT)
        self.outbox.send_now(MISSION_CURRENT)

    # ----------------------------------------------------------------- mission progress

    def start_mission(self, first: int, last: int) -> None:
        """MISSION_START (R3.1): fly items first..last (last 0 = to the end); raises Refused
        when they are not within the mission, hold nothing to fly, or AUTO cannot be entered."""
        count = len(self.mission)
        last = count - 1 if last == 0 else last
        if not 0 <= first <= last < count:
            raise Refused(f"MISSION_START items {first}..{last} not within the mission "
                          f"(0..{count - 1})")
        flown = [seq for seq in self.flown() if first <= seq <= last]
        if not flown:
            raise Refused(f"MISSION_START: items {first}..{last} hold nothing to fly")
        self.check_auto()
        self._start_mission(flown[0], last)

    def _start_mission(self, first: int, last: int) -> None:
        self.missions.current = first
        self.missions.progress = ACTIVE
        self._apply_mode(Mode.AUTO)
        self.outbox.events.append(MissionStart(first, last))
        self.outbox.send_now(MISSION_CURRENT)

    def jump_to(self, seq: int, reset: bool = False) -> None:
        """DO_SET_MISSION_CURRENT (R6.2): make `seq` current; `reset` outside AUTO also clears
        the progress (the next AUTO starts afresh). Raises Refused for an item that is not there."""
        if not self.missions.set_current(seq):
            raise Refused(f"mission item {seq} does not exist "
                          f"(mission has {len(self.mission)} items)")
        if reset and self._mode is not Mode.AUTO:
            self.missions.progress = NOT_STARTED
        self.outbox.send_now(MISSION_CURRENT)
        self.outbox.events.append(CurrentItemSet(seq))

    def set_current_item(self, seq: int) -> None:
        """The loop now flies item `seq`: MISSION_CURRENT goes out at once if it changed."""
        if seq != self.missions.current and self.missions.set_current(seq):
            self.outbox.send_now(MISSION_CURRENT)

    def mission_finished(self) -> None:
        """The last item is complete: mission COMPLETE, and AUTO -> MISSION_END_MODE (R3.4)."""
        self.missions.progress = COMPLETE
        if self._mode is Mode.AUTO:
            self._apply_mode(MISSION_END_MODE)
        self.outbox.send_now(MISSION_CURRENT)
        self.outbox.say(mavlink.MAV_SEVERITY_INFO, "mission complete")

    def mission_replaced(self) -> None:
        """A new (or cleared) mission is active: in AUTO, go to MISSION_END_MODE (R3.4)."""
        if self._mode is Mode.AUTO:
            self._apply_mode(MISSION_END_MODE)
            self.outbox.say(mavlink.MAV_SEVERITY_WARNING,
                            f"mission replaced in AUTO: {MISSION_END_MODE.value}; "
                            "start the new mission to fly it")
