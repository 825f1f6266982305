"""Failsafes and signing of the MAVLink vehicle, with real processes and a pymavlink client."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.modes import Identity, Mode, custom_mode
from tools.demo import DEFAULT_MISSION, MissionRun
from tools.ground_station import GroundStation
from tools.mission_files import GcsError, Item, read_mission

ALT_HOLD = custom_mode(Identity.ARDUSUB, Mode.ALT_HOLD)
SURFACE = custom_mode(Identity.ARDUSUB, Mode.SURFACE)
POSHOLD = custom_mode(Identity.ARDUSUB, Mode.POSHOLD)


def station(mission: MissionRun) -> GroundStation:
    gcs = GroundStation(mission.gcs_connection, printer=lambda text: None)
    gcs.wait_heartbeat(30.0)
    return gcs


def wait_mode(gcs: GroundStation, mode: int, timeout: float, heartbeat: bool = True) -> float:
    """Seconds until a HEARTBEAT shows `mode` (the GCS answers heartbeats only if `heartbeat`)."""
    started = time.monotonic()
    while time.monotonic() - started < timeout:
        msg = gcs.recv(["HEARTBEAT"], 1.0)
        if msg is None:
            continue
        if heartbeat:
            gcs.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if msg.custom_mode == mode:
            return time.monotonic() - started
    raise AssertionError(f"mode {mode} not reached within {timeout} s")


def depth_now(gcs: GroundStation, window: float = 0.5) -> float:
    """Depth of the newest LOCAL_POSITION_NED (older ones queued in the socket are skipped)."""
    last = None
    deadline = time.monotonic() + window
    while time.monotonic() < deadline or last is None:
        msg = gcs.recv(["LOCAL_POSITION_NED"], 5.0)
        assert msg is not None
        last = msg.z
    return last


def test_ground_station_lost_makes_the_vehicle_hold_depth_after_the_timeout(tmp_path):
    with MissionRun(tmp_path, extra=["--param", "FS_GCS_TIMEOUT=2", "--param", "FS_GCS_ACTION=1"]) as mission:
        gcs = station(mission)
        try:
            gcs.upload(read_mission(DEFAULT_MISSION))
            gcs.arm(True)
            gcs.start_mission()
            gcs.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            silent_from = time.monotonic()
            elapsed = wait_mode(gcs, ALT_HOLD, 15.0, heartbeat=False)
            took = time.monotonic() - silent_from
            texts = []
            while (msg := gcs.recv(["STATUSTEXT"], 0.5)) is not None:
                texts.append(msg.text)
        finally:
            gcs.close()
    assert 2.0 <= took <= 4.0, took  # FS_GCS_TIMEOUT = 2 s, then the next loop poll
    assert elapsed <= took


def test_depth_beyond_the_failsafe_limit_makes_the_vehicle_surface(tmp_path):
    # the paper's start is at 55 m: a 52 m limit trips on the first armed control step
    with MissionRun(tmp_path, extra=["--param", "FS_MAX_DEPTH=52"]) as mission:
        gcs = station(mission)
        try:
            gcs.upload(read_mission(DEFAULT_MISSION))
            gcs.arm(True)
            gcs.start_mission()
            wait_mode(gcs, SURFACE, 15.0)
            first = depth_now(gcs)
            time.sleep(3.0)  # lockstep: tens of simulated seconds
            later = depth_now(gcs)
        finally:
            gcs.close()
    assert later < first - 5.0  # climbing towards the surface


def short_mission() -> list[Item]:
    """Home, 4.5 m/s, then a quarter turn of helix climbing 3 m (centre 80 m south of the start)."""
    home = Item(0, 1, 0, 16, 0, 0, 0, 0, 43.0, 5.0, 0.0)
    speed = Item(1, 0, 2, 178, 1, 4.5, -1, 0, 0, 0, 0)
    helix = Item(2, 0, 3, 18, 0.25, 0, 80.0, float("nan"), 43.0, 5.0, -52.0)
    return [home, speed, helix]


@pytest.mark.parametrize(("action", "mode"), [(0, POSHOLD), (2, SURFACE)], ids=["loiter", "surface"])
def test_mission_end_does_what_mis_end_action_says(tmp_path, action, mode):
    with MissionRun(tmp_path, extra=["--param", f"MIS_END_ACTION={action}"]) as mission:
        gcs = station(mission)
        try:
            items = short_mission()
            gcs.upload(items)
            gcs.arm(True)
            gcs.start_mission()
            gcs.follow(len(items), 120.0)
            wait_mode(gcs, mode, 15.0)
            first = depth_now(gcs)
            time.sleep(2.0)
            later = depth_now(gcs)
        finally:
            gcs.close()
    if action == 0:
        assert abs(later - first) < 1.0  # loitering level on the last helix's final depth
    else:
        assert later < first - 2.0


KEY = hashlib.sha256(b"sesame").digest()


def test_signed_vehicle_obeys_only_signed_commands_and_uploads(tmp_path):
    with MissionRun(tmp_path, extra=["--signing-key", "sesame"]) as mission:
        unsigned = station(mission)
        try:
            with pytest.raises(GcsError, match="no COMMAND_ACK"):
                unsigned.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, timeout=1.5)
            with pytest.raises(GcsError, match="stopped requesting"):
                unsigned.upload(read_mission(DEFAULT_MISSION), timeout=2.0)
            hb = unsigned.recv(["HEARTBEAT"], 3.0)
            assert hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.get_msgbuf()[2] & 0x01  # the vehicle signs what it sends (signed flag)
        finally:
            unsigned.close()
        signed = GroundStation(mission.gcs_connection, printer=lambda text: None)
        signed.conn.setup_signing(KEY, sign_outgoing=True)
        try:
            signed.wait_heartbeat(30.0)
            assert signed.upload(read_mission(DEFAULT_MISSION)) < 5.0
            signed.arm(True)
            hb = signed.recv(["HEARTBEAT"], 3.0)
            assert hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            signed.arm(False)
        finally:
            signed.close()
    log = Path(tmp_path / "autopilot.log").read_text()
    assert "armed" in log
