"""NAV_CONTROLLER_OUTPUT.wp_dist is the distance left along the path, as a ground station reads
it (issue 13: on a helix it was the straight line to the exit point, swinging 2-120 m per turn)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Mode
from autopilot.path import Helix, Line
from tests.test_recovery import helix_items
from tests.vehicle_bench import Bench

HELIX_SEQ = 3  # examples/helix.waypoints: 3 turns of 80 m radius, 36 m up


def test_distance_left_is_measured_along_lines_and_helices():
    line = Line((0.0, 0.0, 0.0), (30.0, 40.0, 0.0))
    assert line.distance_left(10.0) == 40.0 and line.distance_left(60.0) == 0.0
    helix = Helix(0.0, 0.0, 80.0, True, 0.0, 50.0, -2.0, turns=3.0)
    one_turn = 2.0 * math.pi * math.hypot(80.0, 2.0)
    assert math.isclose(helix.distance_left(2.0 * math.pi), 2.0 * one_turn)
    assert math.isinf(Line((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), extend=True).distance_left(5.0))


def test_wp_dist_on_a_helix_falls_steadily_to_the_end_of_its_turns(tmp_path):
    bench = Bench(tmp_path / "state")
    try:
        assert bench.upload(helix_items()) == mavlink.MAV_MISSION_ACCEPTED
        assert bench.arm() == mavlink.MAV_RESULT_ACCEPTED
        assert bench.set_mode(Mode.AUTO) == mavlink.MAV_RESULT_ACCEPTED
        assert bench.start_mission() == mavlink.MAV_RESULT_ACCEPTED
        on_helix: list[float] = []
        seq = None
        while bench.t < 120.0 and len(on_helix) < 150:
            bench.run(0.5)
            for current in bench.take("MISSION_CURRENT"):
                seq = current.seq
            if seq == HELIX_SEQ:
                on_helix += [nav.wp_dist for nav in bench.take("NAV_CONTROLLER_OUTPUT")]
            else:
                bench.take("NAV_CONTROLLER_OUTPUT")
    finally:
        bench.close()
    while on_helix and on_helix[0] == 0:  # sent before the first control step: nothing to tell yet
        on_helix.pop(0)
    assert len(on_helix) > 100, "never reached the helix"
    three_turns = 3 * 2 * math.pi * math.hypot(80.0, 36.0 / (3 * 2 * math.pi))
    assert abs(on_helix[0] - three_turns) < 30.0  # the whole helix is left when it starts
    assert all(b <= a + 1 for a, b in zip(on_helix, on_helix[1:]))  # never swings back up
    assert on_helix[0] - on_helix[-1] > 100.0  # it counts down as the vehicle flies
