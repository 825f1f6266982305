"""Missions as path segments (autopilot/mission_plan.py `build_plan`): lines, the helix of
NAV_LOITER_TURNS, per-segment speeds, frames, and the paper's two cases as mission files."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest
from pymavlink import mavutil, mavwp

from autopilot.mission import Home, Mission, MissionItem, geodetic_to_ned, item_position, ned_to_geodetic
from autopilot.mission_checks import check_item
from autopilot.mission_plan import build_plan
from autopilot.params import VehicleConfig
from autopilot.path import Helix, Line
from tests.support.home import HOME
from tests.support.items import local

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
CM = 0.015  # m: 1e-7 deg quantisation of lat/lon is about 1.1 cm



def speed(seq: int, value: float) -> MissionItem:
    return MissionItem(seq, 2, 178, 0, 1, 1.0, value, -1.0, 0.0, 0, 0, math.nan)


def home_item() -> MissionItem:
    return MissionItem(0, 0, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, 430000000, 50000000, 0.0)


def load_wpl(name: str) -> Mission:
    # mavwp builds each item with mavutil's dialect module and picks MAVLink 1 or 2 from $MAVLINK20
    # at the time of the call; other test files of the same worker set that variable after mavutil
    # was imported, so make the two agree whatever ran before (as tests/vehicle_session.py does)
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")
    loader = mavwp.MAVWPLoader()
    loader.load(str(EXAMPLES / name))
    return Mission(tuple(MissionItem.from_mavlink(loader.wp(i)) for i in range(loader.count())))


def close(a: tuple[float, ...], b: tuple[float, ...], tol: float) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def test_paper_helix_mission_file_gives_the_paper_helix() -> None:
    """Section 4.2: x = 80 cos(0.2618 w), y = 80 sin(0.2618 w), z = 50 - 0.5 w, at 4.5 m/s,
    from the paper's start [90, -5, 55]: the entry waypoint is within its 15 m acceptance
    radius, so the helix is the whole path. (The entry waypoint's latitude has 6 decimals,
    79.998 m north, so that MAVProxy's `wp save` (%f) writes it back unchanged; it is within
    WP_RADIUS of the circle, so no radial leg is added.)"""
    mission = load_wpl("helix.waypoints")
    for item in mission.items:
        check_item(item, mission_type=0, home=HOME, config=VehicleConfig(),
                   home_item=item.seq == 0)
    plan = build_plan(mission, start=(90.0, -5.0, 55.0), home=HOME, default_speed=1.0,
                      home_is_item0=True)
    assert [leg.seq for leg in plan.legs] == [2, 3]
    assert plan.legs[0].segment is None and plan.legs[0].reached
    (helix,) = plan.segments
    assert isinstance(helix, Helix)
    assert plan.speeds == (4.5,)
    assert helix.clockwise and helix.turns == 3.0
    assert abs(helix.radius - 80.0) < 1e-9
    assert abs(helix.centre_x) < CM and abs(helix.centre_y) < CM
    assert abs(helix.start_angle) < 1e-3 and abs(helix.start_z - 50.0) < 1e-6
    assert abs(helix.dz_per_rad - (-0.5 / 0.2618)) < 1e-4  # 12 m of climb per turn
    assert abs(helix.end_z - 14.0) < 1e-6
    for w_paper in (0.0, 10.0, 33.3):
        phi = 0.2618 * w_paper
        expected = (80 * math.cos(phi), 80 * math.sin(phi), 50 - 0.5 * w_paper)
        assert close(helix.position(phi), expected, 0.02)


def test_paper_line_mission_file_gives_the_paper_line() -> None:
    """Section 4.1: x = w, y = 10, z = 50 from the start [5, 15, 55]."""
    plan = build_plan(load_wpl("line.waypoints"), start=(5.0, 15.0, 55.0), home=HOME,
                      default_speed=1.0, home_is_item0=True)
    (line,) = plan.segments
    assert isinstance(line, Line) and plan.speeds == (4.5,)
    assert close(line.start, (0.0, 10.0, 50.0), CM)
    assert close(line.end, (1000.0, 10.0, 50.0), 0.01 + CM)
    assert [(leg.seq, leg.reached) for leg in plan.legs] == [(2, True), (3, True)]


def test_waypoints_fly_lines_from_the_start_position_with_speed_changes() -> None:
    items = (home_item(), local(1, 16, 100, 0, 10), speed(2, 2.0), local(3, 16, 100, 100, 20),
             speed(4, -1.0), local(5, 16, 0, 100, 20), speed(6, -2.0), local(7, 16, 0, 0, 5))
    plan = build_plan(Mission(items), start=(0.0, 0.0, 0.0), home=HOME, default_speed=4.5,
                      home_is_item0=True)
    assert [leg.seq for leg in plan.legs] == [1, 3, 5, 7]
    assert plan.speeds == (4.5, 2.0, 2.0, 4.5)
    ends = [leg.segment.end for leg in plan.legs]  # type: ignore[union-attr]
    assert ends == [(100.0, 0.0, 10.0), (100.0, 100.0, 20.0), (0.0, 100.0, 20.0), (0.0, 0.0, 5.0)]
    assert plan.legs[0].segment.start == (0.0, 0.0, 0.0)  # type: ignore[union-attr]
    assert plan.end == (0.0, 0.0, 5.0)
    assert len(plan.path().segments) == 4


def test_helix_enters_at_the_bearing_of_the_previous_point_after_a_radial_line() -> None:
    items = (local(0, 16, 0, -200, 30), local(1, 18, 0, 0, 10, p1=2.5, p3=-40.0))
    plan = build_plan(Mission(items), start=(0.0, -200.0, 30.0), home=HOME, default_speed=3.0,
                      home_is_item0=False)
    radial, helix = plan.segments
    assert isinstance(radial, Line) and isinstance(helix, Helix)
    assert radial.start == (0.0, -200.0, 30.0)
    assert close(radial.end, (0.0, -40.0, 30.0), 1e-9)  # horizontal: the depth is kept
    assert not helix.clockwise and helix.radius == 40.0
    assert abs(helix.start_angle - (-math.pi / 2)) < 1e-12
    assert close(helix.position(0.0), radial.end, 1e-9)
    assert abs(helix.position(helix.w_end)[2] - 10.0) < 1e-9  # final depth after 2.5 turns
    # depth changes linearly with the angle travelled
    assert abs(helix.position(helix.w_end / 2)[2] - 20.0) < 1e-9
    # counter-clockwise seen from above: from west, heading south first (x decreasing)
    assert helix.derivative(0.0)[0] < 0.0
    assert [(leg.seq, leg.reached) for leg in plan.legs] == [(0, True), (1, False), (1, True)]


def test_helix_from_its_axis_enters_due_north() -> None:
    items = (local(0, 18, 0, 0, 10, p1=1.0, p3=20.0),)
    plan = build_plan(Mission(items), start=(0.0, 0.0, 30.0), home=HOME, default_speed=3.0,
                      home_is_item0=False)
    radial, helix = plan.segments
    assert close(radial.end, (20.0, 0.0, 30.0), 1e-9)  # type: ignore[union-attr]
    assert helix.start_angle == 0.0  # type: ignore[union-attr]


def test_nav_delay_is_a_hold_leg_and_waypoint_hold_time_is_kept() -> None:
    items = (local(0, 16, 50, 0, 5, p1=3.0), local(1, 93, p1=12.0), local(2, 16, 100, 0, 5))
    plan = build_plan(Mission(items), start=(0.0, 0.0, 5.0), home=HOME, default_speed=2.0,
                      home_is_item0=False)
    assert [(leg.seq, leg.segment is None, leg.hold) for leg in plan.legs] == [
        (0, False, 3.0), (1, True, 12.0), (2, False, 0.0)]


def test_item0_is_flown_under_generic_and_skipped_under_ardusub() -> None:
    items = (local(0, 16, 10, 0, 5), local(1, 16, 20, 0, 5))
    generic = build_plan(Mission(items), start=(0.0, 0.0, 5.0), home=HOME, default_speed=1.0,
                         home_is_item0=False)
    ardusub = build_plan(Mission(items), start=(0.0, 0.0, 5.0), home=HOME, default_speed=1.0,
                         home_is_item0=True)
    assert [leg.seq for leg in generic.legs] == [0, 1]
    assert [leg.seq for leg in ardusub.legs] == [1]


def test_resume_at_an_item_keeps_the_speed_in_force_and_starts_from_the_vehicle() -> None:
    items = (home_item(), speed(1, 2.5), local(2, 16, 100, 0, 5), local(3, 16, 200, 0, 5))
    plan = build_plan(Mission(items), start=(90.0, 3.0, 6.0), home=HOME, default_speed=4.5,
                      home_is_item0=True, first=3)
    (line,) = plan.segments
    assert line.start == (90.0, 3.0, 6.0) and plan.speeds == (2.5,)  # type: ignore[union-attr]


def test_placeholder_item_is_never_flown() -> None:
    placeholder = MissionItem(0, 3, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)
    check_item(placeholder, mission_type=0, home=HOME, config=VehicleConfig())
    plan = build_plan(Mission((placeholder,)), start=(0.0, 0.0, 0.0), home=HOME,
                      default_speed=1.0, home_is_item0=False)
    assert plan.legs == ()
    assert Mission((placeholder,)).flown_seqs(home_is_item0=False) == ()


@pytest.mark.parametrize(("frame", "z", "depth"), [(0, -20.0, 23.0), (5, -20.0, 23.0),
                                                    (3, -20.0, 20.0), (6, -20.0, 20.0)])
def test_global_frames_give_depth_below_home(frame: int, z: float, depth: float) -> None:
    home = Home(43.0, 5.0, 3.0)  # home 3 m above the reference: AMSL z = -20 is 23 m deep
    lat, lon = ned_to_geodetic(120.0, -35.0, home)
    item = MissionItem(1, frame, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, round(lat * 1e7),
                       round(lon * 1e7), z)
    assert close(item_position(item, home), (120.0, -35.0, depth), CM)


def test_local_frame_scale_is_1e4() -> None:
    item = local(1, 16, 12.3456, -7.5, 42.0)
    assert item_position(item, HOME) == (12.3456, -7.5, 42.0)


def test_geodetic_conversion_round_trips() -> None:
    lat, lon = ned_to_geodetic(-2500.0, 1800.0, HOME)
    assert close(geodetic_to_ned(lat, lon, HOME), (-2500.0, 1800.0), 1e-3)
