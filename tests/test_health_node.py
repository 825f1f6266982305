"""Honest health (docs/health.md), the node's side: what AutopilotNode reports through the brain
(plant stalled or lost, plant faults, a late loop, a brain that raises, a second sender), the
wire clamps that keep a process alive whatever a client sends, and a lost plant told to a ground
station over the wire.

The node tests drive AutopilotNode on an injected clock over a fake python-can bus that plays the
plant, with a small brain that records the conditions it is told.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from autopilot.kernel.loop import TimingWatch  # noqa: E402
from autopilot.mavlink.vehicle import MavlinkVehicle  # noqa: E402
from autopilot.modes import Identity, Mode, custom_mode  # noqa: E402
from autopilot.node import AutopilotNode  # noqa: E402
from link.can.contract import (  # noqa: E402
    ActuatorFrame,
    Fault,
    NodeId,
    NodeMode,
    encode_actuator,
    encode_state,
    encode_status,
)
from link.can.decoder import Decoder  # noqa: E402
from link.wire import Wrench  # noqa: E402
from tests.stations import RawStation, last, texts  # noqa: E402
from tests.support.clock import FakeClock  # noqa: E402
from tests.support.home import HOME  # noqa: E402

CRITICAL, EMERGENCY, NOTICE = mavlink.MAV_SEVERITY_CRITICAL, mavlink.MAV_SEVERITY_EMERGENCY, mavlink.MAV_SEVERITY_NOTICE
PERIOD = 0.02
FORCES = Wrench(100.0, 10.0, 20.0)


# --------------------------------------------------------------------------- the node

class PlantBus:
    """A python-can bus that plays the plant. Lockstep: every receive (`step` s of the clock)
    announces state k, which advances when command k arrives (unless `stalled`). Real time: a
    new state whenever the clock passed the next sample. `silent`: nothing at all. `status`
    frames queued are delivered first."""

    def __init__(self, clock: FakeClock, lockstep: bool, step: float = 0.1, profile: str = "fd") -> None:
        self.clock, self.lockstep, self.step, self.profile = clock, lockstep, step, profile
        self.decoder = Decoder(profile)
        self.k = 0
        self.stalled = False
        self.silent = False
        self.queue: list[Any] = []
        self.commands: list[ActuatorFrame] = []
        self._last_sent: int | None = None
        self._start = clock.t

    def send(self, msg: Any, timeout: float | None = None) -> bool:
        frame = self.decoder.feed(msg)
        if isinstance(frame, ActuatorFrame):
            self.commands.append(frame)
            if self.lockstep and frame.counter == self.k and not self.stalled:
                self.k += 1
        return True

    def state(self) -> Any:
        values = (0.0, 0.0, 10.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
        return encode_state(self.profile, self.k, self.k * PERIOD, values)[0]

    def recv(self, timeout: float | None = None) -> Any:
        if self.lockstep:
            self.clock.t += self.step
        if self.queue:
            return self.queue.pop(0)
        if self.silent:
            return None
        if not self.lockstep:
            self.k = int((self.clock.t - self._start) / PERIOD + 1e-9)
            if self.k == self._last_sent:
                return None
        self._last_sent = self.k
        return self.state()

    def status(self, mode: NodeMode, faults: int) -> None:
        self.queue.append(encode_status(self.profile, NodeId.PLANT, mode, faults)[0])


class RecordingBrain:
    """Stands in for MissionBrain in the node's unit tests: fixed forces, conditions recorded."""

    vehicle = None  # no MAVLink vehicle to report the loop's load to

    def __init__(self, clock: FakeClock, wrench: Wrench = FORCES) -> None:
        self.clock = clock
        self.wrench = wrench
        self.armed = True
        self.step_cost = 0.0  # s of the clock each step takes
        self.fail: Exception | None = None
        self.conditions: list[tuple[str, int | None, str]] = []
        self.lost: list[float] = []
        self.back: list[bool] = []

    def step(self, t: float, state: Any, periods: int = 1) -> tuple[Wrench, None]:
        self.clock.t += self.step_cost
        if self.fail is not None:
            raise self.fail
        return self.wrench, None

    def plant_lost(self, t: float) -> None:
        self.lost.append(t)

    def plant_back(self, t: float, restarted: bool) -> None:
        self.back.append(restarted)

    def finished(self, t: float) -> bool:
        return False

    def poll(self, now: float) -> None:
        return None

    def observe(self, t: float, state: Any) -> None:
        return None

    def plant_ended(self, t: float) -> bool:
        return False

    def idle(self, seconds: float) -> None:
        self.clock.t += seconds

    def condition(self, key: str, severity: int | None, text: str) -> None:
        self.conditions.append((key, severity, text))

    def changes(self, key: str) -> list[int | None]:
        """The severities told for `key`, repeats of the same one collapsed."""
        out: list[int | None] = []
        for k, severity, _ in self.conditions:
            if k == key and (not out or out[-1] != severity):
                out.append(severity)
        return out


