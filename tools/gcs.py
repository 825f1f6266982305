"""`auv-gcs`: a small pymavlink ground station for a person at a terminal.

    auv-gcs --connect udpin:127.0.0.1:14550 fly examples/helix.waypoints
    auv-gcs upload examples/helix.plan        auv-gcs download saved.plan  (or saved.waypoints)
    auv-gcs mode                              auv-gcs mode AUTO
    auv-gcs param get NAV_SPEED               auv-gcs param set NAV_SPEED 3      auv-gcs param list
    auv-gcs watch --count 10                  auv-gcs arm | disarm | start

Mission files: QGroundControl WPL 110 text (`seq current frame cmd p1 p2 p3 p4 x y z autocontinue`,
x/y in degrees for global frames, `nan` allowed; item 0 is the planned home) and QGroundControl
`.plan` JSON (SimpleItems; its `plannedHomePosition` becomes item 0 and its items 1..N, the
numbering QGroundControl uploads to an ArduPilot vehicle, so a `.plan` and the `.waypoints` of
the same mission read the same). `download` writes a `.plan` when the file name ends in `.plan`.
Items go out as MISSION_ITEM_INT (x/y scaled by 1e7 for global frames, 1e4 for local frames as
the MAVLink spec says); the vehicle's MISSION_REQUEST_INT / MISSION_REQUEST are answered until its
MISSION_ACK. `fly` = upload, download and compare field by field, arm, MISSION_START, print each
MISSION_CURRENT / MISSION_ITEM_REACHED until the mission completes, disarm.

`--timeout` bounds every wait for the vehicle (its heartbeat, each reply, the pre-arm checks);
`fly` follows the mission for at most `--mission-timeout`. A refusal prints the vehicle's result code
and the reason it gave in STATUSTEXT.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields, replace
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.runtime import CommandParser
from autopilot.modes import Identity, Mode, custom_mode, mode_from_custom
from autopilot.param_store import param_name
from link.mavlink.signing import key_from_text

GLOBAL_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_INT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                 mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
LOCAL_FRAMES = {mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_ENU}


class GcsError(RuntimeError):
    """A ground-station operation failed; the message says which and why."""


@dataclass(frozen=True)
class Item:
    """One mission item as a file holds it (x/y in degrees for global frames, metres for local)."""

    seq: int
    current: int
    frame: int
    command: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    autocontinue: int = 1

    def scale(self) -> float:
        if self.frame in GLOBAL_FRAMES:
            return 1e7
        if self.frame in LOCAL_FRAMES:
            return 1e4
        return 1.0

    def to_int_fields(self) -> tuple[int, int]:
        s = self.scale()
        if not (math.isfinite(self.x) and math.isfinite(self.y)):
            raise GcsError(f"item {self.seq}: x/y must be finite for MISSION_ITEM_INT, got {self.x}, {self.y}")
        return round(self.x * s), round(self.y * s)

    def message(self, target_system: int, target_component: int) -> mavlink.MAVLink_mission_item_int_message:
        x, y = self.to_int_fields()
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, x, y, self.z, mavlink.MAV_MISSION_TYPE_MISSION)

    @classmethod
    def from_message(cls, msg) -> Item:
        probe = cls(msg.seq, msg.current, msg.frame, msg.command, 0, 0, 0, 0, 0, 0, 0)
        s = probe.scale()
        x, y = (msg.x / s, msg.y / s) if msg.get_type() == "MISSION_ITEM_INT" else (msg.x, msg.y)
        return cls(msg.seq, msg.current, msg.frame, msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                   x, y, msg.z, msg.autocontinue)


def read_mission(path: Path) -> list[Item]:
    """Items of a QGC WPL 110 file or a QGroundControl .plan file; GcsError on a bad file."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise GcsError(f"cannot read mission file {path}: {exc}") from None
    if text.lstrip().startswith("{"):
        return _read_plan(text, path)
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    if not lines or not lines[0].startswith("QGC WPL 110"):
        raise GcsError(f"{path}: not a QGC WPL 110 file (first line must be 'QGC WPL 110')")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        cells = line.split()
        if len(cells) != 12:
            raise GcsError(f"{path}:{number}: expected 12 columns, got {len(cells)}")
        try:
            items.append(Item(int(cells[0]), int(cells[1]), int(cells[2]), int(cells[3]),
                              *(float(c) for c in cells[4:11]), int(float(cells[11]))))
        except ValueError as exc:
            raise GcsError(f"{path}:{number}: {exc}") from None
    return items


