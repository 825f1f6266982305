"""The MAVLink vehicle's sans-IO parts on their own: the telemetry builder table and stream
intervals (autopilot/mavlink/telemetry.py), STATUSTEXT (statustext.py), the command table
(commands.py) and addressing (link/mavlink/transport.py). No sockets, no clocks."""

from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.commands import COMMANDS, CommandContext, handle_command, handle_set_mode
from autopilot.mavlink.events import SpeedChange
from autopilot.mavlink.statustext import STATUSTEXT_LEN, TEXT_BURST, TextLimiter, statustext_messages
from autopilot.mavlink.telemetry import (
    BUILDERS,
    DEFAULT_INTERVALS,
    MIN_INTERVAL,
    StreamTable,
    TelemetryInputs,
    TelemetrySnapshot,
)
from autopilot.modes import Identity, Mode
from autopilot.params import Gains
from link.mavlink.transport import addressed_to, open_transport
from link.wire import VehicleState
from tests.test_flight_state import READY, flight_state

SNAPSHOT = TelemetrySnapshot(5.0, VehicleState(90.0, -5.0, 55.0, 0.02, 3 * math.pi / 4, 3.0, 0.1, -0.05, 0.01, -0.02),
                             speed_d=4.5, theta_d=0.03, psi_d=2.4, cross_track=1.25, vertical_track=-0.5,
                             wp_dist=42.0, tau_u=1000.0, tau_q=-2500.0, tau_r=5000.0)
ACCEPTED, DENIED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
ALWAYS = {mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SYS_STATUS,
          mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
          mavlink.MAVLINK_MSG_ID_HOME_POSITION, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION}


def inputs(snapshot: TelemetrySnapshot | None = SNAPSHOT, **changes: object) -> TelemetryInputs:
    flight = flight_state()
    values = TelemetryInputs(snapshot=snapshot, identity=Identity.ARDUSUB, mode=Mode.MANUAL, armed=False,
                             conditions={}, uptime=12.5, home=flight.missions.home, gains=Gains(), sysid=1,
                             missions=flight.missions)
    return dataclasses.replace(values, **changes)


# --------------------------------------------------------------------------- telemetry

def test_every_builder_makes_its_own_message_and_only_the_stateless_ones_do_without_a_snapshot() -> None:
    assert set(BUILDERS) == set(DEFAULT_INTERVALS)
    encoder = mavlink.MAVLink(None, 1, 1)
    for msg_id, build in BUILDERS.items():
        msg = build(inputs())
        assert msg.get_msgId() == msg_id
        assert msg.pack(encoder)  # every field fits its wire type
        assert (build(inputs(None)) is not None) == (msg_id in ALWAYS), msg.get_type()


def test_builders_carry_the_values_in_the_units_of_their_fields() -> None:
    v = inputs(armed=True, mode=Mode.AUTO, conditions={"navigation": (mavlink.MAV_SEVERITY_CRITICAL, "lost")})
    heartbeat = BUILDERS[mavlink.MAVLINK_MSG_ID_HEARTBEAT](v)
    assert heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED and heartbeat.custom_mode == 3
    assert heartbeat.system_status == mavlink.MAV_STATE_CRITICAL
    status = BUILDERS[mavlink.MAVLINK_MSG_ID_SYS_STATUS](v)
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    attitude = BUILDERS[mavlink.MAVLINK_MSG_ID_ATTITUDE](v)
    assert attitude.time_boot_ms == 12500 and attitude.yaw == pytest.approx(3 * math.pi / 4)
    position = BUILDERS[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT](v)
    assert (position.relative_alt, position.hdg) == (-55000, 13500)
    nav = BUILDERS[mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT](v)
    assert nav.aspd_error == pytest.approx(4.5 - math.sqrt(3.0**2 + 0.1**2 + 0.05**2), abs=1e-6)
    servo = BUILDERS[mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW](dataclasses.replace(
        v, snapshot=dataclasses.replace(SNAPSHOT, tau_u=math.inf, tau_q=-1e9, tau_r=math.nan)))
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw) == (1500, 1000, 1500)  # not finite: neutral


def test_stream_intervals_follow_set_message_interval_and_never_silence_the_heartbeat() -> None:
    streams = StreamTable()
    attitude, heartbeat = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_HEARTBEAT
    assert streams.due(0.0) == [m for m in BUILDERS if DEFAULT_INTERVALS[m] is not None]
    assert streams.due(0.05) == [] and attitude in streams.due(0.1)
    streams.set_interval(attitude, 1.0)  # 1 us: as fast as MIN_INTERVAL allows
    assert streams.interval(attitude) == MIN_INTERVAL
    streams.set_interval(attitude, -1.0)
    assert streams.interval(attitude) is None and attitude not in streams.due(10.0)
    streams.set_interval(attitude, 0.0)
    assert streams.interval(attitude) == DEFAULT_INTERVALS[attitude]
    for refused in (-1.0, 2e6):
        with pytest.raises(ValueError, match="HEARTBEAT"):
            streams.set_interval(heartbeat, refused)
    with pytest.raises(ValueError, match="not -1, 0 or a positive"):
        streams.set_interval(attitude, math.nan)
    assert streams.interval(heartbeat) == 1.0


# --------------------------------------------------------------------------- STATUSTEXT

def test_statustext_is_limited_below_critical_and_the_held_back_count_is_told() -> None:
    limiter = TextLimiter()
    sent = [limiter.admit(mavlink.MAV_SEVERITY_INFO, f"text {n}", 0.0) for n in range(TEXT_BURST + 3)]
    assert all(len(s) == 1 for s in sent[:TEXT_BURST]) and sent[TEXT_BURST:] == [[], [], []]
    assert limiter.admit(mavlink.MAV_SEVERITY_CRITICAL, "critical", 0.0)[-1] == (mavlink.MAV_SEVERITY_CRITICAL,
                                                                             "critical")
    later = limiter.admit(mavlink.MAV_SEVERITY_INFO, "later", 1.0)
    assert later == [(mavlink.MAV_SEVERITY_INFO, "later")] and limiter.suppressed == 3