def run_node(node: AutopilotNode, clock: FakeClock, script: dict[float, Callable[[], None]], until: float) -> None:
    """Run the node until `until` s after the start, doing each action of `script` once its
    time has come (times relative to the start)."""
    start = clock.t
    pending = sorted(script.items())

    def should_stop() -> bool:
        while pending and clock.t - start >= pending[0][0]:
            pending.pop(0)[1]()
        return clock.t - start >= until

    node.run(should_stop)


def silent_between(bus: PlantBus, start: float, end: float) -> dict[float, Callable[[], None]]:
    """A `run_node` script: the plant says nothing from `start` to `end` [s after the start]."""
    return {start: lambda: setattr(bus, "silent", True), end: lambda: setattr(bus, "silent", False)}


def lockstep_node(**options: Any) -> tuple[AutopilotNode, PlantBus, RecordingBrain, FakeClock]:
    clock = FakeClock()
    bus = PlantBus(clock, lockstep=True)
    brain = RecordingBrain(clock, **options)
    return AutopilotNode(bus, brain, PERIOD, lockstep=True, lockstep_timeout=1.0, clock=clock), bus, brain, clock


def realtime_node() -> tuple[AutopilotNode, PlantBus, RecordingBrain, FakeClock]:
    clock = FakeClock()
    bus = PlantBus(clock, lockstep=False)
    brain = RecordingBrain(clock)
    return AutopilotNode(bus, brain, PERIOD, lockstep=False, clock=clock), bus, brain, clock


def test_lockstep_plant_that_stops_advancing_is_reported_stalled_and_cleared_when_it_advances() -> None:
    node, bus, brain, clock = lockstep_node()
    marks: dict[str, int] = {}

    def stall() -> None:
        bus.stalled = True

    def resume() -> None:
        marks["stalled"] = len([c for c in brain.conditions if c[0] == "plant_stalled"])
        bus.stalled = False

    run_node(node, clock, {1.0: stall, 4.0: resume}, until=6.0)
    assert brain.changes("plant_stalled") == [CRITICAL, None]
    assert marks["stalled"] >= 1  # it was active before the plant moved again
    assert "navigation" not in node.conditions  # the plant kept talking: not a lost plant
    assert node.conditions == {}
    stalled = [c for c in brain.conditions if c[0] == "plant_stalled" and c[1] == CRITICAL]
    assert "step" in stalled[0][2]


def test_lockstep_navigation_lost_while_armed_is_critical_with_zero_forces_and_cleared_when_back() -> None:
    node, bus, brain, clock = lockstep_node()

    run_node(node, clock, silent_between(bus, 1.0, 4.0), until=6.0)
    assert brain.changes("navigation") == [CRITICAL, None]
    assert brain.lost and brain.back == [False]  # the plant_lost / plant_back calls stay
    zero = [c for c in bus.commands if (c.tau_u, c.tau_q, c.tau_r) == (0.0, 0.0, 0.0)]
    assert zero and all(c.flags & 0x02 for c in zero)  # FAILSAFE flag on the zero commands
    assert bus.commands[-1].tau_u == 100.0


