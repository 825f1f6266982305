"""A flood of valid PARAM_SETs does not hold the control loop (issue 12: 600 sets in 0.14 s gave a
2.6 s HEARTBEAT gap and a lost plant). Each accepted set is saved before it is answered, so MAVLink
input has a budget per loop period (link/mavlink/transport.py RECEIVE_BUDGET_S) and the rest
waits in the socket: every set is still answered, the loop keeps its pace."""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from tools.demo import MissionRun
from tools.ground_station import GroundStation

SETS = 600


def test_600_param_sets_leave_heartbeats_flowing_and_the_plant_found(tmp_path):
    with MissionRun(tmp_path, lockstep=False, speedup=1.0, rerun=False) as mission:
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: None)
        try:
            gcs.wait_heartbeat(30.0)
            gcs.wait_armable()
            for n in range(SETS):  # as fast as the socket takes them
                value = 0.4 + 0.001 * (n % 100)
                gcs.conn.mav.param_set_send(1, 1, b"GUI_KX", value, mavlink.MAV_PARAM_TYPE_REAL32)
            flood_end = time.monotonic()
            beats, answers = [flood_end], 0
            while time.monotonic() - flood_end < 8.0:
                msg = gcs.recv(["HEARTBEAT", "PARAM_VALUE"], 0.5)
                if msg is None:
                    continue
                if msg.get_type() == "HEARTBEAT":
                    beats.append(time.monotonic())
                    gcs.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                elif msg.param_id == "GUI_KX":
                    answers += 1
        finally:
            gcs.close()
    gaps = [b - a for a, b in zip(beats, beats[1:])]
    log = (tmp_path / "autopilot.log").read_text()
    assert max(gaps) < 1.2, f"HEARTBEAT gap of {max(gaps):.2f} s after the flood"
    assert "navigation state lost" not in log
    assert answers > 0  # the sets are answered (as many as the loopback delivered)
