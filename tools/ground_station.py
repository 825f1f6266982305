"""The ground-station client: one pymavlink connection acting as a GCS (sysid 255, compid 190)
towards one vehicle. `auv-gcs`, the demo, the flood benchmark and the end-to-end tests all use it.

It uploads a mission (answering the vehicle's MISSION_REQUEST_INT / MISSION_REQUEST until its
MISSION_ACK) and downloads it (MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item, each request
retried), reads and sets parameters, arms, changes mode and follows a mission. Every message the
vehicle sends while the station waits is recorded in a `StationLog` (HEARTBEAT times,
MISSION_CURRENT, NAV_CONTROLLER_OUTPUT, positions, SYS_STATUS.errors_comm, MISSION_ITEM_REACHED,
STATUSTEXT with chunks joined, R1.7), so a caller can judge afterwards what the vehicle did;
`listen()` just records for a while. With `keepalive` set, the station sends its own HEARTBEAT at
that interval while it waits (the vehicle's GCS-loss failsafe must not fire while it is watched).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Identity, Mode, custom_mode, mode_from_custom
from autopilot.param_store import param_name
from tools.mission_files import GcsError, Item, for_autopilot


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry else str(result)


def mission_result_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name.removeprefix("MAV_MISSION_") if entry else str(result)



def set_mode_params(identity: Identity, mode: Mode) -> tuple[float, float]:
    """MAV_CMD_DO_SET_MODE param2 and param3 for `mode` in the vehicle's layout (R3.3): ArduSub's
    custom mode number and 0, or the PX4 layout's main and sub mode."""
    value = custom_mode(identity, mode)
    if identity is Identity.ARDUSUB:
        return float(value), 0.0
    return float((value >> 16) & 0xFF), float((value >> 24) & 0xFF)


def _text(msg: Any) -> str:
    text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
    return text.split("\x00", 1)[0]


@dataclass
class StationLog:
    """What a listening ground station saw from its vehicle, each with its wall time (time.monotonic).

    Each record keeps its newest `window` entries (a flight of minutes keeps them all; a day-long
    `auv-gcs watch` stays within a few MB instead of growing by some MB an hour)."""

    heartbeats: list[tuple[float, int, int]] = field(default_factory=list)  # (t, base_mode, custom_mode)
    mission_current: list[tuple[float, int, int]] = field(default_factory=list)  # (t, seq, mission_state)
    nav: list[tuple[float, float, float]] = field(default_factory=list)  # (t, xtrack_error, alt_error)
    positions: list[tuple[float, float, float, float]] = field(default_factory=list)  # (t, x, y, z)
    errors_comm: list[tuple[float, int]] = field(default_factory=list)  # SYS_STATUS
    statustexts: list[tuple[float, str]] = field(default_factory=list)  # chunks joined (R1.7)
    reached: list[int] = field(default_factory=list)
    messages: int = 0
    window: int = 50_000
    _chunks: dict[int, dict[int, str]] = field(default_factory=dict, repr=False)

    def record(self, now: float, msg: Any, vehicle_component: int) -> str | None:
        """Record one message of the vehicle; returns the text of a STATUSTEXT it completes."""
        self.messages += 1
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == vehicle_component:
            self._add(self.heartbeats, (now, msg.base_mode, msg.custom_mode))
        elif kind == "MISSION_CURRENT":
            self._add(self.mission_current, (now, msg.seq, getattr(msg, "mission_state", 0)))
        elif kind == "NAV_CONTROLLER_OUTPUT":
            self._add(self.nav, (now, msg.xtrack_error, msg.alt_error))
        elif kind == "LOCAL_POSITION_NED":
            self._add(self.positions, (now, msg.x, msg.y, msg.z))
        elif kind == "SYS_STATUS":
            self._add(self.errors_comm, (now, msg.errors_comm))
        elif kind == "MISSION_ITEM_REACHED":
            self._add(self.reached, msg.seq)
        elif kind == "STATUSTEXT":
            return self._statustext(now, msg)
        return None

    def _add(self, entries: list, entry: Any) -> None:
        """Append, dropping the oldest entries once there are twice `window` (amortised: one
        deletion per `window` appends)."""
        entries.append(entry)
        if len(entries) >= 2 * self.window:
            del entries[:-self.window]

    def _statustext(self, now: float, msg: Any) -> str | None:
        """A whole text, or a chunk (id != 0) that ends one: the last chunk is shorter than 50."""
        text, chunk_id = _text(msg), getattr(msg, "id", 0)
        if chunk_id:
            parts = self._chunks.setdefault(chunk_id, {})
            parts[msg.chunk_seq] = text
            if len(text) == 50:
                return None
            text = "".join(parts[k] for k in sorted(parts))
            del self._chunks[chunk_id]
        self._add(self.statustexts, (now, text))
        return text

    def texts(self) -> list[str]:
        return [text for _, text in self.statustexts]

    def heartbeat_gaps(self, start: float, end: float) -> list[float]:
        """Gaps between consecutive HEARTBEATs over [start, end], edges included."""
        times = [start] + [t for t, _, _ in self.heartbeats if start < t < end] + [end]
        return [b - a for a, b in zip(times, times[1:])]

    def max_heartbeat_gap(self, start: float, end: float) -> float:
        return max(self.heartbeat_gaps(start, end))

    def between(self, series: list, start: float, end: float) -> list:
        return [row for row in series if start <= row[0] <= end]


