"""Missions flown in-process (autopilot.control.Controller + plant.plant.Plant, calm water, lockstep
simulated time): legs are flown one after the other as autopilot/brain.py does (a leg ends when
its path parameter reaches the segment's end), and every item must be reached with the state
finite. Covers a waypoint behind the vehicle, a reversing leg, and steep first legs flown within
MIS_MAX_ELEV by `build_plan`."""

from __future__ import annotations

import math

from autopilot.control import Controller
from autopilot.mission import Mission, MissionItem
from autopilot.mission_plan import build_plan
from autopilot.params import VehicleConfig
from autopilot.path import Line, PathSequence
from link.wire import VehicleState
from plant.plant import Plant
from tests.support.home import HOME
from tests.support.items import local

DT = 0.02
LEG_TIMEOUT = 400.0  # s of simulated time per leg
REACHED = 5.0  # m: closest approach to the end of each item's last leg (no turning on the spot)



def fly(items: list[MissionItem], start: VehicleState, config: VehicleConfig | None = None) -> dict[int, float]:
    """Fly the plan of `items` from `start`; {item seq: closest approach [m] to the end of its
    last leg}. Fails if a leg does not finish in LEG_TIMEOUT or the state stops being finite."""
    plan = build_plan(Mission(tuple(items)), start=start[:3], home=HOME, default_speed=4.5,
                      home_is_item0=False, config=config or VehicleConfig())
    plant = Plant(start)
    controller: Controller | None = None
    closest: dict[int, float] = {}
    for leg in plan.legs:
        assert leg.segment is not None
        path = PathSequence((leg.segment,))
        if controller is None:
            controller = Controller(path, dt=DT)
        else:
            controller.set_path(path)
        end = leg.segment.position(leg.segment.w_end)
        nearest, t = math.inf, 0.0
        while not controller.finished:
            assert t < LEG_TIMEOUT, f"item {leg.seq}: leg {type(leg.segment).__name__} not finished"
            state = plant.state
            assert all(math.isfinite(v) for v in state), state
            nearest = min(nearest, math.dist((state.x, state.y, state.z), end))
            plant.advance(controller.step(state, leg.speed).wrench, DT)
            t += DT
        if leg.reached:
            closest[leg.seq] = nearest
    return closest


def heading_north(depth: float) -> VehicleState:
    return VehicleState(0.0, 0.0, depth, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0)


def test_waypoint_behind_the_vehicle_then_a_helix_are_both_reached() -> None:
    """20 m behind the start (the vehicle heads north at 3 m/s), then one turn of 80 m down to 30 m."""
    items = [local(0, 16, -20.0, 0.0, 20.0), local(1, 18, -100.0, 0.0, 30.0, p1=1.0, p3=80.0)]
    closest = fly(items, heading_north(20.0))
    assert closest[0] < REACHED and closest[1] < REACHED, closest


def test_reversing_leg_is_flown_back_to_the_start() -> None:
    items = [local(0, 16, 100.0, 0.0, 20.0), local(1, 16, 0.0, 0.0, 20.0)]
    closest = fly(items, heading_north(20.0))
    assert closest[0] < REACHED and closest[1] < REACHED, closest


def test_steep_first_dive_is_flown_as_a_spiral_and_reaches_the_waypoint() -> None:
    """60 deg below the vehicle (50 m ahead, 86.6 m deeper): spiral, then the level leg."""
    closest = fly([local(0, 16, 50.0, 0.0, 106.6)], heading_north(20.0))
    assert closest[0] < REACHED, closest


def test_steep_first_helix_at_25_deg_is_flown_to_its_final_depth() -> None:
    """The report's helix (0.01 turns, final depth 200 m) from a vehicle at 20 m, with the
    envelope at 25 deg: the extra turns at the limit, then its own, end at 200 m."""
    config = VehicleConfig(max_elevation=math.radians(25.0))
    closest = fly([local(0, 18, 0.0, 80.0, 200.0, p1=0.01, p3=80.0)], heading_north(20.0), config)
    assert closest[0] < REACHED, closest


def test_steep_first_helix_at_30_deg_is_flown_to_its_final_depth() -> None:
    """A 30 deg spiral needs 30 deg of pitch plus the angle of attack: inside LIM_PITCH (40 deg)."""
    closest = fly([local(0, 18, 0.0, 80.0, 200.0, p1=0.01, p3=80.0)], heading_north(20.0),
                  config=VehicleConfig(max_elevation=math.radians(30.0)))
    assert closest[0] < REACHED, closest


def test_virtual_target_waits_at_the_segment_start_for_a_vehicle_far_behind() -> None:
    """60 m behind the start of a leg and heading away from it: eq (10)'s rate is negative
    (k_x x_e = -30 m/s < -U_d), yet the path parameter never goes below 0 (the guard in
    autopilot/path.py), and the leg is flown to its end."""
    line_start, line_end = (0.0, 0.0, 20.0), (100.0, 0.0, 20.0)
    controller = Controller(PathSequence((Line(line_start, line_end),)), dt=DT)
    plant = Plant(VehicleState(-60.0, 0.0, 20.0, 0.0, math.pi, 3.0, 0.0, 0.0, 0.0, 0.0))
    first = controller.step(plant.state)
    assert first.guidance.w_dot < 0.0  # the case the guard is for
    lowest, nearest, t = math.inf, math.inf, 0.0
    while not controller.finished:
        assert t < LEG_TIMEOUT
        plant.advance(controller.step(plant.state).wrench, DT)
        lowest = min(lowest, controller.state.w)
        state = plant.state
        nearest = min(nearest, math.dist((state.x, state.y, state.z), line_end))
        t += DT
    assert lowest == 0.0 and nearest < REACHED