def test_plant_faults_in_its_status_frame_are_critical_and_cleared_when_clean() -> None:
    node, bus, brain, clock = lockstep_node()
    script = {
        0.5: lambda: bus.status(NodeMode.RUNNING, Fault.RX_REJECTED),  # a bad frame once seen: logged only
        1.0: lambda: bus.status(NodeMode.FAULT, Fault.NON_FINITE | Fault.RX_REJECTED),
        2.0: lambda: bus.status(NodeMode.FAULT, Fault.NON_FINITE | Fault.RX_REJECTED),
        3.0: lambda: bus.status(NodeMode.RUNNING, Fault.RX_REJECTED),
    }
    run_node(node, clock, script, until=4.0)
    assert brain.changes("plant") == [CRITICAL, None]
    texts_told = [text for key, severity, text in brain.conditions if key == "plant" and severity == CRITICAL]
    assert texts_told[0] == "plant fault: mode FAULT, NON_FINITE"


def test_realtime_navigation_lost_is_critical_and_cleared_when_state_is_back() -> None:
    node, bus, brain, clock = realtime_node()

    run_node(node, clock, silent_between(bus, 1.0, 2.0), until=3.0)
    assert brain.changes("navigation") == [CRITICAL, None]
    assert "timing" not in [c[0] for c in brain.conditions]  # an idle loop keeps its period


def test_realtime_loop_that_cannot_keep_its_period_is_critical_and_cleared_with_hysteresis() -> None:
    node, bus, brain, clock = realtime_node()
    told: dict[str, list[int | None]] = {}

    def slow() -> None:
        brain.step_cost = 1.5 * PERIOD  # each step overruns its period

    def fast() -> None:
        told["while slow"] = brain.changes("timing")
        brain.step_cost = 0.0

    run_node(node, clock, {1.0: slow, 3.0: fast}, until=5.0)
    assert told["while slow"] == [CRITICAL]
    assert brain.changes("timing") == [CRITICAL, None]
    assert node.stats.overruns > 0


def test_timing_watch_trips_above_a_fifth_of_50_periods_late_and_recovers_at_two() -> None:
    watch = TimingWatch()
    assert [watch.add(True, 1.2) for _ in range(11)][-1] is True  # 11 of 50 > 20 %
    assert watch.failing and math.isclose(watch.load, 1.2)
    changes = [watch.add(False, 0.1) for _ in range(50)]
    assert changes.index(False) == 47  # the 48th on-time period leaves 2 late among the last 50
    assert not watch.failing


def test_out_of_range_and_nan_forces_are_clamped_and_counted_never_raised() -> None:
    node, bus, brain, clock = lockstep_node(wrench=Wrench(1e7, math.nan, -1e7))
    run_node(node, clock, {}, until=1.0)
    assert bus.commands
    assert all((c.tau_u, c.tau_q, c.tau_r) == (1e6, 0.0, -1e6) for c in bus.commands)
    assert node.clamped_commands == len({c.counter for c in bus.commands})
    assert node.stats.steps > 0


def test_a_brain_that_raises_is_an_emergency_with_zero_forces_and_the_loop_goes_on() -> None:
    node, bus, brain, clock = lockstep_node()

    def break_it() -> None:
        brain.fail = RuntimeError("bug")

    def fix_it() -> None:
        brain.fail = None

    run_node(node, clock, {1.0: break_it, 2.0: fix_it}, until=4.0)
    assert brain.changes("control") == [EMERGENCY, None]
    assert any((c.tau_u, c.tau_q, c.tau_r) == (0.0, 0.0, 0.0) for c in bus.commands)
    assert bus.commands[-1].tau_u == 100.0


# --------------------------------------------------------------------------- over the wire