def _read_plan(text: str, path: Path) -> list[Item]:
    """A QGroundControl .plan: item 0 = `plannedHomePosition` (NAV_WAYPOINT, MAV_FRAME_GLOBAL,
    current), then `mission.items` as items 1..N, as QGroundControl numbers them for an
    ArduPilot vehicle (`for_autopilot` leaves home out for any other). GcsError naming the key
    or the item otherwise."""
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as exc:
        raise GcsError(f"{path}: not a QGroundControl .plan file: {exc}") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise GcsError(f"{path}: not a QGroundControl .plan file (fileType must be \"Plan\")")
    mission = plan.get("mission")
    if not isinstance(mission, dict):
        raise GcsError(f"{path}: \"mission\" must be an object")
    raw = mission.get("items")
    if not isinstance(raw, list):
        raise GcsError(f"{path}: mission.items must be a list of mission items")
    home = mission.get("plannedHomePosition")
    if (not isinstance(home, list) or len(home) != 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in home)):
        raise GcsError(f"{path}: mission.plannedHomePosition must be [latitude, longitude, altitude], got {home!r}")
    items = [Item(0, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0, 0.0,
                  *(float(v) for v in home))]
    for index, entry in enumerate(raw):
        seq = index + 1
        where = f"{path}: mission.items[{index}] (item {seq})"
        if not isinstance(entry, dict):
            raise GcsError(f"{where}: must be an object, got {entry!r}")
        if entry.get("type") != "SimpleItem":
            kind = entry.get("complexItemType", entry.get("type"))
            raise GcsError(f"{where}: only SimpleItem is supported, got {kind!r}")
        missing = [key for key in ("command", "frame", "params") if key not in entry]
        if missing:
            raise GcsError(f"{where}: missing {', '.join(repr(k) for k in missing)}")
        params = entry["params"]
        if not isinstance(params, list) or len(params) != 7:
            count = len(params) if isinstance(params, list) else type(params).__name__
            raise GcsError(f"{where}: params must hold 7 values (p1-p4, x, y, z), got {count}")
        try:
            values = [math.nan if v is None else float(v) for v in params]
            command, frame = _whole(entry["command"]), _whole(entry["frame"])
        except (TypeError, ValueError) as exc:
            raise GcsError(f"{where}: {exc}") from None
        items.append(Item(seq, 0, frame, command, *values, int(bool(entry.get("autoContinue", True)))))
    return items


def _whole(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
        raise ValueError(f"{value!r} is not a whole number")
    return int(value)


def plan_document(items: list[Item], home: tuple[float, float, float], autopilot: int | None = None,
                  cruise_speed: float = 4.5) -> dict:
    """The QGroundControl .plan (file version 1, mission version 2) of `items` (no home item
    among them) and the planned `home` [deg, deg, m AMSL]."""
    entries = []
    for jump_id, it in enumerate(items, start=1):
        params = [None if math.isnan(v) else v for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)]
        entry = {"autoContinue": bool(it.autocontinue), "command": it.command, "doJumpId": jump_id,
                 "frame": it.frame, "params": params, "type": "SimpleItem"}
        if it.frame in GLOBAL_FRAMES:  # QGroundControl's altitude keys (1 relative, 2 AMSL)
            relative = it.frame in (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": it.z, "AltitudeMode": 1 if relative else 2})
        entries.append(entry)
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "auv-gcs",
        "mission": {"cruiseSpeed": cruise_speed, "firmwareType": autopilot or mavlink.MAV_AUTOPILOT_GENERIC,
                    "globalPlanAltitudeMode": 1, "hoverSpeed": cruise_speed, "items": entries,
                    "plannedHomePosition": list(home), "vehicleType": mavlink.MAV_TYPE_SUBMARINE, "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def write_plan(path: Path, items: list[Item], home: tuple[float, float, float] | None = None,
               autopilot: int | None = None) -> None:
    """Write `items` as a .plan. Without `home`, item 0 is the home (an ArduPilot download,
    or a list `read_mission` returned) and the rest are the plan's items."""
    if home is None:
        if not items or items[0].seq != 0:
            raise GcsError("a .plan needs the planned home position")
        home, items = (items[0].x, items[0].y, items[0].z), items[1:]
    Path(path).write_text(json.dumps(plan_document(items, home, autopilot), indent=4) + "\n")


def write_mission(path: Path, items: Iterable[Item]) -> None:
    """A QGC WPL 110 file (%.8f degrees, like QGroundControl; nan stays nan)."""
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append("\t".join([str(it.seq), str(it.current), str(it.frame), str(it.command),
                                *(f"{v:.8f}" for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)),
                                str(it.autocontinue)]))
    Path(path).write_text("\n".join(lines) + "\n")


