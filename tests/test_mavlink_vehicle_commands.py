"""The MAVLink vehicle's commands over real UDP sockets: arming, modes under both identities,
MISSION_START, one COMMAND_ACK per command to its sender, parameters and the MAVFTP NAK
(docs/mavlink-clients.md R2, R3, R8, R9)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import ArmedChanged, MissionStart, ModeChanged, ParamChanged
from autopilot.mavlink.telemetry import TelemetrySnapshot
from autopilot.modes import Mode
from link.wire import VehicleState
from tests import vehicle_session as vs

ardusub, generic = vs.ardusub, vs.generic  # the fixtures


def test_arming_is_acked_to_the_sender_and_shown_in_an_extra_heartbeat(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    ack = vs.command(conn, 400, 1.0)
    sent = time.monotonic()
    assert (ack.result, ack.target_system, ack.target_component) == (vs.ACCEPTED, 255, 190)
    hb = vs.heartbeat_after(conn, lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and time.monotonic() - sent < 0.5  # not the 1 Hz one (R1.3)
    assert ardusub.call(lambda v: v.armed)
    ack = vs.command(conn, 400, 0.0, target=(1, 0))  # MAVProxy disarms with compid 0 (R1.7)
    assert ack.result == vs.ACCEPTED
    assert vs.heartbeat_after(conn, lambda m: not m.base_mode & 128) is not None
    assert [e for e in ardusub.recorded() if isinstance(e, ArmedChanged)] == [
        ArmedChanged(True), ArmedChanged(False)]


def test_arm_with_nan_is_denied_and_does_not_arm(generic: vs.Running) -> None:
    conn = generic.client(245, 190)  # MAVSDK sends NaN for unused params under GENERIC
    ack = vs.command(conn, 400, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                  math.nan)
    assert (ack.result, ack.target_system, ack.target_component) == (vs.DENIED, 245, 190)
    text = vs.wait_for(conn, "STATUSTEXT")
    assert "param1" in text.text
    assert not generic.call(lambda v: v.armed)
    ack = vs.command(conn, 400, 1.0, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == vs.ACCEPTED


def test_arming_is_refused_while_the_loop_reports_not_ready(tmp_path: Path) -> None:
    running = vs.Running(tmp_path, snapshot=TelemetrySnapshot(0.0, VehicleState(*[0.0] * 10),
                                                           prearm_ok=False,
                                                           prearm_reason="depth sensor"))
    try:
        conn = running.client()
        sys_status = vs.wait_for(conn, "SYS_STATUS")
        assert not sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert vs.command(conn, 400, 1.0).result == vs.DENIED
        assert "depth sensor" in vs.wait_for(conn, "STATUSTEXT").text
        assert vs.command(conn, 400, 1.0, 21196.0).result == vs.ACCEPTED  # forced
    finally:
        running.close()


# --------------------------------------------------------------------------- modes (R3)


def test_modes_under_ardusub_identity(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    assert vs.command(conn, 176, 1.0, 3.0).result == vs.DENIED  # no mission
    assert vs.upload(conn, vs.wpl_items("helix.waypoints")).type == mavlink.MAV_MISSION_ACCEPTED
    assert vs.command(conn, 176, 1.0, 3.0).result == vs.DENIED  # AUTO while disarmed (R3.4)
    assert "arm first" in vs.wait_for(conn, "STATUSTEXT", lambda m: "AUTO" in m.text).text
    assert vs.command(conn, 400, 1.0).result == vs.ACCEPTED
    assert vs.command(conn, 176, 1.0, 3.0).result == vs.ACCEPTED  # MAVProxy `mode auto`
    assert vs.heartbeat_after(conn, lambda m: m.custom_mode == 3) is not None
    assert MissionStart(2, 3) in ardusub.recorded()
    assert vs.command(conn, 176, 1.0, 1.0).result == vs.DENIED  # ACRO is not a mode of this vehicle
    conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 16)  # SET_MODE (R3.5)
    ack = vs.wait_for(conn, "COMMAND_ACK", lambda m: m.command == 11)
    assert (ack.result, ack.target_system) == (vs.ACCEPTED, 255)
    assert vs.heartbeat_after(conn, lambda m: m.custom_mode == 16) is not None
    conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_DECODE_POSITION_SAFETY, 1)  # safetyon
    assert vs.wait_for(conn, "COMMAND_ACK", lambda m: m.command == 11).result == vs.DENIED
    assert vs.command(conn, 176, 1.0, 3.0).result == vs.ACCEPTED  # back to AUTO
    assert vs.command(conn, 400, 0.0).result == vs.ACCEPTED  # disarm leaves AUTO (R3.4)
    hb = vs.heartbeat_after(conn, lambda m: not m.base_mode & 128)
    assert hb.custom_mode == 19
    assert ardusub.call(lambda v: v.mode) is Mode.MANUAL


def test_modes_under_generic_identity_use_the_px4_layout(generic: vs.Running) -> None:
    conn = generic.client(245, 190)
    assert vs.command(conn, 176, 1.0, 4.0, 4.0).result == vs.DENIED  # no mission yet
    assert vs.upload(conn, vs.wpl_items("helix.waypoints", home_item=False)).type == mavlink.MAV_MISSION_ACCEPTED
    # MAVSDK start_mission while disarmed: DO_SET_MODE(1, 4, 4)
    assert vs.command(conn, 176, 1.0, 4.0, 4.0).result == vs.ACCEPTED
    hb = vs.heartbeat_after(conn, lambda m: m.custom_mode == vs.PX4_AUTO_MISSION)
    assert not hb.base_mode & 128
    assert MissionStart(1, 2) in generic.recorded()  # generic: no home item; 0 is DO_CHANGE_SPEED
    # MAVSDK hold before arming: DO_SET_MODE(1, 4, 3) while disarmed (R2.4)
    assert vs.command(conn, 176, 1.0, 4.0, 3.0).result == vs.ACCEPTED
    assert vs.heartbeat_after(conn, lambda m: m.custom_mode == vs.PX4_AUTO_LOITER) is not None
    # MAVProxy `mode auto` sends the ArduSub number 3: PX4 POSCTL, a hold here (R3.2)
    assert vs.command(conn, 176, 1.0, 3.0, 0.0).result == vs.ACCEPTED
    assert generic.call(lambda v: v.mode) is Mode.POSHOLD
    assert vs.command(conn, 176, 1.0, 1.0, math.nan).result == vs.ACCEPTED  # MANUAL, p3 unset
    assert vs.heartbeat_after(conn, lambda m: m.custom_mode == 1 << 16) is not None
    assert vs.command(conn, 176, 1.0, 4.0, 5.0).result == vs.DENIED  # AUTO.RTL: not supported
    assert vs.command(conn, 176, 0.0, 4.0, 4.0).result == vs.DENIED  # no custom-mode flag
    modes = [e.mode for e in generic.recorded() if isinstance(e, ModeChanged)]
    assert modes == [Mode.AUTO, Mode.POSHOLD, Mode.MANUAL]



@pytest.mark.parametrize("identity", ["ardusub", "generic"])
def test_mission_start_works_under_both_identities(tmp_path: Path, identity: str) -> None:
    running = vs.Running(tmp_path, identity)
    try:
        conn = running.client()
        generic = identity == "generic"
        items = vs.wpl_items("line.waypoints", home_item=not generic)
        assert vs.upload(conn, items).type == mavlink.MAV_MISSION_ACCEPTED
        assert vs.command(conn, 400, 1.0).result == vs.ACCEPTED
        assert vs.command(conn, 300, 0.0, 0.0).result == vs.ACCEPTED  # pymavlink set_mode_auto()
        auto = 3 if identity == "ardusub" else vs.PX4_AUTO_MISSION
        assert vs.heartbeat_after(conn, lambda m: m.custom_mode == auto) is not None
        first, last = (1, 2) if generic else (2, 3)  # the first flown item (0 is DO_CHANGE_SPEED)
        assert MissionStart(first, last) in running.recorded()
        current = vs.wait_for(conn, "MISSION_CURRENT", lambda m: m.mission_state == 3)
        assert current.seq == first
        assert vs.command(conn, 300, 3.0, 2.0).result == vs.DENIED  # first > last
    finally:
        running.close()


# --------------------------------------------------------------------------- commands (R2)


def test_every_command_is_acked_to_its_own_sender(ardusub: vs.Running) -> None:
    mavproxy, mavsdk = ardusub.client(255, 230), ardusub.client(245, 190)
    for conn, ids in ((mavproxy, (255, 230)), (mavsdk, (245, 190))):
        for cmd, params, result in [
            (512, (148,), vs.ACCEPTED),                 # REQUEST_MESSAGE AUTOPILOT_VERSION
            (410, (), vs.ACCEPTED),                     # GET_HOME_POSITION
            (511, (245, 1e6), vs.ACCEPTED),             # SET_MESSAGE_INTERVAL EXTENDED_SYS_STATE
            (178, (1.0, 3.0, -1.0), vs.ACCEPTED),       # DO_CHANGE_SPEED
            (178, (1.0, 99.0, -1.0), vs.DENIED),
            (224, (40.0,), vs.DENIED),                  # DO_SET_MISSION_CURRENT: no such item
            (300, (), vs.DENIED),                       # MISSION_START: no mission
            (65000, (), vs.UNSUPPORTED),                # unknown command
        ]:
            ack = vs.command(conn, cmd, *params)
            assert ack is not None, cmd
            assert (ack.result, ack.target_system, ack.target_component) == (result, *ids), cmd
    # COMMAND_INT is served the same way
    mavsdk.mav.command_int_send(1, 1, 0, 512, 0, 0, 148.0, 0, 0, 0, 0, 0, 0)
    assert vs.wait_for(mavsdk, "COMMAND_ACK", lambda m: m.command == 512).result == vs.ACCEPTED
    version = vs.wait_for(mavsdk, "AUTOPILOT_VERSION")
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # R1.5
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_commands_for_another_system_or_component_are_ignored(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    assert vs.command(conn, 400, 1.0, target=(7, 1), timeout=0.5) is None
    assert vs.command(conn, 400, 1.0, target=(1, 2), timeout=0.5) is None
    assert not ardusub.call(lambda v: v.armed)
    assert vs.command(conn, 400, 1.0, target=(0, 0)).result == vs.ACCEPTED


def test_parameters_list_set_and_reject(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    conn.mav.param_request_list_send(1, 1)
    values = {}
    while (msg := vs.wait_for(conn, "PARAM_VALUE", timeout=0.5)) is not None:
        values[msg.param_index] = msg
    count = ardusub.call(lambda v: len(v.params))
    assert sorted(values) == list(range(count))
    assert all(m.param_count == count and m.param_type == 9 for m in values.values())
    conn.mav.param_set_send(1, 1, b"GUI_KX", 0.4, 9)
    msg = vs.wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "GUI_KX")
    assert abs(msg.param_value - 0.4) < 1e-7
    assert abs(ardusub.call(lambda v: v.params.gains().k_x) - 0.4) < 1e-7
    assert any(isinstance(e, ParamChanged) and e.name == "GUI_KX" for e in ardusub.recorded())
    for bad in (0.3, math.nan):  # FUZ_SIGMA 0.3 breaks Table 2 for FUZ_LAMBDA 0.5
        conn.mav.param_set_send(1, 1, b"FUZ_SIGMA", bad, 9)
        msg = vs.wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "FUZ_SIGMA")
        assert abs(msg.param_value - 0.15) < 1e-7  # unchanged
        assert "FUZ_SIGMA" in vs.wait_for(conn, "STATUSTEXT", lambda m: "refused" in m.text).text
    conn.mav.param_request_read_send(1, 1, b"NAV_SPEED", -1)
    assert vs.wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "NAV_SPEED").param_value == 4.5
    conn.mav.param_request_read_send(1, 1, b"", 0)
    assert vs.wait_for(conn, "PARAM_VALUE", lambda m: m.param_index == 0).param_id == "GUI_KX"


def test_every_mavftp_request_is_nacked(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    payload = [0] * 251
    payload[0:6] = [7, 0, 3, 5, 0, 0]  # seq 7, session 3, OpenFileRO
    conn.mav.file_transfer_protocol_send(0, 1, 1, payload)
    reply = vs.wait_for(conn, "FILE_TRANSFER_PROTOCOL")
    p = reply.payload
    assert (p[0] | p[1] << 8, p[2], p[3], p[4], p[5], p[12]) == (8, 3, 129, 1, 5, 10)
    assert (reply.target_system, reply.target_component) == (255, 190)


# --------------------------------------------------------------------------- robustness (R11)