def test_long_statustext_is_chunked_with_an_id_and_an_empty_last_chunk_when_it_ends_on_a_boundary() -> None:
    assert [(m.id, m.chunk_seq) for m in statustext_messages(6, "short", 7)] == [(0, 0)]
    chunks = statustext_messages(6, "x" * (2 * STATUSTEXT_LEN), 7)
    assert [(m.id, m.chunk_seq, len(m.text)) for m in chunks] == [(7, 0, 50), (7, 1, 50), (7, 2, 0)]
    cut = statustext_messages(6, "y" * 1000, 8)  # cut at four chunks, then the empty one
    assert [len(m.text) for m in cut] == [50, 50, 50, 50, 0]


# --------------------------------------------------------------------------- commands

def context(snapshot: TelemetrySnapshot | None = READY, identity: Identity = Identity.ARDUSUB) -> CommandContext:
    flight = flight_state(identity)
    streams = StreamTable()
    return CommandContext(flight, streams, flight.outbox, snapshot,
                          lambda msg_id: BUILDERS[msg_id](inputs(missions=flight.missions)))


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_in_the_table_refuses_a_nan_where_it_needs_a_number(command: int) -> None:
    c = context()
    c.flight.arm(READY)
    c.outbox.take_events()
    result, followups = handle_command(c, command, (math.nan,) * 7)
    if command in (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_GET_HOME_POSITION,
                   mavlink.MAV_CMD_MISSION_START):  # no param used / NaN = 0 (R3.1)
        assert result == ACCEPTED
    elif command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
        assert result == DENIED and c.outbox.events == []
    else:
        assert result == DENIED and followups == [] and c.outbox.texts, mavlink.enums["MAV_CMD"][command].name


def test_the_command_table_acts_on_the_flight_state_and_answers_with_follow_ups() -> None:
    c = context()
    assert handle_command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,) + (0.0,) * 6) == (ACCEPTED, [])
    assert c.flight.armed
    assert handle_command(c, mavlink.MAV_CMD_MISSION_START, (2.0,) + (0.0,) * 6)[0] == ACCEPTED
    assert c.flight.mode is Mode.AUTO and c.flight.missions.current == 2
    result, (interval,) = handle_command(c, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL,
                                         (float(mavlink.MAVLINK_MSG_ID_ATTITUDE),) + (0.0,) * 6)
    assert (result, interval.interval_us) == (ACCEPTED, 100_000)
    result, (home,) = handle_command(c, mavlink.MAV_CMD_REQUEST_MESSAGE,
                                     (float(mavlink.MAVLINK_MSG_ID_HOME_POSITION),) + (0.0,) * 6)
    assert home.get_type() == "HOME_POSITION"
    assert handle_command(c, mavlink.MAV_CMD_REQUEST_MESSAGE, (9999.0,) + (0.0,) * 6)[0] == \
        mavlink.MAV_RESULT_UNSUPPORTED
    assert handle_command(c, mavlink.MAV_CMD_DO_CHANGE_SPEED, (0.0, -2.0) + (0.0,) * 5)[0] == ACCEPTED
    assert c.outbox.events[-1] == SpeedChange(None)
    assert handle_command(c, mavlink.MAV_CMD_NAV_TAKEOFF, (0.0,) * 7) == (mavlink.MAV_RESULT_UNSUPPORTED, [])


def test_arming_refused_by_the_loop_is_denied_and_said() -> None:
    c = context(dataclasses.replace(READY, prearm_ok=False, prearm_reason="depth sensor"))
    assert handle_command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,) + (0.0,) * 6)[0] == DENIED
    assert not c.flight.armed and c.outbox.texts == [(mavlink.MAV_SEVERITY_WARNING,
                                                      "arming refused: depth sensor")]
    assert handle_command(c, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 21196.0) + (0.0,) * 5)[0] == ACCEPTED


def test_set_mode_is_decoded_in_the_identitys_layout() -> None:
    c = context(identity=Identity.GENERIC)
    custom = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert handle_set_mode(c, custom, 4 << 16 | 3 << 24) == ACCEPTED and c.flight.mode is Mode.POSHOLD
    assert handle_set_mode(c, custom, 19) == DENIED and "SET_MODE refused" in c.outbox.texts[-1][1]


def test_only_messages_for_this_system_and_component_are_addressed_to_it() -> None:
    def command_long(system: int, component: int) -> object:
        return mavlink.MAVLink_command_long_message(system, component, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    assert addressed_to(command_long(1, 1), 1) and addressed_to(command_long(0, 0), 1)
    assert not addressed_to(command_long(2, 1), 1) and not addressed_to(command_long(1, 190), 1)
    assert addressed_to(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), 1)
    assert not addressed_to(mavlink.MAVLink_manual_control_message(2, 0, 0, 500, 0, 0), 1)


def test_a_connection_string_without_a_port_is_refused_naming_it() -> None:
    stats: dict[str, int] = {}
    with pytest.raises(ValueError, match="connection 'udpin:127.0.0.1': expected HOST:PORT"):
        open_transport(["udpout:127.0.0.1:14550", "udpin:127.0.0.1"], 1, stats)
    transport = open_transport("udpin:127.0.0.1:0", 1, stats)
    try:
        assert transport.local_addresses[0][0] == "127.0.0.1" and stats["messages"] == 0
    finally:
        transport.close()