def same_item(a: Item, b: Item, xy_tolerance: float | None = None) -> bool:
    """Field-by-field equality as a client checks a download: NaN equals NaN, x/y within the
    int32 scaling (or `xy_tolerance`: 2e-6 deg for files MAVProxy saved with %f), floats to
    float32 precision; `current` is not compared."""
    for f in fields(Item):
        if f.name == "current":
            continue
        u, v = getattr(a, f.name), getattr(b, f.name)
        if isinstance(u, float) or isinstance(v, float):
            if math.isnan(u) and math.isnan(v):
                continue
            if f.name in ("x", "y") and a.scale() > 1:
                tol = xy_tolerance if xy_tolerance is not None else 1.0 / a.scale()
            else:
                tol = 1e-6 * max(1.0, abs(u))
            if not abs(u - v) <= tol:
                return False
        elif u != v:
            return False
    return True


def for_autopilot(items: list[Item], autopilot: int) -> list[Item]:
    """The items of a mission file to upload to a vehicle announcing `autopilot`. A QGC WPL
    file's item 0 is the planned home position (ArduPilot's item 0, never flown there);
    QGroundControl does not upload it to a PX4-style vehicle, which would fly it, and neither
    does this station: for any autopilot but MAV_AUTOPILOT_ARDUPILOTMEGA it is left out and the
    rest renumbered."""
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA or not items or items[0].seq != 0:
        return items
    if items[0].command != mavlink.MAV_CMD_NAV_WAYPOINT or len(items) < 2:
        return items
    rest = [replace(item, seq=seq) for seq, item in enumerate(items[1:])]
    if items[0].current:  # the file's current item was home: the first one left takes its place
        rest[0] = replace(rest[0], current=1)
    return rest


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry else str(result)


def mission_result_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name.removeprefix("MAV_MISSION_") if entry else str(result)


