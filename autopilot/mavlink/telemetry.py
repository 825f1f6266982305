"""Telemetry, sans-IO: one pure builder per message and the stream-interval table (R1, R7, R12).

Values in (`TelemetryInputs`: the loop's `TelemetrySnapshot`, armed, mode, health conditions,
the clock), pymavlink messages out: `BUILDERS[msg_id](inputs)` gives the message, or None when
there is no data for it yet. `StreamTable` holds each message's interval (`DEFAULT_INTERVALS`,
changed by SET_MESSAGE_INTERVAL; REQUEST_DATA_STREAM is accepted and changes nothing, R7) and
says which are due. The vehicle (autopilot/mavlink/vehicle.py) sends them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.vehicle import kinematics
from autopilot.mission import Home, ned_to_geodetic
from autopilot.mission_protocol import MissionProtocol
from autopilot.modes import Identity, Mode, custom_mode
from autopilot.params import Gains
from link.wire import VehicleState

MIN_INTERVAL = 0.01  # s: fastest rate a ground station can ask for
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # autopilot/param_store.decode_param_value
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)  # R1.5
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV

_SENSORS = (mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
_CONTROL = (mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
# what the navigation state stands for: attitude, rates, accelerations, depth and position
_NAVIGATION = (mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
               | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
_SENSORS |= _NAVIGATION

# Health conditions (set_condition keys) and the SYS_STATUS health bits each one makes unhealthy;
# a key not listed here (or "timing", "mission") shows in HEARTBEAT system_status only.
NAVIGATION_KEYS = ("navigation", "plant", "plant_stalled")
CONDITION_UNHEALTHY: dict[str, int] = {
    **dict.fromkeys(NAVIGATION_KEYS, _NAVIGATION | _CONTROL),
    "attitude": mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION,
    "failsafe": _CONTROL,
}

# Default telemetry intervals [s]; None = only on request (REQUEST_MESSAGE / SET_MESSAGE_INTERVAL).
DEFAULT_INTERVALS: dict[int, float | None] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.2,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 0.5,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.5,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: None,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: None,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: None,
}


@dataclass(frozen=True)
class TelemetrySnapshot:
    """What the control loop knows, handed over with `update_telemetry`.

    time [s] on the loop's clock; state: the navigation state (link.wire.VehicleState: NED
    position from home with z = depth, pitch and yaw, body speeds and rates); speed_d [m/s]
    desired resultant speed U_d; theta_d, psi_d [rad] desired pitch and yaw (eq 18);
    cross_track [m] signed horizontal cross-track error y_e and vertical_track [m]
    vertical-track error z_e (positive when the vehicle is below the path) of eq (9); wp_dist
    [m] distance to the end of the current leg; tau_u [N], tau_q, tau_r [N m] actuator
    commands; nav_ok: navigation state fresh; prearm_ok / prearm_reason: may the vehicle arm,
    and why not; failsafe: non-empty (a short reason) while a failsafe is active; load:
    fraction of the control period used.
    NaN marks a value the loop does not have (not in AUTO, for instance).
    """

    time: float
    state: VehicleState
    speed_d: float = math.nan
    theta_d: float = math.nan
    psi_d: float = math.nan
    cross_track: float = math.nan
    vertical_track: float = math.nan
    wp_dist: float = math.nan
    tau_u: float = 0.0
    tau_q: float = 0.0
    tau_r: float = 0.0
    nav_ok: bool = True
    prearm_ok: bool = True
    prearm_reason: str = ""
    failsafe: str = ""
    load: float = 0.0


@dataclass(frozen=True)
class TelemetryInputs:
    """Everything a builder reads. uptime [s] since boot (time_boot_ms, time_usec); gains: the
    limits LIM_TAU_* scale throttle and servo outputs; bad_frames: received, for errors_comm;
    loop_load: the loop's own load figure, None if it gave none (the snapshot's is used)."""

    snapshot: TelemetrySnapshot | None
    identity: Identity
    mode: Mode
    armed: bool
    conditions: dict[str, tuple[int, str]]
    uptime: float
    home: Home
    gains: Gains
    sysid: int
    missions: MissionProtocol
    bad_frames: int = 0
    loop_load: float | None = None

    @property
    def time_boot_ms(self) -> int:
        return int(self.uptime * 1000.0) & 0xFFFFFFFF

    @property
    def time_usec(self) -> int:
        return max(0, int(self.uptime * 1e6))


def finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


def clamp_int(value: float, low: int, high: int, default: int = 0) -> int:
    """`value` rounded into low..high; `default` if it is not finite."""
    if not math.isfinite(value):
        return default
    return int(max(low, min(high, round(value))))


def system_status(conditions: dict[str, tuple[int, str]], armed: bool, failsafe: bool) -> int:
    """HEARTBEAT system_status (docs/mavlink-clients.md R12): any active condition of severity EMERGENCY
    -> MAV_STATE_EMERGENCY; ALERT or CRITICAL (or the snapshot's failsafe) -> MAV_STATE_CRITICAL;
    otherwise ACTIVE when armed, STANDBY when not."""
    worst = min((severity for severity, _ in conditions.values()), default=mavlink.MAV_SEVERITY_DEBUG)
    if worst <= mavlink.MAV_SEVERITY_EMERGENCY:
        return mavlink.MAV_STATE_EMERGENCY
    if worst <= mavlink.MAV_SEVERITY_CRITICAL or failsafe:
        return mavlink.MAV_STATE_CRITICAL
    return mavlink.MAV_STATE_ACTIVE if armed else mavlink.MAV_STATE_STANDBY


def unhealthy_bits(conditions: dict[str, tuple[int, str]]) -> int:
    """The SYS_STATUS health bits the active conditions make unhealthy (CONDITION_UNHEALTHY)."""
    bits = 0
    for key in conditions:
        bits |= CONDITION_UNHEALTHY.get(key, 0)
    return bits


# --------------------------------------------------------------------------- builders

def heartbeat(v: TelemetryInputs) -> Any:
    """HEARTBEAT (R1.1-R1.4): MAV_TYPE_SUBMARINE; CUSTOM_MODE_ENABLED always, SAFETY_ARMED iff
    armed; custom_mode in the identity's layout; system_status by `system_status`."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # R1.3
    if v.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    snap = v.snapshot
    state = system_status(v.conditions, v.armed, snap is not None and bool(snap.failsafe))
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SUBMARINE, v.identity.autopilot, base, custom_mode(v.identity, v.mode), state, 3)


