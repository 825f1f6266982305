"""Mission items and the active mission: what was uploaded, kept bit-exact and persisted.

Items (`MissionItem`) keep every MISSION_ITEM_INT field exactly as uploaded, so a download
returns them bit-exact (docs/mavlink-clients.md R5.4). `MissionStore` persists the active
mission atomically before the upload is acknowledged (`autopilot.persist`). What each item
may hold is checked in `autopilot.mission_checks` (R4.5); how a mission is flown, as
`autopilot.path` segments with a desired speed each (R9), is `autopilot.mission_plan`.

Supported commands (everything else is refused with MAV_MISSION_UNSUPPORTED):

* NAV_WAYPOINT (16): p1 hold [s] (finite, >= 0: NaN is refused, R2.3, since the hold is
  used), p2 acceptance radius [m] (<= 0 or NaN = WP_RADIUS: NaN is MAVSDK's "not set"),
  p3 pass radius and p4 yaw are stored but not used (NaN allowed). Flown as a `Line` from the
  previous point. The first leg starts where the vehicle is when the mission starts, as
  ArduPilot does; if the vehicle is already within the acceptance radius of the first
  waypoint, that leg is skipped and the item is reached at once (this is how the paper's
  line and helix cases start on the path although the vehicle starts a few metres off it).
  A NAV_WAYPOINT at x = y = 0 in a global frame is the placeholder MAVSDK uploads to clear
  a mission under the ardusub identity (R4.7): accepted, stored, never flown.
* NAV_LOITER_TURNS (18): the helix (R9). p1 turns (> 0, fractions allowed), p3 radius [m],
  positive = clockwise seen from above (north towards east), negative = counter-clockwise,
  x/y the centre, z the *final* depth. MAVLink defines no descent profile; the choice here:
  the helix is entered on its circle at the bearing of the previous point seen from the
  centre, at the depth where the item began (the previous point's depth), and the depth
  changes linearly with the angle travelled, reaching z after p1 turns (constant pitch, as
  the paper's helix). When the previous point is not on the circle at that depth, a radial
  `Line` leads from it to the entry point first (horizontal, since the depth is kept),
  unless it is within WP_RADIUS of the entry point (no centimetre-long legs: the helix then
  starts at the entry point). A previous point exactly on the axis enters at bearing 0.
* NAV_DELAY (93): p1 hold time [s] (>= 0; p1 = -1, "time of day", is refused). A leg with
  no segment: the loop holds for `Leg.hold` seconds.
* DO_CHANGE_SPEED (178): p2 = desired resultant speed U_d [m/s] for the following segments
  (-1 = no change, -2 = back to NAV_SPEED); p1 (speed type), p3, p4 and x/y/z (MAVSDK sends
  z = NaN) are not used.

Frames (R9): GLOBAL (0) and GLOBAL_INT (5): x/y = lat/lon * 1e7, z = altitude AMSL, depth =
home altitude - z. GLOBAL_RELATIVE_ALT (3) and GLOBAL_RELATIVE_ALT_INT (6): z relative to
home, depth = -z. LOCAL_NED (1): x/y = north/east metres * 1e4 (MAVLink spec), z = depth.
MISSION (2) is accepted for the commands without a position. Horizontal positions are
converted with pymap3d.geodetic2ned around home at home altitude (the tangent plane);
depth is measured along the local vertical as above, so the curvature drop of the tangent
plane (0.08 m at 1 km) is not mixed into depth.

Item 0: under the ardusub identity item 0 is the home position, as in ArduPilot: it is
stored and returned as uploaded but never validated beyond its mission_type, never flown,
and does not move the vehicle's home. Under the generic identity item 0 is a normal item,
validated and flown like any other (a QGC WPL file written for ArduPilot then starts with a
waypoint at home: delete its line 0 for generic).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.path import Vec3
from autopilot.persist import (
    DurableWriter,
    encode_document,
    float_from_json,
    float_to_json,
    read_document,
    write_document,
)

NAV_WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_TURNS = mavlink.MAV_CMD_NAV_LOITER_TURNS
NAV_DELAY = mavlink.MAV_CMD_NAV_DELAY
DO_CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
SUPPORTED_COMMANDS = {NAV_WAYPOINT: "NAV_WAYPOINT", NAV_LOITER_TURNS: "NAV_LOITER_TURNS",
                      NAV_DELAY: "NAV_DELAY", DO_CHANGE_SPEED: "DO_CHANGE_SPEED"}
POSITION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_TURNS})

GLOBAL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
LOCAL_FRAMES = frozenset({mavlink.MAV_FRAME_LOCAL_NED})
POSITION_FRAMES = GLOBAL_FRAMES | RELATIVE_FRAMES | LOCAL_FRAMES
COMMAND_FRAMES = POSITION_FRAMES | {mavlink.MAV_FRAME_MISSION}

LOCAL_SCALE = 1e4  # MISSION_ITEM_INT x/y in LOCAL_NED: metres * 1e4 (MAVLink spec)
DEG_SCALE = 1e7    # MISSION_ITEM_INT x/y in global frames: degrees * 1e7
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
SPEED_NO_CHANGE, SPEED_DEFAULT = -1.0, -2.0


@dataclass(frozen=True)
class Home:
    """Home position: lat, lon [deg], alt [m AMSL] (the sea surface above home for a sub)."""

    lat: float
    lon: float
    alt: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat) and -90.0 <= self.lat <= 90.0):
            raise ValueError(f"home latitude {self.lat!r} must be within [-90, 90] deg")
        if not (math.isfinite(self.lon) and -180.0 <= self.lon <= 180.0):
            raise ValueError(f"home longitude {self.lon!r} must be within [-180, 180] deg")
        if not math.isfinite(self.alt):
            raise ValueError(f"home altitude {self.alt!r} must be finite")


def geodetic_to_ned(lat: float, lon: float, home: Home) -> tuple[float, float]:
    """North, east [m] of (lat, lon) [deg] on the tangent plane at home (pymap3d)."""
    n, e, _ = pymap3d.geodetic2ned(lat, lon, home.alt, home.lat, home.lon, home.alt)
    return float(n), float(e)


def ned_to_geodetic(north: float, east: float, home: Home) -> tuple[float, float]:
    """Lat, lon [deg] of the point `north`, `east` [m] from home on the tangent plane.

    Inverse of geodetic_to_ned to 1 mm within 3 km (the tangent plane rises above the
    surface the inverse projects onto), far below the 1e-7 deg (1 cm) of MAVLink's lat/lon.
    """
    lat, lon, _ = pymap3d.ned2geodetic(north, east, 0.0, home.lat, home.lon, home.alt)
    return float(lat), float(lon)


# --------------------------------------------------------------------------- items

class ItemRejected(ValueError):
    """An item refused with MAV_MISSION_RESULT `code`; str() says why, naming the item."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class MissionItem:
    """All MISSION_ITEM_INT fields except the targets, exactly as received (R5.4).

    x, y are int32 (deg * 1e7 or local m * 1e4), z and param1..4 float32 values.
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION

    @classmethod
    def from_mavlink(cls, msg: Any) -> MissionItem:
        """From a decoded MISSION_ITEM_INT, or a float MISSION_ITEM (R4.2).

        The float item's x/y are converted to the int encoding of its frame (deg * 1e7,
        local m * 1e4, else rounded); NaN, inf or out-of-int32 x/y raise ItemRejected with
        INVALID_PARAM5_X / INVALID_PARAM6_Y.
        """
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            if msg.frame in LOCAL_FRAMES:
                scale = LOCAL_SCALE
            elif msg.frame in GLOBAL_FRAMES | RELATIVE_FRAMES and _has_location(msg.command):
                scale = DEG_SCALE
            else:
                scale = 1.0
            x = _float_to_int(x * scale, msg.seq, "x", mavlink.MAV_MISSION_INVALID_PARAM5_X)
            y = _float_to_int(y * scale, msg.seq, "y", mavlink.MAV_MISSION_INVALID_PARAM6_Y)
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                   msg.param1, msg.param2, msg.param3, msg.param4, int(x), int(y), msg.z,
                   getattr(msg, "mission_type", mavlink.MAV_MISSION_TYPE_MISSION))

    def to_mavlink(self, target_system: int, target_component: int,
                   current: int | None = None) -> mavlink.MAVLink_mission_item_int_message:
        """MISSION_ITEM_INT with every field as stored; `current` overrides the flag."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current if current is None else current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z,
            self.mission_type)

    def to_json(self) -> dict[str, Any]:
        return {k: float_to_json(v) if isinstance(v, float) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> MissionItem:
        """Inverse of to_json; raises ValueError/KeyError/TypeError on a malformed record."""
        values: dict[str, Any] = {}
        for f in fields(cls):
            raw = data[f.name]
            if f.type == "float":
                values[f.name] = float_from_json(raw)
            elif isinstance(raw, int) and not isinstance(raw, bool):
                values[f.name] = raw
            else:
                raise TypeError(f"mission item field {f.name}: expected an integer, got {raw!r}")
        return cls(**values)


def _has_location(command: int) -> bool:
    """Whether x/y of `command` are a position (pymavlink's MAV_CMD metadata, as MAVProxy)."""
    entry = mavlink.enums["MAV_CMD"].get(command)
    return bool(entry is not None and getattr(entry, "has_location", False))


def _float_to_int(value: float, seq: int, name: str, code: int) -> int:
    if not math.isfinite(value) or not INT32_MIN <= round(value) <= INT32_MAX:
        raise ItemRejected(code, f"mission item {seq}: {name} = {value!r} is not a finite "
                                 "int32 after scaling")
    return round(value)


def command_name(command: int) -> str:
    return SUPPORTED_COMMANDS.get(command, f"command {command}")


def is_placeholder(item: MissionItem) -> bool:
    """MAVSDK's clearing placeholder (R4.7): a NAV_WAYPOINT at x = y = 0 in a global frame."""
    return (item.command == NAV_WAYPOINT and item.frame in GLOBAL_FRAMES | RELATIVE_FRAMES
            and item.x == 0 and item.y == 0)


def item_position(item: MissionItem, home: Home) -> Vec3:
    """NED position (north, east, depth) [m] of a positional item around `home` (R9).

    Raises ItemRejected: INVALID_PARAM5_X / 6_Y for latitude / longitude out of range,
    INVALID_PARAM7 for a non-finite z, UNSUPPORTED_FRAME for a frame without a position.
    """
    where = f"mission item {item.seq}: {command_name(item.command)}"
    if not math.isfinite(item.z):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM7, f"{where} z is {item.z!r}")
    if item.frame in LOCAL_FRAMES:
        return item.x / LOCAL_SCALE, item.y / LOCAL_SCALE, item.z
    if item.frame not in GLOBAL_FRAMES | RELATIVE_FRAMES:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                           f"{where} frame {item.frame} has no position")
    lat, lon = item.x / DEG_SCALE, item.y / DEG_SCALE
    if not -90.0 <= lat <= 90.0:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM5_X,
                           f"{where} latitude {lat:.7f} deg is out of range")
    if not -180.0 <= lon <= 180.0:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM6_Y,
                           f"{where} longitude {lon:.7f} deg is out of range")
    north, east = geodetic_to_ned(lat, lon, home)
    depth = home.alt - item.z if item.frame in GLOBAL_FRAMES else -item.z
    return north, east, depth



