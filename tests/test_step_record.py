"""One record per control step: the speed, path and item the step flew are what the CSV, Rerun
and MAVLink telemetry report (issue 14: after a DO_CHANGE_SPEED the CSV's U_d said NAV_SPEED)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller, ControlOutput
from autopilot.modes import Mode
from autopilot.node import AutopilotNode
from autopilot.path import Line, PathSequence
from autopilot.path_follower import PathFollower
from autopilot.record import COLUMNS, step_row
from link.can.contract import ActuatorFrame, encode_state
from link.can.decoder import Decoder
from link.wire import VehicleState, Wrench
from plant.disturbance import NoProfile
from plant.node import published_values
from plant.plant import Plant
from tests.vehicle_bench import PERIOD, Bench

SPEED = 2.0  # the mission's DO_CHANGE_SPEED [m/s], NAV_SPEED stays 4.5
GLOBAL_RELATIVE_ALT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
MISSION = [  # home; DO_CHANGE_SPEED; a waypoint 700 m north at 50 m depth
    (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), (43.0, 5.0, 0.0)),
    (GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_DO_CHANGE_SPEED, (1.0, SPEED, -1.0, 0.0), (0.0, 0.0, 0.0)),
    (GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 15.0, 0.0, math.nan), (43.0063, 5.0, -50.0)),
]


class PlantOnTheBus:
    """A python-can bus that is `plant`, for the node's lockstep loop in one thread: every receive
    announces state k, command k advances the plant one period and calls `stepped(k + 1)`."""

    def __init__(self, plant: Plant, stepped: Callable[[int], None] = lambda k: None) -> None:
        self.plant, self.stepped = plant, stepped
        self.decoder = Decoder("fd")
        self.k = 0

    def send(self, msg: Any, timeout: float | None = None) -> bool:
        frame = self.decoder.feed(msg)
        if isinstance(frame, ActuatorFrame) and frame.counter == self.k:
            self.plant.advance(Wrench(frame.tau_u, frame.tau_q, frame.tau_r), PERIOD)
            self.k += 1
            self.stepped(self.k)
        return True

    def recv(self, timeout: float | None = None) -> Any:
        return encode_state("fd", self.k, self.k * PERIOD, published_values(self.plant.state))[0]


def bench_clock(bench: Bench) -> Callable[[int], None]:
    """Step k: the bench's simulated clock at k periods, the ground station's heartbeat once a second."""
    def stepped(k: int) -> None:
        if int(bench.t) != int(k * PERIOD):
            bench.send(bench.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        bench.t = round(k * PERIOD, 9)
    return stepped


def test_after_a_do_change_speed_item_the_csv_and_the_telemetry_say_the_speed_flown(tmp_path: Path) -> None:
    bench = Bench(tmp_path / "state", profile=NoProfile())  # calm water: U is the speed flown
    csv = tmp_path / "autopilot.csv"
    try:
        assert bench.upload(MISSION) == mavlink.MAV_MISSION_ACCEPTED
        assert bench.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert bench.set_mode(Mode.AUTO) == mavlink.MAV_RESULT_ACCEPTED
        assert bench.start_mission() == mavlink.MAV_RESULT_ACCEPTED
        node = AutopilotNode(PlantOnTheBus(bench.plant, bench_clock(bench)), bench.brain, PERIOD, log_path=csv,
                             clock=lambda: bench.t)
        node.run(lambda: bench.t >= 30.0)
        bench.poll()
        nav = bench.take("NAV_CONTROLLER_OUTPUT")
        hud = bench.take("VFR_HUD")
    finally:
        bench.close()
    data = np.genfromtxt(csv, delimiter=",", names=True)
    flying = data["item"] == 2
    assert flying.sum() > 0.9 * len(data)
    np.testing.assert_array_equal(data["speed_d"][flying], SPEED)  # the leg's U_d, not NAV_SPEED
    assert abs(data["speed"][-1] - SPEED) < 0.05  # ... which is the speed the vehicle flies
    # and a ground station is told the same: speed error = U_d - U, U = VFR_HUD's airspeed
    assert abs(nav[-1].aspd_error + hud[-1].airspeed - SPEED) < 0.05


def test_the_row_of_a_step_reads_the_path_speed_and_item_the_step_used() -> None:
    first = PathSequence((Line((0.0, 0.0, 10.0), (100.0, 0.0, 10.0)),))
    controller = Controller(first)
    from tools.cases import helix_case

    state = helix_case().initial
    out = controller.step(state, 2.5, item=7)
    controller.set_path(PathSequence((Line((0.0, 0.0, 50.0), (0.0, 100.0, 50.0)),)))  # the next leg
    row = dict(zip(COLUMNS, step_row(1.0, state, out)))
    assert out.path is first and out.speed_d == 2.5
    assert (row["speed_d"], row["item"], row["z_p"]) == (2.5, 7, 10.0)  # on the path it flew
    assert Controller(first).step(state).speed_d == controller.gains.speed  # NAV_SPEED by default


def test_a_controller_without_a_path_waits_for_one() -> None:
    controller = Controller()
    assert not controller.finished
    from tools.cases import helix_case

    state = helix_case().initial
    try:
        controller.step(state)
    except RuntimeError as exc:
        assert "set_path" in str(exc)
    else:
        raise AssertionError("a step without a path must be refused")
    controller.set_path(PathSequence((Line((0.0, 0.0, 10.0), (100.0, 0.0, 10.0)),)))
    assert math.isfinite(controller.step(state).wrench.tau_u)


class NoPathYet(PathFollower):
    """A brain whose law has no path yet: each step is another law's (recovery) held output."""

    def step(self, t: float, state: VehicleState, periods: int = 1) -> tuple[Wrench, ControlOutput]:
        out = self.controller.held_output(Wrench(10.0, 0.0, 0.0), 4.5)
        return out.wrench, out


def test_a_step_on_no_path_goes_to_the_csv_and_not_to_rerun(tmp_path: Path) -> None:
    from autopilot.telemetry import AutopilotTelemetry
    from link.rerun_sink import RerunSink
    from tools.cases import helix_case

    telemetry = AutopilotTelemetry(RerunSink("autopilot", rrd_path=tmp_path / "a.rrd", threaded=False))
    node = AutopilotNode(PlantOnTheBus(Plant(helix_case().initial)), NoPathYet(Controller(), 0.2), PERIOD,
                         log_path=tmp_path / "a.csv", telemetry=telemetry)
    node.run()
    telemetry.close()
    data = np.genfromtxt(tmp_path / "a.csv", delimiter=",", names=True)
    assert len(data) == 11 and np.all(data["tau_u"] == 10.0) and np.all(np.isnan(data["x_p"]))
