"""A mission as it is flown: the legs (path segments of `autopilot.path`, each with a desired
speed) that fly its items from where the vehicle is (R9; the commands: `autopilot.mission`).

The pitch envelope in flight (MIS_MAX_ELEV, docs/missions.md; at upload: `autopilot.mission_checks`):
no segment `build_plan` returns is steeper than `VehicleConfig.max_elevation`, measured as the
path elevation |ups_P| of eq (4). The first leg starts where the vehicle is, unknown at upload;
a steep one is flown within the limit: a waypoint leg becomes a spiral and a level leg
(`limited_line`: a clockwise helix of MIS_SPIRAL_RAD through the start, entered towards the
target, of whole turns at or below the limit, that changes the whole depth and so ends straight
above or below the start, then the leg to the waypoint at its depth), and a helix gets more of
itself first (`limited_helix`: the same circle at the limit elevation from the entry depth down
or up to where the item's own turns, also at the limit, end at its z). The same applies to any
leg that turns out steep at mission start (a mission flown from another item, or stored before
MIS_MAX_ELEV was lowered).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.mission import (
    DO_CHANGE_SPEED,
    NAV_DELAY,
    NAV_LOITER_TURNS,
    NAV_WAYPOINT,
    SPEED_DEFAULT,
    SPEED_NO_CHANGE,
    Home,
    Mission,
    MissionItem,
    command_name,
    is_placeholder,
    item_position,
)
from autopilot.params import DEFAULT_CONFIG, VehicleConfig
from autopilot.path import Helix, Line, PathSequence, Segment, Vec3, path_elevation

COINCIDENT = 1e-6  # m: points closer than this are the same point
ELEVATION_SLACK = 1e-6  # rad: float32 round-off of an item sitting exactly on the limit


def item_helix(item: MissionItem, prev: Vec3, home: Home) -> tuple[Vec3, Helix]:
    """The entry point and the helix of a NAV_LOITER_TURNS item flown from `prev` (module
    docstring: entered on its circle at the bearing of `prev`, at the depth of `prev`)."""
    cx, cy, z_end = item_position(item, home)
    radius, turns = abs(item.param3), item.param1
    off_axis = math.hypot(prev[0] - cx, prev[1] - cy)
    bearing = math.atan2(prev[1] - cy, prev[0] - cx) if off_axis > COINCIDENT else 0.0
    entry = (cx + radius * math.cos(bearing), cy + radius * math.sin(bearing), prev[2])
    helix = Helix(cx, cy, radius, item.param3 > 0.0, bearing, entry[2],
                  (z_end - entry[2]) / (2.0 * math.pi * turns), turns)
    return entry, helix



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
    if math.atan2(abs(dz), horizontal) <= max_elevation + ELEVATION_SLACK:
        return (Line(start, target),)
    bearing = math.atan2(dy, dx) if horizontal > COINCIDENT else 0.0
    turns = max(1, math.ceil(abs(dz) / (2.0 * math.pi * radius * math.tan(max_elevation)) - 1e-9))
    start_angle = bearing - math.pi / 2.0  # clockwise: the tangent at angle phi points to phi + pi/2
    spiral = Helix(start[0] - radius * math.cos(start_angle), start[1] - radius * math.sin(start_angle),
                   radius, True, start_angle, start[2], dz / (2.0 * math.pi * turns), float(turns))
    bottom = spiral.position(spiral.w_end)
    if math.dist(bottom, target) < COINCIDENT:
        return (spiral,)
    return spiral, Line(bottom, target)


def limited_helix(helix: Helix, max_elevation: float) -> tuple[Helix, ...]:
    """`helix` (finite turns), or if it is steeper than `max_elevation` [rad] the same circle
    flown at the limit: first the extra angle that changes the depth from its start to where
    its own turns, at the limit too, end at its final depth, then its own turns."""
    if path_elevation(helix) <= max_elevation + ELEVATION_SLACK:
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
    Items are assumed to have passed `check_item`. See `autopilot.mission` for how each
    command becomes segments; no segment is steeper than config.max_elevation (MIS_MAX_ELEV):
    a steeper waypoint leg is flown as `limited_line`, a steeper helix as `limited_helix`.
    """
    items = tuple(mission.items if isinstance(mission, Mission) else mission)
    first, last = _flown_range(items, first, last, home_is_item0)
    speed = default_speed
    for item in items[:first]:
        if item.command == DO_CHANGE_SPEED:
            speed = _speed_after(item, speed, default_speed)
    legs: list[Leg] = []
    start = prev = (float(start[0]), float(start[1]), float(start[2]))
    for item in items[first:last + 1]:
        if (home_is_item0 and item.seq == 0) or is_placeholder(item):
            continue
        if item.command == DO_CHANGE_SPEED:
            speed = _speed_after(item, speed, default_speed)
        elif item.command == NAV_DELAY:
            legs.append(Leg(item.seq, None, speed, hold=item.param1))
        elif item.command == NAV_WAYPOINT:
            lead_in = not any(leg.segment is not None for leg in legs)
            prev = _waypoint_legs(legs, item, prev, speed, lead_in, home, config)
        elif item.command == NAV_LOITER_TURNS:
            prev = _helix_legs(legs, item, prev, speed, home, config)
        else:
            raise ValueError(f"mission item {item.seq}: {command_name(item.command)} "
                             "cannot be flown")
    return MissionPlan(tuple(legs), start, prev)