def test_mission_brain_tells_a_ground_station_a_lost_plant_by_heartbeat_and_statustext(
        tmp_path: Path, fake_clock: FakeClock) -> None:
    from autopilot.brain import MissionBrain
    from autopilot.control import Controller

    if not hasattr(MissionBrain, "condition"):
        pytest.skip("MissionBrain.condition is not there yet (the lead's slice)")
    clock = fake_clock
    vehicle = MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=tmp_path, home=HOME, clock=clock)
    controller = Controller(None, vehicle.params.gains(), PERIOD)
    brain = MissionBrain(vehicle, controller)
    bus = PlantBus(clock, lockstep=True)
    node = AutopilotNode(bus, brain, PERIOD, lockstep=True, lockstep_timeout=1.0, clock=clock)
    station = RawStation(vehicle.local_addresses[0][1])
    try:
        station.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
        station.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1.0, 21196.0, 0, 0, 0, 0, 0))  # force arm
        time.sleep(0.05)

        run_node(node, clock, silent_between(bus, 1.0, 3.0), until=4.5)  # before FS_GCS_TIMEOUT (5 s)
        got = station.received()
        told = texts(got)
        lost, back = (CRITICAL, "navigation state lost: zero forces"), (NOTICE, "navigation state back")
        assert lost in told and back in told
        assert told.index(lost) < told.index(back)
        states = [m.system_status for m in got if m.get_type() == "HEARTBEAT"]
        assert mavlink.MAV_STATE_CRITICAL in states
        assert states[-1] == mavlink.MAV_STATE_ACTIVE  # armed and healthy again
        assert last(got, "HEARTBEAT").custom_mode == custom_mode(Identity.ARDUSUB, Mode.MANUAL)
    finally:
        station.close()
        vehicle.close()


def test_actuator_commands_from_another_sender_raise_the_bus_condition_until_they_stop() -> None:
    """Issue 12: valid frames from a second "autopilot" were obeyed and nobody said so. A node
    never receives its own frames, so any ActuatorCommand the autopilot sees is someone else's."""
    node, bus, brain, clock = lockstep_node()

    def intrude() -> None:
        bus.queue.extend(encode_actuator("fd", 99, 1.98, 1e6, 0.0, 0.0))

    run_node(node, clock, {1.0: intrude, 1.5: intrude}, until=9.0)
    assert brain.changes("bus") == [CRITICAL, None]  # cleared FOREIGN_HOLD s after the last one
    assert node.foreign_commands == 2
    assert node.conditions == {}


def test_the_plant_reports_conflicting_commands_for_one_step_as_a_second_sender(fake_clock: FakeClock) -> None:
    from plant.node import SECOND_SENDER_CONFLICTS, PlantNode
    from plant.plant import Plant
    from tools.cases import helix_case

    clock = fake_clock
    plant = PlantNode(PlantBus(clock, lockstep=True), Plant(helix_case().initial), PERIOD, clock=clock)
    ours = ActuatorFrame(5, 0.1, 10.0, 0.0, 0.0, 0)
    plant._note_command(ours)
    plant._note_command(ours)  # the autopilot repeating itself is fine
    assert plant.conflicting_commands == 0
    for n in range(SECOND_SENDER_CONFLICTS):
        assert not plant.faults & Fault.SECOND_SENDER
        plant._note_command(ActuatorFrame(5, 0.1, 1e6 + n, 0.0, 0.0, 0))
    assert plant.faults & Fault.SECOND_SENDER and plant.conflicting_commands == SECOND_SENDER_CONFLICTS
    clock.t += 10.0
    plant._status(clock.t, NodeMode.RUNNING)
    assert not plant.faults & Fault.SECOND_SENDER


def test_the_autopilots_own_failsafe_zeroing_is_not_a_second_sender(fake_clock: FakeClock) -> None:
    from link.can.contract import ActuatorFlags
    from plant.node import PlantNode
    from plant.plant import Plant
    from tools.cases import helix_case

    clock = fake_clock
    plant = PlantNode(PlantBus(clock, lockstep=False), Plant(helix_case().initial), PERIOD, lockstep=False,
                      clock=clock)
    plant._note_command(ActuatorFrame(7, 0.14, 500.0, 10.0, -3.0, int(ActuatorFlags.ARMED)))
    for _ in range(10):  # navigation lost: zero forces on the last counter, flagged FAILSAFE
        plant._note_command(ActuatorFrame(7, 0.14, 0.0, 0.0, 0.0, int(ActuatorFlags.ARMED | ActuatorFlags.FAILSAFE)))
    assert plant.conflicting_commands == 0 and not plant.faults & Fault.SECOND_SENDER
