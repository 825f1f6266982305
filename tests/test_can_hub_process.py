"""`auv-hub` as a process of its own: it prints its URL, listens on loopback only, and clients resume
when it is killed and restarted on its port."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from link.can import contract as cc
from link.can.bus import open_bus
from link.can.contract import encode_state
from link.can.decoder import Decoder
from tests.can_support import (
    ROOT,
    STATE,
    URL_LINE,
    child_env,
    clean_settings_fixture,  # noqa: F401 (registers the fixtures clean_can_settings, autouse)
    listening_addresses,
    python_child,
    recv_all,
)


def test_hub_as_a_process_prints_its_url_and_listens_on_loopback_only() -> None:
    proc = python_child("-m", "tools.hub", "--port", "0")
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
    proc = python_child("-m", "tools.hub", "--port", str(port), stderr=subprocess.PIPE)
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
