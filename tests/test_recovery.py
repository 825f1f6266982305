"""The flight envelope: attitude recovery from any state, and the modes that fly behind it.

In-process with the real `Plant` and `Controller`, and whole-vehicle sessions on the lockstep
bench (tests/vehicle_bench.py: the real MavlinkVehicle and MissionBrain over UDP on 127.0.0.1).
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.geometry import wrap_angle
from autopilot.kernel.vehicle import TABLE7
from autopilot.modes import Mode
from autopilot.params import Gains
from autopilot.recovery import AttitudeGuard, is_level, recovery_wrench
from link.wire import ZERO_WRENCH, VehicleState
from plant.plant import Plant
from tests.vehicle_bench import Bench, finite
from tools.cases import CASES
from tools.mission_files import read_mission

HELIX = CASES["helix"]()
MISSION_FILE = "examples/helix.waypoints"


def helix_items():
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    return [(i.frame, i.command, (i.param1, i.param2, i.param3, i.param4), (i.x, i.y, i.z))
            for i in read_mission(root / MISSION_FILE)]


def tumbled(seconds: float) -> Plant:
    """The paper's helix start left `seconds` without control in the section-4 water."""
    plant = Plant(HELIX.initial, profile=HELIX.profile)
    for _ in range(round(seconds / 0.02)):
        plant.advance(ZERO_WRENCH, 0.02)
    return plant


@pytest.mark.parametrize("seconds", [6.0, 20.0, 60.0])
def test_recovery_law_levels_a_vehicle_that_tumbled_in_the_paper_disturbance(seconds):
    plant = tumbled(seconds)
    gains = Gains()
    for _ in range(round(40.0 / 0.02)):
        plant.advance(recovery_wrench(plant.state, TABLE7, gains, gains.speed), 0.02)
    s = plant.state
    assert finite(s)
    assert abs(wrap_angle(s.theta)) < math.radians(10.0), math.degrees(s.theta)
    assert is_level(s, gains.speed), s


@pytest.mark.parametrize("theta_deg", [100.0, 180.0, -135.0, 89.9])
def test_recovery_law_levels_any_pitch_on_the_circle(theta_deg):
    start = VehicleState(0.0, 0.0, 50.0, math.radians(theta_deg), 0.3, -2.0, 1.0, -1.0, 0.5, -0.8)
    plant = Plant(start, profile=HELIX.profile)
    gains = Gains()
    for _ in range(round(40.0 / 0.02)):
        wrench = recovery_wrench(plant.state, TABLE7, gains, gains.speed)
        assert abs(wrench.tau_q) <= gains.tau_q_max and abs(wrench.tau_u) <= gains.tau_u_max
        plant.advance(wrench, 0.02)
    assert abs(wrap_angle(plant.state.theta)) < math.radians(10.0)


def test_guard_enters_beyond_the_limit_and_leaves_only_when_level_calm_and_at_speed():
    guard = AttitudeGuard()
    level = VehicleState(0, 0, 50, 0.05, 0, 4.0, 0, 0, 0.0, 0.0)
    assert not guard.update(level, math.radians(60), 4.5)
    steep = level._replace(theta=math.radians(70))
    assert guard.update(steep, math.radians(60), 4.5) and guard.entered
    slow = level._replace(u=1.0)
    assert guard.update(slow, math.radians(60), 4.5) and not guard.left  # level but slow: still recovering
    assert not guard.update(level, math.radians(60), 4.5) and guard.left
    looped = level._replace(theta=math.radians(70) + 2 * math.pi)  # pitch is read on the circle
    assert guard.update(looped, math.radians(60), 4.5)


def test_paper_helix_never_meets_the_guard():
    """The envelope is around the paper's law, not in it: the paper's helix stays far inside."""
    from tools.simulate import simulate

    run = simulate(HELIX)
    assert max(abs(run["theta"])) < Gains().recovery_pitch / 2
    assert max(abs(run["q_d"])) < Gains().rate_max and max(abs(run["r_d"])) < Gains().rate_max


# ------------------------------------------------------------------------ whole vehicle
@pytest.fixture
def bench(tmp_path):
    b = Bench(tmp_path / "state")
    yield b
    b.close()


