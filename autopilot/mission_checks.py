"""What a mission item may hold, checked as it is uploaded (docs/mavlink-clients.md R4.5).

`check_item` refuses an item by itself with the specific MAV_MISSION_RESULT of R4.5: every
used parameter finite and in range, the frame one its command has, the position within
MIS_MAX_DEPTH and MIS_MAX_RANGE (the commands and frames: `autopilot.mission`). `check_leg`
refuses the leg into an item from the items before it when it is steeper than MIS_MAX_ELEV
(the pitch envelope, below).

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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import (
    COMMAND_FRAMES,
    DO_CHANGE_SPEED,
    NAV_DELAY,
    NAV_LOITER_TURNS,
    NAV_WAYPOINT,
    POSITION_COMMANDS,
    POSITION_FRAMES,
    SPEED_DEFAULT,
    SPEED_NO_CHANGE,
    SUPPORTED_COMMANDS,
    Home,
    ItemRejected,
    MissionItem,
    command_name,
    is_placeholder,
    item_position,
)
from autopilot.mission_plan import COINCIDENT, ELEVATION_SLACK, item_helix
from autopilot.params import PARAMS_BY_NAME, VehicleConfig
from autopilot.path import Line, Vec3, path_elevation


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
    In order: the mission type, the command, its frame, then (but for MAVSDK's placeholder)
    the parameters the command uses and the position of a positional item.
    """
    if item.mission_type != mission_type:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID, f"mission item {item.seq}: mission_type "
                           f"{item.mission_type} differs from the upload's {mission_type}")
    if home_item:
        return
    where = f"mission item {item.seq}: {command_name(item.command)}"
    _check_command_and_frame(item, where)
    if is_placeholder(item):
        return
    _PARAMETER_CHECKS[item.command](item, where, config)
    if item.command in POSITION_COMMANDS:
        _check_position(item, where, home, config)


def _check_command_and_frame(item: MissionItem, where: str) -> None:
    """A supported command (UNSUPPORTED) in a frame it can have (UNSUPPORTED_FRAME)."""
    if item.command not in SUPPORTED_COMMANDS:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED, f"{where} is not supported (use "
                           + ", ".join(SUPPORTED_COMMANDS.values()) + ")")
    allowed = POSITION_FRAMES if item.command in POSITION_COMMANDS else COMMAND_FRAMES
    if item.frame not in allowed:
        raise ItemRejected(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                           f"{where} frame {item.frame} is not supported (use "
                           + ", ".join(str(f) for f in sorted(allowed)) + ")")


def _check_waypoint(item: MissionItem, where: str, config: VehicleConfig) -> None:
    """NAV_WAYPOINT: p1 hold [s] finite and >= 0; p2 acceptance radius optional (NaN)."""
    if not (math.isfinite(item.param1) and item.param1 >= 0.0):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                           f"{where} hold time (param1) = {item.param1!r} s, must be "
                           "finite and >= 0")
    _check_optional(item, 2, "acceptance radius")


def _check_loiter_turns(item: MissionItem, where: str, config: VehicleConfig) -> None:
    """NAV_LOITER_TURNS: p1 turns > 0; p3 radius [m], |p3| within [0.1, MIS_MAX_RANGE]."""
    if not (math.isfinite(item.param1) and item.param1 > 0.0):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                           f"{where} turns (param1) = {item.param1!r}, must be > 0")
    if math.isnan(item.param3):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM3, f"{where} radius is NaN")
    if not (math.isfinite(item.param3) and 0.1 <= abs(item.param3) <= config.max_range):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM3,
                           f"{where} radius (param3) = {item.param3!r} m, |radius| must "
                           f"be within [0.1, {config.max_range:g}] m")


def _check_delay(item: MissionItem, where: str, config: VehicleConfig) -> None:
    """NAV_DELAY: p1 delay [s] finite and >= 0 (no time-of-day delay)."""
    if not (math.isfinite(item.param1) and item.param1 >= 0.0):
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM1,
                           f"{where} delay (param1) = {item.param1!r} s, must be >= 0 "
                           "(time-of-day delays are not supported)")


def _check_change_speed(item: MissionItem, where: str, config: VehicleConfig) -> None:
    """DO_CHANGE_SPEED: p2 a speed within NAV_SPEED's range, or -1 (no change) / -2 (default)."""
    speed = item.param2
    if speed in (SPEED_NO_CHANGE, SPEED_DEFAULT):
        return
    try:
        PARAMS_BY_NAME["NAV_SPEED"].check(speed)
    except ValueError as exc:
        raise ItemRejected(mavlink.MAV_MISSION_INVALID_PARAM2,
                           f"{where} speed (param2): {exc}; or -1 = no change, "
                           "-2 = default") from None


#: the parameter check of each supported command
_PARAMETER_CHECKS: dict[int, Callable[[MissionItem, str, VehicleConfig], None]] = {
    NAV_WAYPOINT: _check_waypoint, NAV_LOITER_TURNS: _check_loiter_turns,
    NAV_DELAY: _check_delay, DO_CHANGE_SPEED: _check_change_speed}


def _check_position(item: MissionItem, where: str, home: Home, config: VehicleConfig) -> None:
    """A positional item: depth within [0, MIS_MAX_DEPTH] (INVALID_PARAM7), at most
    MIS_MAX_RANGE from home horizontally (INVALID_PARAM5_X); `item_position`'s own refusals."""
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
        if start is not None and math.dist(start, target) >= COINCIDENT:
            elevation = path_elevation(Line(start, target))
            if elevation > limit + ELEVATION_SLACK:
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
    _, helix = item_helix(item, start, home)
    elevation = path_elevation(helix)
    if elevation > limit + ELEVATION_SLACK:
        dz = z_end - previous.depth
        need = abs(dz) / (math.tan(limit) * 2.0 * math.pi * helix.radius)
        raise ItemRejected(
            mavlink.MAV_MISSION_INVALID_PARAM1,
            f"{where} {'descends' if dz > 0 else 'climbs'} {_degrees(elevation)} "
            f"({abs(dz):.1f} m in {item.param1:g} turns of {helix.radius:g} m), steeper than "
            f"{_limit_text(config)}: add turns (at least {need:.2f}) or a larger radius")
    end = helix.position(helix.w_end) if previous.point is not None else None
    return TrackEnd(end, helix.end_z, item.seq)
