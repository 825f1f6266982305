"""The CAN wire end to end through the embedded hub: real python-can clients exchange FD and classic
frames unchanged, in order, and keep running while the hub goes away and comes back."""

from __future__ import annotations

import socket
import struct
import time

import can
import pytest

from link.can import contract as cc
from link.can.bus import open_bus
from link.can.contract import encode_actuator, encode_state, encode_status
from link.can.decoder import Decoder
from link.can.hub import Hub, start_hub
from tests.can_support import STATE, clean_settings_fixture, hub_fixture, listening_addresses, recv_all  # noqa: F401 (registers the fixtures hub and clean_can_settings, autouse)
from tools.ports import free_tcp_port


def test_fd_and_classic_frames_cross_the_hub_unchanged_between_two_clients(hub: Hub) -> None:
    sender, receiver = open_bus(channel=hub.url), open_bus(channel=hub.url)
    try:
        sent = (
            encode_state("fd", 11, 0.22, STATE)
            + encode_actuator("fd", 11, 0.22, 25.0, -1.5, 0.75, int(cc.ActuatorFlags.ARMED))
            + encode_state("classic", 12, 0.24, STATE)
            + encode_actuator("classic", 12, 0.24, 25.0, -1.5, 0.75)
            + encode_status("fd", cc.NodeId.AUTOPILOT, cc.NodeMode.RUNNING)
        )
        assert all(sender.send(m) for m in sent)
        got = recv_all(receiver, len(sent))
        assert [(m.arbitration_id, m.is_extended_id, m.is_fd, m.bitrate_switch, m.dlc, bytes(m.data)) for m in got] == [
            (m.arbitration_id, False, m.is_fd, m.bitrate_switch, len(m.data), bytes(m.data)) for m in sent
        ]
        assert got[0].is_fd and got[0].bitrate_switch and len(got[0].data) == 64

        def decode(messages: list[can.Message]) -> list[object]:
            fd, classic = Decoder("fd"), Decoder("classic")
            return [f for m in messages if (f := (fd if m.is_fd else classic).feed(m))]

        frames = decode(got)
        assert frames == decode(sent)
        assert [type(f).__name__ for f in frames] == [
            "StateFrame",
            "ActuatorFrame",
            "StateFrame",
            "ActuatorFrame",
            "StatusFrame",
        ]
        assert frames[0].counter == 11 and frames[2].counter == 12  # type: ignore[attr-defined]
        assert frames[1].tau_u == 25.0 and frames[1].flags == 1  # type: ignore[attr-defined]
        assert sender.recv(0.05) is None  # the hub does not echo a client's own frames
    finally:
        sender.shutdown()
        receiver.shutdown()


def test_lockstep_exchange_over_the_hub_pairs_each_command_with_its_state(hub: Hub) -> None:
    plant, autopilot = open_bus(channel=hub.url), open_bus(channel=hub.url)
    plant_rx, autopilot_rx = Decoder("fd"), Decoder("fd")
    try:
        for k in range(200):
            for msg in encode_state("fd", k, k * 0.02, [k * 0.5] + [0.0] * 9):
                assert plant.send(msg)
            (state,) = [autopilot_rx.feed(m) for m in recv_all(autopilot, 1)]
            assert isinstance(state, cc.StateFrame) and state.counter == k
            for msg in encode_actuator("fd", state.counter, state.t, state.values[0], 0.0, 0.0):
                assert autopilot.send(msg)
            (command,) = [plant_rx.feed(m) for m in recv_all(plant, 1)]
            assert isinstance(command, cc.ActuatorFrame)
            assert (command.counter, command.t, command.tau_u) == (k, k * 0.02, k * 0.5)
        assert plant_rx.rejected_total == autopilot_rx.rejected_total == 0
    finally:
        plant.shutdown()
        autopilot.shutdown()


def test_frames_for_a_client_that_reads_late_wait_in_the_hub_and_arrive_all_in_order(hub: Hub) -> None:
    """The hub writes a frame on to the others at once when their sockets take it, else through
    that client's queue (issue 15); a client that has not been reading for a while still gets
    every frame, in the order sent."""
    sender, late = open_bus(channel=hub.url), open_bus(channel=hub.url)
    try:
        late._inner.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # type: ignore[union-attr]
        for client in hub._server.clients:  # small buffers on the hub's side too: they fill soon
            client._ws.socket.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        count = 3000
        for k in range(count):
            assert sender.send(encode_state("fd", k, k * 0.02, STATE)[0])
        deadline = time.monotonic() + 10.0
        while not any(c.relayed_late for c in hub._server.clients) and time.monotonic() < deadline:
            time.sleep(0.01)  # polling the hub's state (it relays on its own thread), not timing it
        assert any(c.relayed_late for c in hub._server.clients), "the hub's socket to the client never filled"
        decoder = Decoder("fd")
        counters = [decoder.feed(m).counter for m in recv_all(late, count, timeout=30.0)]  # type: ignore[union-attr]
        assert counters == list(range(count))
        assert sender.send(encode_state("fd", count, 0.0, STATE)[0])  # and direct again once drained
        assert decoder.feed(recv_all(late, 1)[0]).counter == count  # type: ignore[union-attr]
    finally:
        sender.shutdown()
        late.shutdown()


