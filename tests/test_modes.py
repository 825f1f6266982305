"""Modes as classes (autopilot/modes/flight.py) and failsafes (autopilot/failsafes.py).

Sans-IO first: each mode class stepped with a state and a `Pilot` made of the real `Controller`
gives the path and the forces the mode stands for, and the same wrench as the whole vehicle (the
lockstep bench, tests/vehicle_bench.py) flying that mode. Then a property test on the bench: any
sequence of mode requests, missions and failsafe triggers keeps the brain to the vehicle's
mode and mission, and a failsafe ends in a mode whose class holds depth or surfaces.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, field

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller, ControlOutput
from autopilot.failsafes import ACTION_MODES
from autopilot.mission_plan import MissionPlan
from autopilot.modes import Mode
from autopilot.modes.flight import (
    MODE_CLASSES,
    Auto,
    DepthHold,
    Manual,
    PositionHold,
    Stick,
    Surface,
    arming_refusal,
    flight_mode,
    manual_wrench,
)
from autopilot.modes.paths import end_loiter
from autopilot.params import FS_ACTIONS, Gains
from autopilot.path import Helix
from link.wire import ZERO_WRENCH, VehicleState
from tests.test_recovery import helix_items
from tests.vehicle_bench import PERIOD, Bench, finite
from tools.cases import CASES
from tools.ports import free_udp_port

START = CASES["helix"]().initial  # the paper's helix start: 55 m deep, heading 135 deg, 2 m/s


@dataclass
class Pilot:
    """The `Pilot` a mode flies with, without a vehicle: a real controller and the hold geometry."""

    controller: Controller = field(default_factory=lambda: Controller(None, Gains(), PERIOD))
    hold_radius: float = 20.0
    surface_climb: float = math.radians(15.0)
    plan: MissionPlan | None = None
    sticks: Stick | None = None
    loiter: Helix | None = None

    def speed_d(self) -> float:
        return self.controller.gains.speed

    def stick(self) -> Stick | None:
        return self.sticks

    def take_end_loiter(self) -> Helix | None:
        loiter, self.loiter = self.loiter, None
        return loiter

    def fly_mission(self, t: float, state: VehicleState, periods: int) -> ControlOutput | None:
        raise AssertionError("no mission to fly here")


def entered(mode: Mode, state: VehicleState = START, pilot: Pilot | None = None):
    pilot = pilot or Pilot()
    flying = flight_mode(mode)
    wrench, out = flying.step(0.0, state, pilot)
    return flying, pilot, wrench, out


# ------------------------------------------------------------------------ the classes, sans IO
def test_every_mode_has_a_class_and_only_manual_flies_without_a_law():
    assert set(MODE_CLASSES) == set(Mode)
    assert [m for m in Mode if not MODE_CLASSES[m].controlled] == [Mode.MANUAL]
    assert [m for m in Mode if MODE_CLASSES[m].requires_mission] == [Mode.AUTO]
    assert all(MODE_CLASSES[m].allows_arming for m in Mode)  # as ArduSub: every mode may arm


def test_failsafe_actions_ask_for_modes_that_hold_depth_or_surface():
    assert set(ACTION_MODES) <= set(FS_ACTIONS.values())
    for mode in ACTION_MODES.values():
        assert MODE_CLASSES[mode].holds_depth or MODE_CLASSES[mode].surfaces, mode


@pytest.mark.parametrize("mode", list(Mode))
def test_arming_is_refused_only_in_auto_without_a_mission(mode):
    assert arming_refusal(mode, has_mission=True) is None
    refusal = arming_refusal(mode, has_mission=False)
    if mode is Mode.AUTO:
        assert refusal is not None and refusal.startswith("arming refused: AUTO has no mission")
    else:
        assert refusal is None


@pytest.mark.parametrize("mode", [Mode.ALT_HOLD, Mode.STABILIZE])
def test_depth_hold_flies_a_line_along_the_heading_at_the_depth_it_was_entered_at(mode):
    flying, pilot, wrench, out = entered(mode)
    assert isinstance(flying, DepthHold) and flying.holds_depth
    (line,) = flying.path.segments
    assert line.start == (START.x, START.y, START.z) and line.end[2] == START.z
    assert math.atan2(line.end[1] - line.start[1], line.end[0] - line.start[0]) == pytest.approx(START.psi)
    assert pilot.controller.path is flying.path
    assert out is not None and out.wrench == wrench
    assert out.guidance.y_e == pytest.approx(0.0, abs=1e-9) and out.guidance.z_e == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("mode", [Mode.POSHOLD, Mode.GUIDED])
def test_position_hold_circles_through_the_vehicle_at_its_depth(mode):
    flying, pilot, _, out = entered(mode)
    assert isinstance(flying, PositionHold) and flying.holds_depth
    (circle,) = flying.path.segments
    assert isinstance(circle, Helix) and circle.radius == pilot.hold_radius and circle.dz_per_rad == 0.0
    assert math.dist((circle.centre_x, circle.centre_y), (START.x, START.y)) == pytest.approx(pilot.hold_radius)
    assert circle.start_z == START.z and out.guidance.y_e == pytest.approx(0.0, abs=1e-9)


def test_position_hold_after_a_mission_loiters_on_its_last_helix_once():
    last = Helix(0.0, -80.0, 80.0, True, 0.5, 40.0, -1.0, turns=1.5)
    pilot = Pilot(loiter=end_loiter(last))
    first, _, _, _ = entered(Mode.POSHOLD, pilot=pilot)
    (loiter,) = first.path.segments
    assert (loiter.centre_x, loiter.centre_y, loiter.radius) == (0.0, -80.0, 80.0)
    assert loiter.start_z == last.end_z and loiter.dz_per_rad == 0.0  # level, at the helix's final depth
    again, _, _, _ = entered(Mode.POSHOLD, pilot=pilot)
    assert again.path.segments[0].start_z == START.z  # the loiter is used once: then a circle where it is


def test_surface_climbs_no_steeper_than_its_limit_to_depth_zero_and_stays_there():
    flying, pilot, _, out = entered(Mode.SURFACE)
    assert isinstance(flying, Surface) and flying.surfaces and not flying.holds_depth
    climb, level = flying.path.segments
    run = math.dist(climb.start[:2], climb.end[:2])
    assert climb.start[2] == START.z and climb.end[2] == 0.0 and level.start[2] == level.end[2] == 0.0
    assert math.atan2(START.z, run) == pytest.approx(pilot.surface_climb)
    at_top, _, _, _ = entered(Mode.SURFACE, START._replace(z=0.2))
    assert [s.end[2] for s in at_top.path.segments] == [0.0]


def test_manual_gives_the_sticks_scaled_and_saturated_and_nothing_without_them():
    gains = Gains()
    flying, pilot, wrench, out = entered(Mode.MANUAL)
    assert isinstance(flying, Manual) and (wrench, out) == (ZERO_WRENCH, None) and flying.path is None
    pilot.sticks = (500, 750, -1000)
    wrench, out = flying.step(0.02, START, pilot)
    assert out is None
    assert wrench == (0.5 * gains.tau_u_max, 0.5 * gains.tau_q_max, -gains.tau_r_max)
    extreme = manual_wrench((32767, -32768, 32767), gains)
    assert extreme == (gains.tau_u_max, -gains.tau_q_max, gains.tau_r_max)


def test_auto_without_a_plan_keeps_position_on_a_circle():
    flying, pilot, _, out = entered(Mode.AUTO)
    assert isinstance(flying, Auto) and flying.requires_mission
    (circle,) = flying.path.segments
    assert isinstance(circle, Helix) and circle.start_z == START.z and out is not None


@pytest.fixture
def bench(tmp_path):
    b = Bench(tmp_path / "state")
    yield b
    b.close()


@pytest.mark.parametrize("mode", [m for m in Mode if m is not Mode.AUTO])
def test_a_mode_class_alone_gives_the_wrench_the_whole_vehicle_gives(bench, mode):
    """The class carries the whole behaviour: stepped with the bench's states and a law of its
    own, it gives what the brain, behind MAVLink, gives for a second of flight in that mode."""
    assert bench.arm() == mavlink.MAV_RESULT_ACCEPTED
    assert bench.set_mode(mode) == mavlink.MAV_RESULT_ACCEPTED
    pilot = Pilot(Controller(Pilot().controller.path, bench.vehicle.params.gains(), PERIOD))
    flying = flight_mode(mode)
    for _ in range(round(1.0 / PERIOD)):
        state = bench.plant.state
        bench.poll(1)
        wrench, _ = bench.brain.step(bench.t, state)
        assert flying.step(bench.t, state, pilot)[0] == wrench
        bench.plant.advance(wrench, PERIOD)
        bench.t = round(bench.t + PERIOD, 9)
    assert mode is Mode.MANUAL or wrench != ZERO_WRENCH


# ------------------------------------------------------------------------ property: the bench
GCS_TIMEOUT = 1.5  # s: more than the bench's 1 Hz heartbeat, less than a silent stretch


@contextlib.contextmanager
def ground_station_silent(bench: Bench):
    """The ground station's datagrams no longer reach the vehicle (its heartbeats go nowhere)."""
    address, bench.vehicle_address = bench.vehicle_address, ("127.0.0.1", free_udp_port())
    try:
        yield
    finally:
        bench.vehicle_address = address


