"""The websocket ends of a hub connection (`link.can.websocket`): masking and buffered reading give
the bytes and frames python-can-remote writes and reads, however the bytes arrive."""

from __future__ import annotations

import os
import socket
import threading

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from link.can.bus import open_bus
from link.can.contract import encode_state
from link.can.hub import Hub
from tests.can_support import STATE, clean_settings_fixture, hub_fixture, recv_all  # noqa: F401 (registers the fixtures hub and clean_can_settings, autouse)


@pytest.mark.parametrize("length", [0, 1, 3, 4, 79, 125, 126, 300, 65535, 70000])
def test_the_client_websocket_masks_frames_that_python_can_remote_reads_back_unchanged(length: int) -> None:
    from can_remote.websocket import WebSocket

    from link.can.websocket import MaskingWebSocket

    near, far = socket.socketpair()
    try:
        sender = MaskingWebSocket(None, "can.binary+json.v1", sock=near)
        sender.mask = True
        reader = WebSocket(None, "can.binary+json.v1", sock=far)  # python-can-remote's own server side
        payload = bytearray(os.urandom(length))
        for _ in range(2):  # a fresh masking key each time, the same payload read back
            writer = threading.Thread(target=sender.send, args=(payload,), daemon=True)  # may exceed the buffer
            writer.start()
            assert reader.read() == payload
            writer.join(5.0)
    finally:
        near.close()
        far.close()


def test_a_remote_bus_sends_through_the_cheaper_masking_and_the_hub_relays_it(hub: Hub) -> None:
    from link.can.websocket import MaskingWebSocket

    sender, receiver = open_bus(channel=hub.url), open_bus(channel=hub.url)
    try:
        assert type(sender._inner.remote_protocol._ws) is MaskingWebSocket  # type: ignore[union-attr]
        (frame,) = encode_state("fd", 4, 0.08, STATE)
        assert sender.send(frame)
        assert bytes(recv_all(receiver, 1)[0].data) == bytes(frame.data)
    finally:
        sender.shutdown()
        receiver.shutdown()


class _CountingSocket:
    """A real socket that counts the reads made on it (select sees its file descriptor)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock, self.reads = sock, 0

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self, size: int) -> bytes:
        self.reads += 1
        return self.sock.recv(size)

    def recv_into(self, buffer, size: int = 0) -> int:
        self.reads += 1
        return self.sock.recv_into(buffer, size)


def _server_frames(payloads: list[bytearray]) -> bytes:
    """The bytes python-can-remote's own server websocket writes for `payloads`."""
    from can_remote.websocket import WebSocket

    near, far = socket.socketpair()
    try:
        writer = WebSocket(None, "can.binary+json.v1", sock=near)
        for payload in payloads:
            writer.send(payload)
        near.shutdown(socket.SHUT_WR)
        return b"".join(iter(lambda: far.recv(65536), b""))
    finally:
        near.close()
        far.close()


@pytest.mark.parametrize("chunk", [1, 7, 100, 65536])
def test_the_client_websocket_reads_frames_however_the_bytes_arrive(chunk: int) -> None:
    """Buffered reading (link.can.websocket.BufferedReading): frames split across reads or several in
    one read come out whole and in order, and a frame already in the buffer is reported ready."""
    from link.can.websocket import client_websocket

    payloads = [bytearray(os.urandom(n)) for n in (79, 0, 47, 126, 300, 79)]
    wire = _server_frames(payloads)
    near, far = socket.socketpair()
    try:
        def write() -> None:
            for i in range(0, len(wire), chunk):
                far.sendall(wire[i:i + chunk])

        writer = threading.Thread(target=write, daemon=True)
        writer.start()
        reader = client_websocket(near)
        assert [reader.read() for _ in payloads] == payloads
        writer.join(5.0)
    finally:
        near.close()
        far.close()


