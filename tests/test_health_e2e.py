"""Honest health over the real wires: hub, plant and autopilot processes in real time (x1), a
pymavlink ground station on 127.0.0.1, and a kill -9 of the plant.

What was seen: after a kill -9 of the plant in real time there was one STATUSTEXT and HEARTBEAT
stayed MAV_STATE_ACTIVE. Now the loss is a condition: HEARTBEAT says CRITICAL while it lasts,
a CRITICAL STATUSTEXT says what, and the return of the plant is announced.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tools.demo import MissionRun
from tools.ground_station import GroundStation


def wait_heartbeat_status(gcs: GroundStation, wanted: set[int], timeout: float) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = gcs.recv(["HEARTBEAT"], 1.0)
        if msg is not None and msg.get_srcSystem() == 1:
            gcs.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            if msg.system_status in wanted:
                return msg.system_status
    raise AssertionError(f"no HEARTBEAT with system_status in {wanted} within {timeout} s")


def texts_until(gcs: GroundStation, needle: str, timeout: float) -> list[tuple[int, str]]:
    seen: list[tuple[int, str]] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = gcs.recv(["STATUSTEXT"], 0.5)
        if msg is not None:
            seen.append((msg.severity, msg.text))
            if needle in msg.text:
                return seen
    raise AssertionError(f"no STATUSTEXT with {needle!r} within {timeout} s: {seen}")


def test_a_killed_plant_shows_as_critical_until_it_is_back(tmp_path):
    with MissionRun(tmp_path, lockstep=False, speedup=1.0, rerun=False) as mission:
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: None)
        try:
            gcs.wait_heartbeat(30.0)
            wait_heartbeat_status(gcs, {mavlink.MAV_STATE_STANDBY}, 30.0)
            plant = next(c for c in mission.fleet.children if c.name == "plant")
            plant.proc.kill()  # kill -9
            plant.proc.wait(10.0)
            assert wait_heartbeat_status(gcs, {mavlink.MAV_STATE_CRITICAL}, 15.0) == mavlink.MAV_STATE_CRITICAL
            lost = texts_until(gcs, "lost", 15.0)
            assert any(sev <= mavlink.MAV_SEVERITY_CRITICAL and "lost" in text for sev, text in lost), lost
            mission.fleet.start("plant", ["-m", "plant.process", *mission.common, *mission.plant_extra])
            texts_until(gcs, "back", 30.0)
            assert wait_heartbeat_status(gcs, {mavlink.MAV_STATE_STANDBY}, 15.0) == mavlink.MAV_STATE_STANDBY
        finally:
            gcs.close()
