"""The brain between MAVLink and the control loop: mission progress, and dispatch to the mode.

`MissionBrain` owns the `Controller` and reacts to what a ground station asks through
`MavlinkVehicle` (see its module for the event model). The vehicle owns armed and the mode; the
brain reads them there (`vehicle.armed`, `vehicle.mode`) and, every control period while armed,
steps the vehicle's mode: one instance of its class (autopilot/modes/flight.py, `MODE_CLASSES`),
made when the vehicle enters the mode, which says what the mode does and its rules.
The brain keeps the mission progress that AUTO flies: the legs of the plan
(`autopilot.mission_plan.build_plan`) one at a time; MISSION_CURRENT follows the leg being flown and
MISSION_ITEM_REACHED is sent as each item completes; a hold time (NAV_DELAY, waypoint p1) is spent
loitering. At the end the vehicle reports the mission complete and leaves AUTO, and
MIS_END_ACTION says: loiter on the last helix at its final depth, hold depth and heading, or
surface. A mission that cannot be flown says so: an item passed far from its end (WARNING), a
vehicle that cannot make headway (the "mission" condition).
Failsafes and watches (autopilot/failsafes.py) ask the vehicle for mode changes: ground station
lost, too deep or too close to the seabed, and the flight envelope (autopilot/recovery.py): in
every mode a pitch beyond RCV_PITCH is the "attitude" condition; armed and in a controlled mode
(not MANUAL), the vehicle flies the recovery law until it is level, calm and at speed, then the
mode resumes from where the vehicle is. Conditions (`condition`) are what HEARTBEAT, SYS_STATUS
and STATUSTEXT report (MavlinkVehicle.set_condition, docs/health.md); arming starts the law afresh.
Disarmed, every force is zero. In lockstep the node does not advance the plant while disarmed,
so a run's simulated time starts when the vehicle is armed (deterministic runs).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller, ControlOutput
from autopilot.failsafes import Failsafes
from autopilot.mavlink.events import (
    ArmedChanged,
    CurrentItemSet,
    ManualInput,
    MissionStart,
    ModeChanged,
    ParamChanged,
    SpeedChange,
)
from autopilot.mavlink.telemetry import TelemetrySnapshot
from autopilot.mavlink.vehicle import MavlinkVehicle
from autopilot.mission_plan import Leg, MissionPlan
from autopilot.modes import Mode
from autopilot.modes.flight import MANUAL_TIMEOUT, MODE_CLASSES, FlightMode, Stick, flight_mode
from autopilot.modes.paths import end_loiter, hold_circle
from autopilot.path import Helix, PathSequence, Segment
from autopilot.recovery import recovery_wrench
from link.wire import ZERO_WRENCH, VehicleState, Wrench

log = logging.getLogger("autopilot")

MISS_DISTANCE = 10.0  # m: an item passed farther than this (or WP_RADIUS) is reported (_say_how_far)
#: the mode MIS_END_ACTION (`autopilot/params.py`) asks for; 0 loiters on the last helix in
#: the vehicle's end-of-mission mode (POSHOLD)
END_ACTION_MODES: dict[int, Mode] = {1: Mode.ALT_HOLD, 2: Mode.SURFACE}


@dataclass
class _Hold:
    """Time left loitering at the end of a leg [s of simulated time]."""

    until: float


class MissionBrain:
    """The Brain of the autopilot process when a ground station flies it (module docstring), and
    the `Pilot` its modes fly with (autopilot/modes/flight.py)."""

    def __init__(self, vehicle: MavlinkVehicle, controller: Controller, hold_radius: float = 20.0,
                 surface_climb: float = math.radians(15.0)) -> None:
        self.vehicle = vehicle
        self.controller = controller
        self.hold_radius = hold_radius
        self.surface_climb = surface_climb
        self.state: VehicleState | None = None
        self.t = 0.0
        self.plan: MissionPlan | None = None
        self.leg_index = 0
        self.hold: _Hold | None = None
        self.flying: FlightMode | None = None  # the vehicle's mode, as entered; None: enter it at the next step
        self.manual: ManualInput | None = None
        self.speed_override: float | None = None
        self.telemetry = None  # an AutopilotTelemetry (autopilot/telemetry.py), set by the process when Rerun is on
        self.failsafes = Failsafes(vehicle, self.condition)
        self._end_loiter: Helix | None = None

    # ---------------------------------------------------------------- Brain protocol
    @property
    def armed(self) -> bool:
        return self.vehicle.armed

    @property
    def current_item(self) -> int:
        """The mission item being flown in AUTO, else -1."""
        leg = self._leg() if self._in_mission_mode() else None
        return leg.seq if leg is not None else -1

    def poll(self, now: float) -> None:
        for event in self.vehicle.poll(now):
            self._on_event(event, now)
        if self.failsafes.check_gcs(now):
            self._forget_mode()

    def idle(self, seconds: float) -> None:
        """The loop's idle time until its next tick: serve MAVLink as it arrives (a mission
        upload then takes milliseconds, not one loop period per item)."""
        now = self.vehicle.clock()
        for event in self.vehicle.poll(now, wait=seconds * 0.9):
            self._on_event(event, now)

    def condition(self, key: str, severity: int | None, text: str) -> None:
        """A health condition found by the loop or the brain (severity MAV_SEVERITY_*, None when
        it cleared): HEARTBEAT, SYS_STATUS, STATUSTEXT and Rerun say it (MavlinkVehicle); the
        process log does too."""
        if severity is None:
            changed = key in self.vehicle.conditions
            self.vehicle.clear_condition(key, text)
        else:
            changed = self.vehicle.conditions.get(key, (None,))[0] != severity
            self.vehicle.set_condition(key, severity, text)
        if changed:
            log.log(logging.INFO if severity is None else logging.WARNING, "%s", text)

    def plant_lost(self, t: float) -> None:
        """Nothing to do here: the node commands zero forces and announces the loss (the
        "navigation" condition); `plant_back` restarts the law when the state returns."""

    def plant_back(self, t: float, restarted: bool) -> None:
        if restarted:
            self.controller.reset()
        else:
            self.controller.resume()

    def finished(self, t: float) -> bool:
        return False  # a vehicle runs until it is stopped

    def plant_ended(self, t: float) -> bool:
        self.vehicle.statustext(mavlink.MAV_SEVERITY_CRITICAL, "plant ended: no navigation state")
        return False

    def observe(self, t: float, state: VehicleState) -> None:
        """A state sample that is not acted on (lockstep while disarmed): telemetry only."""
        self.t, self.state = t, state
        self._recovering(state, controlled=False)
        self._telemetry(None, ZERO_WRENCH)

    def step(self, t: float, state: VehicleState, periods: int = 1) -> tuple[Wrench, ControlOutput | None]:
        """One control period: the depth failsafe, the flight envelope, then (armed) the vehicle's
        mode; disarmed, zero forces."""
        self.t, self.state = t, state
        armed = self.vehicle.armed
        controlled = armed and MODE_CLASSES[self.vehicle.mode].controlled
        if self.plan is None or not self._in_mission_mode() or not armed:
            self.failsafes.mission_moves(None)
        if armed and self.failsafes.check_depth(state):
            self._forget_mode()
        if self._recovering(state, controlled):
            wrench, out = self._recover(state)
        elif not armed:
            wrench, out = ZERO_WRENCH, None
        else:
            wrench, out = self._flying_mode().step(t, state, self, periods)
        self._telemetry(out, wrench)
        return wrench, out

    # ---------------------------------------------------------------- modes
    def _flying_mode(self) -> FlightMode:
        """The vehicle's mode, as this brain flies it (a fresh instance when it changed)."""
        mode = self.vehicle.mode
        if self.flying is None or self.flying.mode is not mode:
            self.flying = flight_mode(mode)
        return self.flying

    def _in_mission_mode(self) -> bool:
        """The vehicle is in a mode that flies the mission (its class requires one: AUTO)."""
        return MODE_CLASSES[self.vehicle.mode].requires_mission

    def _forget_mode(self) -> None:
        """The vehicle changed mode on the brain's request: fly it, from this step on."""
        self.flying = None
        self.plan = None

    def _switch(self, mode: Mode, reason: str) -> None:
        """Ask the vehicle for `mode` on the brain's own account; fly it from this step on."""
        if self.vehicle.set_mode(mode, reason):
            self._forget_mode()

    def _recovering(self, state: VehicleState, controlled: bool) -> bool:
        """The flight envelope (autopilot/failsafes.py): True when this step recovers attitude;
        the mode's law resumes when the guard lets go."""
        recovering = self.failsafes.watch_attitude(state, self.controller.gains.recovery_pitch, self.speed_d(),
                                                   controlled)
        if self.failsafes.guard.left and controlled:
            self.controller.resume()
        return recovering and controlled

    def _recover(self, state: VehicleState) -> tuple[Wrench, ControlOutput]:
        """The recovery law (autopilot/recovery.py), with the law's path position kept."""
        self.failsafes.progress = None  # recovery time is not the mission's progress
        wrench = recovery_wrench(state, self.controller.model, self.controller.gains, self.speed_d())
        return wrench, self.controller.held_output(wrench, self.speed_d(), self.current_item)

    def speed_d(self) -> float:
        """The desired resultant speed U_d now: DO_CHANGE_SPEED's, the leg's in AUTO, else NAV_SPEED."""
        if self.speed_override is not None:
            return self.speed_override
        leg = self._leg() if self._in_mission_mode() else None
        return leg.speed if leg is not None else self.controller.gains.speed

    def stick(self) -> Stick | None:
        """MANUAL_CONTROL x, z, r while fresh (MANUAL_TIMEOUT on the vehicle's clock), else None."""
        m = self.manual
        if m is None or self.vehicle.clock() - m.time > MANUAL_TIMEOUT:
            return None
        return m.x, m.z, m.r

    def take_end_loiter(self) -> Helix | None:
        loiter, self._end_loiter = self._end_loiter, None
        return loiter

    # ---------------------------------------------------------------- events
    def _on_event(self, event, now: float) -> None:
        if isinstance(event, ArmedChanged):
            log.info("%s", "armed" if event.armed else "disarmed")
            self.plan = None
            self.flying = None
            self.hold = None
            self._end_loiter = None
            if event.armed:  # a known state: the law starts afresh from where the vehicle is
                self.controller.reset()
        elif isinstance(event, ModeChanged):
            log.info("mode %s -> %s", event.previous.value, event.mode.value)
            if self.telemetry is not None:
                self.telemetry.mode(self.t, event.mode.value)
            self.flying = None
            if not MODE_CLASSES[event.mode].requires_mission:
                self.plan = None
        elif isinstance(event, MissionStart):
            self._start_mission(event.first, event.last)
        elif isinstance(event, CurrentItemSet):
            if self._in_mission_mode() and self.plan is not None:
                self._start_mission(event.seq, None)
        elif isinstance(event, SpeedChange):
            self.speed_override = event.speed
        elif isinstance(event, ManualInput):
            self.manual = event
        elif isinstance(event, ParamChanged):
            self.controller.set_gains(self.vehicle.params.gains())

    def _start_mission(self, first: int, last: int | None) -> None:
        if self.state is None:
            self.vehicle.statustext(mavlink.MAV_SEVERITY_WARNING, "mission start: no navigation state yet")
            return
        try:
            plan = self.vehicle.plan((self.state.x, self.state.y, self.state.z), first, last)
        except ValueError as exc:
            self.vehicle.statustext(mavlink.MAV_SEVERITY_WARNING, f"mission start refused: {exc}")
            return
        self.plan, self.leg_index, self.hold = plan, -1, None
        self.speed_override = None
        log.info("mission: %d legs from item %d", len(plan.legs), first)
        self._next_leg()

    # ---------------------------------------------------------------- AUTO: mission progress
    def _leg(self) -> Leg | None:
        if self.plan is None or not 0 <= self.leg_index < len(self.plan.legs):
            return None
        return self.plan.legs[self.leg_index]

    def _next_leg(self) -> None:
        assert self.plan is not None
        self.leg_index += 1
        leg = self._leg()
        if leg is None:
            last = self.plan.legs[-1].segment if self.plan.legs else None
            self.plan = None
            self.vehicle.mission_finished()
            self._end_of_mission(last)
            return
        self.vehicle.set_current_item(leg.seq)
        if leg.segment is not None:
            self.controller.set_path(PathSequence((leg.segment,)))
        else:
            self._begin_hold(leg)

    def _end_of_mission(self, last: Segment | None) -> None:
        """MIS_END_ACTION: loiter on the last helix (level, at its final depth), hold, or surface."""
        mode = END_ACTION_MODES.get(int(self.vehicle.params.config().end_action))
        if mode is not None:
            self._switch(mode, "mission end")
        elif (loiter := end_loiter(last)) is not None:
            self._end_loiter = loiter

    def _begin_hold(self, leg: Leg) -> None:
        if leg.hold > 0.0 and self.state is not None:
            self.hold = _Hold(self.t + leg.hold)
            self.controller.set_path(PathSequence((hold_circle(self.state, self.hold_radius),)))
        else:
            self._leg_done(leg)

    def _leg_done(self, leg: Leg) -> None:
        if leg.reached:
            self._say_how_far(leg)
            self.vehicle.item_reached(leg.seq)
        self.hold = None
        self._next_leg()

    def _say_how_far(self, leg: Leg) -> None:
        """The virtual target reaches an item's end whatever the vehicle does (eq 10 slows it, it
        does not stop it): when the vehicle is not within MISS_DISTANCE (or WP_RADIUS, if larger)
        of the item's end, the item is still passed, as ArduPilot passes a waypoint, but the
        ground station is told by how much."""
        segment, s = leg.segment, self.state
        if segment is None or s is None or not math.isfinite(segment.w_end):
            return
        miss = math.dist((s.x, s.y, s.z), segment.position(segment.w_end))
        limit = max(MISS_DISTANCE, self.vehicle.params.config().wp_radius)
        if miss > limit:
            self.vehicle.statustext(mavlink.MAV_SEVERITY_WARNING,
                                    f"mission item {leg.seq} passed {miss:.0f} m from its end "
                                    f"(more than {limit:g} m): the vehicle could not follow its path")

    def fly_mission(self, t: float, state: VehicleState, periods: int = 1) -> ControlOutput | None:
        """AUTO with a plan: one step along the current leg; a leg ends when the controller
        finishes its path (then its hold time, if any, is spent on a circle)."""
        leg = self._leg()
        if leg is None:
            return None
        out = self.controller.step(state, self.speed_d(), periods, leg.seq)
        if self.hold is not None:
            if t >= self.hold.until:
                self._leg_done(leg)
            return out
        self.failsafes.watch_progress(t, leg, self.controller, self.speed_d())
        if self.controller.finished:
            if leg.hold > 0.0:
                self._begin_hold(leg)
            else:
                self._leg_done(leg)
        return out

    # ---------------------------------------------------------------- telemetry
    def _telemetry(self, out: ControlOutput | None, wrench: Wrench) -> None:
        s = self.state
        if s is None:
            return
        values = dict(time=self.t, state=s, tau_u=wrench.tau_u, tau_q=wrench.tau_q, tau_r=wrench.tau_r,
                      failsafe=self.failsafes.active)
        if out is not None and math.isfinite(out.guidance.x_e):
            g = out.guidance
            segment: Segment = out.path.segments[out.path_index]
            # along the path, as a ground station means it: a helix's end point is often close in
            # a straight line while turns remain; x_e (eq 6) > 0 is the vehicle ahead of the target
            left = segment.distance_left(out.w) - g.x_e
            values.update(speed_d=out.speed_d,
                          theta_d=g.theta_d, psi_d=g.psi_d, cross_track=g.y_e, vertical_track=g.z_e,
                          wp_dist=max(0.0, left) if math.isfinite(left) else math.nan)
        self.vehicle.update_telemetry(TelemetrySnapshot(**values))
