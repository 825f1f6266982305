"""COMMAND_LONG / COMMAND_INT and SET_MODE, sans-IO: a table of small handlers (R2, R3).

`handle_command(context, command, params)` gives the COMMAND_ACK result and the messages that
follow the ACK to the sender (R2.1: exactly one ACK per command). A handler returns those
follow-ups, or raises `Refused` with its result; the refusal's reason goes to the operator as
STATUSTEXT (R2.2). NaN means "not set" in unused params, and a used param must be finite (R2.3).
Handlers act through the `CommandContext`: the flight state (autopilot/mavlink/flight.py), the
stream table and builders (autopilot/mavlink/telemetry.py) and the vehicle's outbox.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import Outbox, Refused, SpeedChange
from autopilot.mavlink.flight import FlightState
from autopilot.mavlink.telemetry import StreamTable, TelemetrySnapshot
from autopilot.modes import mode_from_do_set_mode, mode_from_set_mode, whole_number
from autopilot.params import PARAMS_BY_NAME

FORCE_MAGIC = (21196.0, 2989.0)  # COMPONENT_ARM_DISARM param2: force (R2.4)
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED

Params = tuple[float, float, float, float, float, float, float]


@dataclass(frozen=True)
class CommandContext:
    """What a command handler may act on. snapshot: the loop's latest (arming checks); build:
    the message of an id now, None if there is no data for it (REQUEST_MESSAGE)."""

    flight: FlightState
    streams: StreamTable
    outbox: Outbox
    snapshot: TelemetrySnapshot | None
    build: Callable[[int], Any]


Handler = Callable[[CommandContext, Params], list[Any]]


def command_params(msg: Any) -> Params:
    """param1..param7 of a COMMAND_LONG, or of a COMMAND_INT (x, y as floats, z)."""
    if msg.get_type() == "COMMAND_LONG":
        return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)


def nan_as(value: float, default: float) -> float:
    return default if math.isnan(value) else value


def index_param(value: float, name: str) -> int:
    """A command param that carries a non-negative integer (seq, message id)."""
    try:
        return whole_number(value, name)
    except ValueError as exc:
        raise Refused(str(exc)) from None


def arm_disarm(c: CommandContext, p: Params) -> list[Any]:
    """COMPONENT_ARM_DISARM (R2.4): p1 1 arms, 0 disarms; p2 21196 or 2989 forces."""
    if p[0] == 1.0:
        c.flight.arm(c.snapshot, force=p[1] in FORCE_MAGIC)
    elif p[0] == 0.0:
        c.flight.disarm()
    else:
        raise Refused(f"ARM_DISARM param1 = {p[0]!r} must be 1 (arm) or 0 (disarm)")
    return []


def do_set_mode(c: CommandContext, p: Params) -> list[Any]:
    """DO_SET_MODE (R2.4, R3.2): decoded strictly in the identity's layout."""
    try:
        mode = mode_from_do_set_mode(c.flight.identity, p[0], p[1], p[2])
    except ValueError as exc:
        raise Refused(f"mode refused: {exc}") from None
    c.flight.request_mode(mode)
    return []


def mission_start(c: CommandContext, p: Params) -> list[Any]:
    """MISSION_START (R3.1): p1 first item, p2 last item (0 = to the end); NaN = 0."""
    first = index_param(nan_as(p[0], 0.0), "MISSION_START param1 (first item)")
    last = index_param(nan_as(p[1], 0.0), "MISSION_START param2 (last item)")
    c.flight.start_mission(first, last)
    return []


def set_mission_current(c: CommandContext, p: Params) -> list[Any]:
    """DO_SET_MISSION_CURRENT (R6.2, MAVProxy `wp set N`): p1 seq; p2 = 1 resets."""
    c.flight.jump_to(index_param(p[0], "DO_SET_MISSION_CURRENT param1 (seq)"), reset=p[1] == 1.0)
    return []


def requested_message(c: CommandContext, value: float, command: str) -> int:
    """The message id in param1 of `command`; UNSUPPORTED if this vehicle does not produce it."""
    msg_id = index_param(value, f"{command} param1 (message id)")
    if not c.streams.produces(msg_id):
        raise Refused(f"{command}: message {msg_id} is not produced by this vehicle",
                      mavlink.MAV_RESULT_UNSUPPORTED)
    return msg_id


