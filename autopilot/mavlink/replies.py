"""Small stateless answers, sans-IO: the MAVFTP NAK (R8) and PING."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

FTP_ACK, FTP_NAK = 128, 129  # MAVFTP opcodes
FTP_ERR_FILENOTFOUND = 10
FTP_PAYLOAD_LEN = 251


def ftp_nak(msg: Any, sysid: int, compid: int) -> Any:
    """R8: the NAK (FileNotFound) for a MAVFTP request, so MAVProxy falls back to PARAM_* at
    once; None for an ACK or NAK (never answered). Payload: seq u16, session, opcode, size,
    req_opcode, burst, pad, offset u32; the reply is to sysid/compid."""
    payload = list(msg.payload)
    opcode = payload[3]
    if opcode in (FTP_ACK, FTP_NAK):
        return None
    seq = (payload[0] | payload[1] << 8) + 1
    reply = [0] * FTP_PAYLOAD_LEN
    reply[0], reply[1] = seq & 0xFF, (seq >> 8) & 0xFF
    reply[2] = payload[2]  # session
    reply[3] = FTP_NAK
    reply[4] = 1  # size
    reply[5] = opcode  # req_opcode
    reply[12] = FTP_ERR_FILENOTFOUND
    return mavlink.MAVLink_file_transfer_protocol_message(0, sysid, compid, reply)


def ping_reply(msg: Any, sysid: int, compid: int) -> Any:
    """The PING answer to sysid/compid for a request (target 0/0); None for a reply."""
    if msg.target_system == 0 and msg.target_component == 0:
        return mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, sysid, compid)
    return None
