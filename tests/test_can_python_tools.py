"""python-can's and cantools' own tools on the hub: the logger records its traffic, cantools decodes
it to physical values, and the lockstep plant's rows match the frames."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from link.can import contract as cc
from link.can.bus import open_bus
from link.can.contract import encode_actuator, encode_state, encode_status
from link.can.decoder import Decoder
from link.can.hub import Hub
from tests.can_support import ROOT, STATE, child_env, clean_settings_fixture, hub_fixture, python_child, recv_all  # noqa: F401 (registers the fixtures hub and clean_can_settings, autouse)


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
    logger = python_child("-m", "can.logger", "-i", "remote", "-c", hub.url, "-f", str(log_path), cwd=tmp_path,
                          stderr=subprocess.STDOUT)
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