def sys_status(v: TelemetryInputs) -> Any:
    """SYS_STATUS (R7): PREARM_CHECK healthy iff the loop says it may arm (MAVSDK
    is_armable); GEOFENCE set in health only (there is no fence: not present, not
    enabled, and MAVProxy reports no breach); MOTOR_OUTPUTS enabled iff armed (MAVProxy's
    safety status); errors_comm = bad frames received, saturating at 65535. Active
    conditions clear their bits of CONDITION_UNHEALTHY from health; load is the loop's own
    figure (set_loop_load) when it gave one, else the snapshot's, in per-mille up to 1000."""
    snap = v.snapshot
    enabled = _SENSORS & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if v.armed:
        enabled |= mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    health = mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if snap is not None:
        if snap.nav_ok:
            health |= _NAVIGATION
        if snap.prearm_ok:
            health |= mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if not snap.failsafe:
            health |= _CONTROL
    health &= ~unhealthy_bits(v.conditions)
    fraction = v.loop_load if v.loop_load is not None else (0.0 if snap is None else snap.load)
    load = clamp_int(fraction * 1000.0, 0, 1000)
    errors = min(v.bad_frames, 65535)
    return mavlink.MAVLink_sys_status_message(
        _SENSORS, enabled, health, load, 65535, -1, -1, 0, errors, 0, 0, 0, 0)


def extended_sys_state(v: TelemetryInputs) -> Any:
    """EXTENDED_SYS_STATE: IN_AIR while armed, ON_GROUND otherwise."""
    landed = mavlink.MAV_LANDED_STATE_IN_AIR if v.armed else mavlink.MAV_LANDED_STATE_ON_GROUND
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)


def mission_current(v: TelemetryInputs) -> Any:
    """MISSION_CURRENT, as the mission protocol builds it (R6.3)."""
    return v.missions.mission_current()


def attitude(v: TelemetryInputs) -> Any:
    """ATTITUDE: roll 0, pitch theta, yaw psi wrapped to (-pi, pi], rates q, r."""
    if v.snapshot is None:
        return None
    s = v.snapshot.state
    yaw = math.remainder(s.psi, 2.0 * math.pi)
    return mavlink.MAVLink_attitude_message(v.time_boot_ms, 0.0, s.theta, yaw, 0.0, s.q, s.r)


