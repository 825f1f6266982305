"""`auv-gcs`: a small pymavlink ground station: upload, download, compare, arm, start, follow.

    auv-gcs --connect udpin:127.0.0.1:14550 fly examples/helix.waypoints
    auv-gcs upload examples/helix.plan        auv-gcs download saved.waypoints

Mission files: QGroundControl WPL 110 text (`seq current frame cmd p1 p2 p3 p4 x y z autocontinue`,
x/y in degrees for global frames, `nan` allowed) and QGroundControl `.plan` JSON (SimpleItems).
Items go out as MISSION_ITEM_INT (x/y scaled by 1e7 for global frames, 1e4 for local frames as
the MAVLink spec says); the vehicle's MISSION_REQUEST_INT / MISSION_REQUEST are answered until its
MISSION_ACK. `fly` = upload, download and compare field by field, arm, MISSION_START, print each
MISSION_CURRENT / MISSION_ITEM_REACHED until the mission completes, disarm.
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

from link.mavlink_signing import key_from_text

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
    try:
        plan = json.loads(text)
        raw = plan["mission"]["items"]
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise GcsError(f"{path}: not a QGroundControl .plan file: {exc}") from None
    items = []
    for seq, entry in enumerate(raw):
        if entry.get("type") != "SimpleItem":
            raise GcsError(f"{path}: item {seq}: only SimpleItem is supported, got {entry.get('type')!r}")
        params = [math.nan if p is None else float(p) for p in entry["params"]]
        items.append(Item(seq, 1 if seq == 0 else 0, int(entry["frame"]), int(entry["command"]), *params,
                          int(bool(entry.get("autoContinue", True)))))
    return items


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


class GroundStation:
    """A pymavlink connection acting as a GCS (sysid 255, compid 190) towards vehicle `target`."""

    def __init__(self, connect: str, target_system: int = 1, target_component: int = 1,
                 printer: Callable[[str], None] = print, signing_key: bytes | None = None) -> None:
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
        self.last_heartbeat: float | None = None
        self.autopilot: int | None = None  # HEARTBEAT.autopilot of the vehicle, once heard
        self.current_seq = -1
        #: (time_boot_ms, x, y, z [m NED], current mission seq) of every LOCAL_POSITION_NED seen
        self.track: list[tuple[float, float, float, float, int]] = []

    def close(self) -> None:
        self.conn.close()

    def recv(self, types: list[str] | None, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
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
                self.say(f"vehicle: {msg.text}")
            elif kind == "MISSION_CURRENT":
                self.current_seq = msg.seq
            elif kind == "HEARTBEAT":
                self.autopilot = msg.autopilot
            elif kind == "LOCAL_POSITION_NED":
                self.track.append((msg.time_boot_ms, msg.x, msg.y, msg.z, self.current_seq))
            if types is None or msg.get_type() in types:
                return msg

    def wait_heartbeat(self, timeout: float = 30.0) -> None:
        if self.recv(["HEARTBEAT"], timeout) is None:
            raise GcsError(f"no HEARTBEAT from system {self.target_system} within {timeout:.0f} s")
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def for_vehicle(self, items: list[Item]) -> list[Item]:
        """The items to upload to this vehicle (`for_autopilot` with its HEARTBEAT.autopilot)."""
        if self.autopilot is None:
            return items
        chosen = for_autopilot(items, self.autopilot)
        if len(chosen) != len(items):
            self.say("item 0 of the file is the planned home: not uploaded to a PX4-style vehicle")
        return chosen

    def command(self, command: int, *params: float, timeout: float = 3.0) -> int:
        """COMMAND_LONG with up to 7 params; returns the MAV_RESULT of its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.target_system, self.target_component, command, 0, *p)
        deadline = time.monotonic() + timeout
        while (msg := self.recv(["COMMAND_ACK"], max(0.0, deadline - time.monotonic()))) is not None:
            if msg.command == command:
                return msg.result
        raise GcsError(f"no COMMAND_ACK for command {command} within {timeout} s")

    def set_message_interval(self, message_id: int, rate_hz: float) -> None:
        """SET_MESSAGE_INTERVAL: ask the vehicle to stream `message_id` at `rate_hz`."""
        result = self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(message_id), 1e6 / rate_hz)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise GcsError(f"SET_MESSAGE_INTERVAL {message_id} refused: {mavlink.enums['MAV_RESULT'][result].name}")

    def upload(self, items: list[Item], timeout: float = 10.0) -> float:
        """Serve the vehicle's requests until MISSION_ACK; returns the wall time [s]."""
        started = time.monotonic()
        self.conn.mav.mission_count_send(self.target_system, self.target_component, len(items),
                                         mavlink.MAV_MISSION_TYPE_MISSION)
        while True:
            msg = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout)
            if msg is None:
                raise GcsError("mission upload: the vehicle stopped requesting items")
            if msg.get_type() == "MISSION_ACK":
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise GcsError(f"mission upload refused: {mavlink.enums['MAV_MISSION_RESULT'][msg.type].name}")
                return time.monotonic() - started
            if not 0 <= msg.seq < len(items):
                raise GcsError(f"mission upload: vehicle asked for item {msg.seq} of {len(items)}")
            self.conn.mav.send(items[msg.seq].message(self.target_system, self.target_component))

    def download(self, timeout: float = 5.0) -> list[Item]:
        self.conn.mav.mission_request_list_send(self.target_system, self.target_component,
                                                mavlink.MAV_MISSION_TYPE_MISSION)
        count = self.recv(["MISSION_COUNT"], timeout)
        if count is None:
            raise GcsError("mission download: no MISSION_COUNT")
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

    def wait_armable(self, timeout: float = 15.0) -> None:
        """Wait for SYS_STATUS to report the pre-arm checks healthy (navigation data present)."""
        deadline = time.monotonic() + timeout
        while (msg := self.recv(["SYS_STATUS"], max(0.0, deadline - time.monotonic()))) is not None:
            if msg.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK:
                return
        raise GcsError(f"the vehicle did not become armable within {timeout:.0f} s (pre-arm checks)")

    def arm(self, armed: bool = True) -> None:
        if armed:
            self.wait_armable()
        result = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise GcsError(f"{'arm' if armed else 'disarm'} refused: {mavlink.enums['MAV_RESULT'][result].name}")

    def start_mission(self) -> None:
        result = self.command(mavlink.MAV_CMD_MISSION_START, 0.0, 0.0)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise GcsError(f"MISSION_START refused: {mavlink.enums['MAV_RESULT'][result].name}")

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
                self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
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


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="auv-gcs", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", default="udpin:127.0.0.1:14550", help="pymavlink connection string")
    p.add_argument("--sysid", type=int, default=1, help="vehicle system id")
    p.add_argument("--timeout", type=float, default=600.0, help="wall seconds to wait for the mission")
    p.add_argument("--signing-key", default=None, metavar="PASSPHRASE",
                   help="sign with this key (64 hex digits, or a passphrase hashed as MAVProxy does)")
    sub = p.add_subparsers(dest="action", required=True)
    for name in ("upload", "fly"):
        s = sub.add_parser(name)
        s.add_argument("mission", type=Path)
    sub.add_parser("download").add_argument("output", type=Path)
    sub.add_parser("arm")
    sub.add_parser("disarm")
    sub.add_parser("start")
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


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    gcs = GroundStation(args.connect, args.sysid,
                        signing_key=None if args.signing_key is None else key_from_text(args.signing_key))
    try:
        gcs.wait_heartbeat()
        if args.action == "upload":
            gcs.say(f"uploaded in {gcs.upload(read_mission(args.mission)) * 1e3:.0f} ms")
        elif args.action == "fly":
            fly(gcs, read_mission(args.mission), args.timeout)
        elif args.action == "download":
            items = gcs.download()
            write_mission(args.output, items)
            gcs.say(f"{len(items)} items written to {args.output}")
        elif args.action in ("arm", "disarm"):
            gcs.arm(args.action == "arm")
        elif args.action == "start":
            gcs.start_mission()
    except GcsError as exc:
        print(f"auv-gcs: {exc}", file=sys.stderr)
        return 1
    finally:
        gcs.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
