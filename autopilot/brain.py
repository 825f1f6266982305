"""What each mode does to the vehicle: the brain between MAVLink and the control loop.

`MissionBrain` owns the `Controller` and reacts to what a ground station asks through
`MavlinkVehicle` (see its module for the event model). Per mode, while armed:
- AUTO: fly the mission's legs (`autopilot.mission_plan.build_plan`) with the paper's guidance and
  fuzzy control, one leg at a time; MISSION_CURRENT follows the leg being flown and
  MISSION_ITEM_REACHED is sent as each item completes; a hold time (NAV_DELAY, waypoint p1) is
  spent loitering. At the end the vehicle reports the mission complete and leaves AUTO.
- ALT_HOLD, STABILIZE: keep depth and heading: a straight line from where the mode was entered,
  along the heading, at that depth (an underactuated AUV cannot hover).
- POSHOLD, GUIDED: keep position as an AUV can: a circle of `hold_radius` through the vehicle,
  turning towards its heading, at the current depth.
- SURFACE: climb along the heading at no more than `surface_climb` to depth 0, then stay there.
- MANUAL (pilot input only, as ArduSub): zero forces unless MANUAL_CONTROL is fresh:
  x -> tau_u, z (500 neutral) -> tau_q, r -> tau_r, each scaled to its saturation limit and
  saturated there.
Flight envelope (autopilot/recovery.py): in every mode a pitch beyond RCV_PITCH is the
"attitude" condition; armed and not in MANUAL, the vehicle flies the recovery law until it is
level, calm and at speed, then the mode resumes from where the vehicle is. A mission that cannot
be flown says so: an item passed far from its end (WARNING), a vehicle that cannot make headway
(the "mission" condition). Conditions (`condition`) are what HEARTBEAT, SYS_STATUS and STATUSTEXT
report (MavlinkVehicle.set_condition, docs/health.md); arming starts the law afresh.
Failsafes (parameters in the one table, announced as the "failsafe" condition, shown in HEARTBEAT
as MAV_STATE_CRITICAL): ground-station heartbeat lost for FS_GCS_TIMEOUT after one was seen ->
FS_GCS_ACTION (warn, hold depth, surface, disarm); deeper than FS_MAX_DEPTH or closer than
FS_MIN_ALT to the seabed -> SURFACE; navigation state lost -> zero forces (autopilot.node). At
the end of a mission MIS_END_ACTION says: loiter on the last helix at its final depth, hold depth
and heading, or surface.
Disarmed, every force is zero. In lockstep the node does not advance the plant while disarmed,
so a run's simulated time starts when the vehicle is armed (deterministic runs).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller, ControlOutput, saturate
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
from autopilot.params import FS_ACTIONS
from autopilot.path import Helix, Line, PathSequence, Segment
from autopilot.recovery import AttitudeGuard, recovery_wrench
from link.wire import ZERO_WRENCH, VehicleState, Wrench

log = logging.getLogger("autopilot")

MANUAL_TIMEOUT = 1.0  # s of wall clock after which MANUAL_CONTROL input is stale
MISS_DISTANCE = 10.0  # m: an item passed farther than this (or WP_RADIUS) is reported (_say_how_far)
PROGRESS_WINDOW = 20.0  # s of flight over which mission progress is judged (_watch_progress)
PROGRESS_FRACTION = 0.25  # of U_d: slower progress along the path is reported


@dataclass
class _Hold:
    """Time left loitering at the end of a leg [s of simulated time]."""

    until: float


def hold_circle(state: VehicleState, radius: float) -> Helix:
    """A level circle through the vehicle, tangent to its heading, turning clockwise."""
    # centre to the right of the heading; the vehicle sits at angle psi - pi/2 seen from it
    cx = state.x + radius * math.cos(state.psi + math.pi / 2)
    cy = state.y + radius * math.sin(state.psi + math.pi / 2)
    return Helix(cx, cy, radius, True, state.psi - math.pi / 2, state.z, 0.0)


def heading_line(state: VehicleState, depth: float | None = None, length: float = 1000.0) -> Line:
    """A line from the vehicle along its heading at `depth` (default: its own), extended."""
    z = state.z if depth is None else depth
    start = (state.x, state.y, z)
    end = (state.x + length * math.cos(state.psi), state.y + length * math.sin(state.psi), z)
    return Line(start, end, extend=True)


def surface_path(state: VehicleState, max_climb: float) -> PathSequence:
    """Climb along the heading at most `max_climb` [rad] to depth 0, then stay at the surface."""
    if state.z <= 0.5:
        return PathSequence((heading_line(state, 0.0),))
    run = state.z / math.tan(max_climb)
    top = (state.x + run * math.cos(state.psi), state.y + run * math.sin(state.psi), 0.0)
    climb = Line((state.x, state.y, state.z), top)
    level = Line(top, (top[0] + 1000.0 * math.cos(state.psi), top[1] + 1000.0 * math.sin(state.psi), 0.0),
                 extend=True)
    return PathSequence((climb, level))


class MissionBrain:
    """The Brain of the autopilot process when a ground station flies it (module docstring)."""

    def __init__(self, vehicle: MavlinkVehicle, controller: Controller, hold_radius: float = 20.0,
                 surface_climb: float = math.radians(15.0)) -> None:
        self.vehicle = vehicle
        self.controller = controller
        self.hold_radius = hold_radius
        self.surface_climb = surface_climb
        self.mode = vehicle.mode
        self.state: VehicleState | None = None
        self.t = 0.0
        self.plan: MissionPlan | None = None
        self.leg_index = 0
        self.hold: _Hold | None = None
        self.behaviour: PathSequence | None = None  # the path of a hold/surface mode
        self.manual: ManualInput | None = None
        self.speed_override: float | None = None
        self.last_output: ControlOutput | None = None
        self.telemetry = None  # a RerunTelemetry, set by the process when Rerun is on
        self.failsafe = ""  # the active failsafe, shown in HEARTBEAT and SYS_STATUS
        self._gcs_lost = False
        self._end_loiter: Helix | None = None
        self.guard = AttitudeGuard()
        self._progress: tuple[float, float, Leg] | None = None  # (t, w, leg) at the window's start

    # ---------------------------------------------------------------- Brain protocol
    @property
    def armed(self) -> bool:
        return self.vehicle.armed

    @property
    def current_item(self) -> int:
        """The mission item being flown in AUTO, else -1."""
        leg = self._leg() if self.mode is Mode.AUTO else None
        return leg.seq if leg is not None else -1

    def poll(self, now: float) -> None:
        for event in self.vehicle.poll(now):
            self._on_event(event, now)
        self._check_gcs(now)

    def idle(self, seconds: float) -> None:
        """The loop's idle time until its next tick: serve MAVLink as it arrives (a mission
        upload then takes milliseconds, not one loop period per item)."""
        now = self.vehicle.clock()
        for event in self.vehicle.poll(now, wait=seconds * 0.9):
            self._on_event(event, now)

    # ---------------------------------------------------------------- failsafes
    def _check_gcs(self, now: float) -> None:
        """Ground-station heartbeat lost (after one was seen): FS_GCS_ACTION after FS_GCS_TIMEOUT."""
        seen = self.vehicle.last_gcs_heartbeat
        if seen is None:
            return
        cfg = self.vehicle.params.config()
        lost = now - seen > cfg.gcs_timeout
        if lost and not self._gcs_lost:
            self._gcs_lost = True
            action = FS_ACTIONS.get(int(cfg.gcs_action), "warn")
            self._trigger(f"ground station lost for {cfg.gcs_timeout:g} s: {action}", action)
        elif not lost and self._gcs_lost:
            self._gcs_lost = False
            self._clear("ground station back")

    def _check_depth(self, state: VehicleState) -> None:
        """Deeper than FS_MAX_DEPTH, or closer than FS_MIN_ALT to the seabed: surface."""
        cfg = self.vehicle.params.config()
        if state.z > cfg.fs_max_depth:
            reason = f"depth {state.z:.1f} m beyond FS_MAX_DEPTH {cfg.fs_max_depth:g} m"
        elif cfg.seabed_depth > 0.0 and cfg.seabed_depth - state.z < cfg.fs_min_altitude:
            reason = f"altitude {cfg.seabed_depth - state.z:.1f} m below FS_MIN_ALT {cfg.fs_min_altitude:g} m"
        else:
            if self.failsafe.startswith(("depth", "altitude")):
                self._clear("depth back within the failsafe limits")
            return
        if self.mode is not Mode.SURFACE:
            self._trigger(reason + ": surface", "surface")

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

    def _trigger(self, text: str, action: str) -> None:
        self.failsafe = text
        self.condition("failsafe", mavlink.MAV_SEVERITY_CRITICAL, f"failsafe: {text}")
        if action == "hold depth":
            self._switch(Mode.ALT_HOLD, text)
        elif action == "surface":
            self._switch(Mode.SURFACE, text)
        elif action == "disarm":
            self.vehicle.disarm(text)

    def _clear(self, text: str) -> None:
        self.failsafe = ""
        self.condition("failsafe", None, text)

    def _switch(self, mode: Mode, reason: str) -> None:
        """Change mode on the vehicle's own account and act on it from this step on."""
        if self.vehicle.set_mode(mode, reason):
            self.mode = mode
            self.behaviour = None
            self.plan = None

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
        self._watch_attitude(state, controlled=False)
        self._telemetry(None, ZERO_WRENCH)

    def _watch_attitude(self, state: VehicleState, controlled: bool) -> bool:
        """The flight envelope (autopilot/recovery.py): True when this step recovers attitude.
        A tumble is announced in every mode; only controlled modes (armed, not MANUAL) fly the
        recovery law, then hand back to the mode from where the vehicle is."""
        limit = self.controller.gains.recovery_pitch
        recovering = self.guard.update(state, limit, self.speed_d())
        if self.guard.entered:
            action = (f"recovering attitude, then {self.mode.value}" if controlled
                      else f"{self.mode.value if self.vehicle.armed else 'disarmed'}: no control")
            self.condition("attitude", mavlink.MAV_SEVERITY_CRITICAL,
                           f"attitude: pitch {math.degrees(state.theta):.0f} deg beyond RCV_PITCH "
                           f"{math.degrees(limit):.0f} deg, {action}")
        elif self.guard.left:
            self.condition("attitude", None, "attitude: level again" + (
                f", {self.mode.value} resumes" if controlled else ""))
            if controlled:
                self.controller.resume()
        return recovering and controlled

    def step(self, t: float, state: VehicleState, periods: int = 1) -> tuple[Wrench, ControlOutput | None]:
        self.t, self.state = t, state
        out: ControlOutput | None = None
        controlled = self.vehicle.armed and self.mode is not Mode.MANUAL
        if self.plan is None or self.mode is not Mode.AUTO or not self.vehicle.armed:
            self._mission_moves(None)
        if self.vehicle.armed:
            self._check_depth(state)
        if self._watch_attitude(state, controlled):
            self._progress = None  # recovery time is not the mission's progress
            wrench = recovery_wrench(state, self.controller.model, self.controller.gains, self.speed_d())
            out = self.controller.held_output(wrench, self.speed_d(), self.current_item)
        elif not self.vehicle.armed:
            wrench = ZERO_WRENCH
        elif self.mode is Mode.MANUAL:
            wrench = self._manual_wrench()
        elif self.mode is Mode.AUTO and self.plan is not None:
            out = self._fly_mission(t, state, periods)
            wrench = out.wrench if out is not None else ZERO_WRENCH
        else:
            if self.behaviour is None:
                self._enter_behaviour(state)
            out = self.controller.step(state, self.speed_d(), periods) if self.behaviour is not None else None
            wrench = out.wrench if out is not None else ZERO_WRENCH
        self.last_output = out
        self._telemetry(out, wrench)
        return wrench, out

    # ---------------------------------------------------------------- events
    def _on_event(self, event, now: float) -> None:
        if isinstance(event, ArmedChanged):
            log.info("%s", "armed" if event.armed else "disarmed")
            self.plan = None
            self.behaviour = None
            self.hold = None
            self._end_loiter = None
            if event.armed:  # a known state: the law starts afresh from where the vehicle is
                self.controller.reset()
        elif isinstance(event, ModeChanged):
            log.info("mode %s -> %s", event.previous.value, event.mode.value)
            self.mode = event.mode
            if self.telemetry is not None:
                self.telemetry.mode(self.t, event.mode.value)
            self.behaviour = None
            if event.mode is not Mode.AUTO:
                self.plan = None
        elif isinstance(event, MissionStart):
            self._start_mission(event.first, event.last)
        elif isinstance(event, CurrentItemSet):
            if self.mode is Mode.AUTO and self.plan is not None:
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

    # ---------------------------------------------------------------- AUTO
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
        action = int(self.vehicle.params.config().end_action)
        if action == 1:
            self._switch(Mode.ALT_HOLD, "mission end")
        elif action == 2:
            self._switch(Mode.SURFACE, "mission end")
        elif isinstance(last, Helix):
            phi_end = last.start_angle + (last.w_end if last.clockwise else -last.w_end)
            self._end_loiter = Helix(last.centre_x, last.centre_y, last.radius, last.clockwise, phi_end,
                                     last.end_z, 0.0)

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

    def _watch_progress(self, t: float, leg: Leg) -> None:
        """Eq (10) holds the virtual target back for a vehicle that falls behind, so a vehicle that
        cannot make headway (a current stronger than it, no thrust left) would stall a mission
        without a word. Every PROGRESS_WINDOW of flight the target's speed along the path is
        compared with U_d: under PROGRESS_FRACTION of it, the "mission" condition (WARNING) says so;
        it clears when the mission moves again."""
        cs = self.controller.state
        if self._progress is None or self._progress[2] is not leg:
            self._progress = (t, cs.w, leg)
            return
        t0, w0, _ = self._progress
        if t - t0 < PROGRESS_WINDOW:
            return
        self._progress = (t, cs.w, leg)
        tangent = self.controller.path.segments[cs.path_index].derivative(cs.w)
        rate = (cs.w - w0) * math.hypot(*tangent) / (t - t0)
        if rate < PROGRESS_FRACTION * self.speed_d():
            self.condition("mission", mavlink.MAV_SEVERITY_WARNING,
                           f"mission item {leg.seq}: advancing {rate:.2f} m/s along the path, less than "
                           f"{PROGRESS_FRACTION:.0%} of {self.speed_d():g} m/s: the vehicle cannot make headway")
        else:
            self._mission_moves(leg.seq)

    def _mission_moves(self, seq: int | None) -> None:
        if "mission" in self.vehicle.conditions:
            self.condition("mission", None, "mission progressing again" if seq is not None else "mission ended")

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

    def _fly_mission(self, t: float, state: VehicleState, periods: int = 1) -> ControlOutput | None:
        leg = self._leg()
        if leg is None:
            return None
        out = self.controller.step(state, self.speed_d(), periods, leg.seq)
        if self.hold is not None:
            if t >= self.hold.until:
                self._leg_done(leg)
            return out
        self._watch_progress(t, leg)
        if self.controller.finished:
            if leg.hold > 0.0:
                self._begin_hold(leg)
            else:
                self._leg_done(leg)
        return out

    # ---------------------------------------------------------------- other modes
    def _enter_behaviour(self, state: VehicleState) -> None:
        if self.mode in (Mode.ALT_HOLD, Mode.STABILIZE):
            path = PathSequence((heading_line(state),))
        elif self.mode in (Mode.POSHOLD, Mode.GUIDED):
            loiter = self._end_loiter or hold_circle(state, self.hold_radius)
            self._end_loiter = None
            path = PathSequence((loiter,))
        elif self.mode is Mode.SURFACE:
            path = surface_path(state, self.surface_climb)
        else:  # AUTO without a plan: keep position until a mission is started
            path = PathSequence((hold_circle(state, self.hold_radius),))
        self.behaviour = path
        self.controller.set_path(path)

    def _manual_wrench(self) -> Wrench:
        m = self.manual
        if m is None or self.vehicle_time() - m.time > MANUAL_TIMEOUT:
            return ZERO_WRENCH
        g = self.controller.gains
        # MANUAL_CONTROL axes are +-1000 (z 0..1000, 500 neutral) but int16 on the wire: scale,
        # then saturate, so no input can ask for more than LIM_TAU_*
        return Wrench(saturate(m.x / 1000.0, 1.0) * g.tau_u_max, saturate((m.z - 500) / 500.0, 1.0) * g.tau_q_max,
                      saturate(m.r / 1000.0, 1.0) * g.tau_r_max)

    def speed_d(self) -> float:
        """The desired resultant speed U_d now: DO_CHANGE_SPEED's, the leg's in AUTO, else NAV_SPEED."""
        if self.speed_override is not None:
            return self.speed_override
        leg = self._leg() if self.mode is Mode.AUTO else None
        return leg.speed if leg is not None else self.controller.gains.speed

    def vehicle_time(self) -> float:
        return self.vehicle.clock()

    # ---------------------------------------------------------------- telemetry
    def _telemetry(self, out: ControlOutput | None, wrench: Wrench) -> None:
        s = self.state
        if s is None:
            return
        values = dict(time=self.t, state=s, tau_u=wrench.tau_u, tau_q=wrench.tau_q, tau_r=wrench.tau_r,
                      failsafe=self.failsafe)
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