class GroundStation:
    """A pymavlink connection acting as a GCS (sysid 255, compid 190) towards vehicle `target`.

    `timeout` is the default bound of every wait; `watchdog`, if set, is called while waiting
    and may raise GcsError (a launcher's check that its processes still run); `keepalive` [s],
    if set, is the interval of the station's own HEARTBEAT while it waits (module docstring)."""

    def __init__(self, connect: str, target_system: int = 1, target_component: int = 1,
                 printer: Callable[[str], None] = print, signing_key: bytes | None = None,
                 timeout: float = 15.0, keepalive: float | None = None) -> None:
        # MAVLink 2 from the first byte: otherwise pymavlink starts on MAVLink 1 and replaces its
        # encoder when the vehicle's first MAVLink 2 frame arrives, dropping a signing key set before
        os.environ["MAVLINK20"] = "1"
        self.conn = mavutil.mavlink_connection(connect, source_system=255, source_component=190,
                                               dialect="ardupilotmega")
        if signing_key is not None:  # R10: sign everything sent; accept only the vehicle's signed frames
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.target_system = target_system
        self.target_component = target_component
        self.say = printer
        self.timeout = timeout
        self.watchdog: Callable[[], None] | None = None
        self.last_heartbeat: float | None = None
        self.autopilot: int | None = None  # HEARTBEAT.autopilot of the vehicle, once heard
        self.heartbeat = None  # the last HEARTBEAT
        self.current_seq = -1
        self.keepalive = keepalive
        self._heartbeat_sent = -math.inf
        #: everything the vehicle sent while the station waited (STATUSTEXT chunks joined, R1.7)
        self.seen = StationLog()
        #: (time_boot_ms, x, y, z [m NED], current mission seq) of every LOCAL_POSITION_NED seen
        self.track: list[tuple[float, float, float, float, int]] = []

    def close(self) -> None:
        self.conn.close()

    def _wait(self, timeout: float | None) -> float:
        return self.timeout if timeout is None else timeout

    def recv(self, types: list[str] | None, timeout: float | None = None):
        """The next message of one of `types` (None: any) from the vehicle within `timeout`, or
        None; every message of the vehicle that arrives meanwhile is recorded (`seen`)."""
        deadline = time.monotonic() + self._wait(timeout)
        while True:
            if self.watchdog is not None:
                self.watchdog()
            self._keep_alive()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            wait = min(remaining, 0.5 if self.keepalive is None else min(0.5, self.keepalive))
            msg = self.conn.recv_match(blocking=True, timeout=wait)
            if msg is None or msg.get_srcSystem() != self.target_system:
                continue
            self._record(msg)
            if types is None or msg.get_type() in types:
                return msg

    def _record(self, msg: Any) -> None:
        text = self.seen.record(time.monotonic(), msg, self.target_component)
        kind = msg.get_type()
        if text is not None:
            self.say(f"vehicle: {text}")
        elif kind == "MISSION_CURRENT":
            self.current_seq = msg.seq
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == self.target_component:
            self.autopilot = msg.autopilot
            self.heartbeat = msg
            self.last_heartbeat = time.monotonic()
        elif kind == "LOCAL_POSITION_NED":
            self.track.append((msg.time_boot_ms, msg.x, msg.y, msg.z, self.current_seq))

    def _keep_alive(self) -> None:
        if self.keepalive is not None and time.monotonic() - self._heartbeat_sent >= self.keepalive:
            self.send_heartbeat()

    def listen(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Record what the vehicle sends for up to `seconds`; True as soon as `until()` holds
        (checked after each message)."""
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            self.recv(None, min(remaining, 0.1))
            if until is not None and until():
                return True
        return False

    def _await(self, types: list[str], accept: Callable[[Any], bool], timeout: float | None) -> Any:
        """The first message of `types` that `accept` takes within `timeout`, or None."""
        deadline = time.monotonic() + self._wait(timeout)
        while (msg := self.recv(types, max(0.0, deadline - time.monotonic()))) is not None:
            if accept(msg):
                return msg
        return None

    def _ask(self, send: Callable[[], None], types: list[str], accept: Callable[[Any], bool],
             timeout: float | None, tries: int) -> Any:
        """`send()` a request and `_await` its answer, up to `tries` times; None if none came."""
        for _ in range(tries):
            send()
            if (msg := self._await(types, accept, timeout)) is not None:
                return msg
        return None

    def reason_since(self, mark: float, wait: float = 1.0) -> str:
        """The STATUSTEXT the vehicle sent since `mark` (a time.monotonic()), waiting up to `wait`
        for one: a vehicle says why after its ACK, so `mark` is when the answer came (texts that
        came before it, such as a failsafe's, are not the reason)."""
        texts = self.seen.statustexts
        deadline = time.monotonic() + wait
        while not any(at >= mark for at, _ in texts) and time.monotonic() < deadline:
            self.recv(["STATUSTEXT"], max(0.0, deadline - time.monotonic()))
        return "; ".join(text for at, text in texts if at >= mark)

    def refused(self, what: str, code: str) -> GcsError:
        """GcsError for a refusal just received, with the reason the vehicle gives after it."""
        reason = self.reason_since(time.monotonic())
        return GcsError(f"{what} refused: {code}" + (f" ({reason})" if reason else ""))

    def wait_heartbeat(self, timeout: float | None = None) -> None:
        wait = self._wait(timeout)
        if self.recv(["HEARTBEAT"], wait) is None:
            raise GcsError(f"no HEARTBEAT from system {self.target_system} within {wait:g} s "
                           f"(is the vehicle running, and sending to {self.conn.address}?)")
        self.send_heartbeat()

    def send_heartbeat(self) -> None:
        self._heartbeat_sent = time.monotonic()
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def for_vehicle(self, items: list[Item]) -> list[Item]:
        """The items to upload to this vehicle (`for_autopilot` with its HEARTBEAT.autopilot)."""
        if self.autopilot is None:
            return items
        chosen = for_autopilot(items, self.autopilot)
        if len(chosen) != len(items):
            self.say("item 0 of the file is the planned home: not uploaded to a PX4-style vehicle")
        return chosen

    def identity(self) -> Identity:
        """The vehicle's mode layout, from its HEARTBEAT.autopilot (R3.3)."""
        if self.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return Identity.ARDUSUB
        return Identity.GENERIC

    def command(self, command: int, *params: float, timeout: float | None = None) -> int:
        """COMMAND_LONG with up to 7 params; returns the MAV_RESULT of its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
        wait = self._wait(timeout)
        msg = self._await(["COMMAND_ACK"], lambda m: m.command == command, wait)
        if msg is not None:
            return msg.result
        name = mavlink.enums["MAV_CMD"][command].name if command in mavlink.enums["MAV_CMD"] else command
        raise GcsError(f"no COMMAND_ACK for {name} within {wait:g} s")

    def command_accepted(self, what: str, command: int, *params: float) -> None:
        """`command`, GcsError with the result code and the vehicle's reason unless ACCEPTED."""
        result = self.command(command, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self.refused(what, result_name(result))

    def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL: ask the vehicle to stream `message_id` at `rate_hz`."""
        self.command_accepted(f"SET_MESSAGE_INTERVAL {message_id}", mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                              float(message_id), 1e6 / rate_hz)

    def upload(self, items: list[Item], timeout: float | None = None) -> float:
        """Serve the vehicle's requests until MISSION_ACK; returns the wall time [s]."""
        started = time.monotonic()
        self.conn.mav.mission_count_send(self.target_system, self.target_component, len(items),
                                         mavlink.MAV_MISSION_TYPE_MISSION)
        while True:
            msg = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout)
            if msg is None:
                raise GcsError(f"mission upload: the vehicle stopped requesting items ({self._wait(timeout):g} s)")
            if msg.get_type() == "MISSION_ACK":
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise self.refused("mission upload", mission_result_name(msg.type))
                return time.monotonic() - started
            if not 0 <= msg.seq < len(items):
                raise GcsError(f"mission upload: vehicle asked for item {msg.seq} of {len(items)}")
            self.conn.mav.send(items[msg.seq].message(self.target_system, self.target_component))

    def download(self, timeout: float | None = None, tries: int = 3) -> list[Item]:
        """The vehicle's mission: MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item, each
        request sent up to `tries` times, each waiting `timeout` for its answer; a MISSION_ACK at
        the end. GcsError naming what never came."""
        target, mission = (self.target_system, self.target_component), mavlink.MAV_MISSION_TYPE_MISSION
        count = self._ask(lambda: self.conn.mav.mission_request_list_send(*target, mission),
                          ["MISSION_COUNT"], lambda m: True, timeout, tries)
        if count is None:
            raise GcsError(f"mission download: no MISSION_COUNT within {self._wait(timeout):g} s ({tries} tries)")
        items: list[Item] = []
        for seq in range(count.count):
            msg = self._ask(lambda s=seq: self.conn.mav.mission_request_int_send(*target, s, mission),
                            ["MISSION_ITEM_INT"], lambda m, s=seq: m.seq == s, timeout, tries)
            if msg is None:
                raise GcsError(f"mission download: no item {seq}")
            items.append(Item.from_message(msg))
        self.conn.mav.mission_ack_send(self.target_system, self.target_component, mavlink.MAV_MISSION_ACCEPTED,
                                       mavlink.MAV_MISSION_TYPE_MISSION)
        return items

    def home_position(self) -> tuple[float, float, float]:
        """HOME_POSITION [deg, deg, m AMSL], asked for with MAV_CMD_GET_HOME_POSITION."""
        self.command_accepted("GET_HOME_POSITION", mavlink.MAV_CMD_GET_HOME_POSITION)
        msg = self.recv(["HOME_POSITION"])
        if msg is None:
            raise GcsError(f"no HOME_POSITION within {self.timeout:g} s")
        return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3

    def wait_armable(self, timeout: float | None = None) -> None:
        """Wait for SYS_STATUS to report the pre-arm checks healthy (navigation data present)."""
        wait = self._wait(timeout)
        deadline = time.monotonic() + wait
        while (msg := self.recv(["SYS_STATUS"], max(0.0, deadline - time.monotonic()))) is not None:
            if msg.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK:
                return
        raise GcsError(f"the vehicle did not become armable within {wait:g} s (pre-arm checks)")

    def arm(self, armed: bool = True) -> None:
        if armed:
            self.wait_armable()
        self.command_accepted("arm" if armed else "disarm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                              1.0 if armed else 0.0)

    def start_mission(self) -> None:
        self.command_accepted("MISSION_START", mavlink.MAV_CMD_MISSION_START, 0.0, 0.0)

    # ----------------------------------------------------------------- modes and parameters

    def mode_name(self, heartbeat=None) -> str:
        """The mode a HEARTBEAT announces, in the vehicle's layout (a number if unknown)."""
        heartbeat = heartbeat or self.heartbeat
        if heartbeat is None:
            return "?"
        try:
            return mode_from_custom(self.identity(), heartbeat.custom_mode).value
        except ValueError:
            return f"custom mode {heartbeat.custom_mode}"

    def set_mode(self, name: str) -> None:
        """MAV_CMD_DO_SET_MODE in the vehicle's layout; GcsError naming the modes if unknown."""
        try:
            mode = Mode(name.upper())
        except ValueError:
            raise GcsError(f"unknown mode {name!r}; modes: {', '.join(m.value for m in Mode)}") from None
        self.command_accepted(f"mode {mode.value}", mavlink.MAV_CMD_DO_SET_MODE,
                              float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), *set_mode_params(self.identity(), mode))

    def param_get(self, name: str, timeout: float | None = None, tries: int = 1) -> float:
        """PARAM_REQUEST_READ by name (sent up to `tries` times); GcsError if the vehicle has no
        such parameter."""
        msg = self._ask(lambda: self.conn.mav.param_request_read_send(self.target_system, self.target_component,
                                                                      name.encode(), -1),
                        ["PARAM_VALUE"], lambda m: param_name(m) == name, timeout, tries)
        if msg is None:
            raise GcsError(f"parameter {name}: no PARAM_VALUE within {self._wait(timeout):g} s (unknown name?)")
        return float(msg.param_value)

    def param_set(self, name: str, value: float) -> float:
        """PARAM_SET (REAL32); returns the value the vehicle confirmed. GcsError with the
        vehicle's reason when it answers with another value (a refused set)."""
        self.conn.mav.param_set_send(self.target_system, self.target_component, name.encode(), value,
                                     mavlink.MAV_PARAM_TYPE_REAL32)
        msg = self._await(["PARAM_VALUE"], lambda m: param_name(m) == name, None)
        if msg is None:
            raise GcsError(f"parameter {name}: no PARAM_VALUE within {self.timeout:g} s (unknown name?)")
        if not math.isclose(msg.param_value, value, rel_tol=1e-6, abs_tol=1e-6):
            reason = self.reason_since(time.monotonic())
            raise GcsError(f"parameter {name}: {value:g} refused, value stays {msg.param_value:g}"
                           + (f" ({reason})" if reason else ""))
        return float(msg.param_value)

    def param_list(self, rounds: int = 2) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST); missing indices are asked for again one by one,
        `rounds - 1` times."""
        self.conn.mav.param_request_list_send(self.target_system, self.target_component)
        values: dict[int, tuple[str, float]] = {}
        count = None
        for round_ in range(rounds):
            while count is None or len(values) < count:
                msg = self.recv(["PARAM_VALUE"], min(self.timeout, 2.0) if values else self.timeout)
                if msg is None:
                    break
                count = msg.param_count
                values[msg.param_index] = (param_name(msg), float(msg.param_value))
            if count is None:
                raise GcsError(f"no PARAM_VALUE within {self.timeout:g} s")
            missing = sorted(set(range(count)) - set(values))
            if not missing or round_ == rounds - 1:
                break
            for index in missing:
                self.conn.mav.param_request_read_send(self.target_system, self.target_component, b"", index)
        if len(values) < count:
            raise GcsError(f"parameter list: {count - len(values)} of {count} parameters never arrived")
        return dict(values[i] for i in sorted(values))

    def follow(self, total: int, timeout: float) -> list[int]:
        """Print mission progress until MISSION_CURRENT says COMPLETE (or the last item is
        reached); returns the items reported reached. GcsError on timeout or lost heartbeat."""
        reached: list[int] = []
        current = None
        deadline = time.monotonic() + timeout
        last_heartbeat = time.monotonic()
        while time.monotonic() < deadline:
            msg = self.recv(None, 1.0)
            if msg is None:
                if time.monotonic() - last_heartbeat > 5.0:
                    raise GcsError("vehicle heartbeat lost")
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                last_heartbeat = time.monotonic()
                self.send_heartbeat()
            elif kind == "MISSION_ITEM_REACHED" and msg.seq not in reached:
                reached.append(msg.seq)
                self.say(f"item {msg.seq} reached")
            elif kind == "MISSION_CURRENT":
                if msg.seq != current and getattr(msg, "mission_state", 0) != mavlink.MISSION_STATE_COMPLETE:
                    current = msg.seq
                    self.say(f"current item {msg.seq} of {total}")
                if getattr(msg, "mission_state", 0) == mavlink.MISSION_STATE_COMPLETE:
                    self.say("mission complete")
                    return reached
        raise GcsError(f"mission not complete after {timeout:.0f} s (reached {reached})")


