"""What the CAN tests share: fixtures a test module imports to use (``clean_can_settings``, autouse:
no python-can settings from the developer's environment; ``hub``: an in-process hub), free ports,
a child's environment, receiving N frames and the addresses a port listens on."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from link.can.hub import Hub, start_hub

ROOT = Path(__file__).resolve().parents[1]
STATE = (10.5, -3.25, 12.0, 0.05, 1.2, 1.5, 0.01, -0.02, 0.003, -0.004)
URL_LINE = re.compile(r"^CAN hub listening on (ws://127\.0\.0\.1:(\d+)/)$")


@pytest.fixture(autouse=True, name="clean_can_settings")
def clean_settings_fixture(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """No python-can settings from the developer's environment or home directory."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))


@pytest.fixture(name="hub")
def hub_fixture() -> Iterator[Hub]:
    running = start_hub(0)
    yield running
    running.stop()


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


def python_child(*argv: str, cwd: Path = ROOT, stderr: int | None = None) -> subprocess.Popen[str]:
    """``python argv...`` with this checkout on its path, its stdout a text pipe (``stderr``: e.g.
    ``subprocess.STDOUT`` or ``subprocess.PIPE``; None: inherited)."""
    return subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=stderr, text=True,
                            env=child_env(), cwd=cwd)
