"""The plant node on a simulated clock: it never freezes on an attitude, and above x1 the speedup
is a ceiling (plant/node.py, docs/realtime.md). No sockets, no sleeps: a scripted autopilot
answers on a fake bus whose waits advance a fake clock."""

from __future__ import annotations

import heapq
import itertools
import json
import math
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from link.can.contract import (
    Fault,
    StateFrame,
    StatusFrame,
    encode_actuator,
)
from link.can.decoder import Decoder
from link.wire import VehicleState
from plant.disturbance import SineProfile
from plant.environment import environment_from_options
from plant.node import PlantNode, invalid_state, published_values
from plant.plant import Plant
from plant.process import environment_from_args
from plant.process import parser as plant_parser
from tests.support.clock import FakeClock
from tools import demo
from tools.cases import helix_case
from tools.demo import main as demo_main
from tools.launch import environment_args, node_args, speedup_lines
from tools.launch import main as launch_main
from tools.launch import parser as launch_parser
from tools.launch import run as launch_run
from tools.simulate import simulate

PERIOD = 0.02
HELIX_DISTURBANCE = SineProfile(1.0, 0.1, 0.2)  # the paper's helix case (tools/cases.py)


class ScriptedBus:
    """What the plant sends is decoded and kept; each new state (counter k) is answered by an
    autopilot `latency` fake seconds later with a command for k (tau_u = `tau_u`), while
    `answers(k)` is true. `recv(timeout)` advances the fake clock to the next arrival or by the
    timeout."""

    def __init__(self, clock: FakeClock, latency: float = 0.0, tau_u: float = 0.0,
                 answers=lambda counter: True) -> None:
        self.clock = clock
        self.latency = latency
        self.tau_u = tau_u
        self.answers = answers
        self.decoder = Decoder("fd")
        self.states: list[tuple[StateFrame, float]] = []  # (frame, fake time sent)
        self.statuses: list[StatusFrame] = []
        self._answered: set[int] = set()
        self._inbox: list[tuple[float, int, object]] = []
        self._order = itertools.count()

    def send(self, msg) -> None:
        frame = self.decoder.feed(msg)
        if isinstance(frame, StatusFrame):
            self.statuses.append(frame)
        if not isinstance(frame, StateFrame):
            return
        self.states.append((frame, self.clock()))
        if frame.counter not in self._answered and self.answers(frame.counter):
            self._answered.add(frame.counter)
            for reply in encode_actuator("fd", frame.counter, frame.t, self.tau_u, 0.0, 0.0):
                heapq.heappush(self._inbox, (self.clock() + self.latency, next(self._order), reply))

    def recv(self, timeout: float | None = None):
        timeout = 0.0 if timeout is None else timeout
        if self._inbox and self._inbox[0][0] <= self.clock() + timeout:
            arrival, _, msg = heapq.heappop(self._inbox)
            self.clock.t = max(self.clock.t, arrival)
            return msg
        self.clock.sleep(timeout)
        return None


class Steps:
    """Telemetry stub: the wrench of every step the plant took."""

    def __init__(self) -> None:
        self.wrenches: list[tuple[float, ...]] = []
        self.states: list[VehicleState] = []

    def plant_step(self, t, state, wrench, disturbance) -> None:
        self.wrenches.append(tuple(wrench))
        self.states.append(state)


def tumbling_plant() -> Plant:
    """Pitched up 100 deg, no forces, the helix disturbance: a tumble through +-90 deg and past 180."""
    initial = VehicleState(0.0, 0.0, 0.0, math.radians(100.0), 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    return Plant(initial, profile=HELIX_DISTURBANCE)


def realtime_node(bus: ScriptedBus, clock: FakeClock, speedup: float, duration: float, **options) -> PlantNode:
    initial = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    return PlantNode(bus, Plant(initial), PERIOD, lockstep=False, speedup=speedup, duration=duration,
                     clock=clock, sleep=clock.sleep, **options)


# ------------------------------------------------------------------------ attitude


def test_a_lockstep_plant_tumbling_under_the_helix_disturbance_keeps_publishing_theta_wrapped() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock)
    steps = Steps()
    node = PlantNode(bus, tumbling_plant(), PERIOD, lockstep=True, duration=20.0, clock=clock, telemetry=steps)
    node.run(should_stop=lambda: clock() > 60.0)  # a frozen plant would wait for ever
    counters = [frame.counter for frame, _ in bus.states]
    assert node.diverged is None and not node.faults & Fault.NON_FINITE
    assert counters == list(range(len(counters))) and counters[-1] == round(20.0 / PERIOD)  # never held
    assert max(abs(state.theta) for state in steps.states) > math.radians(100.0)  # a tumble, not a recovery
    published = [frame.values[3] for frame, _ in bus.states]
    assert all(-math.pi <= theta <= math.pi for theta in published)
    assert published[-1] == pytest.approx(math.remainder(node.plant.state.theta, 2 * math.pi), abs=1e-6)