class GroundStation:
    """A pymavlink connection acting as a GCS (sysid 255, compid 190) towards vehicle `target`.

    `timeout` is the default bound of every wait; `watchdog`, if set, is called while waiting
    and may raise GcsError (a launcher's check that its processes still run)."""

    def __init__(self, connect: str, target_system: int = 1, target_component: int = 1,
                 printer: Callable[[str], None] = print, signing_key: bytes | None = None,
                 timeout: float = 15.0) -> None:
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
        #: (monotonic time, text) of every STATUSTEXT (chunks joined, R1.7)
        self.texts: list[tuple[float, str]] = []
        self._chunks: dict[int, list[str]] = {}
        #: (time_boot_ms, x, y, z [m NED], current mission seq) of every LOCAL_POSITION_NED seen
        self.track: list[tuple[float, float, float, float, int]] = []

    def close(self) -> None:
        self.conn.close()

    def _wait(self, timeout: float | None) -> float:
        return self.timeout if timeout is None else timeout

    def recv(self, types: list[str] | None, timeout: float | None = None):
        deadline = time.monotonic() + self._wait(timeout)
        while True:
            if self.watchdog is not None:
                self.watchdog()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msg = self.conn.recv_match(type=types, blocking=True, timeout=min(remaining, 0.5))
            if msg is None:
                continue
            if msg.get_srcSystem() != self.target_system:
                continue
            kind = msg.get_type()
            if kind == "STATUSTEXT":
                self._on_statustext(msg)
            elif kind == "MISSION_CURRENT":
                self.current_seq = msg.seq
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == self.target_component:
                self.autopilot = msg.autopilot
                self.heartbeat = msg
                self.last_heartbeat = time.monotonic()
            elif kind == "LOCAL_POSITION_NED":
                self.track.append((msg.time_boot_ms, msg.x, msg.y, msg.z, self.current_seq))
            if types is None or msg.get_type() in types:
                return msg

    def _on_statustext(self, msg) -> None:
        """Print a STATUSTEXT; chunked ones (id != 0) once their last chunk (< 50 chars) is in."""
        text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        chunk_id = getattr(msg, "id", 0)
        if chunk_id:
            parts = self._chunks.setdefault(chunk_id, [])
            parts.append(text)
            if len(text) == 50:
                return
            text = "".join(self._chunks.pop(chunk_id))
        self.texts.append((time.monotonic(), text))
        self.say(f"vehicle: {text}")

    def reason_since(self, mark: float, wait: float = 1.0) -> str:
        """The STATUSTEXT the vehicle sent since `mark` (a time.monotonic()), waiting up to `wait`
        for one: a vehicle says why after its ACK."""
        deadline = time.monotonic() + wait
        while not any(at >= mark for at, _ in self.texts) and time.monotonic() < deadline:
            self.recv(["STATUSTEXT"], max(0.0, deadline - time.monotonic()))
        return "; ".join(text for at, text in self.texts if at >= mark)

    def refused(self, what: str, code: str, mark: float) -> GcsError:
        reason = self.reason_since(mark)
        return GcsError(f"{what} refused: {code}" + (f" ({reason})" if reason else ""))

    def wait_heartbeat(self, timeout: float | None = None) -> None:
        wait = self._wait(timeout)
        if self.recv(["HEARTBEAT"], wait) is None:
            raise GcsError(f"no HEARTBEAT from system {self.target_system} within {wait:g} s "
                           f"(is the vehicle running, and sending to {self.conn.address}?)")
        self.send_heartbeat()

    def send_heartbeat(self) -> None:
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
        deadline = time.monotonic() + wait
        while (msg := self.recv(["COMMAND_ACK"], max(0.0, deadline - time.monotonic()))) is not None:
            if msg.command == command:
                return msg.result
        name = mavlink.enums["MAV_CMD"][command].name if command in mavlink.enums["MAV_CMD"] else command
        raise GcsError(f"no COMMAND_ACK for {name} within {wait:g} s")

    def command_accepted(self, what: str, command: int, *params: float) -> None:
        """`command`, GcsError with the result code and the vehicle's reason unless ACCEPTED."""
        mark = time.monotonic()
        result = self.command(command, *params)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self.refused(what, result_name(result), mark)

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
                    raise self.refused("mission upload", mission_result_name(msg.type), started)
                return time.monotonic() - started
            if not 0 <= msg.seq < len(items):
                raise GcsError(f"mission upload: vehicle asked for item {msg.seq} of {len(items)}")
            self.conn.mav.send(items[msg.seq].message(self.target_system, self.target_component))

    def download(self, timeout: float | None = None) -> list[Item]:
        self.conn.mav.mission_request_list_send(self.target_system, self.target_component,
                                                mavlink.MAV_MISSION_TYPE_MISSION)
        count = self.recv(["MISSION_COUNT"], timeout)
        if count is None:
            raise GcsError(f"mission download: no MISSION_COUNT within {self._wait(timeout):g} s")
        items: list[Item] = []
        for seq in range(count.count):
            for _attempt in range(3):
                self.conn.mav.mission_request_int_send(self.target_system, self.target_component, seq,
                                                       mavlink.MAV_MISSION_TYPE_MISSION)
                msg = self.recv(["MISSION_ITEM_INT"], timeout)
                if msg is not None and msg.seq == seq:
                    items.append(Item.from_message(msg))
                    break
            else:
                raise GcsError(f"mission download: no item {seq}")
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
        identity = self.identity()
        value = custom_mode(identity, mode)
        main, sub = (value, 0) if identity is Identity.ARDUSUB else ((value >> 16) & 0xFF, (value >> 24) & 0xFF)
        self.command_accepted(f"mode {mode.value}", mavlink.MAV_CMD_DO_SET_MODE,
                              float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub))

    def param_get(self, name: str) -> float:
        """PARAM_REQUEST_READ by name; GcsError if the vehicle has no such parameter."""
        self.conn.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
        msg = self._param_value(name)
        if msg is None:
            raise GcsError(f"parameter {name}: no PARAM_VALUE within {self.timeout:g} s (unknown name?)")
        return float(msg.param_value)

    def param_set(self, name: str, value: float) -> float:
        """PARAM_SET (REAL32); returns the value the vehicle confirmed. GcsError with the
        vehicle's reason when it answers with another value (a refused set)."""
        mark = time.monotonic()
        self.conn.mav.param_set_send(self.target_system, self.target_component, name.encode(), value,
                                     mavlink.MAV_PARAM_TYPE_REAL32)
        msg = self._param_value(name)
        if msg is None:
            raise GcsError(f"parameter {name}: no PARAM_VALUE within {self.timeout:g} s (unknown name?)")
        if not math.isclose(msg.param_value, value, rel_tol=1e-6, abs_tol=1e-6):
            reason = self.reason_since(mark)
            raise GcsError(f"parameter {name}: {value:g} refused, value stays {msg.param_value:g}"
                           + (f" ({reason})" if reason else ""))
        return float(msg.param_value)

    def param_list(self) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST), missing indices asked for again once."""
        self.conn.mav.param_request_list_send(self.target_system, self.target_component)
        values: dict[int, tuple[str, float]] = {}
        count = None
        for _round in range(2):
            while count is None or len(values) < count:
                msg = self.recv(["PARAM_VALUE"], min(self.timeout, 2.0) if values else self.timeout)
                if msg is None:
                    break
                count = msg.param_count
                values[msg.param_index] = (param_name(msg), float(msg.param_value))
            if count is None:
                raise GcsError(f"no PARAM_VALUE within {self.timeout:g} s")
            for index in sorted(set(range(count)) - set(values)):
                self.conn.mav.param_request_read_send(self.target_system, self.target_component, b"", index)
        if len(values) < count:
            raise GcsError(f"parameter list: {count - len(values)} of {count} parameters never arrived")
        return dict(values[i] for i in sorted(values))

    def _param_value(self, name: str):
        deadline = time.monotonic() + self.timeout
        while (msg := self.recv(["PARAM_VALUE"], max(0.0, deadline - time.monotonic()))) is not None:
            if param_name(msg) == name:
                return msg
        return None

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


def failing_sensors(sys_status) -> list[str]:
    """Names of the SYS_STATUS sensors enabled but not healthy (docs/health.md)."""
    bad = sys_status.onboard_control_sensors_enabled & ~sys_status.onboard_control_sensors_health
    names = []
    for bit, entry in mavlink.enums["MAV_SYS_STATUS_SENSOR"].items():
        if bit & bad and bit & (bit - 1) == 0:
            names.append(entry.name.removeprefix("MAV_SYS_STATUS_"))
    return names


def watch_line(gcs: GroundStation, latest: dict) -> str:
    """One line of `auv-gcs watch` from the latest message of each kind."""
    hb = latest.get("HEARTBEAT")
    parts = [gcs.mode_name(hb) if hb else "no heartbeat"]
    if hb is not None:
        parts.append("armed" if hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED else "disarmed")
    pos, glob = latest.get("LOCAL_POSITION_NED"), latest.get("GLOBAL_POSITION_INT")
    if glob is not None:
        parts.append(f"{glob.lat / 1e7:.6f},{glob.lon / 1e7:.6f}")
    if pos is not None:
        parts.append(f"N {pos.x:.1f} E {pos.y:.1f} m, depth {pos.z:.1f} m")
    hud = latest.get("VFR_HUD")
    if hud is not None:
        parts.append(f"speed {hud.airspeed:.2f} m/s")
    current = latest.get("MISSION_CURRENT")
    if current is not None:
        total = getattr(current, "total", 0)
        state = getattr(current, "mission_state", 0)
        state_name = mavlink.enums["MISSION_STATE"][state].name.removeprefix("MISSION_STATE_") \
            if state in mavlink.enums["MISSION_STATE"] else str(state)
        parts.append(f"item {current.seq}" + (f"/{total}" if total and total != 65535 else "")
                     + f" {state_name.lower()}")
    health = []
    if hb is not None:
        health.append(mavlink.enums["MAV_STATE"][hb.system_status].name.removeprefix("MAV_STATE_"))
    status = latest.get("SYS_STATUS")
    if status is not None:
        health += [f"{name} failing" for name in failing_sensors(status)]
    if health:
        parts.append("health " + ", ".join(health))
    if gcs.texts:
        parts.append(f"last text: {gcs.texts[-1][1]}")
    return " | ".join(parts)


def watch(gcs: GroundStation, count: int | None, printer: Callable[[str], None] = print) -> int:
    """Print a line a second (mode, armed, position, depth, speed, mission item, health) until
    `count` lines (None: until Ctrl-C); returns the number of lines printed. GcsError when the
    vehicle's heartbeat stops for `gcs.timeout`."""
    latest: dict = {} if gcs.heartbeat is None else {"HEARTBEAT": gcs.heartbeat}
    said = gcs.say
    gcs.say = lambda text: None  # STATUSTEXT shows in the lines ("last text")
    printed = 0
    try:
        next_line = time.monotonic() + 1.0
        while count is None or printed < count:
            msg = gcs.recv(None, max(0.0, next_line - time.monotonic()))
            if msg is not None:
                latest[msg.get_type()] = msg
                if msg.get_type() == "HEARTBEAT":
                    gcs.send_heartbeat()
                continue
            next_line += 1.0
            if gcs.last_heartbeat is None or time.monotonic() - gcs.last_heartbeat > gcs.timeout:
                raise GcsError(f"vehicle heartbeat lost for {gcs.timeout:g} s")
            printer(watch_line(gcs, latest))
            printed += 1
    finally:
        gcs.say = said
    return printed


