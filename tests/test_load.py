"""The control loop under a MAVLink flood, in real time at speedup 1 (issue 6, R1.2, R11.1).

`tools.flood_bench.fly_realtime` flies the example helix through hub, plant and autopilot processes for
24 s of wall time while a `python -m tools.flood` child sends 2,000 hostile datagrams per second
(every category, 20,000 in all) to the vehicle's udpin port from 6 s to 16 s after MISSION_START.
`tools.flood_bench.bench_flood_jitter()` compares the same flight with and without the flood (loop
period p50/p99, overruns); this test asserts only what holds on a loaded 2-core machine: control
steps kept coming at about the nominal 50 Hz, heartbeats kept coming, the mission progressed.
"""

from __future__ import annotations

import pytest

from tools.flood_bench import fly_realtime

RATE, FLOOD_S, FLIGHT_S = 2000.0, 10.0, 24.0
SPEED = 4.5  # m/s, NAV_SPEED of the example mission
HELIX_SEQ = 3


@pytest.fixture(scope="module")
def flooded(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return fly_realtime(tmp_path_factory.mktemp("load"), flight_seconds=FLIGHT_S, flood_rate=RATE,
                        flood_seconds=FLOOD_S, flood_start=6.0, seed=11)


def test_the_flood_was_sent_at_its_rate(flooded):
    assert flooded["flood"]["sent"] >= 0.95 * RATE * FLOOD_S
    assert flooded["flood"]["seconds"] == pytest.approx(FLOOD_S, abs=1.0)
    print(f"\nflooded flight: {flooded}")


def test_control_steps_kept_their_nominal_rate_while_flooded(flooded):
    assert flooded["period_p50_ms"] == pytest.approx(20.0, rel=0.1)
    # computed steps in the flood window: most of the nominal 50 Hz (the rest are overruns the
    # controller steps over by the periods that passed)
    assert flooded["window_steps_logged"] >= 0.6 * flooded["window_steps_nominal"]
    assert flooded["plant_diverged"] is None


def test_heartbeats_kept_coming_while_flooded(flooded):
    assert flooded["heartbeat_max_gap_s"] < 3.0
    assert flooded["heartbeats"] >= 0.8 * FLIGHT_S


def test_the_mission_progressed_on_the_helix_while_flooded(flooded):
    assert HELIX_SEQ in flooded["mission_current"]
    assert flooded["window_travelled_m"] >= 0.5 * SPEED * FLOOD_S
