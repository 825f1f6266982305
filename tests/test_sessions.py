"""Random ground-station sessions against the whole vehicle, in lockstep (property-based).

hypothesis draws sessions of arm / disarm, waits of 0-60 simulated s, mode changes in any order,
uploads of random missions (waypoints, helices, speed changes within the MIS_* limits), starts,
clears, set-current and parameter changes, with and without the paper's section-4 disturbance,
and flies them on the lockstep bench (tests/vehicle_bench.py: the real MavlinkVehicle,
MissionBrain and Plant). Invariants, checked at every sample:

- the plant state is finite, and it moves while armed (never frozen);
- HEARTBEAT tells the truth: the armed flag and mode are the brain's, and a vehicle pitched beyond
  RCV_PITCH, or one with any critical condition, is MAV_STATE_CRITICAL, never ACTIVE;
- SYS_STATUS marks attitude stabilization unhealthy while the attitude condition holds;
- nothing raises (in a process: nothing makes it exit);
- at the end, an accepted mission that was started is completed, or the vehicle said why not
  (a STATUSTEXT of severity WARNING or worse) within the time it may take.

CI runs a bounded number of examples (derandomized: the same every run). Many more:
`AUV_SESSION_EXAMPLES=2000 python3 dev.py test tests/test_sessions.py`.
"""

from __future__ import annotations

import math
import os

from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.geometry import wrap_angle
from autopilot.modes import Mode, custom_mode
from link.wire import VehicleState
from plant.disturbance import NoProfile
from tests.support.home import HOME
from tests.vehicle_bench import Bench, finite

EXAMPLES = int(os.environ.get("AUV_SESSION_EXAMPLES", "12"))
settings.register_profile("sessions", max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES <= 50,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
                          print_blob=True)

LOCAL = mavlink.MAV_FRAME_LOCAL_NED
HOME_ITEM = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0),
             (HOME.lat, HOME.lon, HOME.alt))
START = (90.0, -5.0, 55.0)  # the paper's helix start, where every session begins

coordinate = st.floats(-250.0, 250.0, allow_nan=False)
depth = st.floats(10.0, 90.0, allow_nan=False)


@st.composite
def waypoint(draw):
    hold = draw(st.sampled_from([0.0, 0.0, 5.0]))
    return (LOCAL, mavlink.MAV_CMD_NAV_WAYPOINT, (hold, 0.0, 0.0, math.nan),
            (START[0] + draw(coordinate), START[1] + draw(coordinate), draw(depth)))


@st.composite
def helix(draw):
    turns = draw(st.floats(0.5, 2.0))
    radius = draw(st.floats(50.0, 120.0)) * draw(st.sampled_from([1.0, -1.0]))
    return (LOCAL, mavlink.MAV_CMD_NAV_LOITER_TURNS, (turns, 0.0, radius, 0.0),
            (START[0] + draw(coordinate), START[1] + draw(coordinate), draw(depth)))


speed_change = st.builds(lambda s: (LOCAL, mavlink.MAV_CMD_DO_CHANGE_SPEED, (1.0, s, -1.0, 0.0), (0.0, 0.0, 0.0)),
                         st.floats(2.0, 5.0))
mission = st.lists(st.one_of(waypoint(), waypoint(), helix(), speed_change), min_size=1, max_size=4)

action = st.one_of(
    st.tuples(st.just("arm"), st.booleans()),
    st.tuples(st.just("wait"), st.floats(0.0, 60.0)),
    st.tuples(st.just("mode"), st.sampled_from(list(Mode))),
    st.tuples(st.just("upload"), mission),
    st.tuples(st.just("start"), st.none()),
    st.tuples(st.just("clear"), st.none()),
    st.tuples(st.just("current"), st.integers(0, 4)),
    st.tuples(st.just("param"), st.sampled_from([("NAV_SPEED", 3.0), ("NAV_SPEED", 4.5), ("WP_RADIUS", 5.0),
                                                 ("FUZ_SIGMA", 0.0), ("CTL_KF_Q", 1.2)])),
)
session = st.lists(action, min_size=1, max_size=8)


class Checker:
    """The invariants of the module docstring over one bench's samples and messages."""

    def __init__(self, bench: Bench) -> None:
        self.bench = bench
        self.seen = 0
        self.previous = None
        self.worries: list[str] = []  # STATUSTEXT of severity WARNING or worse

    def check(self) -> None:
        b = self.bench
        for t, state, armed in b.samples[self.seen:]:
            assert finite(state), f"t={t}: state not finite {state}"
            if armed and self.previous is not None:
                assert state != self.previous, f"t={t}: plant frozen while armed"
            self.previous = state
        self.seen = len(b.samples)
        limit = b.brain.controller.gains.recovery_pitch
        state = b.plant.state
        conditions = b.vehicle.conditions
        critical = any(sev <= mavlink.MAV_SEVERITY_CRITICAL for sev, _ in conditions.values())
        if abs(wrap_angle(state.theta)) > limit + math.radians(1.0):
            assert "attitude" in conditions, f"pitch {math.degrees(state.theta):.0f} deg but no attitude condition"
        # as a ground station asks: REQUEST_MESSAGE for both, answered at once
        for msg_id in (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SYS_STATUS):
            assert b.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id) == mavlink.MAV_RESULT_ACCEPTED
        hb = b.heartbeats()[-1]
        assert bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) == b.brain.armed
        assert hb.custom_mode == custom_mode(b.identity, b.vehicle.mode)
        if critical:
            assert hb.system_status in (mavlink.MAV_STATE_CRITICAL, mavlink.MAV_STATE_EMERGENCY), conditions
        sys_status = b.take("SYS_STATUS")[-1]
        if "attitude" in conditions:
            assert not sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        self.worries += [text for sev, text in b.texts() if sev <= mavlink.MAV_SEVERITY_WARNING]


