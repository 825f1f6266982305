"""The pitch envelope of missions (MIS_MAX_ELEV): steep legs between items are refused at upload
with a reason (autopilot/mission_checks.py), and a steep first leg (from the vehicle) is flown
within the limit by `build_plan` (autopilot/mission_plan.py). Also: every used item parameter
that is not finite is refused."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import ItemRejected, Mission, MissionItem, MissionStore
from autopilot.mission_checks import TrackEnd, check_item, check_leg
from autopilot.mission_plan import build_plan, limited_helix, limited_line
from autopilot.mission_protocol import MissionProtocol, Notice, Peer
from autopilot.params import VEHICLE_PARAMS, VehicleConfig
from autopilot.path import Helix, Line, path_elevation
from tests.support.home import HOME
from tests.support.items import local

GCS = Peer(255, 190, "gcs")
R = mavlink
LIMIT = math.radians(30.0)  # the limit these cases are written for (the default is 20 deg)
CONFIG = VehicleConfig(max_elevation=LIMIT)



def to_msg(item: MissionItem):
    return item.to_mavlink(1, 1)


def upload(proto: MissionProtocol, items: list[MissionItem]) -> tuple[int, list[str]]:
    """Upload `items` (stops at the first refusal); (MISSION_ACK result, notice texts)."""
    proto.drain_events()
    out = proto.handle(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0), GCS, 0.0)
    while True:
        (reply,) = out
        if reply.msg.get_type() == "MISSION_ACK":
            texts = [e.text for e in proto.drain_events() if isinstance(e, Notice)]
            return reply.msg.type, texts
        out = proto.handle(to_msg(items[reply.msg.seq]), GCS, 0.0)


def generic(tmp_path: Path) -> MissionProtocol:
    return MissionProtocol(MissionStore(tmp_path), home=HOME, home_is_item0=False, config=lambda: CONFIG)


def segments_within(plan, limit: float = LIMIT) -> bool:
    return all(path_elevation(segment) <= limit + 1e-9 for segment in plan.segments)


def continuous(plan) -> bool:
    """Each segment starts where the previous one ends (the virtual target does not jump)."""
    segs = plan.segments
    return all(math.dist(a.position(a.w_end), b.position(0.0)) < 1e-6 for a, b in zip(segs, segs[1:]))


# --------------------------------------------------------------------------- the parameter

def test_mis_max_elev_is_a_vehicle_parameter_of_20_deg_by_default() -> None:
    specs = {p.name: p for p in VEHICLE_PARAMS}
    spec = specs["MIS_MAX_ELEV"]
    assert spec.field == "max_elevation" and spec.unit == "rad"
    assert math.isclose(math.degrees(spec.default), 20.0)
    assert math.isclose(VehicleConfig().max_elevation, spec.default)
    assert specs["MIS_SPIRAL_RAD"].default == VehicleConfig().spiral_radius == 60.0


# --------------------------------------------------------------------------- upload

def test_steep_helix_after_a_waypoint_is_refused_with_its_elevation_and_the_limit(tmp_path: Path) -> None:
    """The report: 0.01 turns of 20 m to a final depth of 200 m, after a waypoint at 10 m."""
    proto = generic(tmp_path)
    good = [local(0, 16, 0, 0, 10), local(1, 16, 100, 0, 10)]
    assert upload(proto, good)[0] == R.MAV_MISSION_ACCEPTED
    old = proto.mission
    result, texts = upload(proto, [local(0, 16, 0, 0, 10), local(1, 18, 0, 0, 200, p1=0.01, p3=20.0)])
    assert result == R.MAV_MISSION_INVALID_PARAM1
    assert proto.mission is old  # the previous mission is intact
    (text,) = texts
    elevation = math.degrees(math.atan(190.0 / (0.01 * 2 * math.pi * 20.0)))
    assert f"mission item 1: NAV_LOITER_TURNS descends {elevation:.1f} deg" in text
    assert "steeper than MIS_MAX_ELEV 30 deg" in text and "add turns" in text


def test_steep_waypoint_leg_between_items_is_refused_with_param7(tmp_path: Path) -> None:
    proto = generic(tmp_path)
    result, texts = upload(proto, [local(0, 16, 0, 0, 10), local(1, 93, p1=1.0, frame=2),
                                   local(2, 16, 50, 0, 96.6)])  # 60 deg below item 0
    assert result == R.MAV_MISSION_INVALID_PARAM7
    assert "mission item 2: NAV_WAYPOINT descends 60.0 deg from item 0, steeper than MIS_MAX_ELEV 30 deg" \
        in texts[0]
    # climbing is limited the same way
    result, texts = upload(proto, [local(0, 16, 0, 0, 96.6), local(1, 16, 50, 0, 10)])
    assert result == R.MAV_MISSION_INVALID_PARAM7 and "climbs 60.0 deg" in texts[0]


def test_steep_waypoint_after_a_helix_is_refused(tmp_path: Path) -> None:
    """The helix ends at a known point (entered from item 0): the leg from there is checked."""
    proto = generic(tmp_path)
    items = [local(0, 16, 0, -100, 20), local(1, 18, 0, 0, 20, p1=1.0, p3=40.0),
             local(2, 16, 0, -60, 100)]  # the helix ends due west at (0, -40, 20): 76 deg
    result, texts = upload(proto, items)
    assert result == R.MAV_MISSION_INVALID_PARAM7 and "from item 1" in texts[0]


def test_legs_within_the_limit_and_legs_from_the_vehicle_are_accepted(tmp_path: Path) -> None:
    proto = generic(tmp_path)
    items = [local(0, 18, 0, 0, 200, p1=0.01, p3=20.0),  # first: starts at the vehicle's depth
             local(1, 16, 0, -100, 200), local(2, 16, 0, -200, 250),  # 26.6 deg
             local(3, 18, 0, -300, 150, p1=1.0, p3=100.0)]  # 100 m in one turn of 100 m: 9 deg
    assert upload(proto, items) == (R.MAV_MISSION_ACCEPTED, ["mission of 4 items accepted"])


def test_ardusub_home_item_does_not_start_a_leg(tmp_path: Path) -> None:
    proto = MissionProtocol(MissionStore(tmp_path), home=HOME, home_is_item0=True)
    home = MissionItem(0, 0, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, 430000000, 50000000, 0.0)
    assert upload(proto, [home, local(1, 16, 10, 0, 100)])[0] == R.MAV_MISSION_ACCEPTED


def test_a_lower_limit_refuses_what_the_default_accepts(tmp_path: Path) -> None:
    items = [local(0, 16, 0, 0, 10), local(1, 16, 100, 0, 50)]  # 21.8 deg
    assert upload(generic(tmp_path), items)[0] == R.MAV_MISSION_ACCEPTED
    strict = MissionProtocol(MissionStore(tmp_path / "b"), home=HOME, home_is_item0=False,
                             config=lambda: VehicleConfig(max_elevation=math.radians(20.0)))
    result, texts = upload(strict, items)
    assert result == R.MAV_MISSION_INVALID_PARAM7 and "MIS_MAX_ELEV 20 deg" in texts[0]


def test_check_leg_tracks_depth_but_not_position_after_a_helix_from_the_vehicle() -> None:
    config = CONFIG
    track = check_leg(local(0, 18, 0, 0, 50, p1=2.0, p3=30.0), TrackEnd(), home=HOME, config=config)
    assert track.point is None and track.depth == 50.0
    # a second helix from that known depth is checked
    with pytest.raises(ItemRejected) as refused:
        check_leg(local(1, 18, 0, 0, 250, p1=0.1, p3=30.0), track, home=HOME, config=config)
    assert refused.value.code == R.MAV_MISSION_INVALID_PARAM1


# --------------------------------------------------------------------------- non-finite params

NON_FINITE = [
    ("waypoint hold NaN", local(1, 16, 10, 0, 10, p1=math.nan), R.MAV_MISSION_INVALID_PARAM1),
    ("waypoint hold inf", local(1, 16, 10, 0, 10, p1=math.inf), R.MAV_MISSION_INVALID_PARAM1),
    ("waypoint acceptance inf", local(1, 16, 10, 0, 10, p2=math.inf), R.MAV_MISSION_INVALID_PARAM2),
    ("waypoint z NaN", local(1, 16, 10, 0, math.nan), R.MAV_MISSION_INVALID_PARAM7),
    ("waypoint z inf", local(1, 16, 10, 0, math.inf), R.MAV_MISSION_INVALID_PARAM7),
    ("loiter turns inf", local(1, 18, 10, 0, 10, p1=math.inf, p3=20.0), R.MAV_MISSION_INVALID_PARAM1),
    ("loiter radius inf", local(1, 18, 10, 0, 10, p1=1.0, p3=-math.inf), R.MAV_MISSION_INVALID_PARAM3),
    ("loiter z NaN", local(1, 18, 10, 0, math.nan, p1=1.0, p3=20.0), R.MAV_MISSION_INVALID_PARAM7),
    ("delay NaN", local(1, 93, p1=math.nan, frame=2), R.MAV_MISSION_INVALID_PARAM1),
    ("delay inf", local(1, 93, p1=math.inf, frame=2), R.MAV_MISSION_INVALID_PARAM1),
    ("speed inf", local(1, 178, p1=1.0, p2=math.inf, frame=2), R.MAV_MISSION_INVALID_PARAM2),
    ("speed NaN", local(1, 178, p1=1.0, p2=math.nan, frame=2), R.MAV_MISSION_INVALID_PARAM2),
]


@pytest.mark.parametrize(("label", "bad", "code"), NON_FINITE, ids=[c[0] for c in NON_FINITE])
def test_used_parameter_that_is_not_finite_is_refused_with_its_index(
        tmp_path: Path, label: str, bad: MissionItem, code: int) -> None:
    proto = generic(tmp_path)
    assert upload(proto, [local(0, 16, 0, 0, 10)])[0] == R.MAV_MISSION_ACCEPTED
    old = proto.mission
    result, texts = upload(proto, [local(0, 16, 0, 0, 10), bad])
    assert result == code, label
    assert proto.mission is old
    assert texts and texts[0].startswith("mission item 1:"), texts


UNUSED_NAN = [
    ("waypoint acceptance, pass radius and yaw", local(1, 16, 10, 0, 10, p2=math.nan, p3=math.nan)),
    ("loiter p2 and p4", local(1, 18, 10, 0, 10, p1=1.0, p2=math.nan, p3=20.0)),
    ("delay p2..p4 and z", MissionItem(1, 2, 93, 0, 1, 5.0, math.nan, math.nan, math.nan, 0, 0, math.nan)),
    ("speed p1, p3, p4 and z", MissionItem(1, 2, 178, 0, 1, math.nan, 2.0, math.nan, math.nan, 0, 0, math.nan)),
]


@pytest.mark.parametrize(("label", "ok"), UNUSED_NAN, ids=[c[0] for c in UNUSED_NAN])
def test_unused_parameters_may_be_nan(label: str, ok: MissionItem) -> None:
    check_item(ok, mission_type=0, home=HOME, config=CONFIG)


# --------------------------------------------------------------------------- at mission start

def test_steep_first_waypoint_leg_is_flown_as_a_spiral_then_a_level_leg() -> None:
    """A 60 deg dive from the vehicle to a waypoint 50 m away and 86.6 m deeper."""
    start, target = (0.0, 0.0, 10.0), (50.0, 0.0, 96.6)
    plan = build_plan(Mission((local(0, 16, *target),)), start=start, home=HOME, default_speed=2.0,
                      home_is_item0=False, config=CONFIG)
    spiral, line = plan.segments
    assert isinstance(spiral, Helix) and isinstance(line, Line)
    assert spiral.radius == CONFIG.spiral_radius and spiral.turns == int(spiral.turns) >= 1
    assert math.dist(spiral.position(0.0), start) < 1e-9
    assert spiral.derivative(0.0)[0] > 0.0 and abs(spiral.derivative(0.0)[1]) < 1e-9  # towards the target
    assert math.dist(line.start, (0.0, 0.0, 96.6)) < 1e-9  # below the start, at the target's depth
    assert path_elevation(line) < 1e-9
    # the fewest whole turns: one turn fewer would be steeper than the limit
    assert math.atan(86.6 / (2 * math.pi * spiral.radius * (spiral.turns - 1) or 1e-9)) > LIMIT
    assert math.dist(line.end, target) < 1e-9 and continuous(plan) and segments_within(plan)
    assert [(leg.seq, leg.reached) for leg in plan.legs] == [(0, False), (0, True)]


def test_straight_down_is_a_spiral_alone() -> None:
    segments = limited_line((5.0, 5.0, 0.0), (5.0, 5.0, 150.0), LIMIT, 20.0)
    (spiral,) = segments
    assert isinstance(spiral, Helix) and math.dist(spiral.position(spiral.w_end), (5.0, 5.0, 150.0)) < 1e-9
    assert path_elevation(spiral) <= LIMIT


def test_legs_within_the_limit_stay_straight() -> None:
    assert limited_line((0.0, 0.0, 0.0), (100.0, 0.0, 57.0), LIMIT, 60.0) == (
        Line((0.0, 0.0, 0.0), (100.0, 0.0, 57.0)),)


def test_steep_first_helix_is_preceded_by_more_of_itself_at_the_limit() -> None:
    """The report's helix from a vehicle at 5 m: 0.01 turns of 20 m to 200 m."""
    plan = build_plan(Mission((local(0, 18, 0, 0, 200, p1=0.01, p3=20.0),)), start=(0.0, -20.0, 5.0),
                      home=HOME, default_speed=2.0, home_is_item0=False, config=CONFIG)
    extra, own = plan.segments
    assert isinstance(extra, Helix) and isinstance(own, Helix)
    assert (own.radius, own.turns, own.clockwise) == (20.0, 0.01, True)
    assert math.isclose(path_elevation(extra), LIMIT) and math.isclose(path_elevation(own), LIMIT)
    assert math.isclose(own.end_z, 200.0) and math.isclose(extra.start_z, 5.0)
    assert continuous(plan) and math.isclose(plan.end[2], 200.0)
    assert [(leg.seq, leg.reached) for leg in plan.legs] == [(0, False), (0, True)]


