"""The websocket ends of a hub connection (python-can-remote's ``can.binary+json.v1`` transport),
made cheaper than python-can-remote 0.3.0's (issue 15, docs/benchmarks.md "CAN lockstep path").

- :class:`BufferedReading`: one ``recv`` for whatever frames have arrived instead of two or three
  per frame, for both ends.
- :class:`HubWebSocket` (the hub's end, :func:`hub_websocket`): unmasks a client's frame in one
  integer operation instead of a loop over every byte.
- :class:`MaskingWebSocket` (the client's end, :func:`client_websocket`): masks what it sends
  (RFC 6455) in one integer operation per frame: the same frames, a quarter of the cost.
- :class:`ClientProtocol`: python-can-remote's client protocol, sending a CAN frame's binary
  message built in one ``struct`` call (:func:`binary_payload`).
- :func:`binary_ws_frame`: a CAN frame as the server-to-client websocket frame, built once for
  every client it is relayed to (``link.can.hub``); :func:`relayed_ws_frame` the same frame made
  from the bytes a client sent, without decoding them into a ``can.Message`` first.

The bytes on the wire are the ones python-can-remote writes and reads.
"""

from __future__ import annotations

import os
import socket
import struct

import can
from can_remote.client import RemoteClientProtocol
from can_remote.protocol import (
    BINARY_MESSAGE_TYPE,
    BINARY_MSG_STRUCT,
    IS_BRS,
    IS_ERROR_FRAME,
    IS_ESI,
    IS_EXTENDED_ID,
    IS_FD,
    IS_REMOTE_FRAME,
)
from can_remote.websocket import BINARY, WebSocket, WebsocketClosed

#: bytes a buffered websocket asks its socket for at a time (BufferedReading)
READ_CHUNK = 16384


class BufferedReading:
    """Websocket reading through a buffer, for python-can-remote's ``WebSocket`` (a mix-in placed
    before it): python-can-remote 0.3.0 asks the socket for exactly the bytes it needs next, two
    or three ``recv`` calls per frame (header, mask, payload); here one ``recv`` of up to
    READ_CHUNK bytes takes whatever has arrived (often several frames at once: a state and a
    status frame, a burst), and the frames are cut from the buffer (issue 15, docs/benchmarks.md
    "CAN lockstep path"). ``wait`` is True at once while a buffered frame is unread (the socket
    is then empty and ``select`` would say so). The bytes read and the frames are the same. A
    websocket whose class is swapped for one with this mix-in after it has read (the client's,
    after the bus request) starts with an empty buffer: the base class never reads ahead."""

    _buffer: bytes = b""  # the unread bytes (class default: an instance starts with none)

    def wait(self, timeout: float | None = None) -> bool:
        return bool(self._buffer) or super().wait(timeout)  # type: ignore[misc]

    def _read_exactly(self, n: int) -> bytearray:
        buffer = self._buffer
        while len(buffer) < n:
            received = self.socket.recv(max(READ_CHUNK, n - len(buffer)))  # type: ignore[attr-defined]
            if not received:
                self._buffer = buffer
                raise WebsocketClosed(1006, "Socket closed unexpectedly")
            buffer = buffer + received if buffer else received
        self._buffer = buffer[n:]
        return bytearray(buffer[:n])


