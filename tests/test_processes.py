"""Autopilot, plant and hub as separate processes over CAN (real processes, loopback only)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from argparse import Namespace
from pathlib import Path

import can
import numpy as np
import pytest

from link.can.contract import encode_state
from tools.cases import case_to_scenario, helix_case
from tools.launch import Fleet, node_args, report, run, start_hub
from tools.simulate import simulate

DURATION = 40.0


def read_csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", names=True)


def launch(tmp_path: Path, **options) -> dict:
    args = Namespace(scenario="helix", run_dir=tmp_path, lockstep=True, speedup=1.0, duration=DURATION,
                     can_fd=True, can_channel=None, log_level="WARNING", timeout=120.0, autopilot_arg=[])
    for key, value in options.items():
        setattr(args, key, value)
    return run(args)


@pytest.fixture(scope="module")
def wire_reference():
    return simulate(helix_case(), duration=DURATION, wire_float32=True)


@pytest.mark.parametrize("fd", [True, False], ids=["can-fd", "classic-can"])
def test_lockstep_over_can_flies_the_in_process_trajectory_bit_for_bit(tmp_path, wire_reference, fd):
    result = launch(tmp_path, can_fd=fd)
    assert result["outcome"] == "completed"
    flown = read_csv(tmp_path / "autopilot.csv")
    assert len(flown) == len(wire_reference["t"])
    for column in ("x", "y", "z", "theta", "u", "v", "w", "q", "r", "tau_u", "tau_q", "tau_r"):
        # identical to the in-process run that applies the frames' float32 rounding ...
        np.testing.assert_array_equal(flown[column], wire_reference[column], err_msg=column)
    plain = simulate(helix_case(), duration=DURATION)
    # ... and within 1e-4 m / 1e-5 rad of the plain float64 in-process run (stated tolerance)
    for column in ("x", "y", "z"):
        assert np.max(np.abs(flown[column] - plain[column])) < 1e-4
    assert np.max(np.abs(flown["theta"] - plain["theta"])) < 1e-5
    for role in ("autopilot", "plant"):  # what the benchmark's CPU per step is made of
        stats = json.loads((tmp_path / f"{role}_stats.json").read_text())
        assert 0.0 < stats["extra"]["loop_cpu_s"]
    for pid in result["pids"].values():  # every process stopped
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def fifo_permitted() -> bool:
    """Whether a process started here may put itself under SCHED_FIFO (root or CAP_SYS_NICE)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


@pytest.mark.parametrize("rt_priority", [0, 50], ids=["normal", "sched-fifo"])
def test_realtime_run_at_speedup_10_completes_and_reports_loop_figures(tmp_path, rt_priority):
    result = launch(tmp_path, lockstep=False, speedup=10.0, duration=20.0, rt_priority=rt_priority)
    assert result["outcome"] == "completed"
    applied = rt_priority if rt_priority and fifo_permitted() else 0
    for role in ("autopilot", "plant"):
        stats = json.loads((tmp_path / f"{role}_stats.json").read_text())
        assert stats["steps"] > 0.9 * 20.0 / 0.02
        # the speedup is a ceiling: never faster than 2 ms a step, slower when the machine is loaded
        assert stats["period_p50_ms"] >= 0.8 * 2.0
        assert stats["rt_priority"] == applied  # refused (not root): a warning, normal scheduling
        assert len(stats["overrun_log"]) == min(stats["overruns"], 100)
        assert 0.0 < stats["work_p50_ms"] <= stats["work_p99_ms"]
        if role == "autopilot":  # the wait for the plant's sample, reported apart from the work
            extra = stats["extra"]
            assert 0.0 <= extra["sample_wait_p50_ms"] <= extra["sample_wait_p99_ms"] <= extra["sample_wait_max_ms"]
    text = "\n".join(report(tmp_path))
    assert "loop period p50" in text and "bus load" in text and "round trip" in text
    assert "work per step p50" in text and "wait for the plant's sample after wake-up" in text
    assert (f"SCHED_FIFO {applied}" if applied else "normal scheduling") in text
    flown = read_csv(tmp_path / "autopilot.csv")
    assert flown["off_track"][-1] < flown["off_track"][0]


class Bench:
    """Hub + plant + autopilot started one by one, so a test can kill and restart them."""

    def __init__(self, tmp_path: Path, lockstep: bool, duration: float = 600.0) -> None:
        self.run_dir = tmp_path
        self.scenario = tmp_path / "scenario.json"
        self.scenario.write_text(json.dumps(case_to_scenario(helix_case())))
        self.fleet = Fleet(tmp_path)
        self.url = start_hub(self.fleet)
        self.args = Namespace(run_dir=tmp_path, log_level="INFO", lockstep=lockstep, speedup=1.0,
                              duration=duration, can_fd=True, no_rerun=True)

    def start(self, module: str):
        extra = ["--follow-scenario"] if module.startswith("autopilot") else []
        return self.fleet.start(module.split(".")[0] + f"-{len(self.fleet.children)}",
                                node_args(module, self.scenario, self.args, self.url) + extra)

    def wait_rows(self, name: str, rows: int, timeout: float = 30.0) -> None:
        path = self.run_dir / name
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if path.exists() and sum(1 for _ in path.open()) > rows:
                return
            time.sleep(0.05)
        raise AssertionError(f"{name} did not reach {rows} rows")

    def stop(self) -> None:
        self.fleet.stop()