def test_any_finite_attitude_can_be_published_and_only_what_the_wire_cannot_carry_is_invalid() -> None:
    level = VehicleState(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    for theta in (math.radians(89.99), math.radians(100.0), math.pi, -2.5, 7.0, 1000.0):
        state = level._replace(theta=theta, psi=-theta)
        assert invalid_state(state) is None
        values = published_values(state)
        assert -math.pi <= values[3] <= math.pi and -math.pi <= values[4] <= math.pi
        assert values[3] == pytest.approx(math.remainder(theta, 2 * math.pi))
    assert published_values(level._replace(theta=0.3)) == level._replace(theta=0.3)  # exact below pi
    assert "non-finite" in invalid_state(level._replace(q=math.nan))
    assert "u" in invalid_state(level._replace(u=2000.0))  # names the signal out of its DBC range
    assert "z" in invalid_state(level._replace(z=-2e5))


def test_a_non_finite_state_is_reported_as_non_finite_and_the_plant_holds_and_keeps_answering() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock)
    plant = tumbling_plant()
    node = PlantNode(bus, plant, PERIOD, lockstep=True, duration=2.0, clock=clock, announce_interval=0.25)
    real_advance = plant.advance

    def advance(wrench, period):
        state = real_advance(wrench, period)
        if plant.t > 0.5:
            plant.state = state._replace(q=math.nan)
        return plant.state

    plant.advance = advance
    stop_at = 5.0  # fake seconds: the held plant waits for ever, as a held plant does
    node.run(should_stop=lambda: clock() > stop_at)
    assert node.diverged is not None and node.faults & Fault.NON_FINITE
    held = [frame for frame, sent in bus.states if sent > 1.0]
    assert len(held) >= 10  # re-announced every announce_interval: still answering
    assert {frame.counter for frame in held} == {round(0.5 / PERIOD)}  # the last valid state
    assert all(math.isfinite(v) for frame in held for v in frame.values)
    assert any(status.faults & Fault.NON_FINITE for status in bus.statuses)


# ------------------------------------------------------------------------ ceiling


def test_above_x1_a_slow_autopilot_makes_the_plant_wait_and_simulated_time_fall_behind() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock, latency=0.005, tau_u=50.0)  # 5 ms per answer; the x10 interval is 2 ms
    steps = Steps()
    node = realtime_node(bus, clock, speedup=10.0, duration=2.0, telemetry=steps)
    start = clock()
    stats = node.run(should_stop=lambda: clock() > 60.0)
    wall = clock() - start
    assert node.plant.t == pytest.approx(2.0)
    assert node.plant.t < 0.5 * 10.0 * wall  # the clock slowed down: a ceiling, not a promise
    assert stats.extra["command_waits"] > 0.9 * len(steps.wrenches)
    assert stats.extra["command_stalls"] == 0
    assert all(wrench == (50.0, 0.0, 0.0) for wrench in steps.wrenches)  # each step with its own command
    assert stats.achieved_speedup == pytest.approx(PERIOD / 0.005, rel=0.1)
    assert stats.achieved_speedup_recent == pytest.approx(PERIOD / 0.005, rel=0.1)


def test_above_x1_a_fast_autopilot_runs_at_the_ceiling_without_waiting() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock, latency=0.0005)
    node = realtime_node(bus, clock, speedup=10.0, duration=2.0)
    stats = node.run(should_stop=lambda: clock() > 60.0)
    assert stats.extra["command_waits"] == 0 and stats.extra["command_stalls"] == 0
    assert stats.achieved_speedup == pytest.approx(10.0, rel=0.02)


