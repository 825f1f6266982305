"""The hub answers CAN websocket upgrades from this machine and nothing else (issue 12: it served
files, and upgraded any web page's connection)."""

from __future__ import annotations

import base64
import os
import socket

import can
import pytest

from link.can.hub import loopback_origin, start_hub


@pytest.fixture
def hub():
    running = start_hub(0)
    yield running
    running.stop()


def request(port: int, lines: list[str]) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        chunks = []
        while True:
            try:
                data = sock.recv(65536)
            except TimeoutError:
                break
            if not data:
                break
            chunks.append(data)
            if b"\r\n\r\n" in b"".join(chunks) and not b"".join(chunks).startswith(b"HTTP/1.1 101"):
                break
        return b"".join(chunks)


def upgrade(port: int, origin: str | None) -> bytes:
    key = base64.b64encode(os.urandom(16)).decode()
    lines = ["GET / HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13", "Sec-WebSocket-Protocol: can.json.v1"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=5.0) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        return sock.recv(4096)


def test_a_plain_get_is_refused_and_serves_no_file(hub):
    for path in ("/", "/index.html", "/../../../../../../../../etc/hostname"):
        answer = request(hub.port, [f"GET {path} HTTP/1.1", "Host: x"])
        assert answer.startswith(b"HTTP/1.1 403"), answer[:80]
        hostname = open("/etc/hostname", "rb").read().strip()
        assert hostname not in answer.split(b"\r\n\r\n", 1)[-1]


def test_a_web_page_origin_is_refused_and_a_loopback_one_is_upgraded(hub):
    assert upgrade(hub.port, "http://evil.example.com").startswith(b"HTTP/1.1 403")
    assert upgrade(hub.port, "http://127.0.0.1:8080").startswith(b"HTTP/1.1 101")


def test_python_can_clients_still_connect_and_exchange_frames(hub):
    with can.Bus(interface="remote", channel=hub.url) as a, can.Bus(interface="remote", channel=hub.url) as b:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False))
        got = b.recv(5.0)
    assert got is not None and got.arbitration_id == 0x123 and bytes(got.data) == b"\x01\x02"


@pytest.mark.parametrize("origin, allowed", [("http://localhost:3000", True), ("http://[::1]", True),
                                             ("http://127.9.9.9", True), ("http://10.0.0.1", False),
                                             ("null", False), ("http://localhost.evil.com", False)])
def test_loopback_origins(origin, allowed):
    assert loopback_origin(origin) is allowed


def test_a_client_that_does_not_read_is_dropped_and_the_others_go_on(hub):
    """Issue 12: a client that does not read grew the hub without bound (32 -> 47 MB in 60 s)."""
    import time

    deaf = can.Bus(interface="remote", channel=hub.url)  # never calls recv
    with can.Bus(interface="remote", channel=hub.url) as sender, \
            can.Bus(interface="remote", channel=hub.url) as listener:
        deadline = time.monotonic() + 60.0
        frame = can.Message(arbitration_id=0x100, data=bytes(64), is_fd=True, is_extended_id=False)
        while hub.client_count > 2 and time.monotonic() < deadline:
            for _ in range(200):
                sender.send(frame)
            while listener.recv(0.001) is not None:
                pass
        assert hub.client_count == 2, "the client that does not read was not dropped"
        sender.send(can.Message(arbitration_id=0x101, data=b"\x05", is_extended_id=False))
        got = listener.recv(5.0)
        while got is not None and got.arbitration_id != 0x101:
            got = listener.recv(5.0)
        assert got is not None  # the reading client got the frame after the flood
    hung_up(deaf)


def test_a_periodic_task_faster_than_the_hub_allows_drops_that_client(hub):
    import time

    greedy = can.Bus(interface="remote", channel=hub.url)
    try:
        greedy.send_periodic(can.Message(arbitration_id=0x200, data=b"\x01", is_extended_id=False), 0.0005)
        deadline = time.monotonic() + 10.0
        while hub.client_count and time.monotonic() < deadline:
            time.sleep(0.05)  # polling the hub's state, not timing it
        assert hub.client_count == 0
    finally:
        hung_up(greedy)


def hung_up(bus: can.BusABC) -> None:
    """Shut a client down whose connection the hub closed (its own close then fails)."""
    try:
        bus.shutdown()
    except OSError:
        bus._is_shutdown = True  # python-can would try again, and warn, when it collects the bus