def _flown_range(items: tuple[MissionItem, ...], first: int | None, last: int | None,
                 home_is_item0: bool) -> tuple[int, int]:
    """`build_plan`'s first and last item: by default the first flown item and the final one;
    raises ValueError for an empty mission or a range outside it."""
    if not items:
        raise ValueError("the mission is empty")
    if first is None:
        flown = Mission(items).flown_seqs(home_is_item0)
        first = flown[0] if flown else len(items) - 1
    last = len(items) - 1 if last is None else last
    if not 0 <= first <= last < len(items):
        raise ValueError(f"items {first}..{last} are not within the mission's 0..{len(items) - 1}")
    return first, last


def _waypoint_legs(legs: list[Leg], item: MissionItem, prev: Vec3, speed: float, lead_in: bool,
                   home: Home, config: VehicleConfig) -> Vec3:
    """Append the legs of a NAV_WAYPOINT flown from `prev` and return its position: none with
    a segment if it is at `prev`, or (`lead_in`: no segment yet) within its acceptance radius;
    else `limited_line`'s, the last holding for p1."""
    target = item_position(item, home)
    radius = item.param2 if item.param2 > 0.0 else config.wp_radius
    distance = math.dist(prev, target)
    if distance < COINCIDENT or (lead_in and distance <= radius):
        legs.append(Leg(item.seq, None, speed, hold=_hold(item.param1)))
    else:
        segments = limited_line(prev, target, config.max_elevation, config.spiral_radius)
        legs.extend(Leg(item.seq, segment, speed, reached=False) for segment in segments[:-1])
        legs.append(Leg(item.seq, segments[-1], speed, hold=_hold(item.param1)))
    return target


def _helix_legs(legs: list[Leg], item: MissionItem, prev: Vec3, speed: float, home: Home,
                config: VehicleConfig) -> Vec3:
    """Append the legs of a NAV_LOITER_TURNS flown from `prev` and return where it ends: a
    radial Line to its entry point unless within WP_RADIUS of it, then `limited_helix`'s."""
    entry, helix = item_helix(item, prev, home)
    if math.dist(prev, entry) > config.wp_radius:
        legs.append(Leg(item.seq, Line(prev, entry), speed, reached=False))
    *extra, own = limited_helix(helix, config.max_elevation)
    legs.extend(Leg(item.seq, segment, speed, reached=False) for segment in extra)
    legs.append(Leg(item.seq, own, speed))
    return own.position(own.w_end)
