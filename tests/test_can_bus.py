"""The CAN wire end to end: the embedded hub, real python-can clients, python-can's tools."""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from link.can import contract as cc
from link.can.bus import add_can_arguments, bus_from_args, open_bus, resolve_config
from link.can.contract import encode_actuator, encode_state, encode_status
from link.can.decoder import Decoder
from link.can.hub import Hub, start_hub

ROOT = Path(__file__).resolve().parents[1]
STATE = (10.5, -3.25, 12.0, 0.05, 1.2, 1.5, 0.01, -0.02, 0.003, -0.004)
URL_LINE = re.compile(r"^CAN hub listening on (ws://127\.0\.0\.1:(\d+)/)$")


@pytest.fixture(autouse=True)
def clean_can_settings(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No python-can settings from the developer's environment or home directory."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))


@pytest.fixture
def hub() -> Iterator[Hub]:
    running = start_hub(0)
    yield running
    running.stop()


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def recv_all(bus: can.BusABC, count: int, timeout: float = 2.0) -> list[can.Message]:
    """``count`` messages from ``bus`` (fewer only if ``timeout`` s pass)."""
    out: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(out) < count and (remaining := deadline - time.monotonic()) > 0:
        msg = bus.recv(remaining)
        if msg is not None:
            out.append(msg)
    return out


def child_env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


# ------------------------------------------------------------------------------ the hub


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
    port = free_port()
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


def test_hub_as_a_process_prints_its_url_and_listens_on_loopback_only() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.hub", "--port", "0"],
        stdout=subprocess.PIPE,
        text=True,
        env=child_env(),
        cwd=ROOT,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        match = URL_LINE.match(line)
        assert match, line
        url, port = match.group(1), int(match.group(2))
        assert listening_addresses(port) == {"127.0.0.1"}
        with open_bus(channel=url) as a, open_bus(channel=url) as b:
            (frame,) = encode_state("fd", 3, 0.06, STATE)
            assert a.send(frame)
            assert Decoder("fd").feed(recv_all(b, 1)[0]) == cc.StateFrame(
                3,
                0.06,
                Decoder("fd").feed(frame).values,  # type: ignore[union-attr]
            )
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def start_hub_process(port: int = 0) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.hub", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(),
        cwd=ROOT,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    match = URL_LINE.match(line)
    if not match:
        proc.kill()
        _, err = proc.communicate(10)
        pytest.fail(f"hub did not start: {line!r} {err}")
    return proc, match.group(1)


def test_killed_hub_process_restarted_on_its_port_and_clients_resume() -> None:
    first, url = start_hub_process()
    port = int(url.rsplit(":", 1)[1].strip("/"))
    a = open_bus(channel=url, backoff_initial=0.02, backoff_max=0.1)
    b = open_bus(channel=url, backoff_initial=0.02, backoff_max=0.1)
    second: subprocess.Popen[str] | None = None
    try:
        busy = subprocess.run(
            [sys.executable, "-m", "tools.hub", "--port", str(port)],
            capture_output=True,
            text=True,
            env=child_env(),
            cwd=ROOT,
            timeout=30,
        )
        assert busy.returncode == 1 and f"cannot listen on 127.0.0.1:{port}" in busy.stderr
        first.kill()
        first.wait(10)
        assert b.recv(0.05) is None
        (frame,) = encode_state("fd", 8, 0.16, STATE)
        deadline = time.monotonic() + 2.0
        while a.send(frame) and time.monotonic() < deadline:
            pass  # the first send after the kill may still be accepted by the kernel
        assert not a.connected and a.send(frame) is False
        second, _ = start_hub_process(port)
        assert a.wait_connected(5.0) and b.wait_connected(5.0)
        assert a.send(frame)
        assert bytes(recv_all(b, 1)[0].data) == bytes(frame.data)
    finally:
        a.shutdown()
        b.shutdown()
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()


def listening_addresses(port: int) -> set[str]:
    """Local addresses of TCP sockets listening on ``port`` (from /proc/net/tcp and tcp6)."""
    found: set[str] = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as rows:
            next(rows)
            for row in rows:
                local, state = row.split()[1], row.split()[3]
                address, hex_port = local.split(":")
                if state == "0A" and int(hex_port, 16) == port:
                    if len(address) == 8:
                        found.add(socket.inet_ntoa(bytes.fromhex(address)[::-1]))
                    else:
                        found.add(address)
    return found


def test_in_process_hub_binds_127_0_0_1(hub: Hub) -> None:
    assert listening_addresses(hub.port) == {"127.0.0.1"}


# ------------------------------------------------------------------- settings and flags


def test_default_bus_is_the_embedded_hub_with_can_fd() -> None:
    config = resolve_config()
    assert (config["interface"], config["channel"], config["fd"]) == ("remote", "ws://127.0.0.1:54701/", True)


def test_open_bus_falls_back_to_python_can_environment_variables(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "env-test-channel")
    monkeypatch.setenv("CAN_CONFIG", '{"fd": false}')
    a, b = open_bus(), open_bus()
    try:
        assert a.config["interface"] == "virtual" and a.config["channel"] == "env-test-channel"
        assert a.profile == "classic"
        for msg in encode_actuator(a.profile, 5, 0.1, 1.0, 2.0, 3.0):
            assert a.send(msg)
        decoder = Decoder(b.profile)
        frames = [f for m in recv_all(b, 5) if (f := decoder.feed(m))]
        assert [f.counter for f in frames] == [5]  # type: ignore[union-attr]
    finally:
        a.shutdown()
        b.shutdown()


def test_command_line_flags_and_config_file_select_the_bus(tmp_path: Path) -> None:
    config_file = tmp_path / "can.ini"
    config_file.write_text("[default]\ninterface = virtual\nchannel = file-channel\nbitrate = 500000\n")
    parser = argparse.ArgumentParser()
    add_can_arguments(parser)

    from_file = bus_from_args(parser.parse_args(["--can-config", str(config_file)]))
    overridden = bus_from_args(
        parser.parse_args(["--can-config", str(config_file), "--can-channel", "flag-channel", "--no-can-fd"])
    )
    try:
        assert (from_file.config["channel"], from_file.config["bitrate"], from_file.profile) == (
            "file-channel",
            500000,
            "fd",
        )
        assert (overridden.config["channel"], overridden.profile) == ("flag-channel", "classic")
    finally:
        from_file.shutdown()
        overridden.shutdown()
    hub_args = parser.parse_args(["--can-interface", "remote", "--can-channel", "ws://127.0.0.1:1/", "--can-fd"])
    assert (hub_args.can_interface, hub_args.can_channel, hub_args.can_fd) == ("remote", "ws://127.0.0.1:1/", True)


def test_unknown_interface_fails_at_open_with_python_can_error() -> None:
    with pytest.raises(can.CanInterfaceNotImplementedError, match="nonexistent"):
        open_bus(interface="nonexistent")


# --------------------------------------------------------------- python-can's own tools


def test_can_logger_api_records_hub_traffic_to_blf_readable_with_cantools(hub: Hub, tmp_path: Path) -> None:
    path = tmp_path / "run.blf"
    sent = encode_state("fd", 21, 0.42, STATE) + encode_actuator("classic", 21, 0.42, 30.0, -2.0, 1.0)
    with open_bus(channel=hub.url) as sender, open_bus(channel=hub.url) as recorder:
        for msg in sent:
            assert sender.send(msg)
        with can.Logger(path) as writer:
            for msg in recv_all(recorder, len(sent)):
                writer(msg)
    logged = list(can.LogReader(path))
    assert [(m.arbitration_id, m.is_fd, bytes(m.data)) for m in logged] == [
        (m.arbitration_id, m.is_fd, bytes(m.data)) for m in sent
    ]
    db = cc.database()
    physical = db.decode_message(logged[0].arbitration_id, bytes(logged[0].data), decode_choices=False)
    assert physical["counter"] == 21 and physical["x"] == 10.5 and physical["psi"] == pytest.approx(1.2)
    classic = Decoder("classic")
    (command,) = [f for m in logged[1:] if (f := classic.feed(m))]
    assert (command.counter, command.tau_u, command.tau_q) == (21, 30.0, -2.0)  # type: ignore[union-attr]


def test_python_can_logger_on_the_hub_and_cantools_decode_show_physical_values(hub: Hub, tmp_path: Path) -> None:
    log_path = tmp_path / "run.log"
    logger = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "remote", "-c", hub.url, "-f", str(log_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=child_env(),
        cwd=tmp_path,
    )
    try:
        assert logger.stdout is not None
        assert logger.stdout.readline().startswith("Connected to RemoteBus")
        with open_bus(channel=hub.url) as sender:
            for msg in encode_state("fd", 33, 0.66, STATE) + encode_actuator("classic", 33, 0.66, 40.0, 0.5, -0.25):
                assert sender.send(msg)
            # can.logger buffers its file; pad with status frames until our frames are on disk.
            deadline = time.monotonic() + 10.0
            while "101#04" not in read_text(log_path) and time.monotonic() < deadline:
                for _ in range(50):
                    sender.send(encode_status("fd", cc.NodeId.AUTOPILOT, cc.NodeMode.RUNNING)[0])
                logger_alive_or_fail(logger)
        logger.send_signal(signal.SIGINT)
        logger.wait(10)
    finally:
        if logger.poll() is None:
            logger.kill()
            logger.wait()
    decoded = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(ROOT / "link" / "can" / "auv.dbc")],
        stdin=log_path.open(),
        capture_output=True,
        text=True,
        check=True,
        timeout=30,
    ).stdout
    assert "NavigationState(counter: 33, t: 0.66 s, x: 10.5 m, y: -3.25 m, z: 12.0 m," in decoded
    assert "ActuatorCommandClassic(part: tau_u, counter_lo: 33, tau_u: 40.0 N)" in decoded
    assert "ActuatorCommandClassic(part: tau_r, counter_lo: 33, tau_r: -0.25 N m)" in decoded
    assert "AutopilotStatus(node_id: autopilot, mode: RUNNING, faults: 0, rejected: 0)" in decoded