# --------------------------------------------------------------------------- mission + store

@dataclass(frozen=True)
class Mission:
    """The active mission: items with seq 0..n-1 (mission_type MISSION)."""

    items: tuple[MissionItem, ...] = ()

    def __post_init__(self) -> None:
        for i, item in enumerate(self.items):
            if item.seq != i:
                raise ValueError(f"mission item {i} has seq {item.seq}")

    def __len__(self) -> int:
        return len(self.items)

    def flown_seqs(self, home_is_item0: bool) -> tuple[int, ...]:
        """Seqs of the items the vehicle flies or holds at (not DO_*, home or placeholder)."""
        return tuple(item.seq for item in self.items
                     if not (home_is_item0 and item.seq == 0)
                     and item.command in (NAV_WAYPOINT, NAV_LOITER_TURNS, NAV_DELAY)
                     and not is_placeholder(item))


MISSION_SCHEMA = "auv-autopilot/mission"


def _parse_mission(payload: Any) -> Mission:
    return Mission(tuple(MissionItem.from_json(d) for d in payload["items"]))


class MissionStore:
    """The active mission, persisted to `state_dir/mission.json` before it is used.

    `load_problem` tells why a persisted mission could not be loaded (it was moved aside and
    the store starts empty). With state_dir None nothing is persisted (in-process runs).
    """

    FILENAME = "mission.json"

    def __init__(self, state_dir: Path | None, wall_clock: Callable[[], float] = time.time,
                 writer: DurableWriter | None = None):
        self.path = None if state_dir is None else Path(state_dir) / self.FILENAME
        self.writer = writer
        self.mission = Mission()
        self.load_problem: str | None = None
        if self.path is not None:
            loaded = read_document(self.path, MISSION_SCHEMA, _parse_mission,
                                   wall_clock=wall_clock)
            self.load_problem = loaded.problem
            if loaded.value is not None:
                self.mission = loaded.value

    def replace(self, mission: Mission) -> None:
        """Persist `mission` atomically, then make it active (raises OSError on failure)."""
        if self.path is not None:
            write_document(self.path, MISSION_SCHEMA, self._payload(mission))
        self.mission = mission

    def submit(self, mission: Mission) -> int | None:
        """Start saving `mission` on the writer's thread and return its ticket (activate it
        with `replace_saved` once the ticket is durable); None: there is no writer, and it was
        saved and activated here (`replace`). Raises OSError if it cannot be saved."""
        if self.writer is None or self.path is None:
            self.replace(mission)
            return None
        return self.writer.submit(self.path, encode_document(MISSION_SCHEMA, self._payload(mission)))

    def replace_saved(self, mission: Mission) -> None:
        """Make `mission`, whose file the writer has written, active."""
        self.mission = mission

    def resume(self) -> None:
        """After a failed save: accept saves again (the file on disk is the old mission)."""
        if self.writer is not None and self.path is not None:
            self.writer.resume(self.path)

    @staticmethod
    def _payload(mission: Mission) -> dict[str, Any]:
        return {"items": [item.to_json() for item in mission.items]}