def attitude_quaternion(v: TelemetryInputs) -> Any:
    """ATTITUDE_QUATERNION of the pitch-then-yaw attitude (no roll)."""
    if v.snapshot is None:
        return None
    s = v.snapshot.state
    ct, st = math.cos(s.theta / 2.0), math.sin(s.theta / 2.0)
    cp, sp = math.cos(s.psi / 2.0), math.sin(s.psi / 2.0)
    return mavlink.MAVLink_attitude_quaternion_message(
        v.time_boot_ms, ct * cp, -st * sp, st * cp, ct * sp, 0.0, s.q, s.r)


def ned_velocity(state: VehicleState) -> tuple[float, float, float]:
    """NED velocity [m/s] by eq (1) (autopilot.kernel.vehicle.kinematics)."""
    x_dot, y_dot, z_dot, _, _ = kinematics(state)
    return x_dot, y_dot, z_dot


def local_position_ned(v: TelemetryInputs) -> Any:
    """LOCAL_POSITION_NED: x, y, z from home [m] and the NED velocity of eq (1)."""
    if v.snapshot is None:
        return None
    s = v.snapshot.state
    vn, ve, vd = ned_velocity(s)
    return mavlink.MAVLink_local_position_ned_message(v.time_boot_ms, s.x, s.y, s.z, vn, ve, vd)


def global_position_int(v: TelemetryInputs) -> Any:
    """GLOBAL_POSITION_INT (R7): lat/lon from pymap3d around home, alt mm AMSL,
    relative_alt = -depth [mm], velocities cm/s, hdg cdeg."""
    if v.snapshot is None:
        return None
    s = v.snapshot.state
    if not all(math.isfinite(c) for c in (s.x, s.y, s.z)):
        return None
    lat, lon = ned_to_geodetic(s.x, s.y, v.home)
    vn, ve, vd = ned_velocity(s)
    hdg = clamp_int(math.degrees(s.psi) % 360.0 * 100.0, 0, 35999, 65535)
    return mavlink.MAVLink_global_position_int_message(
        v.time_boot_ms, round(lat * 1e7), round(lon * 1e7),
        round((v.home.alt - s.z) * 1000.0), round(-s.z * 1000.0),
        clamp_int(vn * 100.0, -32768, 32767), clamp_int(ve * 100.0, -32768, 32767),
        clamp_int(vd * 100.0, -32768, 32767), hdg)


def water_speed(s: VehicleState) -> float:
    """The resultant speed through the water U = sqrt(u^2 + v^2 + w^2) [m/s]."""
    return math.sqrt(s.u * s.u + s.v * s.v + s.w * s.w)


def vfr_hud(v: TelemetryInputs) -> Any:
    """VFR_HUD: airspeed = resultant water speed U, groundspeed = horizontal speed,
    throttle = |tau_u| / LIM_TAU_U in %, alt AMSL, climb = -dz/dt."""
    if v.snapshot is None:
        return None
    s = v.snapshot.state
    vn, ve, vd = ned_velocity(s)
    return mavlink.MAVLink_vfr_hud_message(
        water_speed(s), math.hypot(vn, ve), clamp_int(math.degrees(s.psi) % 360.0, 0, 359),
        clamp_int(abs(v.snapshot.tau_u) / v.gains.tau_u_max * 100.0, 0, 100), v.home.alt - s.z, -vd)


def nav_controller_output(v: TelemetryInputs) -> Any:
    """NAV_CONTROLLER_OUTPUT: nav_pitch/nav_bearing = theta_d/psi_d [deg], wp_dist [m],
    alt_error = vertical-track error z_e [m] (target altitude - altitude), aspd_error =
    U_d - U [m/s], xtrack_error = the cross-track error y_e [m]."""
    snap = v.snapshot
    if snap is None:
        return None
    bearing = clamp_int(math.degrees(math.remainder(finite_or(snap.psi_d, 0.0), 2 * math.pi)), -180, 180)
    return mavlink.MAVLink_nav_controller_output_message(
        0.0, math.degrees(snap.theta_d), bearing, bearing, clamp_int(snap.wp_dist, 0, 65535),
        snap.vertical_track, snap.speed_d - water_speed(snap.state), snap.cross_track)