def fly_mission(b: Bench, limit: float) -> list[int]:
    reached: list[int] = []
    end = b.t + limit
    while b.t < end and b.vehicle.mode is Mode.AUTO:
        b.run(5.0)
        reached += [m.seq for m in b.take("MISSION_ITEM_REACHED")]
    return reached


def test_arm_and_wait_in_manual_then_the_mission_is_flown_after_a_recovery(bench):
    """What was seen: arm, 5 s in MANUAL, MISSION_START: the disturbance tumbled the vehicle and
    the plant froze. Now the vehicle tumbles (physics), AUTO recovers and flies the helix."""
    assert bench.upload(helix_items()) == mavlink.MAV_MISSION_ACCEPTED
    assert bench.arm() == mavlink.MAV_RESULT_ACCEPTED
    bench.run(8.0)
    assert abs(wrap_angle(bench.plant.state.theta)) > math.radians(60.0)  # it did tumble
    assert bench.set_mode(Mode.AUTO) == mavlink.MAV_RESULT_ACCEPTED
    assert bench.start_mission() == mavlink.MAV_RESULT_ACCEPTED
    reached = fly_mission(bench, 600.0)
    texts = [text for _, text in bench.texts()]
    assert 3 in reached and bench.vehicle.mode is not Mode.AUTO, (reached, texts[-5:])
    assert any(t.startswith("attitude: pitch") for t in texts) and any("level again" in t for t in texts)
    assert all(finite(s) for _, s, _ in bench.samples)
    # after the mission: the end-of-mission hold keeps the vehicle level under the disturbance
    bench.run(200.0)
    assert max(abs(wrap_angle(s.theta)) for _, s, _ in bench.samples[-5000:]) < math.radians(35.0)


def test_tumble_shows_in_heartbeat_while_it_lasts_and_recovery_is_announced(bench):
    bench.arm()
    bench.take("HEARTBEAT")
    bench.run(8.0)  # MANUAL, no input: the vehicle tumbles
    assert any(h.system_status == mavlink.MAV_STATE_CRITICAL for h in bench.heartbeats())
    assert any(sev == mavlink.MAV_SEVERITY_CRITICAL and "attitude" in text for sev, text in bench.texts())
    bench.set_mode(Mode.POSHOLD)
    bench.run(60.0)
    assert bench.heartbeats()[-1].system_status == mavlink.MAV_STATE_ACTIVE
    assert any("level again" in text for _, text in bench.texts())


@pytest.mark.parametrize("mode", [Mode.POSHOLD, Mode.ALT_HOLD, Mode.STABILIZE, Mode.GUIDED])
def test_hold_modes_hold_under_the_paper_disturbance(bench, mode):
    bench.arm()
    assert bench.set_mode(mode) == mavlink.MAV_RESULT_ACCEPTED
    depth = bench.plant.state.z
    bench.run(400.0)
    last = [s for _, s, _ in bench.samples[-10000:]]  # the last 200 s
    assert max(abs(wrap_angle(s.theta)) for s in last) < math.radians(35.0)
    assert max(abs(s.z - depth) for s in last) < 2.0


def test_manual_control_at_int16_extremes_is_saturated_to_the_limits(bench):
    bench.arm()
    gains = bench.brain.controller.gains
    bench.send(bench.mav.manual_control_encode(1, 32767, -32768, 32767, -32768, 0))
    bench.poll()
    wrench, _ = bench.brain.step(bench.t, bench.plant.state)
    assert abs(wrench.tau_u) == pytest.approx(gains.tau_u_max)
    assert abs(wrench.tau_q) == pytest.approx(gains.tau_q_max)
    assert abs(wrench.tau_r) == pytest.approx(gains.tau_r_max)


def test_a_second_flight_of_the_mission_from_where_the_vehicle_is(bench):
    """What was seen: a second `auv-gcs fly` of the helix faulted at t = 61 s."""
    bench.upload(helix_items())
    bench.arm()
    bench.set_mode(Mode.AUTO)
    bench.start_mission()
    assert 3 in fly_mission(bench, 600.0)
    bench.arm(False)
    bench.arm()
    assert bench.set_mode(Mode.AUTO) == mavlink.MAV_RESULT_ACCEPTED
    assert bench.start_mission() == mavlink.MAV_RESULT_ACCEPTED
    assert 3 in fly_mission(bench, 900.0)
    assert all(finite(s) for _, s, _ in bench.samples)


