"""The MAVLink vehicle: what ground stations talk to (docs/mavlink-clients.md R1-R9, R11).

The control loop owns one `MavlinkVehicle` and, once per iteration, in its own thread:

1. ``events = vehicle.poll(now)`` reads every pending datagram or packet, answers it
   (commands, mission and parameter protocols, MAVFTP NAK), runs the upload retries and
   sends the telemetry that is due. It never blocks (unless given ``wait``) and never raises
   on bad input. It returns the `VehicleEvent`s since the last poll, in order.
2. ``vehicle.update_telemetry(TelemetrySnapshot(...))`` hands over the navigation state and
   control outputs; they go out at the rates of `DEFAULT_INTERVALS` (adjustable by the
   ground station with SET_MESSAGE_INTERVAL, or once with REQUEST_MESSAGE).
3. As the mission progresses: ``set_current_item(seq)`` when a leg of item seq begins,
   ``item_reached(seq)`` when an item completes, ``mission_finished()`` at the end; and
   ``statustext(severity, text)`` for anything the operator should read.
4. Health: ``set_condition(key, severity, text)`` while something the vehicle cannot do holds
   (every step is fine: it is announced once, and again only when its severity changes),
   ``clear_condition(key, text)`` when its cause is gone (docs/health.md). HEARTBEAT
   system_status and the SYS_STATUS health bits follow the active `conditions`.

Events (what changed; the loop reacts on the next iteration), one per cause:
* `ArmedChanged(armed)`, `ModeChanged(mode, previous)`.
* `MissionStart(first, last)`: fly items first..last from where the vehicle is now (build
  the plan with `vehicle.plan(start, first, last)`); sent on MISSION_START and on entering
  AUTO (from the current item, or from the start once the mission is complete). Under the
  generic identity AUTO may be entered disarmed: fly once armed.
* `CurrentItemSet(seq)`: a ground station jumped to item seq (MISSION_SET_CURRENT or
  DO_SET_MISSION_CURRENT). In AUTO, fly from seq now (rebuild the plan); otherwise it is
  where AUTO will start.
* `MissionReplaced(mission)`: a new (or cleared) mission; in AUTO the vehicle also goes to
  POSHOLD, and the new mission is flown only after a new start.
* `SpeedChange(speed)`: DO_CHANGE_SPEED command, speed [m/s] or None = back to NAV_SPEED.
* `ManualInput(x, y, z, r, buttons, time)`: MANUAL_CONTROL (also kept in `vehicle.manual`).
* `ParamChanged(name, value)`: read `vehicle.params.gains()` / `config()` again.
Changes the vehicle makes by itself (AUTO -> MANUAL on disarm, AUTO -> POSHOLD at the end
of a mission or when the mission is replaced in flight) are reported the same way. Disarming
also clears the mission progress (NOT_STARTED, current item = the first one flown): arming
again and entering AUTO flies the mission from its start, from where the vehicle is.

Rules it enforces (R-numbers of docs/mavlink-clients.md):
* HEARTBEAT from compid 1, MAV_TYPE_SUBMARINE, MAVLink 2, 1 Hz and again at once after
  arming, disarming or a mode change; CUSTOM_MODE_ENABLED always, SAFETY_ARMED iff armed
  (R1.1-R1.3). Modes per identity: `autopilot.modes` (R1.4, R3).
* Messages addressed to another system or component are ignored (R1.7, R11.3); every
  COMMAND_LONG / COMMAND_INT for this vehicle gets exactly one COMMAND_ACK, to the
  sender's sysid/compid and address (R2.1, R2.2). NaN means "not set" in unused params,
  and a used param must be finite (R2.3). Refusals also say why in a STATUSTEXT.
* AUTO is never reported while disarmed under the ardusub identity: entering AUTO needs
  the vehicle armed there, and disarming leaves AUTO for MANUAL under both identities
  (R3.4). MAV_CMD_MISSION_START works under both identities (R3.1).
* Every UDP datagram is parsed on its own by a fresh parser (R11.2); bad bytes are counted
  in `stats`, at most `MAX_DATAGRAMS` datagrams per link and `MAX_FRAMES` frames per datagram
  are handled per poll, so heartbeats keep going under a flood (R1.2, R11.1).

Connections: any pymavlink connection string. ``udpin:HOST:PORT`` listens,
``udpout:HOST:PORT`` sends to a ground station that listens (as ArduPilot SITL does); both
are served by this module's own sockets. Every other string (tcp:, tcpin:, serial devices,
...) is opened with `pymavlink.mavutil.mavlink_connection` and its bytes are parsed here as
a stream. Replies go to the address a request came from; telemetry goes to every udpout
target and every address heard from in the last `PEER_TIMEOUT` seconds, so several ground
stations can be connected at once. Defaults: `DEFAULT_CONNECTIONS`, loopback only.

Signing (R10): with `signing_key` every frame sent is signed, and only frames with a valid
signature and a fresh timestamp are obeyed (`link.mavlink.signing`, which verifies before it
advances a stream's timestamp); unsigned HEARTBEAT and RADIO_STATUS pass; rejections are counted
in `stats["signature_rejected"]`. SETUP_SIGNING is honoured when signed with the current key or
received on one of `trusted_links`.

Not implemented: fence and rally items (R4.6: UNSUPPORTED),
guided-mode targets (GUIDED is a mode the loop may give a meaning to).
"""

from __future__ import annotations

import logging
import math
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.vehicle import kinematics
from autopilot.mission import (
    Home,
    Mission,
    MissionPlan,
    MissionStore,
    build_plan,
    ned_to_geodetic,
)
from autopilot.mission_protocol import (
    ACTIVE,
    COMPLETE,
    NOT_STARTED,
    PAUSED,
    CurrentItemSet,
    MissionProtocol,
    MissionReplaced,
    Notice,
    Outgoing,
    Peer,
)
from autopilot.modes import (
    Identity,
    Mode,
    custom_mode,
    mode_from_do_set_mode,
    mode_from_set_mode,
    whole_number,
)
from autopilot.param_store import ParamStore, handle_param_message
from autopilot.params import PARAMS_BY_NAME
from autopilot.path import Vec3
from autopilot.persist import DurableWriter, atomic_write, encode_document, read_document
from link.mavlink.signing import SignatureChecker, carries_signature, enable_outgoing
from link.wire import VehicleState

log = logging.getLogger(__name__)

DEFAULT_CONNECTIONS = ("udpout:127.0.0.1:14550", "udpin:127.0.0.1:14551")
COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # R1.1: MAVSDK only sees compid 1 as an autopilot
FORCE_MAGIC = (21196.0, 2989.0)  # COMPONENT_ARM_DISARM param2: force (R2.4)
MAX_DATAGRAMS = 256  # per link and poll
MAX_FRAMES = 32  # per datagram
MAX_READ = 4096  # bytes per datagram / stream read (a MAVLink frame is at most 280)
PEER_TIMEOUT = 15.0  # s: stream telemetry to an address heard from this recently
MAX_PEERS = 16  # per link
RECEIVE_BUDGET_S = 0.004  # wall seconds of MAVLink input handling per poll (_receive)
MIN_INTERVAL = 0.01  # s: fastest rate a ground station can ask for
STATUSTEXT_LEN = 50
CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # autopilot/param_store.decode_param_value
                | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)  # R1.5
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | mavlink.FIRMWARE_VERSION_TYPE_DEV
SIGNING_FILE = "signing.json"  # in state_dir: the signing timestamp kept across restarts
SIGNING_SCHEMA = "auv-autopilot/signing"
WRITER_CLOSE_TIMEOUT = 5.0  # [s] close() waits this long for state files being written
SIGNING_SAVE_INTERVAL = 1.0  # s between saves of it (while signed frames arrive)
TEXT_RATE = 10.0  # STATUSTEXT per second below CRITICAL, on average
TEXT_BURST = 20  # and at most this many at once
MISSION_END_MODE = Mode.POSHOLD  # R3.4: a non-mission mode once the mission is over
DISARM_MODE = Mode.MANUAL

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
# Rerun event level of a MAV_SEVERITY_* (link.rerun_sink.LEVELS)
_EVENT_LEVEL = {mavlink.MAV_SEVERITY_EMERGENCY: "CRITICAL", mavlink.MAV_SEVERITY_ALERT: "CRITICAL",
                mavlink.MAV_SEVERITY_CRITICAL: "CRITICAL", mavlink.MAV_SEVERITY_ERROR: "ERROR",
                mavlink.MAV_SEVERITY_WARNING: "WARN"}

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