def _positive(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return value


def _count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {text}")
    return value


def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="auv-gcs", description=__doc__)
    p.add_argument("--connect", default="udpin:127.0.0.1:14550", help="pymavlink connection string")
    p.add_argument("--sysid", type=int, default=1, help="vehicle system id")
    p.add_argument("--timeout", type=_positive, default=10.0,
                   help="wall seconds to wait for the vehicle: its heartbeat and each reply")
    p.add_argument("--mission-timeout", type=_positive, default=600.0,
                   help="wall seconds to follow a mission (fly)")
    p.add_argument("--signing-key", default=None, metavar="PASSPHRASE",
                   help="sign with this key (64 hex digits, or a passphrase hashed as MAVProxy does; "
                        "default: unsigned)")
    sub = p.add_subparsers(dest="action", required=True)
    sub.add_parser("upload", help="upload a mission file").add_argument("mission", type=Path)
    sub.add_parser("fly", help="upload, check, arm, start and follow a mission").add_argument("mission", type=Path)
    sub.add_parser("download", help="download the mission to a .waypoints or .plan file").add_argument(
        "output", type=Path)
    sub.add_parser("arm")
    sub.add_parser("disarm")
    sub.add_parser("start", help="MISSION_START, then follow the mission")
    sub.add_parser("mode", help="print the mode, or change it").add_argument(
        "mode", nargs="?", default=None, help=", ".join(m.value for m in Mode))
    param = sub.add_parser("param", help="read and write parameters")
    psub = param.add_subparsers(dest="param_action", required=True)
    psub.add_parser("get").add_argument("name")
    pset = psub.add_parser("set")
    pset.add_argument("name")
    pset.add_argument("value", type=float)
    psub.add_parser("list")
    w = sub.add_parser("watch", help="a line a second: mode, armed, position, depth, speed, item, health")
    w.add_argument("--count", type=_count, default=None, help="stop after N lines (default: until Ctrl-C)")
    return p