def read_text(path: Path) -> str:
    return path.read_text() if path.exists() else ""


def logger_alive_or_fail(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is not None:
        output = proc.stdout.read() if proc.stdout else ""
        pytest.fail(f"python -m can.logger exited with {proc.returncode}: {output}")


def test_the_lockstep_plant_logs_each_step_with_the_state_it_was_commanded_from(tmp_path: Path) -> None:
    """The plant publishes state k+1 before it writes the row of step k (issue 15: the row and the
    telemetry then overlap the autopilot's work); the row still holds t_k, the state published as
    k, the command for k and its counter."""
    import csv
    import threading

    import numpy as np

    from plant.node import PlantNode
    from plant.plant import Plant
    from tools.cases import helix_case

    channel = f"plant-log-{os.getpid()}-{time.monotonic_ns()}"
    plant_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    autopilot = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    case = helix_case()
    node = PlantNode(plant_bus, Plant(case.initial, profile=case.profile), lockstep=True, duration=0.2,
                     log_path=tmp_path / "plant.csv")
    runner = threading.Thread(target=node.run, daemon=True)
    runner.start()
    decoder, published, commands = Decoder("fd"), {}, {}
    try:
        deadline = time.monotonic() + 20.0
        while runner.is_alive() and time.monotonic() < deadline:
            frame = decoder.feed(autopilot.recv(0.1))
            if isinstance(frame, cc.StateFrame) and frame.counter not in published:
                published[frame.counter] = frame
                commands[frame.counter] = (100.0 + frame.counter, 1.0, -1.0)
                for msg in encode_actuator("fd", frame.counter, frame.t, *commands[frame.counter]):
                    autopilot.send(msg)
        runner.join(5.0)
    finally:
        plant_bus.shutdown()
        autopilot.shutdown()
    with open(tmp_path / "plant.csv") as rows:
        logged = list(csv.DictReader(rows))
    assert [int(r["command_counter"]) for r in logged] == list(range(10))
    for k, row in enumerate(logged):
        assert float(row["t"]) == pytest.approx(k * 0.02)
        state = [np.float32(float(row[name])) for name in ("x", "y", "z", "u", "v", "w", "q", "r")]
        sent = published[k].as_dict()
        assert state == [np.float32(sent[name]) for name in ("x", "y", "z", "u", "v", "w", "q", "r")]
        assert tuple(float(row[n]) for n in ("tau_u", "tau_q", "tau_r")) == commands[k]
    assert max(published) == 10  # the state after the last step went out too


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