def test_frames_that_arrived_together_are_read_with_one_socket_read() -> None:
    """One recv for the frames waiting, not two or three per frame (python-can-remote 0.3.0),
    on the client's side and on the hub's; `wait` says a buffered frame is ready although the
    socket itself is empty."""
    from link.can.websocket import client_websocket, hub_websocket

    payloads = [bytearray(os.urandom(n)) for n in (79, 47, 79, 20)]
    near, far = socket.socketpair()
    try:
        counted = _CountingSocket(near)
        reader = client_websocket(counted)  # type: ignore[arg-type]
        far.sendall(_server_frames(payloads))
        assert reader.wait(1.0)
        assert reader.read() == payloads[0]
        assert reader.wait(0.0) and reader.read() == payloads[1]
        assert [reader.read(), reader.read()] == payloads[2:]
        assert counted.reads == 1
        assert not reader.wait(0.0)
        hub_side, client_side = _CountingSocket(far), client_websocket(near)
        hub_reader = hub_websocket(hub_side)  # type: ignore[arg-type]
        for payload in payloads:  # masked, as a client sends
            client_side.send(payload)
        assert [hub_reader.read() for _ in payloads] == payloads
        assert hub_side.reads == 1
    finally:
        near.close()
        far.close()


class _OneMessage:
    """A websocket that has one message to read (python-can-remote's ``recv`` asks no more)."""

    protocol = "can.binary+json.v1"

    def __init__(self, data: bytearray) -> None:
        self.data = data

    def wait(self, timeout: float | None = None) -> bool:
        return True

    def read(self) -> bytearray:
        return bytearray(self.data)


@settings(max_examples=300, deadline=None)
@given(stamp=st.floats(allow_nan=False), sent=st.floats(allow_nan=False), ident=st.integers(0, 2**32 - 1),
       dlc=st.integers(0, 255), flags=st.integers(0, 255), data=st.binary(max_size=70))
def test_the_hub_relays_a_clients_bytes_as_the_frame_of_the_message_python_can_remote_decodes(
        stamp: float, sent: float, ident: int, dlc: int, flags: int, data: bytes) -> None:
    """The hub relays what a client sent without decoding it (``relayed_ws_frame``): the bytes are
    those of the frame it built of python-can-remote's decoded ``can.Message`` (``binary_ws_frame``),
    and ``message_of`` is that message."""
    from can_remote.protocol import BINARY_MESSAGE_TYPE, BINARY_MSG_STRUCT, RemoteProtocolBase

    from link.can.websocket import binary_ws_frame, message_of, relayed_ws_frame

    payload = bytearray((BINARY_MESSAGE_TYPE,)) + BINARY_MSG_STRUCT.pack(sent, ident, dlc, flags) + data
    theirs = RemoteProtocolBase(_OneMessage(payload)).recv()
    mine = message_of(payload)
    assert (mine.timestamp, mine.arbitration_id, mine.dlc, bytes(mine.data)) == (
        theirs.timestamp, theirs.arbitration_id, theirs.dlc, bytes(theirs.data))
    assert mine.equals(theirs, timestamp_delta=None)
    assert relayed_ws_frame(bytearray(payload), stamp) == binary_ws_frame(theirs, stamp)


class _Captured:
    """A websocket that keeps the frames it is asked to send (python-can-remote's ``send``)."""

    protocol = "can.binary+json.v1"

    def __init__(self) -> None:
        self.frames: list[tuple[int, bytes]] = []

    def send(self, obj) -> None:
        from can_remote.websocket import WebSocket

        WebSocket.send(self, obj)  # type: ignore[arg-type]

    def send_frame(self, opcode: int, data: bytes | bytearray = b"") -> None:
        self.frames.append((opcode, bytes(data)))


@settings(max_examples=200, deadline=None)
@given(stamp=st.floats(allow_nan=False), ident=st.integers(0, 2**29 - 1), extended=st.booleans(),
       remote=st.booleans(), error=st.booleans(), fd=st.booleans(), brs=st.booleans(), esi=st.booleans(),
       data=st.binary(max_size=64))
def test_the_client_protocol_sends_the_frames_python_can_remote_sends(
        stamp: float, ident: int, extended: bool, remote: bool, error: bool, fd: bool, brs: bool, esi: bool,
        data: bytes) -> None:
    from can_remote.protocol import RemoteProtocolBase

    from link.can.websocket import ClientProtocol

    msg = can.Message(timestamp=stamp, arbitration_id=ident, is_extended_id=extended, is_remote_frame=remote,
                      is_error_frame=error, is_fd=fd, bitrate_switch=brs, error_state_indicator=esi, data=data)
    theirs, mine = _Captured(), _Captured()
    RemoteProtocolBase(theirs).send_msg(msg)
    protocol = object.__new__(ClientProtocol)  # without its bus request
    RemoteProtocolBase.__init__(protocol, mine)
    protocol.send_msg(msg)
    assert mine.frames == theirs.frames and len(mine.frames) == 1