# --------------------------------------------------------------------------- loop interface

@dataclass(frozen=True)
class TelemetrySnapshot:
    """What the control loop knows, handed over with `update_telemetry`.

    time [s] on the loop's clock; x, y, z [m] NED position from home, z = depth; theta, psi
    [rad] pitch and yaw; u, v, w [m/s] body surge, sway, heave; q, r [rad/s] body pitch and
    yaw rates; speed_d [m/s] desired resultant speed U_d; theta_d, psi_d [rad] desired pitch
    and yaw (eq 18); cross_track [m] signed horizontal cross-track error y_e and
    vertical_track [m] vertical-track error z_e (positive when the vehicle is below the
    path) of eq (9); wp_dist [m] distance to the end of the current leg; tau_u [N], tau_q,
    tau_r [N m] actuator commands; nav_ok: navigation state fresh; prearm_ok /
    prearm_reason: may the vehicle arm, and why not; failsafe: non-empty (a short reason)
    while a failsafe is active; load: fraction of the control period used.
    NaN marks a value the loop does not have (not in AUTO, for instance).
    """

    time: float
    x: float
    y: float
    z: float
    theta: float
    psi: float
    u: float
    v: float
    w: float
    q: float
    r: float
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
class ArmedChanged:
    armed: bool


@dataclass(frozen=True)
class ModeChanged:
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
    name: str
    value: float


VehicleEvent = (ArmedChanged | ModeChanged | MissionStart | CurrentItemSet | MissionReplaced
                | SpeedChange | ManualInput | ParamChanged)


# --------------------------------------------------------------------------- links

class _Refused(Exception):
    """A command refused with `result` (DENIED by default); str() is told to the operator."""

    def __init__(self, text: str, result: int = mavlink.MAV_RESULT_DENIED) -> None:
        super().__init__(text)
        self.result = result


def _host_port(text: str, spec: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"connection {spec!r}: expected HOST:PORT after the scheme")
    return host, int(port)


class _UdpLink:
    """A UDP socket: bound (udpin) and/or with a fixed target (udpout). Loopback by default."""

    stream = False

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.targets: list[tuple[str, int]] = []
        scheme, _, rest = spec.partition(":")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if scheme in ("udpin", "udp"):
                self.sock.bind(_host_port(rest, spec))
            else:
                host, port = _host_port(rest, spec)
                target = (socket.gethostbyname(host), port)
                self.targets.append(target)
                local = "127.0.0.1" if target[0].startswith("127.") else "0.0.0.0"
                self.sock.bind((local, 0))
            self.sock.setblocking(False)
        except OSError:
            self.sock.close()
            raise

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> Iterator[tuple[bytes, Any]]:
        """The waiting datagrams, read one at a time as they are asked for (what is not asked
        for stays in the socket for the next poll)."""
        for _ in range(MAX_DATAGRAMS):
            try:
                data, address = self.sock.recvfrom(MAX_READ)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send
                return
            yield data, address

    def send(self, data: bytes, address: Any) -> None:
        self.sock.sendto(data, address)

    def close(self) -> None:
        self.sock.close()


class _StreamLink:
    """Any other pymavlink connection (tcp:, tcpin:, serial ...): bytes parsed as a stream."""

    stream = True
    targets = (None,)

    def __init__(self, spec: str, sysid: int) -> None:
        from pymavlink import mavutil

        self.spec = spec
        self.conn = mavutil.mavlink_connection(spec, source_system=sysid,
                                               source_component=COMPID, autoreconnect=True)
        self.parser = _new_parser()

    @property
    def local_address(self) -> Any:
        return None

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def receive(self) -> Iterator[tuple[bytes, Any]]:
        for _ in range(MAX_DATAGRAMS):
            try:
                data = self.conn.recv(MAX_READ)
            except OSError:
                return
            if not data:
                return
            yield (data if isinstance(data, bytes) else bytes(data, "latin-1"), None)

    def send(self, data: bytes, address: Any) -> None:
        self.conn.write(data)

    def close(self) -> None:
        self.conn.close()


def _new_parser() -> mavlink.MAVLink:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser


def _finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default


def _index(value: float, name: str) -> int:
    """A command param that carries a non-negative integer (seq, message id)."""
    try:
        return whole_number(value, name)
    except ValueError as exc:
        raise _Refused(str(exc)) from None


def _clamp_int(value: float, low: int, high: int, default: int = 0) -> int:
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


# --------------------------------------------------------------------------- the vehicle

class _Stream:
    __slots__ = ("builder", "default", "interval", "due")

    def __init__(self, builder: Callable[[], Any], default: float | None) -> None:
        self.builder = builder
        self.default = default
        self.interval = default
        self.due = 0.0