def test_at_x1_the_wall_clock_rules_and_the_plant_does_not_wait_for_a_late_command() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock, latency=0.03, tau_u=50.0)  # answers arrive 1.5 periods late
    steps = Steps()
    node = realtime_node(bus, clock, speedup=1.0, duration=2.0, telemetry=steps)
    stats = node.run(should_stop=lambda: clock() > 60.0)
    wakes = [sent for _, sent in bus.states[1:]]  # after the initial state's first answer
    assert stats.extra["command_waits"] == 0
    assert stats.achieved_speedup == pytest.approx(1.0, rel=0.02)
    assert wakes[-1] - wakes[0] == pytest.approx((len(wakes) - 1) * PERIOD, abs=1e-6)  # one step per period
    assert (0.0, 0.0, 0.0) not in steps.wrenches[1:]  # the held command, as hardware in the loop


def test_above_x1_a_dead_autopilot_costs_stalls_then_zero_forces_within_the_command_timeout() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock, latency=0.0005, tau_u=50.0, answers=lambda counter: counter < 25)
    steps = Steps()
    node = realtime_node(bus, clock, speedup=10.0, duration=3.0, telemetry=steps, command_timeout=0.1)
    stats = node.run(should_stop=lambda: clock() > 60.0)
    assert node.plant.t == pytest.approx(3.0)  # not frozen
    forced = [k for k, wrench in enumerate(steps.wrenches) if wrench[0] == 50.0]
    assert forced[-1] <= 25 + round(0.1 / PERIOD)  # held at most command_timeout of simulated time
    assert all(wrench == (0.0, 0.0, 0.0) for wrench in steps.wrenches[forced[-1] + 1:])
    assert 1 <= stats.extra["command_stalls"] <= round(0.1 / PERIOD) + 1
    assert node.faults & Fault.RX_TIMEOUT
    # timed out, the plant no longer waits: the rest of the run goes at the ceiling
    tail = [sent for frame, sent in bus.states if frame.counter > 100]
    assert tail[-1] - tail[0] == pytest.approx((len(tail) - 1) * PERIOD / 10.0, abs=1e-6)


def test_above_x1_commands_resuming_after_a_timeout_are_waited_for_again() -> None:
    clock = FakeClock(0.0)
    bus = ScriptedBus(clock, latency=0.005, answers=lambda counter: not 25 <= counter < 60)
    node = realtime_node(bus, clock, speedup=10.0, duration=3.0, command_timeout=0.1)
    stats = node.run(should_stop=lambda: clock() > 60.0)
    assert not node.faults & Fault.RX_TIMEOUT  # cleared when commands came back
    late = [sent for frame, sent in bus.states if frame.counter > 120]
    assert late[-1] - late[0] == pytest.approx((len(late) - 1) * 0.005, rel=0.05)  # the autopilot's pace
    assert stats.extra["command_stalls"] >= 1


# ------------------------------------------------------------------------ launchers


def plant_options(argv: list[str]) -> list[str]:
    """The auv-plant arguments auv-run builds from its own command line `argv`."""
    args = launch_parser().parse_args(["helix", *argv])
    args.run_dir, args.recording_id = Path("runs/x"), "r"
    return node_args("plant.process", Path("scenario.json"), args, None)


def test_auv_run_forwards_exactly_the_water_options_given_to_the_plant_only() -> None:
    given = ["--environment", "current", "--current=-0.5,0.2,0", "--current-tau", "30", "--current-seed", "7"]
    forwarded = plant_options(given)
    water = [a for a in forwarded if a.startswith(("--environment", "--current"))]
    assert water == ["--environment=current", "--current=-0.5,0.2,0", "--current-tau=30.0", "--current-seed=7"]
    plant_args = plant_parser().parse_args(forwarded[2:])  # what auv-plant makes of them
    expected = environment_from_options("current", "-0.5,0.2,0", None, 30.0, 7)
    assert environment_from_args(plant_args) == expected
    assert not [a for a in plant_options([]) if a.startswith(("--environment", "--current"))]
    args = launch_parser().parse_args(["helix", *given])
    args.run_dir, args.recording_id = Path("runs/x"), "r"
    autopilot = node_args("autopilot.process", Path("scenario.json"), args, None)
    assert not [a for a in autopilot if a.startswith(("--environment", "--current"))]


