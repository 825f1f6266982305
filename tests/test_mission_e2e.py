"""The vehicle flown end to end by real ground stations: MAVLink over UDP, CAN between processes.

pymavlink (through tools.gcs) and MAVProxy itself upload the example helix mission, arm, start
it and follow it to its end; the helix geometry is checked from telemetry alone.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.record import COLUMNS
from tools.demo import DEFAULT_MISSION, MissionRun
from tools.flow_clients import MAVPROXY, MavproxyConsole
from tools.gcs import fly
from tools.ground_station import GroundStation
from tools.metrics import steady_figures
from tools.mission_files import read_mission, same_item
from tools.simulate import Run

HELIX_SEQ = 3  # examples/helix.waypoints: home, speed, entry waypoint, LOITER_TURNS


def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares circle (Kasa): centre and radius."""
    a = np.column_stack([x, y, np.ones_like(x)])
    b = x * x + y * y
    cx2, cy2, c = np.linalg.lstsq(a, b, rcond=None)[0]
    cx, cy = cx2 / 2, cy2 / 2
    return cx, cy, math.sqrt(c + cx * cx + cy * cy)


def flown(run_dir: Path) -> Run:
    data = np.genfromtxt(run_dir / "autopilot.csv", delimiter=",", names=True)
    return Run("mission", {name: np.asarray(data[name]) for name in COLUMNS})


def test_example_helix_mission_over_mavlink_and_can_converges_and_telemetry_shows_the_helix(tmp_path):
    with MissionRun(tmp_path) as mission:
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: None)
        try:
            gcs.wait_heartbeat(30.0)
            gcs.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0)
            items = read_mission(DEFAULT_MISSION)
            result = fly(gcs, items, timeout=300.0)
        finally:
            gcs.close()
    assert result["reached"] == [2, HELIX_SEQ]
    # converges like the in-process case once on the helix
    run = flown(tmp_path)
    on_helix = run["item"] == HELIX_SEQ
    helix = Run("helix", {k: v[on_helix] for k, v in run.data.items()})
    assert steady_figures(helix, helix["t"][0] + 60.0).off_track_max < 0.1
    # geometry from telemetry alone (LOCAL_POSITION_NED while MISSION_CURRENT was the helix)
    track = np.array([p for p in gcs.track if p[4] == HELIX_SEQ])
    assert len(track) > 200
    x, y, z = track[:, 1], track[:, 2], track[:, 3]
    cx, cy, radius = fit_circle(x, y)
    assert radius == pytest.approx(80.0, abs=1.0)
    assert math.hypot(cx, cy) < 1.0  # centred on home, as the mission item says
    angle = np.unwrap(np.arctan2(y - cy, x - cx))
    assert np.all(np.diff(angle) > -0.01)  # clockwise seen from above: north towards east
    assert (angle[-1] - angle[0]) / (2 * math.pi) == pytest.approx(3.0, abs=0.1)
    assert z[-1] == pytest.approx(14.0, abs=0.5)  # final depth of the LOITER_TURNS item
    settled = angle - angle[0] > math.pi  # after half a turn the vehicle is on the helix
    climb_per_turn = -np.polyfit(angle[settled], z[settled], 1)[0] * 2 * math.pi
    assert climb_per_turn == pytest.approx(12.0, abs=0.2)  # constant pitch: 12 m per turn


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is installed by dev.py set-up")
def test_mavproxy_loads_lists_saves_arms_flies_the_helix_and_disarms(tmp_path):
    saved = tmp_path / "saved.waypoints"
    with MissionRun(tmp_path / "run") as mission:
        console = MavproxyConsole(mission.gcs_connection, tmp_path)
        try:
            console.expect(r"Detected vehicle|online system 1", 30)
            console.send(f"wp load {DEFAULT_MISSION}")
            console.expect(r"Loaded 4 (waypoints|mission items)", 30)
            console.expect(r"Sent all 4 (waypoints|mission items)|Flight plan received", 30)
            console.send("wp list")
            console.expect(r"Saved 4 (waypoints|mission items)|Requesting 4 (waypoints|mission items)", 30)
            time.sleep(1.0)
            console.send(f"wp save {saved}")
            console.expect(r"Saved 4 (waypoints|mission items)", 30)
            # lockstep runs the simulation as soon as the vehicle is armed: go to AUTO at once,
            # before the disturbance can tumble an uncontrolled vehicle in MANUAL
            console.send("arm throttle")
            console.send("mode auto")
            console.expect(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 30)
            console.expect(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED", 30)
            console.expect(r"waypoint 3", 120)
            console.expect(r"mission complete", 300)
            console.send("disarm")
            console.expect(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 30)
        finally:
            console.close()
    assert any("waypoint 2" in line for line in console.log)  # MAVProxy's report of each current item
    original, back = read_mission(DEFAULT_MISSION), read_mission(saved)
    assert len(back) == len(original)
    # MAVProxy's wp save writes %f: 1e-6 deg, so compare x/y within 2e-6 deg (docs/mavlink-clients.md R5.4)
    assert all(same_item(a, b, xy_tolerance=2e-6) for a, b in zip(original, back))
    run = flown(tmp_path / "run")
    assert HELIX_SEQ in set(run["item"].astype(int))


ARM_ACK = r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED"


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is installed by dev.py set-up")
def test_mavproxy_signing_key_disable_and_remove_against_a_signing_vehicle(tmp_path):
    with MissionRun(tmp_path / "run", extra=["--signing-key", "sesame"]) as mission:
        console = MavproxyConsole(mission.gcs_connection, tmp_path)
        try:
            console.expect(r"Detected vehicle|online system 1", 30)  # its heartbeats are signed
            console.send("arm throttle")
            console.absent(ARM_ACK, 3.0)  # unsigned: ignored
            console.send("signing key sesame")
            console.expect(r"Setup signing key", 10)
            console.send("arm throttle")
            console.expect(ARM_ACK, 15)
            console.send("disarm")
            console.expect(ARM_ACK, 15)
            console.send("signing disable")
            console.expect(r"Disabled signing", 10)
            console.send("arm throttle")
            console.absent(ARM_ACK, 3.0)  # unsigned again: ignored again
            console.send("signing key sesame")
            console.send("signing remove")  # SETUP_SIGNING with a zero key, signed with the key
            console.expect(r"Removed signing", 10)
            console.expect(r"signing disabled", 15)  # the vehicle's STATUSTEXT
            console.send("arm throttle")
            console.expect(ARM_ACK, 15)  # the vehicle no longer requires signing
            console.send("disarm")
            console.expect(ARM_ACK, 15)
        finally:
            console.close()
    log = (tmp_path / "run" / "autopilot.log").read_text()
    assert "signing disabled" in log