class MavlinkVehicle:
    """The vehicle side of MAVLink for the control loop (see the module docstring).

    connections: one pymavlink connection string or several; identity: "ardusub" (default)
    or "generic" (R3.3); sysid: MAVLink system id (compid is always 1); state_dir: where the
    mission and parameters are persisted (None: nowhere); home: Home or (lat, lon, alt_amsl)
    [deg, deg, m]; params: the ParamStore (default: a new one over state_dir); clock: seconds,
    used when poll() is not given `now` (inject a fake clock in tests).
    """

    def __init__(self, connections: str | Sequence[str] = DEFAULT_CONNECTIONS, *,
                 identity: Identity | str = Identity.ARDUSUB, sysid: int = 1,
                 state_dir: Path | None = None, home: Home | tuple[float, float, float],
                 params: ParamStore | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 signing_key: bytes | None = None, trusted_links: Sequence[int] = ()) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid {sysid} must be within 1..255")
        self.identity = Identity(identity)
        self.sysid = sysid
        self.home = home if isinstance(home, Home) else Home(*home)
        # state files are written on a thread of their own; replies wait until they are durable
        self._writer = DurableWriter() if state_dir is not None else None
        self._held_params: dict[int, tuple[Peer, int]] = {}  # writer ticket -> who asked, param index
        self.params = params if params is not None else ParamStore(state_dir, writer=self._writer)
        self._clock = clock
        self._boot = self._now = clock()
        self.missions = MissionProtocol(MissionStore(state_dir, writer=self._writer), home=self.home,
                                        config=self.params.config,
                                        home_is_item0=self.identity.home_is_item0)
        self._armed = False
        self._mode = Mode.MANUAL
        self._snapshot: TelemetrySnapshot | None = None
        self.manual: ManualInput | None = None  # the latest MANUAL_CONTROL
        self.stats: dict[str, int] = dict.fromkeys(
            ("datagrams", "messages", "bad_frames", "unknown_messages", "ignored",
             "handler_errors", "send_errors", "telemetry_errors", "dropped_frames", "signature_rejected",
             "statustext_suppressed", "budget_exhausted"), 0)
        self._conditions: dict[str, tuple[int, str]] = {}
        self.loop_load: float | None = None  # the control loop's own figure (set_loop_load)
        self._telemetry = None  # a RerunTelemetry: conditions also go there as events
        self.tlog = None  # a link.mavlink.tlog.TelemetryLog: every packet sent and received is logged there
        self._text_tokens = float(TEXT_BURST)
        self._text_time: float | None = None
        self._texts_suppressed = 0
        # R10: with a key, everything sent is signed and only verified frames are obeyed
        self._signing_path = None if state_dir is None else Path(state_dir) / SIGNING_FILE
        self._signing_saved = -math.inf
        self._signing_mark = 0  # the high-water mark last persisted
        self.signing: SignatureChecker | None = None
        self.trusted_links = frozenset(trusted_links)
        self.last_gcs_heartbeat: float | None = None
        self._events: list[VehicleEvent] = []
        self._urgent: dict[int, None] = {}  # message ids to send at the next _flush, in order
        self._texts: list[tuple[int, str]] = []
        self._greeted: set[tuple[tuple[int, int], Any]] = set()  # GCS (ids, address) already told
        self._greeted_at = -math.inf
        self._storage_problems = [p for p in (self.missions.store.load_problem, self.params.load_problem) if p]
        for problem in self._storage_problems:  # logged now, announced at the first poll
            self._queue_text(mavlink.MAV_SEVERITY_WARNING, problem)
        if signing_key is not None:
            self.signing = SignatureChecker(signing_key, floor=self._signing_floor())
        self._statustext_id = 0
        self._encoders: dict[tuple[int, Any], mavlink.MAVLink] = {}
        self._peers: list[dict[Any, float]] = []
        self._verified_peers: list[set[Any]] = []  # per link: peers whose signed frames were verified
        self._streams = self._make_streams()
        self._links: list[_UdpLink | _StreamLink] = []
        specs = [connections] if isinstance(connections, str) else list(connections)
        try:
            for spec in specs:
                if spec.split(":", 1)[0] in ("udpin", "udp", "udpout"):
                    self._links.append(_UdpLink(spec))
                else:
                    self._links.append(_StreamLink(spec, sysid))
                self._peers.append({})
                self._verified_peers.append(set())
        except BaseException:
            self.close()
            raise

    # ----------------------------------------------------------------- properties

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def clock(self) -> Callable[[], float]:
        """The clock given at construction (the time base of `poll` and ManualInput.time)."""
        return self._clock

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def mission(self) -> Mission:
        return self.missions.mission

    @property
    def current_item(self) -> int:
        return self.missions.current

    @property
    def mission_state(self) -> int:
        """MISSION_STATE_* as streamed in MISSION_CURRENT."""
        return self.missions.mission_state()

    @property
    def conditions(self) -> dict[str, tuple[int, str]]:
        """Active health conditions: {key: (MAV_SEVERITY_*, text)} (a copy)."""
        return dict(self._conditions)

    @property
    def local_addresses(self) -> list[Any]:
        """Bound (host, port) of each link (None for stream links), in connection order."""
        return [link.local_address for link in self._links]

    # ----------------------------------------------------------------- loop calls

    def poll(self, now: float | None = None, wait: float = 0.0) -> list[VehicleEvent]:
        """Handle all pending input, run timeouts, send due telemetry; return new events.

        now [s]: the current time on the vehicle's clock (default: clock()). With wait > 0,
        keep handling input as it arrives for up to `wait` seconds (a loop can spend its idle
        time here instead of sleeping; later times are taken from the clock).
        """
        now = self._now = self._clock() if now is None else now
        self._receive(now)
        deadline = self._clock() + wait
        while wait > 0.0:
            remaining = deadline - self._clock()
            if remaining <= 0.0 or not self._wait_readable(remaining):
                break
            now = self._now = self._clock()
            self._receive(now)
        self._settle_writes()
        self._send_many(self.missions.tick(now))
        self._react_to_missions()
        self._send_due(now)
        self._flush()
        events, self._events = self._events, []
        return events

    @property
    def telemetry(self) -> Any:
        return self._telemetry

    @telemetry.setter
    def telemetry(self, sink: Any) -> None:
        """Where conditions go as Rerun events; a state file that could not be loaded is told
        there at once (issue 12: corrupt storage says so loudly, not only in STATUSTEXT)."""
        self._telemetry = sink
        for problem in self._storage_problems if sink is not None else ():
            self._event(mavlink.MAV_SEVERITY_WARNING, problem)

    def _event(self, severity: int, text: str) -> None:
        """`text` as a Rerun event, if there is a sink."""
        if self._telemetry is None:
            return
        try:
            self._telemetry.event(self._now, text, _EVENT_LEVEL.get(severity, "INFO"))
        except Exception:  # noqa: BLE001 - a telemetry sink must never stop the vehicle
            log.warning("cannot log the event to Rerun", exc_info=True)

    def settle_storage(self, timeout: float = WRITER_CLOSE_TIMEOUT) -> bool:
        """Wait (up to `timeout` [s]) for the state files being written and send what waited
        for them; True if nothing is left to write. A loop never needs this (each poll sends
        what is durable by then); a caller that must know a reply went out does."""
        idle = self._writer is None or self._writer.idle(timeout)
        self._settle_writes()
        self._flush()
        return idle

    def _settle_writes(self) -> None:
        """Answer what waited for the state writer: PARAM_VALUE for each set, MISSION_ACK for
        each upload or clear, now that their files are durable (or the failure, with the value
        or mission unchanged)."""
        if self._writer is None:
            return
        for ticket, error in self._writer.completed():
            if self.params.settle(ticket, error):
                peer, index = self._held_params.pop(ticket)
                name = self.params.specs[index].name
                self._reply(peer, self.params.param_value(index))
                if error is None:
                    self._events.append(ParamChanged(name, self.params.value(name)))
                else:
                    self._queue_text(mavlink.MAV_SEVERITY_ERROR, f"param {name} not saved ({error}); value unchanged")
                continue
            replies = self.missions.settle(ticket, error)
            if replies is not None:
                self._send_many(replies)
            elif error is not None:  # the signing timestamp, saved without an answer
                log.warning("signing timestamp not saved: %s", error)
                self._writer.resume(self._signing_path)

    def update_telemetry(self, snapshot: TelemetrySnapshot) -> None:
        """Latest navigation state and control outputs (sent at the stream rates)."""
        self._snapshot = snapshot

    def statustext(self, severity: int, text: str) -> None:
        """Send STATUSTEXT (MAV_SEVERITY_*) to every ground station; long text is chunked."""
        self._queue_text(severity, text)
        self._flush()

    def set_condition(self, key: str, severity: int, text: str) -> None:
        """Condition `key` holds (MAV_SEVERITY_* `severity`, operator's `text`); call it every
        step while it does. Announced (STATUSTEXT at that severity, an extra HEARTBEAT and
        SYS_STATUS, a Rerun event) when it becomes active or its severity changes; a new text
        alone is kept, not announced. STATUSTEXT goes through the rate limit, which never holds
        back CRITICAL or worse."""
        if not 0 <= severity <= mavlink.MAV_SEVERITY_DEBUG:
            raise ValueError(f"condition {key!r}: severity {severity!r} is not a MAV_SEVERITY_* (0..7)")
        previous = self._conditions.get(key)
        self._conditions[key] = (severity, text)
        if previous is None or previous[0] != severity:
            self._announce_condition(severity, text)

    def clear_condition(self, key: str, text: str) -> None:
        """Condition `key` no longer holds: announce the recovery (MAV_SEVERITY_NOTICE, `text`)
        the same way; nothing happens if it was not active."""
        if self._conditions.pop(key, None) is not None:
            self._announce_condition(mavlink.MAV_SEVERITY_NOTICE, text)

    def _greet(self) -> None:
        """A ground station not heard before (its first HEARTBEAT, at most one greeting a
        second): tell it what is wrong now (the active conditions, a state file that could not
        be loaded), as it missed the first announcement."""
        for problem in self._storage_problems:
            self._queue_text(mavlink.MAV_SEVERITY_WARNING, problem)
        for severity, text in self._conditions.values():
            self._queue_text(severity, text)

    def _announce_condition(self, severity: int, text: str) -> None:
        self._heartbeat_now()
        self._send_now(mavlink.MAVLINK_MSG_ID_SYS_STATUS)
        self._queue_text(severity, text)
        self._event(severity, text)
        self._flush()

    def set_loop_load(self, fraction: float) -> None:
        """The control loop's load: its own work over its period (1.0 = the whole period),
        shown in SYS_STATUS.load in per-mille (clamped to 0..1000); it replaces the
        snapshot's `load`."""
        self.loop_load = fraction

    def _queue_text(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT, at most TEXT_RATE per second (bursts of TEXT_BURST) below
        MAV_SEVERITY_CRITICAL: a flood of refusable packets must not flood every ground
        station (and the log) in turn; what is held back is counted and announced."""
        now = self._now
        if self._text_time is not None:
            self._text_tokens = min(TEXT_BURST, self._text_tokens + (now - self._text_time) * TEXT_RATE)
        self._text_time = now
        if severity > mavlink.MAV_SEVERITY_CRITICAL:
            if self._text_tokens < 1.0:
                self._texts_suppressed += 1
                self.stats["statustext_suppressed"] += 1
                log.debug("statustext suppressed: %s", text)
                return
            self._text_tokens -= 1.0
        if self._texts_suppressed:
            held, self._texts_suppressed = self._texts_suppressed, 0
            self._texts.append((mavlink.MAV_SEVERITY_NOTICE, f"{held} messages suppressed (rate limit)"))
        log.log(logging.WARNING if severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO,
                "statustext: %s", text)
        self._texts.append((severity, text))

    def _flush(self) -> None:
        """Send what a change caused (extra HEARTBEAT, MISSION_CURRENT, then STATUSTEXT):
        after the replies to the message being handled, so a COMMAND_ACK comes first."""
        urgent, self._urgent = self._urgent, {}
        for msg_id in urgent:
            msg = self._build(msg_id)
            if msg is not None:
                self._broadcast(msg)
        texts, self._texts = self._texts, []
        for severity, text in texts:
            self._send_statustext(severity, text)

    def _send_statustext(self, severity: int, text: str) -> None:
        raw = text.encode("ascii", errors="replace")[:4 * STATUSTEXT_LEN]
        if len(raw) <= STATUSTEXT_LEN:
            self._broadcast(mavlink.MAVLink_statustext_message(severity, raw, 0, 0))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")  # an unterminated last chunk needs an empty one after it
        for seq, chunk in enumerate(chunks):
            self._broadcast(mavlink.MAVLink_statustext_message(
                severity, chunk, self._statustext_id, seq))

    def set_current_item(self, seq: int) -> None:
        """The loop now flies item `seq`: MISSION_CURRENT goes out at once if it changed."""
        if seq != self.missions.current and self.missions.set_current(seq):
            self._send_mission_current()
            self._flush()

    def item_reached(self, seq: int) -> None:
        """Item `seq` is complete: MISSION_ITEM_REACHED(seq) to every ground station (R6.3)."""
        self._send(self.missions.item_reached(seq))

    def mission_finished(self) -> None:
        """The last item is complete: mission COMPLETE, and AUTO -> MISSION_END_MODE (R3.4)."""
        self.missions.progress = COMPLETE
        if self._mode is Mode.AUTO:
            self._apply_mode(MISSION_END_MODE)
        self._send_mission_current()
        self.statustext(mavlink.MAV_SEVERITY_INFO, "mission complete")  # flushes

    def set_mode(self, mode: Mode, reason: str = "") -> bool:
        """Change mode on the loop's own account (a failsafe, say); False if refused.

        Entering AUTO follows the same rules as a ground station's request (a mission to fly;
        armed under ardusub) and starts the mission at the current item.
        """
        try:
            self._request_mode(mode)
        except _Refused as exc:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"mode {mode.value} refused: {exc}")
            return False
        if reason:
            self._queue_text(mavlink.MAV_SEVERITY_WARNING, f"mode {mode.value}: {reason}")
        self._flush()
        return True

    def disarm(self, reason: str = "") -> None:
        """Disarm on the loop's own account (leaves AUTO, R3.4)."""
        self._set_armed(False)
        if reason:
            self._queue_text(mavlink.MAV_SEVERITY_WARNING, f"disarmed: {reason}")
        self._flush()

    def plan(self, start: Vec3, first: int | None = None, last: int | None = None) -> MissionPlan:
        """`autopilot.mission.build_plan` for the active mission with this vehicle's home,
        identity, NAV_SPEED and limits (a DO_CHANGE_SPEED *command* is the loop's to apply:
        it arrives as a SpeedChange event)."""
        return build_plan(self.mission, start=start, home=self.home,
                          default_speed=self.params.gains().speed,
                          home_is_item0=self.identity.home_is_item0,
                          config=self.params.config(), first=first, last=last)

    def close(self) -> None:
        """Finish the state files being written, send what waited for them, close the links."""
        if self._writer is not None:
            if not self._writer.close(timeout=WRITER_CLOSE_TIMEOUT):
                log.warning("state files still being written after %.0f s at close", WRITER_CLOSE_TIMEOUT)
            self._settle_writes()
            self._flush()
        for link in self._links:
            try:
                link.close()
            except OSError:
                pass
        self._links = []

    def __enter__(self) -> MavlinkVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- receive

    def _wait_readable(self, timeout: float) -> bool:
        fds = [fd for fd in (link.fileno() for link in self._links) if fd is not None]
        if not fds:
            return False
        try:
            readable, _, _ = select.select(fds, [], [], timeout)
        except (OSError, ValueError):
            return False
        return bool(readable)

    def _receive(self, now: float) -> None:
        """Handle waiting input for at most RECEIVE_BUDGET_S of work (each link gets a turn), as
        ArduPilot's scheduler gives each task a budget: a flood (600 PARAM_SETs, each saved to
        disk before it is answered) waits in the sockets for the next polls instead of holding
        the control loop (issue 12: a 2.6 s HEARTBEAT gap and a lost plant)."""
        share = RECEIVE_BUDGET_S / max(1, len(self._links))
        for index, link in enumerate(self._links):
            started = time.perf_counter()
            for data, address in link.receive():
                self.stats["datagrams"] += 1
                parser = link.parser if link.stream else _new_parser()  # R11.2
                self._parse(parser, data, index, address, now)
                if time.perf_counter() - started > share:
                    self.stats["budget_exhausted"] += 1
                    break

    def _parse(self, parser: mavlink.MAVLink, data: bytes, link: int, address: Any,
               now: float) -> None:
        try:
            msg = parser.parse_char(data)
            frames = 0
            while msg is not None:
                frames += 1
                if frames > MAX_FRAMES and not self._links[link].stream:
                    self.stats["dropped_frames"] += 1
                    return
                if self.tlog is not None and msg.get_type() != "BAD_DATA":
                    self.tlog.packet(msg.get_msgbuf())
                self._dispatch(msg, link, address, now)
                msg = parser.parse_char(b"")
        except Exception:  # noqa: BLE001 - hostile bytes must never stop the loop (R11.1)
            self.stats["bad_frames"] += 1
            log.debug("unparsable data from %s", address, exc_info=True)
            if self._links[link].stream:
                self._links[link].parser = _new_parser()

    def _dispatch(self, msg: Any, link: int, address: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats["bad_frames"] += 1
            return
        if kind.startswith("UNKNOWN_"):
            self.stats["unknown_messages"] += 1
            return
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if sysid == self.sysid and compid == COMPID:
            return  # our own traffic echoed back
        if self.signing is not None:
            refused = self.signing.check(msg)
            if refused is not None and not (kind == "SETUP_SIGNING" and link in self.trusted_links):
                self.stats["signature_rejected"] += 1
                log.debug("%s from %s refused: %s", kind, address, refused)
                return
            self._save_signing(now)
        self.stats["messages"] += 1
        self._remember(link, address, now, signed=self.signing is not None and carries_signature(msg))
        if not self._for_me(msg):
            self.stats["ignored"] += 1
            return
        handler = self._handlers.get(kind)
        if handler is None:
            return
        peer = Peer(sysid, compid, (link, address))
        try:
            handler(self, msg, peer, now)
        except Exception:  # noqa: BLE001 - a bug in one handler must not stop the loop
            self.stats["handler_errors"] += 1
            log.exception("error handling %s from %s", kind, address)
        self._flush()

    def _for_me(self, msg: Any) -> bool:
        """R1.7, R11.3: target_system in {own, 0}, target_component in {1, 0}."""
        target_system = getattr(msg, "target_system", None)
        if target_system is None:
            target_system = getattr(msg, "target", None)  # MANUAL_CONTROL
        if target_system is not None and target_system not in (0, self.sysid):
            return False
        target_component = getattr(msg, "target_component", None)
        return target_component is None or target_component in (0, COMPID)

    def _remember(self, link: int, address: Any, now: float, signed: bool = False) -> None:
        """Stream telemetry to `address` from now on. Over MAX_PEERS, the stalest unsigned peer
        goes first: with signing on, unsigned senders (allowed HEARTBEATs) never take a slot from
        a station whose frames were verified (issue 12: 20 such sockets blinded a signed GCS)."""
        peers, verified = self._peers[link], self._verified_peers[link]
        if signed:
            verified.add(address)
        peers[address] = now
        if len(peers) > MAX_PEERS:
            unsigned = [a for a in peers if a not in verified]
            stalest = min(unsigned or peers, key=peers.__getitem__)
            del peers[stalest]
            verified.discard(stalest)

    # ----------------------------------------------------------------- send

    def _encoder(self, link: int, address: Any) -> mavlink.MAVLink:
        key = (link, address)
        encoder = self._encoders.get(key)
        if encoder is None:
            if len(self._encoders) > 4 * MAX_PEERS * max(1, len(self._links)):
                self._encoders.clear()
            encoder = self._encoders[key] = mavlink.MAVLink(None, self.sysid, COMPID)
            if self.signing is not None:
                enable_outgoing(encoder, self.signing.key, link_id=link % 256, timestamp=self.signing.timestamp)
        return encoder

    def _send_to(self, msg: Any, link: int, address: Any, logged: bool = True) -> None:
        encoder = self._encoder(link, address)
        try:
            data = msg.pack(encoder)
        except (struct.error, TypeError, ValueError):  # a value that does not fit its field
            self.stats["telemetry_errors"] += 1
            log.warning("cannot pack %s", msg.get_type(), exc_info=True)
            return
        encoder.seq = (encoder.seq + 1) % 256
        if logged and self.tlog is not None:
            self.tlog.packet(data)
        try:
            self._links[link].send(data, address)
        except OSError:
            self.stats["send_errors"] += 1

    def _destinations(self, now: float) -> list[tuple[int, Any]]:
        out: list[tuple[int, Any]] = []
        for index, link in enumerate(self._links):
            seen = {a for a, t in self._peers[index].items() if now - t <= PEER_TIMEOUT}
            for address in [*link.targets, *sorted(seen - set(link.targets), key=str)]:
                out.append((index, address))
        return out

    def _broadcast(self, msg: Any) -> None:
        for index, (link, address) in enumerate(self._destinations(self._now)):
            self._send_to(msg, link, address, logged=index == 0)  # the .tlog holds each message once

    def _send(self, out: Outgoing) -> None:
        if out.to is None:
            self._broadcast(out.msg)
        else:
            link, address = out.to.address
            if link < len(self._links):
                self._send_to(out.msg, link, address)

    def _send_many(self, outs: list[Outgoing]) -> None:
        for out in outs:
            self._send(out)

    def _reply(self, peer: Peer, msg: Any) -> None:
        self._send(Outgoing(msg, peer))

    # ----------------------------------------------------------------- telemetry

    def _make_streams(self) -> dict[int, _Stream]:
        builders: dict[int, Callable[[], Any]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._msg_heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._msg_sys_status,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._msg_extended_sys_state,
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: self.missions.mission_current,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._msg_attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._msg_attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._msg_local_position,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._msg_global_position,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: self._msg_vfr_hud,
            mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self._msg_nav_controller,
            mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._msg_servo_output,
            mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._msg_actuator_output,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._msg_home_position,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._msg_autopilot_version,
        }
        return {msg_id: _Stream(builder, DEFAULT_INTERVALS[msg_id])
                for msg_id, builder in builders.items()}

    def _build(self, msg_id: int) -> Any:
        """Message `msg_id` from the latest snapshot, None if there is no data for it; a
        snapshot value that breaks a builder is counted, never raised out of poll()."""
        try:
            return self._streams[msg_id].builder()
        except (ArithmeticError, ValueError, TypeError):
            self.stats["telemetry_errors"] += 1
            log.warning("cannot build message %d from the snapshot", msg_id, exc_info=True)
            return None

    def _send_due(self, now: float) -> None:
        for msg_id, stream in self._streams.items():
            if stream.interval is None or now < stream.due - 1e-6:  # float time stamps
                continue
            stream.due += stream.interval
            if stream.due <= now:  # first send, or behind after a stall: no burst
                stream.due = now + stream.interval
            msg = self._build(msg_id)
            if msg is not None:
                for link, address in self._destinations(now):
                    self._send_to(msg, link, address)

    def _send_now(self, msg_id: int) -> None:
        """Send message `msg_id` to every ground station at the next `_flush`."""
        self._urgent[msg_id] = None

    def _send_mission_current(self) -> None:
        self._send_now(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)

    def _time_boot_ms(self) -> int:
        return int((self._now - self._boot) * 1000.0) & 0xFFFFFFFF

    def _time_usec(self) -> int:
        return max(0, int((self._now - self._boot) * 1e6))

    def _msg_heartbeat(self) -> Any:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # R1.3
        if self._armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        snap = self._snapshot
        state = system_status(self._conditions, self._armed, snap is not None and bool(snap.failsafe))
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_SUBMARINE, self.identity.autopilot, base,
            custom_mode(self.identity, self._mode), state, 3)

    def _msg_sys_status(self) -> Any:
        """SYS_STATUS (R7): PREARM_CHECK healthy iff the loop says it may arm (MAVSDK
        is_armable); GEOFENCE set in health only (there is no fence: not present, not
        enabled, and MAVProxy reports no breach); MOTOR_OUTPUTS enabled iff armed (MAVProxy's
        safety status); errors_comm = bad frames received, saturating at 65535. Active
        conditions clear their bits of CONDITION_UNHEALTHY from health; load is the loop's own
        figure (set_loop_load) when it gave one, else the snapshot's, in per-mille up to 1000."""
        snap = self._snapshot
        enabled = _SENSORS & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if self._armed:
            enabled |= mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        health = mavlink.MAV_SYS_STATUS_GEOFENCE | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if snap is not None:
            if snap.nav_ok:
                health |= _NAVIGATION
            if snap.prearm_ok:
                health |= mavlink.MAV_SYS_STATUS_PREARM_CHECK
            if not snap.failsafe:
                health |= _CONTROL
        health &= ~unhealthy_bits(self._conditions)
        fraction = self.loop_load if self.loop_load is not None else (0.0 if snap is None else snap.load)
        load = _clamp_int(fraction * 1000.0, 0, 1000)
        errors = min(self.stats["bad_frames"], 65535)
        return mavlink.MAVLink_sys_status_message(
            _SENSORS, enabled, health, load, 65535, -1, -1, 0, errors, 0, 0, 0, 0)

    def _msg_extended_sys_state(self) -> Any:
        landed = mavlink.MAV_LANDED_STATE_IN_AIR if self._armed else mavlink.MAV_LANDED_STATE_ON_GROUND
        return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)

    def _msg_attitude(self) -> Any:
        s = self._snapshot
        if s is None:
            return None
        yaw = math.remainder(s.psi, 2.0 * math.pi)
        return mavlink.MAVLink_attitude_message(self._time_boot_ms(), 0.0, s.theta, yaw, 0.0,
                                                s.q, s.r)

    def _msg_attitude_quaternion(self) -> Any:
        s = self._snapshot
        if s is None:
            return None
        ct, st = math.cos(s.theta / 2.0), math.sin(s.theta / 2.0)
        cp, sp = math.cos(s.psi / 2.0), math.sin(s.psi / 2.0)
        return mavlink.MAVLink_attitude_quaternion_message(
            self._time_boot_ms(), ct * cp, -st * sp, st * cp, ct * sp, 0.0, s.q, s.r)

    def _velocity(self, s: TelemetrySnapshot) -> tuple[float, float, float]:
        """NED velocity [m/s] by eq (1) (autopilot.kernel.vehicle.kinematics)."""
        x_dot, y_dot, z_dot, _, _ = kinematics(
            VehicleState(s.x, s.y, s.z, s.theta, s.psi, s.u, s.v, s.w, s.q, s.r))
        return x_dot, y_dot, z_dot

    def _msg_local_position(self) -> Any:
        s = self._snapshot
        if s is None:
            return None
        vn, ve, vd = self._velocity(s)
        return mavlink.MAVLink_local_position_ned_message(self._time_boot_ms(), s.x, s.y, s.z,
                                                          vn, ve, vd)

    def _msg_global_position(self) -> Any:
        """GLOBAL_POSITION_INT (R7): lat/lon from pymap3d around home, alt mm AMSL,
        relative_alt = -depth [mm], velocities cm/s, hdg cdeg."""
        s = self._snapshot
        if s is None or not all(math.isfinite(c) for c in (s.x, s.y, s.z)):
            return None
        lat, lon = ned_to_geodetic(s.x, s.y, self.home)
        vn, ve, vd = self._velocity(s)
        hdg = _clamp_int(math.degrees(s.psi) % 360.0 * 100.0, 0, 35999, 65535)
        return mavlink.MAVLink_global_position_int_message(
            self._time_boot_ms(), round(lat * 1e7), round(lon * 1e7),
            round((self.home.alt - s.z) * 1000.0), round(-s.z * 1000.0),
            _clamp_int(vn * 100.0, -32768, 32767), _clamp_int(ve * 100.0, -32768, 32767),
            _clamp_int(vd * 100.0, -32768, 32767), hdg)

    def _msg_vfr_hud(self) -> Any:
        """VFR_HUD: airspeed = resultant water speed U, groundspeed = horizontal speed,
        throttle = |tau_u| / LIM_TAU_U in %, alt AMSL, climb = -dz/dt."""
        s = self._snapshot
        if s is None:
            return None
        vn, ve, vd = self._velocity(s)
        tau_max = self.params.gains().tau_u_max
        return mavlink.MAVLink_vfr_hud_message(
            math.sqrt(s.u * s.u + s.v * s.v + s.w * s.w), math.hypot(vn, ve),
            _clamp_int(math.degrees(s.psi) % 360.0, 0, 359),
            _clamp_int(abs(s.tau_u) / tau_max * 100.0, 0, 100), self.home.alt - s.z, -vd)

    def _msg_nav_controller(self) -> Any:
        """NAV_CONTROLLER_OUTPUT: nav_pitch/nav_bearing = theta_d/psi_d [deg], wp_dist [m],
        alt_error = vertical-track error z_e [m] (target altitude - altitude), aspd_error =
        U_d - U [m/s], xtrack_error = the cross-track error y_e [m]."""
        s = self._snapshot
        if s is None:
            return None
        speed = math.sqrt(s.u * s.u + s.v * s.v + s.w * s.w)
        bearing = _clamp_int(math.degrees(math.remainder(_finite_or(s.psi_d, 0.0), 2 * math.pi)),
                             -180, 180)
        return mavlink.MAVLink_nav_controller_output_message(
            0.0, math.degrees(s.theta_d), bearing, bearing,
            _clamp_int(s.wp_dist, 0, 65535), s.vertical_track, s.speed_d - speed, s.cross_track)

    def _msg_servo_output(self) -> Any:
        """SERVO_OUTPUT_RAW: servo1..3 = 1500 + 500 tau / tau_max [us] for tau_u, tau_q, tau_r
        (tau_max = LIM_TAU_U, LIM_TAU_Q, LIM_TAU_R), so 1000/2000 us are the saturations."""
        s = self._snapshot
        if s is None:
            return None
        g = self.params.gains()
        pwm = [_clamp_int(1500.0 + 500.0 * tau / limit, 1000, 2000, 1500)
               for tau, limit in ((s.tau_u, g.tau_u_max), (s.tau_q, g.tau_q_max),
                                  (s.tau_r, g.tau_r_max))]
        return mavlink.MAVLink_servo_output_raw_message(self._time_usec(), 0, *pwm, 0, 0, 0, 0, 0)

    def _msg_actuator_output(self) -> Any:
        """ACTUATOR_OUTPUT_STATUS: actuator[0..2] = tau_u [N], tau_q, tau_r [N m], unscaled."""
        s = self._snapshot
        if s is None:
            return None
        actuator = [s.tau_u, s.tau_q, s.tau_r] + [0.0] * 29
        return mavlink.MAVLink_actuator_output_status_message(self._time_usec(), 0b111, actuator)

    def _msg_home_position(self) -> Any:
        """HOME_POSITION (R1.6): lat/lon 1e7, alt mm AMSL; local position of home is 0."""
        h = self.home
        return mavlink.MAVLink_home_position_message(
            round(h.lat * 1e7), round(h.lon * 1e7), round(h.alt * 1000.0), 0.0, 0.0, 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self._time_usec())

    def _msg_autopilot_version(self) -> Any:
        """AUTOPILOT_VERSION (R1.5): capabilities include MISSION_INT."""
        zeros = [0] * 8
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, zeros, zeros, zeros, 0, 0, self.sysid)

    # ----------------------------------------------------------------- modes and arming

    def _heartbeat_now(self) -> None:
        self._send_now(mavlink.MAVLINK_MSG_ID_HEARTBEAT)  # R1.3: extra heartbeat on change

    def _set_armed(self, armed: bool) -> None:
        if armed == self._armed:
            return
        self._armed = armed
        self._events.append(ArmedChanged(armed))
        if not armed:
            if self._mode is Mode.AUTO:
                self._apply_mode(DISARM_MODE)  # R3.4
            # a known state to come back to: the next AUTO flies the mission from its start
            self.missions.progress = NOT_STARTED
            flown = self._flown()
            self.missions.set_current(flown[0] if flown else 0)
            self._send_mission_current()
        self._heartbeat_now()
        self._queue_text(mavlink.MAV_SEVERITY_INFO, "armed" if armed else "disarmed")

    def _arm(self, force: bool) -> None:
        if self._armed:
            return
        snap = self._snapshot
        if not force:
            if snap is None:
                raise _Refused("arming refused: no navigation data from the control loop yet")
            if not snap.prearm_ok:
                raise _Refused(f"arming refused: {snap.prearm_reason or 'pre-arm checks failed'}")
            if snap.failsafe:
                raise _Refused(f"arming refused: failsafe active ({snap.failsafe})")
        self._set_armed(True)

    def _check_auto(self) -> None:
        if not self.missions.has_flown_items():
            raise _Refused("AUTO refused: no mission to fly; upload one first")
        if self.identity is Identity.ARDUSUB and not self._armed:
            raise _Refused("AUTO refused: arm first (the ardusub identity never shows AUTO "
                           "while disarmed)")

    def _request_mode(self, mode: Mode) -> None:
        """Change to `mode` as asked by a ground station or the loop (raises _Refused)."""
        if mode is Mode.AUTO:
            self._check_auto()
            if self._mode is not Mode.AUTO:
                first = self.missions.current
                if self.missions.progress == COMPLETE or first not in self._flown():
                    first = self._flown()[0]  # restart a finished mission from its start
                self._start_mission(first, len(self.mission) - 1)
            return
        self._apply_mode(mode)

    def _flown(self) -> tuple[int, ...]:
        return self.mission.flown_seqs(self.identity.home_is_item0)

    def _start_mission(self, first: int, last: int) -> None:
        self.missions.current = first
        self.missions.progress = ACTIVE
        self._apply_mode(Mode.AUTO)
        self._events.append(MissionStart(first, last))
        self._send_mission_current()

    def _apply_mode(self, mode: Mode) -> None:
        previous = self._mode
        if mode is previous:
            return
        self._mode = mode
        self.missions.in_mission_mode = mode is Mode.AUTO
        if previous is Mode.AUTO and self.missions.progress == ACTIVE:
            self.missions.progress = PAUSED
        self._events.append(ModeChanged(mode, previous))
        self._heartbeat_now()
        self._send_mission_current()

    def _react_to_missions(self) -> None:
        """Turn mission-protocol events into vehicle events and STATUSTEXT."""
        for event in self.missions.drain_events():
            if isinstance(event, Notice):
                self._queue_text(event.severity, event.text)
                continue
            self._events.append(event)  # type: ignore[arg-type]
            if isinstance(event, MissionReplaced) and self._mode is Mode.AUTO:
                self._apply_mode(MISSION_END_MODE)
                self._queue_text(mavlink.MAV_SEVERITY_WARNING,
                                f"mission replaced in AUTO: {MISSION_END_MODE.value}; "
                                "start the new mission to fly it")

    # ----------------------------------------------------------------- commands (R2)

    def _on_command(self, msg: Any, peer: Peer, now: float) -> None:
        if msg.get_type() == "COMMAND_LONG":
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x),
                      float(msg.y), msg.z)
        followups: list[Any] = []
        handler = self._commands.get(msg.command)
        if handler is None:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        else:
            try:
                result = handler(self, params, followups)
            except _Refused as exc:
                result = exc.result
                self._queue_text(mavlink.MAV_SEVERITY_WARNING, str(exc))
        self._reply(peer, mavlink.MAVLink_command_ack_message(
            msg.command, result, 0, 0, peer.sysid, peer.compid))
        for followup in followups:
            self._reply(peer, followup)

    def _cmd_arm_disarm(self, p: tuple[float, ...], followups: list[Any]) -> int:
        force = p[1] in FORCE_MAGIC
        if p[0] == 1.0:
            self._arm(force)
        elif p[0] == 0.0:
            self._set_armed(False)
        else:
            raise _Refused(f"ARM_DISARM param1 = {p[0]!r} must be 1 (arm) or 0 (disarm)")
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_do_set_mode(self, p: tuple[float, ...], followups: list[Any]) -> int:
        try:
            mode = mode_from_do_set_mode(self.identity, p[0], p[1], p[2])
        except ValueError as exc:
            raise _Refused(f"mode refused: {exc}") from None
        self._request_mode(mode)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_mission_start(self, p: tuple[float, ...], followups: list[Any]) -> int:
        """MISSION_START (R3.1): p1 first item, p2 last item (0 = to the end); NaN = 0."""
        first = _index(_nan_as(p[0], 0.0), "MISSION_START param1 (first item)")
        last = _index(_nan_as(p[1], 0.0), "MISSION_START param2 (last item)")
        count = len(self.mission)
        last = count - 1 if last == 0 else last
        if not 0 <= first <= last < count:
            raise _Refused(f"MISSION_START items {first}..{last} not within the mission "
                           f"(0..{count - 1})")
        flown = [seq for seq in self._flown() if first <= seq <= last]
        if not flown:
            raise _Refused(f"MISSION_START: items {first}..{last} hold nothing to fly")
        self._check_auto()
        self._start_mission(flown[0], last)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_set_mission_current(self, p: tuple[float, ...], followups: list[Any]) -> int:
        """DO_SET_MISSION_CURRENT (R6.2, MAVProxy `wp set N`): p1 seq; p2 = 1 resets."""
        seq = _index(p[0], "DO_SET_MISSION_CURRENT param1 (seq)")
        if not self.missions.set_current(seq):
            raise _Refused(f"mission item {seq} does not exist "
                           f"(mission has {len(self.mission)} items)")
        if p[1] == 1.0 and self._mode is not Mode.AUTO:
            self.missions.progress = NOT_STARTED
        self._send_mission_current()
        self._events.append(CurrentItemSet(seq))
        return mavlink.MAV_RESULT_ACCEPTED

    def _requested_message(self, value: float, command: str) -> int:
        msg_id = _index(value, f"{command} param1 (message id)")
        if msg_id not in self._streams:
            raise _Refused(f"{command}: message {msg_id} is not produced by this vehicle",
                           mavlink.MAV_RESULT_UNSUPPORTED)
        return msg_id

    def _cmd_request_message(self, p: tuple[float, ...], followups: list[Any]) -> int:
        """REQUEST_MESSAGE (R1.5, R1.6): ACK, then the message to the requester."""
        msg_id = self._requested_message(p[0], "REQUEST_MESSAGE")
        msg = self._build(msg_id)
        if msg is None:
            raise _Refused(f"REQUEST_MESSAGE: no data for message {msg_id} yet",
                           mavlink.MAV_RESULT_FAILED)
        followups.append(msg)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_autopilot_capabilities(self, p: tuple[float, ...], followups: list[Any]) -> int:
        followups.append(self._msg_autopilot_version())
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_home(self, p: tuple[float, ...], followups: list[Any]) -> int:
        followups.append(self._msg_home_position())
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_set_message_interval(self, p: tuple[float, ...], followups: list[Any]) -> int:
        """SET_MESSAGE_INTERVAL: p2 interval [us], -1 = off, 0 = default (R2.4, R7)."""
        msg_id = self._requested_message(p[0], "SET_MESSAGE_INTERVAL")
        interval_us = p[1]
        stream = self._streams[msg_id]
        if not math.isfinite(interval_us) or interval_us < -1.0:
            raise _Refused(f"SET_MESSAGE_INTERVAL param2 = {interval_us!r} us is not -1, 0 "
                           "or a positive interval")
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and (interval_us == -1.0 or interval_us > 1e6):
            # R1.2: clients drop a vehicle whose heartbeats are more than 3 s apart
            raise _Refused("SET_MESSAGE_INTERVAL: HEARTBEAT cannot be turned off or slowed below 1 Hz")
        if interval_us == -1.0:
            stream.interval = None
        elif interval_us == 0.0:
            stream.interval = stream.default
        else:
            stream.interval = max(interval_us * 1e-6, MIN_INTERVAL)
        stream.due = 0.0
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_message_interval(self, p: tuple[float, ...], followups: list[Any]) -> int:
        msg_id = self._requested_message(p[0], "GET_MESSAGE_INTERVAL")
        interval = self._streams[msg_id].interval
        followups.append(mavlink.MAVLink_message_interval_message(
            msg_id, -1 if interval is None else round(interval * 1e6)))
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_change_speed(self, p: tuple[float, ...], followups: list[Any]) -> int:
        """DO_CHANGE_SPEED (R2.4): p2 speed [m/s], -1 = no change, -2 = back to NAV_SPEED."""
        speed = p[1]
        if speed == -1.0:
            return mavlink.MAV_RESULT_ACCEPTED
        if speed == -2.0:
            self._events.append(SpeedChange(None))
            return mavlink.MAV_RESULT_ACCEPTED
        try:
            PARAMS_BY_NAME["NAV_SPEED"].check(speed)
        except ValueError as exc:
            raise _Refused(f"DO_CHANGE_SPEED param2: {exc}") from None
        self._events.append(SpeedChange(speed))
        return mavlink.MAV_RESULT_ACCEPTED

    _commands: dict[int, Callable[[MavlinkVehicle, tuple[float, ...], list[Any]], int]] = {
        mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        mavlink.MAV_CMD_DO_SET_MODE: _cmd_do_set_mode,
        mavlink.MAV_CMD_MISSION_START: _cmd_mission_start,
        mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: _cmd_set_mission_current,
        mavlink.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_autopilot_capabilities,
        mavlink.MAV_CMD_GET_HOME_POSITION: _cmd_get_home,
        mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
        mavlink.MAV_CMD_DO_CHANGE_SPEED: _cmd_change_speed,
    }

    # ----------------------------------------------------------------- other messages

    def _on_set_mode(self, msg: Any, peer: Peer, now: float) -> None:
        """SET_MODE (R3.5), decoded like DO_SET_MODE; answered, as ArduPilot does, with a
        COMMAND_ACK whose command is the SET_MODE message id (11)."""
        try:
            self._request_mode(mode_from_set_mode(self.identity, msg.base_mode, msg.custom_mode))
            result = mavlink.MAV_RESULT_ACCEPTED
        except (ValueError, _Refused) as exc:
            result = mavlink.MAV_RESULT_DENIED
            self._queue_text(mavlink.MAV_SEVERITY_WARNING, f"SET_MODE refused: {exc}")
        self._reply(peer, mavlink.MAVLink_command_ack_message(
            mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, peer.sysid, peer.compid))

    def _on_mission(self, msg: Any, peer: Peer, now: float) -> None:
        self._send_many(self.missions.handle(msg, peer, now))
        self._react_to_missions()

    def _on_param(self, msg: Any, peer: Peer, now: float) -> None:
        reply = handle_param_message(self.params, msg)
        if reply.ticket is not None and reply.index is not None:  # answered by _settle_writes once saved
            self._held_params[reply.ticket] = (peer, reply.index)
        for value in reply.messages:
            self._reply(peer, value)
        for severity, text in reply.notices:
            self._queue_text(severity, text)
        if reply.changed is not None:
            self._events.append(ParamChanged(reply.changed, self.params.value(reply.changed)))

    def _on_manual_control(self, msg: Any, peer: Peer, now: float) -> None:
        self.manual = ManualInput(msg.x, msg.y, msg.z, msg.r, msg.buttons, now)
        self._events.append(self.manual)

    def _on_ftp(self, msg: Any, peer: Peer, now: float) -> None:
        """R8: NAK every MAVFTP request (FileNotFound), so MAVProxy falls back to PARAM_*
        at once. Payload: seq u16, session, opcode, size, req_opcode, burst, pad, offset u32."""
        payload = list(msg.payload)
        opcode = payload[3]
        if opcode in (128, 129):  # an ACK or NAK: never answer those
            return
        seq = (payload[0] | payload[1] << 8) + 1
        reply = [0] * 251
        reply[0], reply[1] = seq & 0xFF, (seq >> 8) & 0xFF
        reply[2] = payload[2]  # session
        reply[3] = 129  # NAK
        reply[4] = 1  # size
        reply[5] = opcode  # req_opcode
        reply[12] = 10  # MAV_FTP_ERR_FILENOTFOUND
        self._reply(peer, mavlink.MAVLink_file_transfer_protocol_message(
            0, peer.sysid, peer.compid, reply))

    def _on_ping(self, msg: Any, peer: Peer, now: float) -> None:
        if msg.target_system == 0 and msg.target_component == 0:  # a request, not a reply
            self._reply(peer, mavlink.MAVLink_ping_message(
                msg.time_usec, msg.seq, peer.sysid, peer.compid))

    def _on_ignored(self, msg: Any, peer: Peer, now: float) -> None:
        """Accepted and ignored: REQUEST_DATA_STREAM (R7)."""

    def _on_heartbeat(self, msg: Any, peer: Peer, now: float) -> None:
        """A ground station's HEARTBEAT feeds the GCS-loss failsafe (the peer is remembered).
        With signing on, an unsigned one still earns telemetry but not that: anyone could send
        it, and it would keep the failsafe quiet while the real ground station is gone."""
        if msg.type == mavlink.MAV_TYPE_GCS and (self.signing is None or carries_signature(msg)):
            self.last_gcs_heartbeat = now
        station = (peer.ids, peer.address)
        if msg.type == mavlink.MAV_TYPE_GCS and station not in self._greeted and now - self._greeted_at >= 1.0:
            if len(self._greeted) >= 4 * MAX_PEERS:
                self._greeted.clear()
            self._greeted.add(station)
            self._greeted_at = now
            self._greet()

    def _signing_floor(self) -> int:
        """The signing timestamp persisted before a restart (0: none), `SIGNING_FILE`."""
        if self._signing_path is None:
            return 0
        loaded = read_document(self._signing_path, SIGNING_SCHEMA, lambda p: int(p["timestamp"]))
        if loaded.problem:
            self._storage_problems.append(loaded.problem)  # told to every station, as the others
            self._queue_text(mavlink.MAV_SEVERITY_WARNING, loaded.problem)
        return loaded.value or 0

    def _save_signing(self, now: float) -> None:
        """Persist the signing high-water mark (at most every SIGNING_SAVE_INTERVAL s), plus
        that interval's worth of timestamps: after a restart nothing accepted before it, even
        after the last save, can be replayed (ArduPilot stores its signing timestamp too). A
        station whose clock is behind is refused for at most that long after a restart."""
        if self._signing_path is None or self.signing is None or now - self._signing_saved < SIGNING_SAVE_INTERVAL:
            return
        if self.signing.high_water <= max(self.signing.floor, self._signing_mark):
            return  # nothing newer accepted (unsigned telemetry requests, say): nothing to write
        self._signing_saved, self._signing_mark = now, self.signing.high_water
        margin = int(2 * SIGNING_SAVE_INTERVAL * 100_000)  # 10 us units
        data = encode_document(SIGNING_SCHEMA, {"timestamp": self.signing.high_water + margin})
        try:
            if self._writer is not None:
                self._writer.submit(self._signing_path, data)  # no answer waits for it
            else:
                atomic_write(self._signing_path, data)
        except OSError as exc:
            log.warning("signing timestamp not saved: %s", exc)

    def _on_setup_signing(self, msg: Any, peer: Peer, now: float) -> None:
        """SETUP_SIGNING (R10): honoured only when signed with the current key (it passed the
        check in _dispatch) or received on a trusted link; an all-zero key turns signing off."""
        signed_ok = self.signing is not None and carries_signature(msg)  # and _dispatch verified it
        if not (signed_ok or peer.address[0] in self.trusted_links):
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "SETUP_SIGNING refused: not signed with the current key")
            return
        key = bytes(msg.secret_key)
        if not any(key):
            self.signing = None
            self._encoders.clear()
            self.statustext(mavlink.MAV_SEVERITY_WARNING, "signing disabled")
            return
        self.signing = SignatureChecker(key, floor=self.signing.high_water if self.signing is not None
                                        else self._signing_floor())
        self._encoders.clear()
        self.statustext(mavlink.MAV_SEVERITY_NOTICE, "signing key installed")

    _handlers: dict[str, Callable[[MavlinkVehicle, Any, Peer, float], None]] = {
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_MODE": _on_set_mode,
        "MISSION_COUNT": _on_mission,
        "MISSION_ITEM_INT": _on_mission,
        "MISSION_ITEM": _on_mission,
        "MISSION_REQUEST_LIST": _on_mission,
        "MISSION_REQUEST_INT": _on_mission,
        "MISSION_REQUEST": _on_mission,
        "MISSION_CLEAR_ALL": _on_mission,
        "MISSION_SET_CURRENT": _on_mission,
        "MISSION_ACK": _on_mission,
        "MISSION_WRITE_PARTIAL_LIST": _on_mission,
        "PARAM_REQUEST_LIST": _on_param,
        "PARAM_REQUEST_READ": _on_param,
        "PARAM_SET": _on_param,
        "MANUAL_CONTROL": _on_manual_control,
        "FILE_TRANSFER_PROTOCOL": _on_ftp,
        "PING": _on_ping,
        "HEARTBEAT": _on_heartbeat,
        "SETUP_SIGNING": _on_setup_signing,
        "REQUEST_DATA_STREAM": _on_ignored,
    }


def _nan_as(value: float, default: float) -> float:
    return default if math.isnan(value) else value
