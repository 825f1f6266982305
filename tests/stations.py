"""Test support shared by the vehicle tests: a bare UDP ground station that the test itself polls
the vehicle for (no thread, no waiting on the vehicle's clock)."""

from __future__ import annotations

import socket
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class RawStation:
    """A bare UDP socket on 127.0.0.1 that talks MAVLink 2 (sysid 255) to a vehicle on `port`."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = port
        self.encoder = mavlink.MAVLink(None, 255, 190)

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.encoder), ("127.0.0.1", self.port))
        self.encoder.seq = (self.encoder.seq + 1) % 256

    def received(self) -> list[Any]:
        """What the vehicle has sent so far (waits 0.2 s for the first datagram)."""
        self.sock.settimeout(0.2)
        out: list[Any] = []
        try:
            while True:
                out += mavlink.MAVLink(None).parse_buffer(self.sock.recv(4096)) or []
                self.sock.settimeout(0.05)
        except TimeoutError:
            return out

    def close(self) -> None:
        self.sock.close()


def texts(received: list[Any]) -> list[tuple[int, str]]:
    """(severity, text) of the STATUSTEXTs among `received` (chunks as they came)."""
    return [(m.severity, m.text) for m in received if m.get_type() == "STATUSTEXT"]


def last(received: list[Any], kind: str) -> Any:
    """The last message of type `kind` among `received`; fails the test if there is none."""
    found = [m for m in received if m.get_type() == kind]
    assert found, f"no {kind} among {[m.get_type() for m in received]}"
    return found[-1]