def behind_then_helix():
    """What was seen: a waypoint 20 m behind the start, then the paper's helix (tau_u at its limit,
    u negative, pitch past 85 deg at t = 35 s). The start heads 135 deg: behind is north-west...
    south-east of (90, -5)."""
    back = (90.0 - 20.0 * math.cos(3 * math.pi / 4), -5.0 - 20.0 * math.sin(3 * math.pi / 4), 55.0)
    items = helix_items()
    home, speed, _, loiter = items
    return [home, speed, (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, math.nan),
                          back), loiter]


def test_a_waypoint_behind_the_start_then_the_helix_is_flown_in_the_paper_disturbance(bench):
    assert bench.upload(behind_then_helix()) == mavlink.MAV_MISSION_ACCEPTED
    bench.arm()
    bench.set_mode(Mode.AUTO)
    bench.start_mission()
    reached = fly_mission(bench, 900.0)
    assert reached[:2] == [2, 3] or (2 in reached and 3 in reached), reached
    assert all(finite(s) for _, s, _ in bench.samples)
    assert max(abs(wrap_angle(s.theta)) for _, s, _ in bench.samples) < Gains().recovery_pitch


@pytest.mark.parametrize("how", ["clear", "upload"])
def test_hold_after_a_clear_or_an_upload_in_auto_holds_under_the_disturbance(bench, how):
    """What was seen: POSHOLD entered after an upload or a clear in AUTO diverged (t = 79 s)."""
    bench.upload(helix_items())
    bench.arm()
    bench.set_mode(Mode.AUTO)
    bench.start_mission()
    bench.run(40.0)
    if how == "clear":
        bench.send(bench.mav.mission_clear_all_encode(1, 1, 0))
        bench.poll()
    else:
        assert bench.upload(behind_then_helix()) == mavlink.MAV_MISSION_ACCEPTED
    bench.run(1.0)
    mode = bench.vehicle.mode
    bench.run(300.0)
    last = [s for _, s, _ in bench.samples[-10000:]]
    assert max(abs(wrap_angle(s.theta)) for s in last) < math.radians(35.0), mode
    assert bench.brain.armed and bench.vehicle.mode is mode


def test_an_item_passed_far_from_its_end_is_reported(tmp_path):
    """A vehicle that cannot follow its path (here: a 15 deg dive with LIM_PITCH at 6 deg) still
    passes the item when the virtual target does, and the ground station is told by how much."""
    from plant.disturbance import NoProfile

    bench = Bench(tmp_path / "state", profile=NoProfile(), params={"LIM_PITCH": 0.1})
    try:
        def waypoint(x, z):
            return (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, math.nan),
                    (x, -5.0, z))
        home = helix_items()[0]
        assert bench.upload([home, waypoint(0.0, 55.0), waypoint(-150.0, 95.0)]) == mavlink.MAV_MISSION_ACCEPTED
        bench.arm()
        bench.set_mode(Mode.AUTO)
        bench.start_mission()
        assert 2 in fly_mission(bench, 300.0)
        warnings = [text for sev, text in bench.texts() if sev == mavlink.MAV_SEVERITY_WARNING]
        assert any("mission item 2 passed" in text for text in warnings), warnings
    finally:
        bench.close()


def test_a_vehicle_that_cannot_make_headway_says_so(tmp_path):
    """Eq (10) holds the target back for a vehicle that falls behind: without thrust the mission
    would stall without a word. Now the "mission" condition says so (WARNING)."""
    from plant.disturbance import NoProfile

    bench = Bench(tmp_path / "state", profile=NoProfile(), params={"LIM_TAU_U": 1.0})
    try:
        far = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, math.nan),
               (-400.0, -5.0, 55.0))
        assert bench.upload([helix_items()[0], far]) == mavlink.MAV_MISSION_ACCEPTED
        bench.arm()
        bench.set_mode(Mode.AUTO)
        bench.start_mission()
        bench.run(200.0)
        assert "mission" in bench.vehicle.conditions
        assert any(sev == mavlink.MAV_SEVERITY_WARNING and "cannot make headway" in text
                   for sev, text in bench.texts())
        bench.set_mode(Mode.POSHOLD)
        bench.run(1.0)
        assert "mission" not in bench.vehicle.conditions
    finally:
        bench.close()