def request_message(c: CommandContext, p: Params) -> list[Any]:
    """REQUEST_MESSAGE (R1.5, R1.6): ACK, then the message to the requester."""
    msg_id = requested_message(c, p[0], "REQUEST_MESSAGE")
    msg = c.build(msg_id)
    if msg is None:
        raise Refused(f"REQUEST_MESSAGE: no data for message {msg_id} yet", mavlink.MAV_RESULT_FAILED)
    return [msg]


def autopilot_capabilities(c: CommandContext, p: Params) -> list[Any]:
    """REQUEST_AUTOPILOT_CAPABILITIES (R1.5): ACK, then AUTOPILOT_VERSION."""
    return [c.build(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)]


def get_home_position(c: CommandContext, p: Params) -> list[Any]:
    """GET_HOME_POSITION (R1.6): ACK, then HOME_POSITION."""
    return [c.build(mavlink.MAVLINK_MSG_ID_HOME_POSITION)]


def set_message_interval(c: CommandContext, p: Params) -> list[Any]:
    """SET_MESSAGE_INTERVAL: p2 interval [us], -1 = off, 0 = default (R2.4, R7)."""
    msg_id = requested_message(c, p[0], "SET_MESSAGE_INTERVAL")
    try:
        c.streams.set_interval(msg_id, p[1])
    except ValueError as exc:
        raise Refused(str(exc)) from None
    return []


def get_message_interval(c: CommandContext, p: Params) -> list[Any]:
    """GET_MESSAGE_INTERVAL: ACK, then MESSAGE_INTERVAL [us] (-1: not streamed)."""
    msg_id = requested_message(c, p[0], "GET_MESSAGE_INTERVAL")
    interval = c.streams.interval(msg_id)
    return [mavlink.MAVLink_message_interval_message(
        msg_id, -1 if interval is None else round(interval * 1e6))]


def change_speed(c: CommandContext, p: Params) -> list[Any]:
    """DO_CHANGE_SPEED (R2.4): p2 speed [m/s], -1 = no change, -2 = back to NAV_SPEED."""
    speed = p[1]
    if speed == -1.0:
        return []
    if speed == -2.0:
        c.outbox.events.append(SpeedChange(None))
        return []
    try:
        PARAMS_BY_NAME["NAV_SPEED"].check(speed)
    except ValueError as exc:
        raise Refused(f"DO_CHANGE_SPEED param2: {exc}") from None
    c.outbox.events.append(SpeedChange(speed))
    return []


COMMANDS: dict[int, Handler] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mavlink.MAV_CMD_DO_SET_MODE: do_set_mode,
    mavlink.MAV_CMD_MISSION_START: mission_start,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message,
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: autopilot_capabilities,
    mavlink.MAV_CMD_GET_HOME_POSITION: get_home_position,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    mavlink.MAV_CMD_DO_CHANGE_SPEED: change_speed,
}


def handle_command(context: CommandContext, command: int, params: Params) -> tuple[int, list[Any]]:
    """(MAV_RESULT for the COMMAND_ACK, messages to send after it) for `command`."""
    handler = COMMANDS.get(command)
    if handler is None:
        return mavlink.MAV_RESULT_UNSUPPORTED, []
    try:
        return ACCEPTED, handler(context, params)
    except Refused as exc:
        context.outbox.say(mavlink.MAV_SEVERITY_WARNING, str(exc))
        return exc.result, []


def handle_set_mode(context: CommandContext, base_mode: int, custom_mode: int) -> int:
    """SET_MODE (R3.5), decoded like DO_SET_MODE: ACCEPTED or DENIED (said why)."""
    try:
        context.flight.request_mode(mode_from_set_mode(context.flight.identity, base_mode, custom_mode))
    except (ValueError, Refused) as exc:
        context.outbox.say(mavlink.MAV_SEVERITY_WARNING, f"SET_MODE refused: {exc}")
        return mavlink.MAV_RESULT_DENIED
    return ACCEPTED