def failsafe_mode_holds(bench: Bench, action: str) -> None:
    """After a failsafe that asked for `action`: armed, the vehicle is in a mode whose class holds
    depth or surfaces, and the brain flies that mode's class; "disarm" leaves it disarmed."""
    if action == "disarm":
        assert not bench.brain.armed
    if action not in ACTION_MODES or not bench.brain.armed:
        return
    rules = MODE_CLASSES[bench.vehicle.mode]
    assert rules.holds_depth or rules.surfaces, bench.vehicle.mode
    bench.run(PERIOD)
    if not bench.brain.failsafes.guard.recovering and bench.brain.flying is not None:
        assert type(bench.brain.flying) is MODE_CLASSES[bench.vehicle.mode]


def keeps_to_its_mission(bench: Bench) -> None:
    """The brain never flies a mission the vehicle does not have, nor outside AUTO."""
    b = bench.brain
    if b.plan is not None and b.armed:
        assert bench.vehicle.mode is Mode.AUTO
        seqs = {item.seq for item in bench.vehicle.mission.items}
        assert {leg.seq for leg in b.plan.legs} <= seqs
    if b.current_item >= 0:
        assert bench.vehicle.mode is Mode.AUTO and b.current_item < len(bench.vehicle.mission)


step = st.one_of(
    st.tuples(st.just("arm"), st.booleans()),
    st.tuples(st.just("wait"), st.floats(0.0, 8.0)),
    st.tuples(st.just("mode"), st.sampled_from(list(Mode))),
    st.tuples(st.just("upload"), st.none()),
    st.tuples(st.just("start"), st.none()),
    st.tuples(st.just("clear"), st.none()),
    st.tuples(st.just("gcs lost"), st.sampled_from(sorted(FS_ACTIONS))),
    st.tuples(st.just("too deep"), st.none()),
)