def test_hub_restarted_on_the_same_port_and_clients_resume_without_exception(hub: Hub) -> None:
    a = open_bus(channel=hub.url, backoff_initial=0.02, backoff_max=0.1)
    b = open_bus(channel=hub.url, backoff_initial=0.02, backoff_max=0.1)
    (frame,) = encode_state("fd", 1, 0.02, STATE)
    try:
        assert a.send(frame) and len(recv_all(b, 1)) == 1
        port = hub.port
        hub.stop()
        assert b.recv(0.05) is None  # sees the hub go, returns None instead of raising
        deadline = time.monotonic() + 2.0
        while a.send(frame) and time.monotonic() < deadline:
            pass  # the first send after the loss may still be accepted by the kernel
        assert not a.connected and not b.connected
        assert a.send(frame) is False and b.recv(0.0) is None
        assert a.stats.send_failed >= 2 and a.stats.disconnects == b.stats.disconnects == 1
        assert b.stats.recv_unavailable >= 1

        restarted = start_hub(port)
        try:
            assert a.wait_connected(5.0) and b.wait_connected(5.0)
            assert a.send(frame)
            (back,) = recv_all(b, 1)
            assert bytes(back.data) == bytes(frame.data)
            assert a.stats.connects == b.stats.connects == 2
        finally:
            restarted.stop()
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_client_that_vanishes_is_dropped_by_the_hub_without_leaking_its_bus(hub: Hub) -> None:
    doomed = can.Bus(interface="remote", channel=hub.url)
    with open_bus(channel=hub.url) as sender:
        (frame,) = encode_state("fd", 2, 0.04, STATE)
        for _ in range(20):
            assert sender.send(frame)  # unread frames pile up in the doomed client's socket
        deadline = time.monotonic() + 2.0
        while hub.client_count < 2 and time.monotonic() < deadline:
            pass
        # Like a killed process with unread data: the connection is reset (RST), not closed.
        doomed.socket.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        doomed.socket.close()
        can.BusABC.shutdown(doomed)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and (hub.client_count, len(virtual_queues(hub))) != (1, 1):
            sender.send(frame)  # the hub keeps forwarding to the dead client until it notices
            time.sleep(0.01)
        assert (hub.client_count, len(virtual_queues(hub))) == (1, 1)
        with open_bus(channel=hub.url) as late:
            assert sender.send(frame)
            assert bytes(recv_all(late, 1)[0].data) == bytes(frame.data)


def virtual_queues(hub: Hub) -> list[object]:
    """The hub's server-side virtual bus queues (one per live client)."""
    from can.interfaces import virtual

    return list(virtual.channels.get(hub.channel, []))


def test_bus_opened_before_the_hub_exists_connects_when_it_appears() -> None:
    port = free_tcp_port()
    bus = open_bus(channel=f"ws://127.0.0.1:{port}/", backoff_initial=0.02, backoff_max=0.1)
    try:
        assert not bus.connected
        assert bus.send(encode_state("fd", 0, 0.0, STATE)[0]) is False
        started = time.monotonic()
        assert bus.recv(0.2) is None
        assert 0.15 <= time.monotonic() - started < 1.0  # waited for the timeout, did not spin
        late = start_hub(port)
        try:
            assert bus.wait_connected(5.0)
            with open_bus(channel=late.url) as peer:
                assert peer.send(encode_status("fd", cc.NodeId.PLANT, cc.NodeMode.RUNNING)[0])
                (msg,) = recv_all(bus, 1)
                assert isinstance(Decoder("fd").feed(msg), cc.StatusFrame)
        finally:
            late.stop()
    finally:
        bus.shutdown()
    assert bus.stats.connect_failures >= 1


def test_in_process_hub_binds_127_0_0_1(hub: Hub) -> None:
    assert listening_addresses(hub.port) == {"127.0.0.1"}


def test_the_hub_relays_between_a_binary_client_and_a_json_client_both_ways(hub: Hub) -> None:
    """The hub relays a binary client's bytes without decoding them, except for a client of the
    JSON subprotocol, which gets the decoded message through its sender thread; and what that
    client sends reaches the binary one as the same frame."""
    from can_remote.client import RemoteClientProtocol
    from can_remote.websocket import WebSocket

    binary = open_bus("remote", hub.url, fd=True)
    json_client = RemoteClientProtocol({}, WebSocket(hub.url, ["can.json.v1"]))
    try:
        assert binary.wait_connected(5.0) and not json_client._use_binary
        (state,) = encode_state("fd", 7, 0.14, STATE)
        binary.send(state)
        got = None
        deadline = time.monotonic() + 2.0
        while not isinstance(got, can.Message) and time.monotonic() < deadline:
            got = json_client.recv(0.5)
        assert isinstance(got, can.Message)
        assert (got.arbitration_id, bytes(got.data), got.is_fd, got.bitrate_switch, got.dlc) == (
            state.arbitration_id, bytes(state.data), True, True, 64)
        (command,) = encode_actuator("fd", 7, 0.14, 1.0, -2.0, 3.0, flags=5)
        json_client.send_msg(command)
        (back,) = recv_all(binary, 1)
        assert (back.arbitration_id, bytes(back.data), back.is_fd, back.bitrate_switch) == (
            command.arbitration_id, bytes(command.data), True, True)
    finally:
        json_client.close()
        binary.shutdown()