def servo_output_raw(v: TelemetryInputs) -> Any:
    """SERVO_OUTPUT_RAW: servo1..3 = 1500 + 500 tau / tau_max [us] for tau_u, tau_q, tau_r
    (tau_max = LIM_TAU_U, LIM_TAU_Q, LIM_TAU_R), so 1000/2000 us are the saturations."""
    s = v.snapshot
    if s is None:
        return None
    g = v.gains
    pwm = [clamp_int(1500.0 + 500.0 * tau / limit, 1000, 2000, 1500)
           for tau, limit in ((s.tau_u, g.tau_u_max), (s.tau_q, g.tau_q_max), (s.tau_r, g.tau_r_max))]
    return mavlink.MAVLink_servo_output_raw_message(v.time_usec, 0, *pwm, 0, 0, 0, 0, 0)


def actuator_output_status(v: TelemetryInputs) -> Any:
    """ACTUATOR_OUTPUT_STATUS: actuator[0..2] = tau_u [N], tau_q, tau_r [N m], unscaled."""
    s = v.snapshot
    if s is None:
        return None
    actuator = [s.tau_u, s.tau_q, s.tau_r] + [0.0] * 29
    return mavlink.MAVLink_actuator_output_status_message(v.time_usec, 0b111, actuator)


def home_position(v: TelemetryInputs) -> Any:
    """HOME_POSITION (R1.6): lat/lon 1e7, alt mm AMSL; local position of home is 0."""
    h = v.home
    return mavlink.MAVLink_home_position_message(
        round(h.lat * 1e7), round(h.lon * 1e7), round(h.alt * 1000.0), 0.0, 0.0, 0.0,
        [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, v.time_usec)


def autopilot_version(v: TelemetryInputs) -> Any:
    """AUTOPILOT_VERSION (R1.5): capabilities include MISSION_INT."""
    zeros = [0] * 8
    return mavlink.MAVLink_autopilot_version_message(
        CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, zeros, zeros, zeros, 0, 0, v.sysid)


Builder = Callable[[TelemetryInputs], Any]
BUILDERS: dict[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: nav_controller_output,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: actuator_output_status,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
}


# --------------------------------------------------------------------------- stream intervals

class _Stream:
    __slots__ = ("default", "interval", "due")

    def __init__(self, default: float | None) -> None:
        self.default = default
        self.interval = default
        self.due = 0.0


class StreamTable:
    """Each message's stream interval [s] (None: only on request) and when it is next due."""

    def __init__(self, defaults: dict[int, float | None] = DEFAULT_INTERVALS) -> None:
        # in the order of BUILDERS: what is due at once goes out in that order
        order = [*BUILDERS, *(msg_id for msg_id in defaults if msg_id not in BUILDERS)]
        self._streams = {msg_id: _Stream(defaults[msg_id]) for msg_id in order if msg_id in defaults}

    def produces(self, msg_id: int) -> bool:
        return msg_id in self._streams

    def interval(self, msg_id: int) -> float | None:
        return self._streams[msg_id].interval

    def set_interval(self, msg_id: int, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL's param2 [us]: -1 = off, 0 = default, else at most every
        MIN_INTERVAL; due at once. ValueError (nothing changes) for any other value, or for
        turning HEARTBEAT off or slower than 1 Hz (R1.2: clients drop a vehicle whose heartbeats
        are more than 3 s apart)."""
        stream = self._streams[msg_id]
        if not math.isfinite(interval_us) or interval_us < -1.0:
            raise ValueError(f"SET_MESSAGE_INTERVAL param2 = {interval_us!r} us is not -1, 0 "
                             "or a positive interval")
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and (interval_us == -1.0 or interval_us > 1e6):
            raise ValueError("SET_MESSAGE_INTERVAL: HEARTBEAT cannot be turned off or slowed below 1 Hz")
        if interval_us == -1.0:
            stream.interval = None
        elif interval_us == 0.0:
            stream.interval = stream.default
        else:
            stream.interval = max(interval_us * 1e-6, MIN_INTERVAL)
        stream.due = 0.0

    def due(self, now: float) -> list[int]:
        """The messages due at `now` [s], in table order; each is then due one interval later
        (or one interval from now, after a stall or at the first send: no burst)."""
        out = []
        for msg_id, stream in self._streams.items():
            if stream.interval is None or now < stream.due - 1e-6:  # float time stamps
                continue
            stream.due += stream.interval
            if stream.due <= now:
                stream.due = now + stream.interval
            out.append(msg_id)
        return out