@pytest.mark.parametrize("argv, option", [
    (["--environment", "current", "--current", "1,2"], "--current"),
    (["--current-sigma", "0.1"], "--current-sigma"),
    (["--environment", "current", "--current-tau", "0"], "--current-tau"),
])
def test_launchers_refuse_bad_water_options_in_one_line_before_starting_anything(tmp_path, capsys, argv,
                                                                                   option) -> None:
    run_dir = tmp_path / "run"
    assert launch_main(["helix", "--run-dir", str(run_dir), "--no-rerun", *argv]) == 2
    assert demo_main(["--run-dir", str(run_dir), "--no-rerun", *argv]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("auv-run: ") and lines[1].startswith("auv-demo: ")
    assert all(option in line for line in lines)
    assert not run_dir.exists()  # no process was started, no run folder written


def test_auv_demo_starts_the_plant_with_the_water_options(tmp_path, monkeypatch) -> None:
    started: dict[str, list[str]] = {}
    monkeypatch.setattr(demo, "start_hub", lambda fleet: "tcp://127.0.0.1:1")
    monkeypatch.setattr(demo.Fleet, "start",
                        lambda self, name, args, capture_stdout=False: started.update({name: args}))
    args = demo.parser().parse_args(["--environment", "calm"])
    demo.MissionRun(tmp_path, rerun=False, plant_extra=environment_args(args)).start()
    assert started["plant"][-1] == "--environment=calm"
    assert "--environment=calm" not in started["autopilot"]


def test_the_run_report_says_when_the_speedup_was_not_achieved() -> None:
    slow = {"achieved_speedup": 4.1, "achieved_speedup_recent": 3.9, "requested_speedup": 10.0,
            "extra": {"command_waits": 900, "command_wait_s": 1.5, "command_stalls": 2}}
    text = "\n".join(speedup_lines(slow))
    assert "achieved speedup 4.10x of x10 requested (last seconds: 3.90x)" in text
    assert "below 90 %" in text and "ceiling" in text and "900 late commands" in text and "2 stalls" in text
    kept = "\n".join(speedup_lines({**slow, "achieved_speedup": 9.5, "extra": {}}))
    assert "9.50x of x10" in kept and "below" not in kept
    assert "lockstep" in "\n".join(speedup_lines({"achieved_speedup": 40.0, "requested_speedup": None}))


# ------------------------------------------------------------------------ processes


def test_a_realtime_run_beyond_what_the_machine_keeps_applies_every_command_to_its_own_step(tmp_path) -> None:
    """x50 (a 0.4 ms interval) is more than this machine keeps: the simulated clock slows down
    instead of the plant stepping on with held commands, so each step applies the command
    computed on its state, except the stalls it counts; with none the run is the lockstep run."""
    args = Namespace(scenario="helix", run_dir=tmp_path, lockstep=False, speedup=50.0, duration=10.0,
                     can_fd=True, can_channel=None, log_level="WARNING", timeout=120.0, autopilot_arg=[],
                     no_rerun=True)
    assert launch_run(args)["outcome"] == "completed"
    stats = json.loads((tmp_path / "plant_stats.json").read_text())
    assert stats["requested_speedup"] == 50.0 and stats["achieved_speedup"] > 0.0
    plant = np.genfromtxt(tmp_path / "plant.csv", delimiter=",", names=True)
    own = plant["command_counter"] == np.arange(len(plant))
    assert int(np.sum(~own)) <= stats["extra"]["command_stalls"]
    if stats["extra"]["command_stalls"] == 0:
        flown = np.genfromtxt(tmp_path / "autopilot.csv", delimiter=",", names=True)
        reference = simulate(helix_case(), duration=10.0, wire_float32=True)
        for column in ("x", "y", "z", "theta", "psi", "tau_u", "tau_q", "tau_r"):
            np.testing.assert_array_equal(flown[column], reference[column], err_msg=column)


def test_the_plant_applies_only_what_its_actuators_give():
    """Issue 12: a second sender made the plant apply tau_u = 1e6 N (500 x LIM_TAU_U)."""
    from link.wire import Wrench
    from plant.actuators import VEHICLE_ACTUATORS

    limits = VEHICLE_ACTUATORS
    assert limits.apply(Wrench(1e6, -1e7, float("nan"))) == Wrench(limits.tau_u, -limits.tau_q, 0.0)
    assert limits.apply(Wrench(100.0, -200.0, 300.0)) == Wrench(100.0, -200.0, 300.0)
    initial = helix_case().initial
    clock = FakeClock(0.0)
    node = PlantNode(ScriptedBus(clock), Plant(initial), PERIOD, lockstep=True, clock=clock)
    node._advance(Wrench(1e6, 0.0, 0.0), 0)
    reference = Plant(initial)
    reference.advance(Wrench(limits.tau_u, 0.0, 0.0), PERIOD)
    assert node.plant.state == reference.state
    assert node.saturated_commands == 1
