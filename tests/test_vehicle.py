"""auv-vehicle, the vehicle that stays up for a ground station (tools/vehicle.py), run as a user
runs it: a subprocess, a ground station over MAVLink, Ctrl-C; and the .tlog it leaves behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from autopilot.param_store import ParamStore
from tests.can_support import child_env
from tools.ground_station import GroundStation
from tools.mission_files import read_mission, same_item
from tools.ports import free_udp_port

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "examples" / "helix.waypoints"






class Vehicle:
    """`auv-vehicle --lockstep` on free ports, its output read line by line."""

    def __init__(self, tmp_path: Path, state_dir: Path, name: str, *extra: str) -> None:
        self.gcs_port, self.vehicle_port = free_udp_port(), free_udp_port()
        self.run_dir = tmp_path / name
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.vehicle", "--lockstep", "--no-rerun", "--run-dir", str(self.run_dir),
             "--state-dir", str(state_dir), f"--mavlink=udpout:127.0.0.1:{self.gcs_port}",
             f"--mavlink=udpin:127.0.0.1:{self.vehicle_port}", *extra],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=child_env())
        self.lines: list[str] = []

    def wait_up(self, timeout: float = 60.0) -> None:
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line.rstrip())
            if line.startswith("Ctrl-C stops it"):
                return
        self.stop()
        pytest.fail(f"auv-vehicle did not come up: {self.lines} {self.proc.stderr.read()}")

    def children(self) -> list[int]:
        path = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children")
        return [int(p) for p in path.read_text().split()]

    def interrupt(self, sig: int = signal.SIGINT, timeout: float = 30.0) -> tuple[int, str, str]:
        self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=timeout)
        return self.proc.returncode, "\n".join(self.lines) + out, err

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate(timeout=10)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in Path(f"/proc/{pid}/status").read_text()


def fly_first_leg(gcs_port: int, items: list) -> None:
    """Upload `items` through a ground station on `gcs_port`, arm, start: the vehicle moves 10 m."""
    gcs = GroundStation(f"udpin:127.0.0.1:{gcs_port}", printer=lambda _text: None)
    try:
        gcs.wait_heartbeat(30.0)
        gcs.upload(items)
        gcs.arm()
        gcs.start_mission()
        start = gcs.recv(["LOCAL_POSITION_NED"], 5.0)
        deadline = time.monotonic() + 20.0
        moved = 0.0
        while time.monotonic() < deadline and moved < 10.0:
            msg = gcs.recv(["LOCAL_POSITION_NED"], 1.0)
            if msg is not None:
                moved = ((msg.x - start.x) ** 2 + (msg.y - start.y) ** 2) ** 0.5
        assert moved >= 10.0, "the vehicle did not fly the mission's first leg"
    finally:
        gcs.close()


def assert_tlog_holds_the_upload_and_the_flight(path: Path) -> None:
    """autopilot.tlog: the mission as the ground station uploaded it, and positions of a vehicle
    that flew more than 5 m, stamped with wall-clock UNIX time in order."""
    tlog = mavutil.mavlink_connection(str(path))
    uploaded, positions = {}, []
    while (msg := tlog.recv_match(type=["MISSION_ITEM_INT", "GLOBAL_POSITION_INT"])) is not None:
        if msg.get_type() == "MISSION_ITEM_INT" and msg.get_srcSystem() == 255:
            uploaded[msg.seq] = msg
        elif msg.get_type() == "GLOBAL_POSITION_INT" and msg.get_srcSystem() == 1:
            positions.append((msg.lat, msg.lon, msg.relative_alt, tlog.timestamp))
    assert sorted(uploaded) == [0, 1, 2, 3]  # the mission as the ground station uploaded it
    assert [(m.command, m.x) for m in (uploaded[1], uploaded[3])] == [(178, 0), (18, 430000000)]
    (lat0, lon0, *_), (lat1, lon1, *_) = positions[0], positions[-1]
    assert len(positions) > 3 and abs(lat1 - lat0) + abs(lon1 - lon0) > 500  # 1e-7 deg: it flew > 5 m
    stamps = [p[3] for p in positions]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 600  # wall-clock UNIX time


def test_the_vehicle_stays_up_is_flown_stops_on_ctrl_c_and_keeps_its_mission_across_a_restart(tmp_path) -> None:
    state = tmp_path / "state"
    items = read_mission(MISSION)
    first = Vehicle(tmp_path, state, "first", "--param", "NAV_SPEED=4.0")
    try:
        first.wait_up()
        text = "\n".join(first.lines)
        assert f"mavproxy.py --master=udpin:127.0.0.1:{first.gcs_port}" in text
        assert f'udpin://127.0.0.1:{first.gcs_port}' in text  # MAVSDK
        assert "QGroundControl" in text and str(state) in text
        children = first.children()
        assert len(children) == 3  # hub, plant, autopilot
        fly_first_leg(first.gcs_port, items)
        code, out, err = first.interrupt()
        assert code == 0, err
        assert "stopped (SIGINT)" in out and not [pid for pid in children if alive(pid)]
        assert f"wrote {first.run_dir / 'autopilot.tlog'}" in out
    finally:
        first.stop()
    assert_tlog_holds_the_upload_and_the_flight(first.run_dir / "autopilot.tlog")

    extra_port = free_udp_port()
    second = Vehicle(tmp_path, state, "second", "--out", f"127.0.0.1:{extra_port}")
    try:
        second.wait_up()
        gcs = GroundStation(f"udpin:127.0.0.1:{extra_port}", printer=lambda _text: None)  # a second station
        try:
            gcs.wait_heartbeat(30.0)
            kept = gcs.download()
            gcs.conn.mav.param_request_read_send(1, 1, b"NAV_SPEED", -1)
            value = gcs.recv(["PARAM_VALUE"], 10.0)
        finally:
            gcs.close()
        assert len(kept) == len(items) and all(same_item(a, b, 1e-6) for a, b in zip(kept[1:], items[1:]))
        assert value is not None and value.param_id == "NAV_SPEED" and value.param_value == pytest.approx(4.0)
        code, out, err = second.interrupt(signal.SIGTERM)  # as a service manager stops it
        assert code == 0 and "stopped (SIGTERM)" in out, err
    finally:
        second.stop()


def test_a_child_that_dies_is_named_with_the_end_of_its_log_and_the_vehicle_exits_1(tmp_path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    ParamStore(state).set("NAV_SPEED", 4.0)
    (state / "notes.txt").write_text("mine")
    vehicle = Vehicle(tmp_path, state, "run", "--wipe")
    try:
        vehicle.wait_up()
        assert not (state / ParamStore.FILENAME).exists()  # -w forgot the parameters...
        assert (state / "notes.txt").read_text() == "mine"  # ...and nothing else
        hub, plant, autopilot = vehicle.children()
        os.kill(plant, signal.SIGKILL)
        _, err = vehicle.proc.communicate(timeout=30)
        assert vehicle.proc.returncode == 1
        first = err.splitlines()[0]
        assert first.startswith("auv-vehicle: plant was killed by SIGKILL; the end of ") and "plant.log" in first
        assert not alive(hub) and not alive(autopilot)
    finally:
        vehicle.stop()


@pytest.mark.parametrize(("argv", "first_line"), [
    (["--param", "NAV_SPEED=abc"], "auv-vehicle: --param NAV_SPEED: 'abc' is not a number"),
    (["--speedup", "0"], "auv-vehicle: argument --speedup: must be a finite number > 0, got '0'"),
    (["--speedup", "-2"], "auv-vehicle: argument --speedup: must be a finite number > 0, got '-2'"),
    (["--run-dir", "/proc/no/such"], "auv-vehicle: --run-dir /proc/no/such: cannot create or write it"),
    (["--can-interface", "virtual"], "auv-vehicle: --can-interface virtual: python-can's virtual bus exists "
                                     "inside one process"),
    (["--home", "43,5"], "auv-vehicle: --home expects LAT,LON,ALT"),
])
def test_bad_options_are_one_line_naming_the_option_and_exit_2_before_anything_starts(argv, first_line,
                                                                                        tmp_path) -> None:
    done = subprocess.run([sys.executable, "-m", "tools.vehicle", "--state-dir", str(tmp_path / "s"), *argv],
                          capture_output=True, text=True, cwd=ROOT, env=child_env(), timeout=60)
    assert done.returncode == 2
    assert done.stderr.splitlines()[0].startswith(first_line), done.stderr
    assert not (tmp_path / "s").exists()  # refused before anything was made or started