class HubWebSocket(BufferedReading, WebSocket):
    """python-can-remote's websocket with the server's reading made cheaper: buffered
    (BufferedReading), and the mask key and the payload are read in one call and unmasked in one
    integer operation (python-can-remote 0.3.0 XORs byte by byte in Python); the frames are the
    same."""

    def read_frame(self) -> tuple[int, bytearray]:
        b1, b2 = self._read_exactly(2)
        opcode = b1 & 0xF
        length = b2 & 0x7F
        if length == 126:
            (length,) = struct.unpack(">H", self._read_exactly(2))
        elif length == 127:
            (length,) = struct.unpack(">Q", self._read_exactly(8))
        if not b2 & 0x80:
            return opcode, self._read_exactly(length)
        masked = self._read_exactly(4 + length)
        if not length:
            return opcode, bytearray()
        key = (bytes(masked[:4]) * (length // 4 + 1))[:length]
        plain = int.from_bytes(masked[4:], "big") ^ int.from_bytes(key, "big")
        return opcode, bytearray(plain.to_bytes(length, "big"))


def hub_websocket(sock: socket.socket, subprotocol: str = "can.binary+json.v1") -> WebSocket:
    """The hub's end of a client connection over an open socket, as the hub serves it."""
    return HubWebSocket(None, subprotocol, sock=sock)


def _server_header(length: int) -> bytes:
    """The header of an unmasked (server-to-client) binary websocket frame of ``length`` bytes."""
    if length <= 125:
        return bytes((0x80 | BINARY, length))
    if length <= 65535:
        return bytes((0x80 | BINARY, 126)) + struct.pack(">H", length)
    return bytes((0x80 | BINARY, 127)) + struct.pack(">Q", length)


_MESSAGE_HEAD = struct.Struct(">B" + BINARY_MSG_STRUCT.format.lstrip(">"))  # type byte + BINARY_MSG_STRUCT


def binary_payload(msg: can.Message, timestamp: float) -> bytes:
    """``msg`` stamped ``timestamp`` as the binary message of the ``can.binary+json.v1``
    subprotocol (type byte, ``BINARY_MSG_STRUCT`` header, data): what python-can-remote's
    ``send_msg`` builds, in one ``struct`` call."""
    flags = ((IS_EXTENDED_ID if msg.is_extended_id else 0) | (IS_REMOTE_FRAME if msg.is_remote_frame else 0)
             | (IS_ERROR_FRAME if msg.is_error_frame else 0) | (IS_FD if msg.is_fd else 0)
             | (IS_BRS if msg.bitrate_switch else 0) | (IS_ESI if msg.error_state_indicator else 0))
    return _MESSAGE_HEAD.pack(BINARY_MESSAGE_TYPE, timestamp, msg.arbitration_id, msg.dlc, flags) + bytes(msg.data)


def binary_ws_frame(msg: can.Message, timestamp: float) -> bytes:
    """``msg`` as the server-to-client websocket frame of the ``can.binary+json.v1`` subprotocol
    (unmasked, as a server sends it): what python-can-remote's ``send_msg`` writes, built once."""
    payload = binary_payload(msg, timestamp)
    return _server_header(len(payload)) + payload


class ClientProtocol(RemoteClientProtocol):
    """python-can-remote's client protocol whose ``send_msg`` builds a binary message in one
    ``struct`` call (:func:`binary_payload`, the same bytes; issue 15: every node sends a frame
    per lockstep step) and hands it to the websocket's ``send_frame``; the JSON subprotocol and
    everything else are python-can-remote's."""

    def send_msg(self, msg: can.Message) -> None:
        if not self._use_binary:
            super().send_msg(msg)
            return
        self._ws.send_frame(BINARY, binary_payload(msg, msg.timestamp))


#: bytes before the data of a binary CAN message: its type byte and ``BINARY_MSG_STRUCT``
BINARY_HEADER = 1 + BINARY_MSG_STRUCT.size
_KNOWN_FLAGS = IS_EXTENDED_ID | IS_REMOTE_FRAME | IS_ERROR_FRAME | IS_FD | IS_BRS | IS_ESI
_TIMESTAMP = struct.Struct(">d")  # the first field of BINARY_MSG_STRUCT


def relayed_ws_frame(payload: bytearray, timestamp: float) -> bytes:
    """A client's binary CAN message ``payload`` (type byte, header, data; at least
    BINARY_HEADER bytes) as the server-to-client websocket frame that :func:`binary_ws_frame`
    builds of the ``can.Message`` python-can-remote decodes it to, stamped ``timestamp``: the
    header's timestamp replaced and the flag bits python-can-remote does not know cleared (it
    reads only those), the id, DLC and data relayed as they came (a remote frame's data dropped,
    as ``can.Message`` drops it). ``payload`` is changed in place."""
    _TIMESTAMP.pack_into(payload, 1, timestamp)
    payload[BINARY_HEADER - 1] &= _KNOWN_FLAGS
    if payload[BINARY_HEADER - 1] & IS_REMOTE_FRAME:
        del payload[BINARY_HEADER:]
    return _server_header(len(payload)) + payload


def message_of(payload: bytearray) -> can.Message:
    """The ``can.Message`` python-can-remote's ``recv`` decodes a binary CAN message to."""
    timestamp, arb_id, dlc, flags = BINARY_MSG_STRUCT.unpack_from(payload, 1)
    return can.Message(timestamp=timestamp, arbitration_id=arb_id, dlc=dlc,
                       is_extended_id=bool(flags & IS_EXTENDED_ID), is_remote_frame=bool(flags & IS_REMOTE_FRAME),
                       is_error_frame=bool(flags & IS_ERROR_FRAME), is_fd=bool(flags & IS_FD),
                       bitrate_switch=bool(flags & IS_BRS), error_state_indicator=bool(flags & IS_ESI),
                       data=payload[BINARY_HEADER:])


class MaskingWebSocket(BufferedReading, WebSocket):
    """python-can-remote's client websocket whose ``send_frame`` builds the masked frame in one
    integer XOR (python-can-remote 0.3.0 XORs byte by byte in Python): the frame is the one RFC
    6455 defines, with a fresh random 4-byte masking key per frame, written in one ``sendall``.
    It reads through a buffer (:class:`BufferedReading`: one ``recv`` for whatever frames have
    arrived, not two or three per frame)."""

    def send_frame(self, opcode: int, data: bytes | bytearray = b"") -> None:
        length = len(data)
        if length <= 125:
            frame = bytearray((0x80 | opcode, 0x80 | length))
        elif length <= 65535:
            frame = bytearray((0x80 | opcode, 0x80 | 126)) + struct.pack(">H", length)
        else:
            frame = bytearray((0x80 | opcode, 0x80 | 127)) + struct.pack(">Q", length)
        mask = os.urandom(4)
        frame += mask
        if length:
            key = (mask * (length // 4 + 1))[:length]
            frame += (int.from_bytes(data, "big") ^ int.from_bytes(key, "big")).to_bytes(length, "big")
        with self._send_lock:
            if not self.closed:
                self.socket.sendall(frame)


def client_websocket(sock: socket.socket, subprotocol: str = "can.binary+json.v1") -> WebSocket:
    """The client end of a hub connection over an open socket, as ``link.can.reconnecting`` makes
    a ``remote`` bus's (masking what it sends); for measuring it (``auv-bench``)."""
    websocket = MaskingWebSocket(None, subprotocol, sock=sock)
    websocket.mask = True
    return websocket