def clear_mission(bench: Bench, _) -> None:
    bench.send(bench.mav.mission_clear_all_encode(1, 1, 0))
    bench.poll()


def lose_ground_station(bench: Bench, action: int) -> None:
    """FS_GCS_ACTION `action`, and the ground station silent for twice FS_GCS_TIMEOUT."""
    bench.vehicle.params.set("FS_GCS_ACTION", action)
    with ground_station_silent(bench):
        bench.run(2 * GCS_TIMEOUT)
        bench.poll()
    failsafe_mode_holds(bench, FS_ACTIONS[action])


def dive_too_deep(bench: Bench, _) -> None:
    """FS_MAX_DEPTH just above the vehicle, for a second of flight."""
    bench.vehicle.params.set("FS_MAX_DEPTH", max(1.0, bench.plant.state.z - 1.0))
    bench.run(1.0)
    if bench.plant.state.z > bench.vehicle.params.config().fs_max_depth:
        failsafe_mode_holds(bench, "surface")
    bench.vehicle.params.set("FS_MAX_DEPTH", 250.0)


#: what a session step does to the bench, by the name `step` draws
PLAY = {
    "arm": Bench.arm,
    "wait": Bench.run,
    "mode": Bench.set_mode,
    "upload": lambda bench, _: bench.upload(helix_items()),
    "start": lambda bench, _: bench.start_mission(),
    "clear": clear_mission,
    "gcs lost": lose_ground_station,
    "too deep": dive_too_deep,
}


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(step, min_size=1, max_size=6))
@example([("start", None), ("gcs lost", 1)])
@example([("start", None), ("gcs lost", 3), ("arm", True), ("mode", Mode.AUTO), ("gcs lost", 2)])
@example([("mode", Mode.MANUAL), ("too deep", None), ("mode", Mode.POSHOLD), ("gcs lost", 1)])
@example([("start", None), ("clear", None), ("too deep", None), ("upload", None), ("mode", Mode.AUTO)])
def test_any_session_of_modes_and_failsafes_keeps_the_brain_to_the_vehicle(tmp_path_factory, steps):
    """Armed with the helix mission uploaded, then any session (bounded, the same every run)."""
    bench = Bench(tmp_path_factory.mktemp("state"), params={"FS_GCS_TIMEOUT": GCS_TIMEOUT})
    try:
        assert bench.upload(helix_items()) == mavlink.MAV_MISSION_ACCEPTED
        assert bench.arm() == mavlink.MAV_RESULT_ACCEPTED
        for kind, value in steps:
            PLAY[kind](bench, value)
            keeps_to_its_mission(bench)
        assert all(finite(s) for _, s, _ in bench.samples)
    finally:
        bench.close()