def test_limited_helix_climbs_too_and_keeps_its_direction() -> None:
    steep = Helix(0.0, 0.0, 10.0, False, 1.0, 100.0, -30.0, 0.5)
    extra, own = limited_helix(steep, LIMIT)
    assert extra.dz_per_rad < 0.0 and own.turns == 0.5 and not own.clockwise
    assert math.dist(extra.position(extra.w_end), own.position(0.0)) < 1e-9
    assert math.isclose(own.end_z, steep.end_z)


def test_paper_cases_and_gentle_missions_get_no_extra_segments() -> None:
    items = (local(0, 16, 100, 0, 10), local(1, 18, 200, 0, 40, p1=3.0, p3=80.0))
    plan = build_plan(Mission(items), start=(0.0, 0.0, 10.0), home=HOME, default_speed=2.0,
                      home_is_item0=False, config=CONFIG)
    assert len(plan.segments) == 3  # the line, the radial line, the helix


def test_a_mission_stored_before_the_limit_was_lowered_is_flown_within_it() -> None:
    items = (local(0, 16, 0, 0, 10), local(1, 16, 100, 0, 60))  # 26.6 deg, accepted at 30
    plan = build_plan(Mission(items), start=(0.0, 0.0, 10.0), home=HOME, default_speed=2.0,
                      home_is_item0=False, config=VehicleConfig(max_elevation=math.radians(15.0)))
    assert segments_within(plan, math.radians(15.0)) and continuous(plan)
    assert math.dist(plan.end, (100.0, 0.0, 60.0)) < 1e-9
