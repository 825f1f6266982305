"""Mission files a ground station reads and writes, and the items it sends (R5.4).

Mission files: QGroundControl WPL 110 text (`seq current frame cmd p1 p2 p3 p4 x y z autocontinue`,
x/y in degrees for global frames, `nan` allowed; item 0 is the planned home) and QGroundControl
`.plan` JSON (SimpleItems; its `plannedHomePosition` becomes item 0 and its items 1..N, the
numbering QGroundControl uploads to an ArduPilot vehicle, so a `.plan` and the `.waypoints` of
the same mission read the same). Items go out as MISSION_ITEM_INT (x/y scaled by 1e7 for global
frames, 1e4 for local frames as the MAVLink spec says). `same_item` compares a download with its
upload as a client does; `for_autopilot` picks what to upload to a given autopilot.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields, replace
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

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
