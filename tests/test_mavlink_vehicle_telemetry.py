"""The MAVLink vehicle's telemetry over real UDP sockets: HEARTBEAT, stream rates and intervals,
what the snapshot becomes on the wire, STATUSTEXT (docs/mavlink-clients.md R1, R7, R12)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.statustext import TEXT_BURST, TEXT_RATE
from autopilot.mavlink.telemetry import TelemetrySnapshot
from autopilot.mission import ned_to_geodetic
from autopilot.params import Gains
from link.wire import VehicleState
from tests import vehicle_session as vs
from tests.stations import RawStation

ardusub = vs.ardusub  # the fixture


def test_stream_rates_follow_the_injected_clock(tmp_path: Path) -> None:
    vehicle, station, clock = vs.clocked_vehicle(tmp_path)
    try:
        station.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        time.sleep(0.05)  # let the datagram land; no other waiting: time is the fake clock's
        for step in range(101):  # 5 s of 20 Hz polls
            clock.t = 1000.0 + 0.05 * step
            vehicle.update_telemetry(vs.SNAPSHOT)
            vehicle.poll()
        kinds = [m.get_type() for m in station.received()]
        assert kinds.count("HEARTBEAT") == 6  # t = 0, 1, ..., 5 s
        assert kinds.count("SYS_STATUS") == 6
        assert kinds.count("ATTITUDE") == 51  # 10 Hz
        assert kinds.count("GLOBAL_POSITION_INT") == 26  # 5 Hz
        assert "HOME_POSITION" not in kinds  # on request only
    finally:
        station.close()
        vehicle.close()


def test_statustext_below_critical_is_rate_limited_and_the_suppressed_count_announced(tmp_path: Path) -> None:
    vehicle, station, clock = vs.clocked_vehicle(tmp_path)
    try:
        vs.deliver(vehicle, station, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # and its first heartbeat
        for n in range(100):  # a burst of refusals, all at one instant
            vehicle.statustext(mavlink.MAV_SEVERITY_WARNING, f"refused {n}")
        texts = vs.statustexts(station.received())
        assert texts == [f"refused {n}" for n in range(TEXT_BURST)]
        assert vehicle.stats["statustext_suppressed"] == 100 - TEXT_BURST
        vehicle.statustext(mavlink.MAV_SEVERITY_CRITICAL, "depth limit")  # never held back
        texts = vs.statustexts(station.received())
        assert texts == [f"{100 - TEXT_BURST} messages suppressed (rate limit)", "depth limit"]
        clock.t += 1.0  # one second (seen by the next poll) refills TEXT_RATE tokens
        vehicle.poll()
        for n in range(int(TEXT_RATE) + 5):
            vehicle.statustext(mavlink.MAV_SEVERITY_INFO, f"later {n}")
        clock.t += 1.0
        vehicle.poll()
        vehicle.statustext(mavlink.MAV_SEVERITY_INFO, "after")
        texts = vs.statustexts(station.received())
        assert texts == [f"later {n}" for n in range(int(TEXT_RATE))] + ["5 messages suppressed (rate limit)", "after"]
        assert vehicle.stats["statustext_suppressed"] == 100 - TEXT_BURST + 5
    finally:
        station.close()
        vehicle.close()


def test_a_snapshot_of_nans_never_breaks_poll(tmp_path: Path) -> None:
    vehicle, station, clock = vs.clocked_vehicle(tmp_path)
    nan = math.nan
    try:
        station.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        time.sleep(0.05)
        for step in range(30):
            clock.t = 1000.0 + 0.1 * step
            vehicle.update_telemetry(TelemetrySnapshot(clock.t, VehicleState(*[nan] * 10), tau_u=nan,
                                                       tau_q=math.inf, tau_r=-math.inf))
            vehicle.poll()
        kinds = [m.get_type() for m in station.received()]
        assert kinds.count("HEARTBEAT") == 3 and "ATTITUDE" in kinds
        assert "GLOBAL_POSITION_INT" not in kinds  # no position, no message
        assert vehicle.stats["handler_errors"] == 0
    finally:
        station.close()
        vehicle.close()


def test_a_corrupt_state_file_is_announced(tmp_path: Path) -> None:
    (tmp_path / "mission.json").write_text('{"schema": "auv-autopilot/mission", "payl')
    vehicle, station, _ = vs.clocked_vehicle(tmp_path)
    try:
        texts = vs.statustexts(vs.deliver(vehicle, station, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        assert any("mission.json" in t for t in texts), texts
        assert len(vehicle.mission) == 0 and list(tmp_path.glob("mission.json.corrupt-*"))
    finally:
        station.close()
        vehicle.close()


# --------------------------------------------------------------------------- identity (R1)



@pytest.mark.parametrize(("identity", "autopilot", "manual"),
                         [("ardusub", 3, 19), ("generic", 0, 1 << 16)])
def test_heartbeat_announces_a_submarine_autopilot_on_mavlink2(tmp_path: Path, identity: str,
                                                               autopilot: int,
                                                               manual: int) -> None:
    running = vs.Running(tmp_path, identity)
    try:
        conn = running.client()
        hb = vs.wait_for(conn, "HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert (hb.type, hb.autopilot, hb.mavlink_version) == (12, autopilot, 3)
        assert hb.base_mode == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb.custom_mode == manual
        assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame
        # (the 1 Hz rate is checked against the injected clock above)
    finally:
        running.close()


def test_home_position_is_sent_on_both_kinds_of_request(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    assert vs.command(conn, 410, target=(1, 0)).result == vs.ACCEPTED  # MAVProxy: compid 0 (R1.6)
    home = vs.wait_for(conn, "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (430000000, 50000000, 0)
    assert vs.command(conn, 512, 242.0).result == vs.ACCEPTED  # MAVSDK
    assert vs.wait_for(conn, "HOME_POSITION") is not None


def test_message_intervals_follow_set_message_interval(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    assert vs.command(conn, 511, 30.0, 20000.0).result == vs.ACCEPTED  # ATTITUDE at 50 Hz
    assert vs.command(conn, 511, 33.0, -1.0).result == vs.ACCEPTED  # GLOBAL_POSITION_INT off
    assert vs.command(conn, 511, 0.0, -1.0).result == vs.DENIED  # heartbeat stays
    assert vs.command(conn, 511, 0.0, 2e6).result == vs.DENIED  # and stays at 1 Hz or faster
    assert vs.command(conn, 511, 9999.0, 1e6).result == vs.UNSUPPORTED
    conn.mav.command_long_send(1, 1, 510, 0, 30.0, 0, 0, 0, 0, 0, 0)
    assert vs.wait_for(conn, "MESSAGE_INTERVAL", lambda m: m.message_id == 30).interval_us == 20000
    time.sleep(0.2)
    counts = {"ATTITUDE": 0, "GLOBAL_POSITION_INT": 0}
    end = time.monotonic() + 1.0
    while (remaining := end - time.monotonic()) > 0:
        msg = conn.recv_match(type=list(counts), blocking=True, timeout=remaining)
        if msg is not None:
            counts[msg.get_type()] += 1
    assert counts["ATTITUDE"] >= 30 and counts["GLOBAL_POSITION_INT"] == 0
    assert vs.command(conn, 511, 33.0, 0.0).result == vs.ACCEPTED  # back to the default
    assert vs.wait_for(conn, "GLOBAL_POSITION_INT") is not None


def test_telemetry_carries_the_snapshot(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    s = vs.SNAPSHOT.state
    pos = vs.wait_for(conn, "GLOBAL_POSITION_INT")
    lat, lon = ned_to_geodetic(s.x, s.y, vs.HOME)
    assert (pos.lat, pos.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert pos.relative_alt == -55000 and pos.alt == -55000 and pos.hdg == 13500
    local = vs.wait_for(conn, "LOCAL_POSITION_NED")
    assert (local.x, local.y, local.z) == (90.0, -5.0, 55.0)
    att = vs.wait_for(conn, "ATTITUDE")
    assert abs(att.pitch - 0.02) < 1e-6 and abs(att.yaw - 3 * math.pi / 4) < 1e-6
    nav = vs.wait_for(conn, "NAV_CONTROLLER_OUTPUT")
    assert abs(nav.xtrack_error - 1.25) < 1e-6 and nav.wp_dist == 42
    g = Gains()  # servo and throttle are scaled by the LIM_TAU_* defaults
    servo = vs.wait_for(conn, "SERVO_OUTPUT_RAW")
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw) == tuple(
        round(1500 + 500 * tau / limit) for tau, limit in ((1000.0, g.tau_u_max), (-2500.0, g.tau_q_max),
                                                           (5000.0, g.tau_r_max)))
    act = vs.wait_for(conn, "ACTUATOR_OUTPUT_STATUS")
    assert act.actuator[:3] == [1000.0, -2500.0, 5000.0] and act.active == 0b111
    hud = vs.wait_for(conn, "VFR_HUD")
    assert hud.alt == -55.0 and hud.heading == 135 and hud.throttle == round(100 * 1000.0 / g.tau_u_max)
    status = vs.wait_for(conn, "SYS_STATUS")
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE
    assert vs.wait_for(conn, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert vs.wait_for(conn, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_NO_MISSION


def test_every_new_station_is_told_of_a_corrupt_state_file_and_the_active_conditions(tmp_path: Path) -> None:
    """Issue 12: a corrupt state file was announced once; a station that connected later never
    knew the vehicle had started from defaults."""
    (tmp_path / "mission.json").write_text("{corrupt")
    vehicle, first, clock = vs.clocked_vehicle(tmp_path)
    gcs = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    try:
        clock.t += 10.0
        assert any("mission.json is corrupt" in t for t in vs.statustexts(vs.deliver(vehicle, first, gcs)))
        vehicle.set_condition("navigation", mavlink.MAV_SEVERITY_CRITICAL, "navigation state lost")
        clock.t += 60.0  # long after: the rate limit has refilled
        later = RawStation(first.port)
        try:
            texts = vs.statustexts(vs.deliver(vehicle, later, gcs))
        finally:
            later.close()
        assert any("mission.json is corrupt" in t for t in texts), texts
        assert any("navigation state lost" in t for t in texts), texts
    finally:
        first.close()
        vehicle.close()
