"""The README's CAN HIL recipe, run as written: a hub, python-can's logger on it writing a
candump-format log, `auv-run` on that hub, then `cantools decode` showing physical values; and
the CAN choices that cannot work, each one line within a few seconds."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from tests.can_support import child_env
from tools.ports import free_tcp_port

ROOT = Path(__file__).resolve().parents[1]
ENV = child_env()


def start(*argv: str, cwd: Path = ROOT) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=cwd, env=ENV)


def read_until(proc: subprocess.Popen[str], pattern: str, timeout: float = 30.0) -> re.Match:
    assert proc.stdout is not None
    seen: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        seen.append(line)
        if match := re.search(pattern, line):
            return match
    raise AssertionError(f"never printed {pattern!r}: {seen}")


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT) -> None:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_the_hil_recipe_logs_a_run_that_cantools_decodes_to_physical_values(tmp_path) -> None:
    hub = start("-m", "tools.hub", "--port", "0")
    logger = None
    try:
        url = read_until(hub, r"CAN hub listening on (ws://\S+)")[1]
        logger = start("-m", "can.logger", "-i", "remote", "-c", url, "-f", "run.log", cwd=tmp_path)
        read_until(logger, r"Connected to RemoteBus")
        run = subprocess.run([sys.executable, "-m", "tools.launch", "helix", "--duration", "2", "--no-rerun",
                              "--can-channel", url, "--run-dir", str(tmp_path / "run"), "--progress-interval", "0.2"],
                             capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=120)
        assert run.returncode == 0, run.stderr
        assert run.stdout.splitlines()[0].startswith(f"auv-run: CAN hub {url}")  # the port, while it runs
        stop(logger)
    finally:
        if logger is not None:
            stop(logger)
        stop(hub, signal.SIGTERM)
    log = (tmp_path / "run.log").read_text()
    assert log.startswith("(")  # candump -L format: (timestamp) channel ID#DATA
    decoded = subprocess.run([sys.executable, "-m", "cantools", "decode", str(ROOT / "link" / "can" / "auv.dbc")],
                             input=log, capture_output=True, text=True, timeout=60)
    assert decoded.returncode == 0, decoded.stderr
    out = decoded.stdout
    assert "NavigationState(" in out and "ActuatorCommand(" in out
    assert re.search(r"x: 90\.0 m,\n\s+y: -5\.0 m,\n\s+z: 55\.0 m", out)  # the helix case's start, in metres
    forces = [float(v) for v in re.findall(r"tau_u: (-?[\d.]+) N", out)]
    assert len(forces) >= 50 and any(f != 0.0 for f in forces)  # 2 s of 50 Hz surge commands, in newtons




def can_opens(**config: str) -> bool:
    try:
        can.Bus(**config).shutdown()
    except Exception:  # noqa: BLE001 - whatever the backend says, it cannot be used here
        return False
    return True


def auv_run(*argv: str, timeout: float = 30.0) -> tuple[int, str, float]:
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "tools.launch", "helix", "--duration", "1", "--no-rerun", *argv],
                          capture_output=True, text=True, cwd=ROOT, env=ENV, timeout=timeout)
    return done.returncode, (done.stderr.splitlines() or [""])[0], time.monotonic() - started


def test_socketcan_without_that_channel_is_one_line_saying_how_to_make_it(tmp_path) -> None:
    if can_opens(interface="socketcan", channel="novcan7"):
        pytest.skip("this machine has a novcan7 interface")
    code, first, _ = auv_run("--can-interface", "socketcan", "--can-channel", "novcan7",
                             "--run-dir", str(tmp_path))
    assert code == 2
    assert first.startswith("auv-run: CAN interface socketcan channel novcan7 cannot be opened (")
    assert "ip link add dev novcan7 type vcan" in first
    assert not (tmp_path / "plant.log").exists()  # nothing was started


def test_pcan_without_hardware_is_one_line_naming_the_driver(tmp_path) -> None:
    if can_opens(interface="pcan"):
        pytest.skip("this machine has a PCAN adapter")
    code, first, _ = auv_run("--can-interface", "pcan", "--run-dir", str(tmp_path))
    assert code == 2 and first.startswith("auv-run: CAN interface pcan channel (its default) cannot be opened")
    assert "PEAK driver" in first


def test_a_wrong_hub_port_is_one_line_within_the_connect_timeout(tmp_path) -> None:
    port = free_tcp_port()
    code, first, wall = auv_run("--can-channel", f"ws://127.0.0.1:{port}/", "--can-connect-timeout", "1",
                                "--run-dir", str(tmp_path))
    assert code == 2
    assert first.startswith(f"auv-run: CAN interface remote channel ws://127.0.0.1:{port}/ cannot be opened "
                            "within 1 s (connect: ConnectionRefusedError")
    assert "auv-hub prints its own" in first
    assert not (tmp_path / "plant.log").exists()


def test_a_process_given_a_wrong_hub_port_exits_2_naming_the_url(tmp_path) -> None:
    port = free_tcp_port()
    done = subprocess.run([sys.executable, "-m", "plant.process", "--scenario", "helix", "--no-rerun",
                           "--run-dir", str(tmp_path), "--can-channel", f"ws://127.0.0.1:{port}/",
                           "--can-connect-timeout", "0.5"], capture_output=True, text=True, cwd=ROOT, env=ENV,
                          timeout=60)
    assert done.returncode == 2
    assert [line for line in done.stderr.splitlines() if line.startswith("auv-plant:")][0].startswith(
        f"auv-plant: CAN interface remote channel ws://127.0.0.1:{port}/ cannot be opened within 0.5 s")


def test_virtual_across_two_processes_is_refused_with_the_reason(tmp_path) -> None:
    code, first, _ = auv_run("--can-interface", "virtual", "--run-dir", str(tmp_path))
    assert code == 2
    assert first.startswith("auv-run: --can-interface virtual: python-can's virtual bus exists inside one "
                            "process, and the plant and the autopilot are two")