def test_plant_killed_and_restarted_is_detected_and_control_resumes(tmp_path):
    bench = Bench(tmp_path, lockstep=False)
    try:
        plant = bench.start("plant.process")
        autopilot = bench.start("autopilot.process")
        bench.wait_rows("autopilot.csv", 50)
        plant.proc.send_signal(signal.SIGKILL)
        plant.proc.wait()
        time.sleep(0.5)
        bench.start("plant.process")
        rows_before = sum(1 for _ in (tmp_path / "autopilot.csv").open())
        bench.wait_rows("autopilot.csv", rows_before + 20)  # control resumed (however slow the start)
        autopilot.proc.send_signal(signal.SIGTERM)
        autopilot.proc.wait(10)
    finally:
        bench.stop()
    stats = json.loads((tmp_path / "autopilot_stats.json").read_text())["extra"]
    assert stats["plant_restarts"] == 1  # the new plant's counters start again at 0
    # detected on the 3rd control tick without state (2.5 periods of 20 ms) on a quiet machine; a
    # loaded one stalls deliveries for 50-150 ms now and then (losses of their own) and may
    # schedule the loop late: the bound is what a ground station needs, not the machine's speed
    assert stats["plant_lost_events"] >= 1
    assert min(stats["plant_lost_detect_ms"]) < 1000.0
    assert stats["zero_force_commands"] > 5       # zero forces while the plant was away
    assert sum(1 for _ in (tmp_path / "autopilot.csv").open()) > rows_before + 20  # control resumed


def test_autopilot_killed_makes_the_plant_zero_its_actuators_within_the_timeout(tmp_path):
    bench = Bench(tmp_path, lockstep=False)
    try:
        bench.start("plant.process")
        autopilot = bench.start("autopilot.process")
        bench.wait_rows("plant.csv", 100)  # the plant flushes its log every 500 rows
        time.sleep(1.0)
        autopilot.proc.send_signal(signal.SIGKILL)
        time.sleep(1.5)
    finally:
        bench.stop()
    plant = read_csv(tmp_path / "plant.csv")
    commanded = np.nonzero(plant["command_counter"] >= 0)[0]
    last_command = commanded[-1]
    zeros = plant[last_command + 1:]
    assert len(zeros) > 20
    assert np.all(zeros["tau_u"] == 0) and np.all(zeros["tau_q"] == 0) and np.all(zeros["tau_r"] == 0)
    # the first zeroed step comes at most command_timeout (0.1 s) + one period after the last command
    assert zeros["t"][0] - plant["t"][last_command] <= 0.1 + 0.02 + 1e-9


def test_hub_restart_both_nodes_reconnect_and_the_lockstep_run_completes(tmp_path):
    bench = Bench(tmp_path, lockstep=True, duration=30.0)
    try:
        plant = bench.start("plant.process")
        autopilot = bench.start("autopilot.process")
        bench.wait_rows("autopilot.csv", 200)
        hub = bench.fleet.children[0]
        port = bench.url.rsplit(":", 1)[-1].strip("/")
        hub.proc.send_signal(signal.SIGKILL)
        hub.proc.wait()
        time.sleep(0.5)
        restarted = bench.fleet.start("hub-2", ["-m", "tools.hub", "--port", port], capture_stdout=True)
        assert restarted.proc.stdout is not None and "listening" in restarted.proc.stdout.readline()
        autopilot.proc.wait(60)
        plant.proc.wait(10)
    finally:
        bench.stop()
    flown = read_csv(tmp_path / "autopilot.csv")
    assert flown["t"][-1] == pytest.approx(30.0)
    np.testing.assert_array_equal(np.diff(flown["t"]) > 0, True)  # no step lost or repeated
    assert len(flown) == round(30.0 / 0.02) + 1


def test_garbage_and_truncated_frames_on_the_bus_are_counted_and_ignored(tmp_path):
    bench = Bench(tmp_path, lockstep=True, duration=20.0)
    try:
        plant = bench.start("plant.process")
        autopilot = bench.start("autopilot.process")
        bench.wait_rows("autopilot.csv", 100)
        with can.Bus(interface="remote", channel=bench.url, receive_own_messages=False) as intruder:
            rng = np.random.default_rng(5)
            good = encode_state("fd", 0, 0.0, [0.0] * 10)[0]
            for i in range(300):
                kind = i % 3
                if kind == 0:    # random id and bytes
                    msg = can.Message(arbitration_id=int(rng.integers(0, 0x7FF)), data=rng.bytes(8),
                                      is_extended_id=False)
                elif kind == 1:  # a state frame cut short
                    msg = can.Message(arbitration_id=good.arbitration_id, data=good.data[:20], is_fd=True,
                                      is_extended_id=False)
                else:            # a state frame with NaN payload
                    data = bytearray(good.data)
                    data[16:20] = b"\x00\x00\xc0\x7f"
                    msg = can.Message(arbitration_id=good.arbitration_id, data=bytes(data), is_fd=True,
                                      is_extended_id=False)
                intruder.send(msg)
        autopilot.proc.wait(60)
        plant.proc.wait(10)
    finally:
        bench.stop()
    stats = json.loads((tmp_path / "autopilot_stats.json").read_text())
    assert stats["frames_rejected"] >= 150
    assert json.loads((tmp_path / "plant_stats.json").read_text())["frames_rejected"] >= 50
    flown = read_csv(tmp_path / "autopilot.csv")
    assert flown["t"][-1] == pytest.approx(20.0) and len(flown) == 1001