def fly(gcs: GroundStation, items: list[Item], timeout: float) -> dict:
    """Upload, verify by download, arm, start and follow; returns figures of the operation."""
    items = gcs.for_vehicle(items)
    upload_s = gcs.upload(items)
    gcs.say(f"uploaded {len(items)} items in {upload_s * 1e3:.0f} ms")
    back = gcs.download()
    mismatched = [a.seq for a, b in zip(items, back) if not same_item(a, b)]
    if len(back) != len(items) or mismatched:
        raise GcsError(f"downloaded mission differs from the upload (items {mismatched}, {len(back)} items)")
    gcs.say("download matches the upload field by field")
    gcs.arm(True)
    gcs.start_mission()
    gcs.say("armed, mission started")
    reached = gcs.follow(len(items), timeout)
    gcs.arm(False)
    gcs.say("disarmed")
    return {"upload_s": upload_s, "reached": reached}


def save_mission(gcs: GroundStation, path: Path, items: list[Item]) -> None:
    """Write a download: a .plan (the planned home from item 0 under ArduPilot, else from
    HOME_POSITION) or WPL 110 text."""
    if path.suffix.lower() == ".plan":
        home = None if gcs.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else gcs.home_position()
        write_plan(path, items, home, gcs.autopilot)
    else:
        write_mission(path, items)


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    items: list[Item] = []
    try:  # the file first: a bad one costs no wait for the vehicle
        if args.action in ("upload", "fly"):
            items = read_mission(args.mission)
        if args.action == "download" and not args.output.parent.is_dir():
            raise GcsError(f"download: folder {args.output.parent} does not exist")
    except GcsError as exc:
        print(f"auv-gcs: {exc}", file=sys.stderr)
        return 2
    try:
        key = None if args.signing_key is None else key_from_text(args.signing_key)
        gcs = GroundStation(args.connect, args.sysid, signing_key=key, timeout=args.timeout)
    except (ValueError, OSError) as exc:
        print(f"auv-gcs: --connect {args.connect}: {exc}", file=sys.stderr)
        return 2
    try:
        gcs.wait_heartbeat()
        if args.action == "upload":
            gcs.say(f"uploaded in {gcs.upload(gcs.for_vehicle(items)) * 1e3:.0f} ms")
        elif args.action == "fly":
            fly(gcs, items, args.mission_timeout)
        elif args.action == "download":
            items = gcs.download()
            save_mission(gcs, args.output, items)
            gcs.say(f"{len(items)} items written to {args.output}")
        elif args.action in ("arm", "disarm"):
            gcs.arm(args.action == "arm")
            gcs.say(f"{args.action}ed")
        elif args.action == "start":
            gcs.start_mission()
            gcs.say("mission started")
        elif args.action == "mode":
            if args.mode is not None:
                gcs.set_mode(args.mode)
                deadline = time.monotonic() + gcs.timeout  # accepted: wait for the heartbeat to show it
                while gcs.mode_name() != args.mode.upper() and time.monotonic() < deadline:
                    gcs.recv(["HEARTBEAT"], max(0.0, deadline - time.monotonic()))
            print(gcs.mode_name())
        elif args.action == "param":
            if args.param_action == "get":
                print(f"{args.name.upper()} = {gcs.param_get(args.name.upper()):g}")
            elif args.param_action == "set":
                print(f"{args.name.upper()} = {gcs.param_set(args.name.upper(), args.value):g}")
            else:
                for name, value in gcs.param_list().items():
                    print(f"{name:<16} {value:g}")
        elif args.action == "watch":
            watch(gcs, args.count)
    except GcsError as exc:
        print(f"auv-gcs: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130 if args.action != "watch" else 0
    finally:
        gcs.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