def play(bench: Bench, checker: Checker, steps) -> int | None:
    """Run the session; the ACK of the last accepted upload, or None."""
    accepted = None
    for kind, value in steps:
        if kind == "arm":
            bench.arm(value)
        elif kind == "wait":
            bench.run(value)
        elif kind == "mode":
            bench.set_mode(value)
        elif kind == "upload":
            if bench.upload([HOME_ITEM, *value]) == mavlink.MAV_MISSION_ACCEPTED:
                accepted = len(value)
        elif kind == "start":
            bench.start_mission()
        elif kind == "clear":
            bench.send(bench.mav.mission_clear_all_encode(1, 1, 0))
            bench.poll()
        elif kind == "current":
            bench.send(bench.mav.mission_set_current_encode(1, 1, value))
            bench.poll()
        elif kind == "param":
            name, number = value
            bench.send(bench.mav.param_set_encode(1, 1, name.encode(), number, mavlink.MAV_PARAM_TYPE_REAL32))
            bench.poll()
        checker.check()
    return accepted


#: found by hypothesis (2000 examples): a dive under the start, two helices round it and a third
#: elsewhere, about 4 km of path: the check must give a mission the time its path takes
LONG_MISSION = [("upload", [(LOCAL, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, math.nan), (90.0, -5.0, 89.67)),
                            (LOCAL, mavlink.MAV_CMD_NAV_LOITER_TURNS, (1.70, 0.0, -111.89, 0.0), (90.0, -5.0, 87.97)),
                            (LOCAL, mavlink.MAV_CMD_NAV_LOITER_TURNS, (1.70, 0.0, -111.89, 0.0), (90.0, -5.0, 87.97)),
                            (LOCAL, mavlink.MAV_CMD_NAV_LOITER_TURNS, (1.77, 0.0, 87.97, 0.0), (281.18, -5.0, 16.61))])]


@settings(settings.get_profile("sessions"))
@example(steps=LONG_MISSION, calm=False)
@given(steps=session, calm=st.booleans())
def test_random_ground_station_sessions_keep_the_vehicle_flyable_and_honest(tmp_path_factory, steps, calm):
    bench = Bench(tmp_path_factory.mktemp("state"), profile=NoProfile() if calm else None)
    try:
        checker = Checker(bench)
        play(bench, checker, steps)
        # the end of every session: start what is stored, fly it, and it completes or says why not
        if bench.vehicle.mission.flown_seqs(bench.vehicle.identity.home_is_item0):
            bench.arm(True)
            bench.set_mode(Mode.AUTO)
            bench.start_mission()
            checker.check()
            flying = bench.vehicle.mode is Mode.AUTO and bench.brain.plan is not None
            # time enough for the plan's path at the slowest speed a session sets, and more
            length = sum(leg.segment.w_end * math.hypot(*leg.segment.derivative(0.0))
                         for leg in (bench.brain.plan.legs if flying else ()) if leg.segment is not None)
            for _ in range(round((1.5 * length / 2.0 + 120.0) / 5.0)):
                if not (bench.vehicle.mode is Mode.AUTO and bench.brain.plan is not None):
                    break
                bench.run(5.0)
                checker.check()
            texts = [text for _, text in bench.texts()]
            completed = any("mission complete" in t for t in texts) or bench.brain.plan is None
            assert not flying or completed or checker.worries, "an accepted mission neither flew nor said why"
    finally:
        bench.close()


@st.composite
def any_state(draw):
    """A state the vehicle can be put in: any pitch on the circle, any heading, reversed or fast
    surge, sideways and vertical drift, spinning, far from the path, at any depth."""
    angle = st.floats(-math.pi, math.pi)
    return VehicleState(START[0] + draw(st.floats(-300.0, 300.0)), START[1] + draw(st.floats(-300.0, 300.0)),
                        draw(st.floats(5.0, 150.0)), draw(angle), draw(angle), draw(st.floats(-5.0, 6.0)),
                        draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0)), draw(st.floats(-1.0, 1.0)),
                        draw(st.floats(-1.0, 1.0)))


@settings(settings.get_profile("sessions"), max_examples=max(4, EXAMPLES // 2))
@given(start=any_state(), mode=st.sampled_from([Mode.AUTO, Mode.POSHOLD, Mode.ALT_HOLD, Mode.SURFACE]),
       calm=st.booleans())
def test_from_any_state_the_vehicle_returns_to_controlled_flight(tmp_path_factory, start, mode, calm):
    bench = Bench(tmp_path_factory.mktemp("state"), initial=start, profile=NoProfile() if calm else None)
    try:
        if mode is Mode.AUTO:
            assert bench.upload([HOME_ITEM, (LOCAL, mavlink.MAV_CMD_NAV_LOITER_TURNS, (3.0, 0.0, 80.0, 0.0),
                                             (START[0], START[1] + 80.0, 50.0))]) == mavlink.MAV_MISSION_ACCEPTED
        bench.arm()
        assert bench.set_mode(mode) == mavlink.MAV_RESULT_ACCEPTED
        if mode is Mode.AUTO:
            assert bench.start_mission() == mavlink.MAV_RESULT_ACCEPTED
        bench.run(240.0)
        last = [s for _, s, _ in bench.samples[-2500:]]  # the last 50 s
        assert all(finite(s) for _, s, _ in bench.samples)
        assert not bench.brain.failsafes.guard.recovering
        assert max(abs(wrap_angle(s.theta)) for s in last) < math.radians(45.0)
    finally:
        bench.close()
