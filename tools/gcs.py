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

The client is `tools/ground_station.py`; the mission files are read and written by
`tools/mission_files.py`.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.runtime import CommandParser
from autopilot.modes import Mode
from link.mavlink.signing import key_from_text
from tools.ground_station import GroundStation
from tools.mission_files import GcsError, Item, read_mission, same_item, write_mission, write_plan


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
    if gcs.seen.statustexts:
        parts.append(f"last text: {gcs.seen.statustexts[-1][1]}")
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


def _mode(gcs: GroundStation, args: argparse.Namespace, items: list[Item]) -> None:
    if args.mode is not None:
        gcs.set_mode(args.mode)
        deadline = time.monotonic() + gcs.timeout  # accepted: wait for the heartbeat to show it
        while gcs.mode_name() != args.mode.upper() and time.monotonic() < deadline:
            gcs.recv(["HEARTBEAT"], max(0.0, deadline - time.monotonic()))
    print(gcs.mode_name())


def _param(gcs: GroundStation, args: argparse.Namespace, items: list[Item]) -> None:
    if args.param_action == "get":
        print(f"{args.name.upper()} = {gcs.param_get(args.name.upper()):g}")
    elif args.param_action == "set":
        print(f"{args.name.upper()} = {gcs.param_set(args.name.upper(), args.value):g}")
    else:
        for name, value in gcs.param_list().items():
            print(f"{name:<16} {value:g}")


def _download(gcs: GroundStation, args: argparse.Namespace, items: list[Item]) -> None:
    items = gcs.download()
    save_mission(gcs, args.output, items)
    gcs.say(f"{len(items)} items written to {args.output}")


def _arm(gcs: GroundStation, args: argparse.Namespace, items: list[Item]) -> None:
    gcs.arm(args.action == "arm")
    gcs.say(f"{args.action}ed")


def _start(gcs: GroundStation, args: argparse.Namespace, items: list[Item]) -> None:
    gcs.start_mission()
    gcs.say("mission started")


#: what each action does once the vehicle's heartbeat is in (GcsError on failure)
ACTIONS: dict[str, Callable[[GroundStation, argparse.Namespace, list[Item]], object]] = {
    "upload": lambda gcs, args, items: gcs.say(f"uploaded in {gcs.upload(gcs.for_vehicle(items)) * 1e3:.0f} ms"),
    "fly": lambda gcs, args, items: fly(gcs, items, args.mission_timeout),
    "download": _download, "arm": _arm, "disarm": _arm, "start": _start, "mode": _mode, "param": _param,
    "watch": lambda gcs, args, items: watch(gcs, args.count),
}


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
        ACTIONS[args.action](gcs, args, items)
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
