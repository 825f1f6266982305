"""Mission items, their validation, the mission store, and missions as path segments.

Items (`MissionItem`) keep every MISSION_ITEM_INT field exactly as uploaded, so a download
returns them bit-exact (docs/mavlink-clients.md R5.4). `check_item` refuses an item with the
specific MAV_MISSION_RESULT of R4.5. `MissionStore` persists the active mission atomically
before the upload is acknowledged (`autopilot.persist`). `build_plan` turns a mission into
`autopilot.path` segments with a desired speed each (R9).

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

Pitch envelope (MIS_MAX_ELEV, docs/missions.md): no leg of a mission may be steeper than
`VehicleConfig.max_elevation` (autopilot/params.py), measured as the path elevation |ups_P| of eq (4). At upload
(`check_leg`, fed item by item with the `TrackEnd` of the items before) a waypoint leg
between two items steeper than it is refused with INVALID_PARAM7 (its depth makes it steep)
and a helix whose start depth is fixed by the item before (its elevation is
atan(|dz| / (turns 2 pi R))) with INVALID_PARAM1 (add turns). The first leg starts where the
vehicle is, unknown at upload; `build_plan` flies a steep one within the limit instead: a
waypoint leg becomes a spiral and a level leg (`limited_line`: a clockwise helix of
MIS_SPIRAL_RAD through the start, entered towards the target, of whole turns at or below
the limit, that changes the whole depth and so ends straight above or below the start, then
the leg to the waypoint at its depth), and a helix gets more of itself first
(`limited_helix`: the same circle at the limit elevation from the entry depth down or up
to where the item's own turns, also at the limit, end at its z).
The same applies to any leg that turns out steep at mission start (a mission flown from
another item, or stored before MIS_MAX_ELEV was lowered).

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
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import pymap3d
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.params import DEFAULT_CONFIG, PARAMS_BY_NAME, VehicleConfig
from autopilot.path import Helix, Line, PathSequence, Segment, Vec3, path_elevation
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
_COINCIDENT = 1e-6  # m: points closer than this are the same point
_ELEVATION_SLACK = 1e-6  # rad: float32 round-off of an item sitting exactly on the limit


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


def _param_code(n: int) -> int:
    return getattr(mavlink, f"MAV_MISSION_INVALID_PARAM{n}")


def _check_optional(item: MissionItem, n: int, label: str) -> None:
    """An optional param: NaN = not set; otherwise finite and >= 0 (INVALID_PARAMn)."""
    value = getattr(item, f"param{n}")
    if math.isnan(value):
        return
    if not math.isfinite(value) or value < 0.0:
        raise ItemRejected(_param_code(n), f"mission item {item.seq}: "
                           f"{command_name(item.command)} {label} (param{n}) = {value!r}, "
                           "must be finite and >= 0")


def check_item(item: MissionItem, *, mission_type: int, home: Home, config: VehicleConfig,
               home_item: bool = False) -> None:
    """Refuse an item with the MAV_MISSION_RESULT of R4.5 (raises ItemRejected), or return.

    `mission_type` is that of the MISSION_COUNT (a different item type gives INVALID);
    `home_item` marks item 0 under the ardusub identity (only its mission_type is checked).
    """
    where = f"mission item {item.seq}: {command_name(item.command)}"
    if item.mission_type != mission_type:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID, f"mission item {item.seq}: mission_type "
                           f"{item.mission_type} differs from the upload's {mission_type}")
    if home_item:
        return
    if item.command not in SUPPORTED_COMMANDS:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED, f"{where} is not supported (use "
                           + ", ".join(SUPPORTED_COMMANDS.values()) + ")")
    allowed = POSITION_FRAMES if item.command in POSITION_COMMANDS else COMMAND_FRAMES
    if item.frame not in allowed:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                           f"{where} frame {item.frame} is not supported (use "
                           + ", ".join(str(f) for f in sorted(allowed)) + ")")
    if is_placeholder(item):
        return
    if item.command == NAV_WAYPOINT:
        if not (math.isfinite(item.param1) and item.param1 >= 0.0):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"{where} hold time (param1) = {item.param1!r} s, must be "
                               "finite and >= 0")
        _check_optional(item, 2, "acceptance radius")
    elif item.command == NAV_LOITER_TURNS:
        if not (math.isfinite(item.param1) and item.param1 > 0.0):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"{where} turns (param1) = {item.param1!r}, must be > 0")
        if math.isnan(item.param3):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM3, f"{where} radius is NaN")
        if not (math.isfinite(item.param3) and 0.1 <= abs(item.param3) <= config.max_range):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM3,
                               f"{where} radius (param3) = {item.param3!r} m, |radius| must "
                               f"be within [0.1, {config.max_range:g}] m")
    elif item.command == NAV_DELAY:
        if not (math.isfinite(item.param1) and item.param1 >= 0.0):
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                               f"{where} delay (param1) = {item.param1!r} s, must be >= 0 "
                               "(time-of-day delays are not supported)")
    elif item.command == DO_CHANGE_SPEED:
        speed = item.param2
        if speed not in (SPEED_NO_CHANGE, SPEED_DEFAULT):
            try:
                PARAMS_BY_NAME["NAV_SPEED"].check(speed)
            except ValueError as exc:
                raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM2,
                                   f"{where} speed (param2): {exc}; or -1 = no change, "
                                   "-2 = default") from None
    if item.command in POSITION_COMMANDS:
        north, east, depth = item_position(item, home)
        if not 0.0 <= depth <= config.max_depth:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM7,
                               f"{where} depth {depth:.2f} m outside [0, {config.max_depth:g}]"
                               " m (MIS_MAX_DEPTH)")
        distance = math.hypot(north, east)
        if distance > config.max_range:
            raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM5_X,
                               f"{where} is {distance:.0f} m from home, more than "
                               f"MIS_MAX_RANGE = {config.max_range:g} m")


# --------------------------------------------------------------------------- pitch envelope

@dataclass(frozen=True)
class TrackEnd:
    """Where the items uploaded so far leave the vehicle, as far as they alone fix it.

    point: NED end (m, z = depth) of the last flown item, None while it depends on where the
    vehicle starts (no positional item yet, or a helix entered from the vehicle's bearing);
    depth [m]: its depth, None before the first positional item; seq: that item.
    """

    point: Vec3 | None = None
    depth: float | None = None
    seq: int = -1


def _degrees(angle: float) -> str:
    return f"{math.degrees(angle):.1f} deg"


def _limit_text(config: VehicleConfig) -> str:
    return f"MIS_MAX_ELEV {math.degrees(config.max_elevation):.4g} deg"


def _item_helix(item: MissionItem, prev: Vec3, home: Home) -> tuple[Vec3, Helix]:
    """The entry point and the helix of a NAV_LOITER_TURNS item flown from `prev` (module
    docstring: entered on its circle at the bearing of `prev`, at the depth of `prev`)."""
    cx, cy, z_end = item_position(item, home)
    radius, turns = abs(item.param3), item.param1
    off_axis = math.hypot(prev[0] - cx, prev[1] - cy)
    bearing = math.atan2(prev[1] - cy, prev[0] - cx) if off_axis > _COINCIDENT else 0.0
    entry = (cx + radius * math.cos(bearing), cy + radius * math.sin(bearing), prev[2])
    helix = Helix(cx, cy, radius, item.param3 > 0.0, bearing, entry[2],
                  (z_end - entry[2]) / (2.0 * math.pi * turns), turns)
    return entry, helix


def check_leg(item: MissionItem, previous: TrackEnd, *, home: Home, config: VehicleConfig,
              home_item: bool = False) -> TrackEnd:
    """Refuse `item` if the leg into it from `previous` is steeper than MIS_MAX_ELEV (raises
    ItemRejected), else return the TrackEnd after it. `item` must have passed `check_item`.

    A waypoint leg from a known point: INVALID_PARAM7 (its depth makes it steep). A helix from
    a known depth: elevation atan(|dz| / (turns 2 pi R)), INVALID_PARAM1 (add turns). Legs
    from the vehicle's position are not known here: `build_plan` flies them within the limit.
    """
    if home_item or is_placeholder(item) or item.command not in POSITION_COMMANDS:
        return previous
    where = f"mission item {item.seq}: {command_name(item.command)}"
    limit = config.max_elevation
    if item.command == NAV_WAYPOINT:
        target = item_position(item, home)
        start = previous.point
        if start is not None and math.dist(start, target) >= _COINCIDENT:
            elevation = path_elevation(Line(start, target))
            if elevation > limit + _ELEVATION_SLACK:
                dz = target[2] - start[2]
                need = abs(dz) / math.tan(limit)
                raise ItemRejected(
                    mavlink.MAV_MISSION_INVALID_PARAM7,
                    f"{where} {'descends' if dz > 0 else 'climbs'} {_degrees(elevation)} from item "
                    f"{previous.seq}, steeper than {_limit_text(config)}: put it at least "
                    f"{need:.0f} m away horizontally or within "
                    f"{math.hypot(target[0] - start[0], target[1] - start[1]) * math.tan(limit):.1f} m "
                    f"of item {previous.seq}'s depth")
        return TrackEnd(target, target[2], item.seq)
    cx, cy, z_end = item_position(item, home)
    if previous.depth is None:
        return TrackEnd(None, z_end, item.seq)  # starts at the vehicle's depth: see build_plan
    # the helix's elevation does not depend on its entry bearing: enter due north if unknown
    start = previous.point or (cx + abs(item.param3), cy, previous.depth)
    _, helix = _item_helix(item, start, home)
    elevation = path_elevation(helix)
    if elevation > limit + _ELEVATION_SLACK:
        dz = z_end - previous.depth
        need = abs(dz) / (math.tan(limit) * 2.0 * math.pi * helix.radius)
        raise ItemRejected(
            mavlink.MAV_MISSION_INVALID_PARAM1,
            f"{where} {'descends' if dz > 0 else 'climbs'} {_degrees(elevation)} "
            f"({abs(dz):.1f} m in {item.param1:g} turns of {helix.radius:g} m), steeper than "
            f"{_limit_text(config)}: add turns (at least {need:.2f}) or a larger radius")
    end = helix.position(helix.w_end) if previous.point is not None else None
    return TrackEnd(end, helix.end_z, item.seq)


def limited_line(start: Vec3, target: Vec3, max_elevation: float, radius: float) -> tuple[Line | Helix, ...]:
    """Segments from `start` to `target` (NED m) none steeper than `max_elevation` [rad].

    Within the limit: the straight Line. Steeper: a clockwise spiral of `radius` [m] through
    `start`, entered towards the target (north if the target is straight below or above), of
    the fewest whole turns at or below the limit, that changes the whole depth and so ends
    straight below or above `start`; then the level Line to the target at its depth (none if
    the target is straight below or above).
    """
    dx, dy, dz = (target[0] - start[0], target[1] - start[1], target[2] - start[2])
    horizontal = math.hypot(dx, dy)
    if math.atan2(abs(dz), horizontal) <= max_elevation + _ELEVATION_SLACK:
        return (Line(start, target),)
    bearing = math.atan2(dy, dx) if horizontal > _COINCIDENT else 0.0
    turns = max(1, math.ceil(abs(dz) / (2.0 * math.pi * radius * math.tan(max_elevation)) - 1e-9))
    start_angle = bearing - math.pi / 2.0  # clockwise: the tangent at angle phi points to phi + pi/2
    spiral = Helix(start[0] - radius * math.cos(start_angle), start[1] - radius * math.sin(start_angle),
                   radius, True, start_angle, start[2], dz / (2.0 * math.pi * turns), float(turns))
    bottom = spiral.position(spiral.w_end)
    if math.dist(bottom, target) < _COINCIDENT:
        return (spiral,)
    return spiral, Line(bottom, target)


def limited_helix(helix: Helix, max_elevation: float) -> tuple[Helix, ...]:
    """`helix` (finite turns), or if it is steeper than `max_elevation` [rad] the same circle
    flown at the limit: first the extra angle that changes the depth from its start to where
    its own turns, at the limit too, end at its final depth, then its own turns."""
    if path_elevation(helix) <= max_elevation + _ELEVATION_SLACK:
        return (helix,)
    dz_total = helix.end_z - helix.start_z
    dz_per_rad = math.copysign(helix.radius * math.tan(max_elevation), dz_total)
    own_dz = dz_per_rad * helix.w_end
    extra_angle = (dz_total - own_dz) / dz_per_rad
    sign = 1.0 if helix.clockwise else -1.0
    first = Helix(helix.centre_x, helix.centre_y, helix.radius, helix.clockwise, helix.start_angle,
                  helix.start_z, dz_per_rad, extra_angle / (2.0 * math.pi))
    own = Helix(helix.centre_x, helix.centre_y, helix.radius, helix.clockwise,
                helix.start_angle + sign * extra_angle, first.end_z, dz_per_rad, helix.turns)
    return first, own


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

    def clear(self) -> None:
        self.replace(Mission())


# --------------------------------------------------------------------------- mission -> path

@dataclass(frozen=True)
class Leg:
    """One piece of a flown mission.

    seq: the mission item it belongs to (MISSION_CURRENT while flying it); segment: the path
    to follow, or None for no motion (NAV_DELAY, or a waypoint the vehicle is already at);
    speed: desired resultant speed U_d [m/s]; hold [s]: time to hold at the end of the leg;
    reached: True on the last leg of its item (report MISSION_ITEM_REACHED(seq) after it).
    """

    seq: int
    segment: Line | Helix | None
    speed: float
    hold: float = 0.0
    reached: bool = True


@dataclass(frozen=True)
class MissionPlan:
    """The legs of a mission from a start point; see `build_plan`."""

    legs: tuple[Leg, ...]
    start: Vec3
    end: Vec3  # where the last segment ends (a waypoint or the helix end); start if none

    @property
    def segments(self) -> tuple[Segment, ...]:
        return tuple(leg.segment for leg in self.legs if leg.segment is not None)

    @property
    def speeds(self) -> tuple[float, ...]:
        """Desired resultant speed [m/s] of each of `segments`."""
        return tuple(leg.speed for leg in self.legs if leg.segment is not None)

    def path(self) -> PathSequence:
        """All segments as one PathSequence (raises ValueError if there is none)."""
        return PathSequence(self.segments)


def _speed_after(item: MissionItem, speed: float, default: float) -> float:
    if item.param2 == SPEED_DEFAULT:
        return default
    if item.param2 == SPEED_NO_CHANGE:
        return speed
    return item.param2


def _hold(value: float) -> float:
    return 0.0 if math.isnan(value) else value


def build_plan(mission: Mission | Sequence[MissionItem], *, start: Vec3, home: Home,
               default_speed: float, home_is_item0: bool,
               config: VehicleConfig = DEFAULT_CONFIG, first: int | None = None,
               last: int | None = None) -> MissionPlan:
    """The legs that fly items `first`..`last` (inclusive) from `start` (NED m, z = depth).

    first defaults to the first flown item, last to the final item. DO_CHANGE_SPEED items
    before `first` still set the speed, so a mission resumed at item k flies at the speed in
    force at k; `default_speed` (NAV_SPEED) applies until the first DO_CHANGE_SPEED.
    Items are assumed to have passed `check_item`. See the module docstring for how each
    command becomes segments; no segment is steeper than config.max_elevation (MIS_MAX_ELEV):
    a steeper waypoint leg is flown as `limited_line`, a steeper helix as `limited_helix`.
    """
    items = tuple(mission.items if isinstance(mission, Mission) else mission)
    if not items:
        raise ValueError("the mission is empty")
    if first is None:
        flown = Mission(items).flown_seqs(home_is_item0)
        first = flown[0] if flown else len(items) - 1
    last = len(items) - 1 if last is None else last
    if not 0 <= first <= last < len(items):
        raise ValueError(f"items {first}..{last} are not within the mission's 0..{len(items) - 1}")
    speed = default_speed
    for item in items[:first]:
        if item.command == DO_CHANGE_SPEED:
            speed = _speed_after(item, speed, default_speed)
    legs: list[Leg] = []
    start = prev = (float(start[0]), float(start[1]), float(start[2]))
    for item in items[first:last + 1]:
        if (home_is_item0 and item.seq == 0) or is_placeholder(item):
            continue
        lead_in = not any(leg.segment is not None for leg in legs)
        if item.command == DO_CHANGE_SPEED:
            speed = _speed_after(item, speed, default_speed)
        elif item.command == NAV_DELAY:
            legs.append(Leg(item.seq, None, speed, hold=item.param1))
        elif item.command == NAV_WAYPOINT:
            target = item_position(item, home)
            radius = item.param2 if item.param2 > 0.0 else config.wp_radius
            distance = math.dist(prev, target)
            if distance < _COINCIDENT or (lead_in and distance <= radius):
                legs.append(Leg(item.seq, None, speed, hold=_hold(item.param1)))
            else:
                segments = limited_line(prev, target, config.max_elevation, config.spiral_radius)
                legs.extend(Leg(item.seq, segment, speed, reached=False) for segment in segments[:-1])
                legs.append(Leg(item.seq, segments[-1], speed, hold=_hold(item.param1)))
            prev = target
        elif item.command == NAV_LOITER_TURNS:
            entry, helix = _item_helix(item, prev, home)
            if math.dist(prev, entry) > config.wp_radius:
                legs.append(Leg(item.seq, Line(prev, entry), speed, reached=False))
            *extra, own = limited_helix(helix, config.max_elevation)
            legs.extend(Leg(item.seq, segment, speed, reached=False) for segment in extra)
            legs.append(Leg(item.seq, own, speed))
            prev = own.position(own.w_end)
        else:
            raise ValueError(f"mission item {item.seq}: {command_name(item.command)} "
                             "cannot be flown")
    return MissionPlan(tuple(legs), start, prev)
