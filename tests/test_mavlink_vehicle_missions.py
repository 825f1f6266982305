"""The MAVLink vehicle's mission protocol over real UDP sockets, with pymavlink clients and, when
installed, real MAVProxy (docs/mavlink-clients.md R4-R6)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import MissionStart
from autopilot.mission import ned_to_geodetic
from autopilot.modes import Mode
from tests import vehicle_session as vs
from tools.flow_clients import MAVPROXY
from tools.ports import free_udp_port

ardusub = vs.ardusub  # the fixture


def test_helix_mission_uploads_downloads_bit_exact_and_persists(tmp_path: Path) -> None:
    running = vs.Running(tmp_path)
    try:
        conn = running.client()
        items = vs.wpl_items("helix.waypoints")
        items[1].z = math.nan  # as MAVSDK's DO_CHANGE_SPEED
        assert vs.upload(conn, items).type == mavlink.MAV_MISSION_ACCEPTED
        assert (tmp_path / "mission.json").exists()
        back = vs.download(conn, pipelined=True)
        assert [vs.bits(m) for m in back] == [vs.bits(m) for m in items]
        assert math.isnan(back[1].z) and math.isnan(back[3].param4)
        assert [m.current for m in back] == [0, 0, 1, 0]
        plan = running.call(lambda v: v.plan((90.0, -5.0, 55.0)))
        assert plan.speeds == (4.5,) and plan.segments[0].radius == 80.0
    finally:
        running.close()
    again = vs.Running(tmp_path)  # a restart loads the acknowledged mission
    try:
        assert [vs.bits(m) for m in vs.download(again.client(), pipelined=False)] == [
            vs.bits(m) for m in items]
    finally:
        again.close()


def test_rejected_upload_keeps_the_old_mission(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    vs.upload(conn, vs.wpl_items("helix.waypoints"))
    bad = vs.wpl_items("helix.waypoints")
    bad[3].param3 = math.nan
    ack = vs.upload(conn, bad)
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM3
    text = vs.wait_for(conn, "STATUSTEXT", lambda m: "radius" in m.text)
    assert "mission item 3" in text.text
    assert vs.download(conn)[3].param3 == 80.0


def test_set_current_and_progress_are_streamed(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    vs.upload(conn, vs.wpl_items("helix.waypoints"))
    conn.mav.mission_set_current_send(1, 1, 3)  # MAVSDK
    assert vs.wait_for(conn, "MISSION_CURRENT", lambda m: m.seq == 3, timeout=0.5) is not None
    assert vs.command(conn, 224, 2.0).result == vs.ACCEPTED  # MAVProxy `wp set 2`
    assert vs.wait_for(conn, "MISSION_CURRENT", lambda m: m.seq == 2, timeout=0.5) is not None
    assert vs.command(conn, 400, 1.0).result == vs.ACCEPTED
    assert vs.command(conn, 300).result == vs.ACCEPTED
    ardusub.call(lambda v: v.item_reached(2))
    assert vs.wait_for(conn, "MISSION_ITEM_REACHED").seq == 2
    ardusub.call(lambda v: v.set_current_item(3))
    assert vs.wait_for(conn, "MISSION_CURRENT", lambda m: m.seq == 3 and m.mission_state == 3,
                    timeout=0.5) is not None
    ardusub.call(lambda v: v.mission_finished())
    done = vs.wait_for(conn, "MISSION_CURRENT", lambda m: m.mission_state == 5, timeout=0.5)
    assert done.seq == 3
    assert vs.heartbeat_after(conn, lambda m: m.custom_mode == 16) is not None  # POSHOLD (R3.4)


def test_clear_all_is_acknowledged(ardusub: vs.Running) -> None:
    conn = ardusub.client()
    vs.upload(conn, vs.wpl_items("line.waypoints"))
    conn.mav.mission_clear_all_send(1, 1, 0)
    assert vs.wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    conn.mav.mission_request_list_send(1, 1, 0)
    assert vs.wait_for(conn, "MISSION_COUNT").count == 0



@pytest.mark.parametrize("period", [None, 0.02], ids=["poll-wait", "poll-50Hz"])
def test_upload_and_download_of_100_items_wall_time(tmp_path: Path,
                                                    period: float | None) -> None:
    running = vs.Running(tmp_path, period=period)
    try:
        _upload_download_100(running, "poll(wait=5 ms)" if period is None else "poll() at 50 Hz")
    finally:
        running.close()


def _upload_download_100(running: vs.Running, how: str) -> None:
    conn = running.client()
    items = []
    for seq in range(100):
        lat, lon = ned_to_geodetic(10.0 * seq, 5.0 * (seq % 2), vs.HOME)
        items.append(mavlink.MAVLink_mission_item_int_message(
            1, 1, seq, 3, 16, int(seq == 0), 1, 0.0, 2.0, 0.0, math.nan, round(lat * 1e7),
            round(lon * 1e7), -10.0 - seq * 0.5, 0))
    start = time.perf_counter()
    assert vs.upload(conn, items, timeout=20.0).type == mavlink.MAV_MISSION_ACCEPTED
    uploaded = time.perf_counter()
    back = vs.download(conn, pipelined=False, timeout=20.0)
    done = time.perf_counter()
    assert [vs.bits(m) for m in back] == [vs.bits(m) for m in items]
    print(f"\n100 items over loopback, {how}: upload {uploaded - start:.3f} s, "
          f"download {done - uploaded:.3f} s (one request at a time)")
    assert uploaded - start < 8.0 and done - uploaded < 8.0


# --------------------------------------------------------------------------- params, FTP (R8)



class MavproxyOnStdin:
    """Real MAVProxy listening on a free UDP port, driven on its stdin; its output is collected."""

    def __init__(self, cwd: Path) -> None:
        self.port = free_udp_port()
        self.proc = subprocess.Popen(
            [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{self.port}", "--no-state",
             "--default-modules=link,wp,ftp,param,arm,mode,misc,cmdlong"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            cwd=cwd, env=dict(os.environ, MAVLINK20="1"), bufsize=1)
        self.lines: list[str] = []
        threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True).start()

    def expect(self, text: str, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in list(self.lines)):
                return
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {text!r}; output:\n" + "".join(self.lines))

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def close(self) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed")
def test_real_mavproxy_loads_lists_arms_and_starts_the_helix(tmp_path: Path) -> None:
    """MAVProxy on stdin: `wp load` (QGC WPL with a helix), `wp list`, `arm throttle`,
    `mode auto`. MAVProxy always exits 1, so its output and the vehicle are judged."""
    mavproxy = MavproxyOnStdin(tmp_path)
    running = None
    try:
        mavproxy.expect("Waiting for heartbeat")
        running = vs.Running(tmp_path / "state", connections=[f"udpout:127.0.0.1:{mavproxy.port}"])
        mavproxy.expect("online system 1")
        mavproxy.expect("Received ")  # parameters, after the MAVFTP NAK fallback (R8)
        mavproxy.send(f"wp load {vs.EXAMPLES / 'helix.waypoints'}")
        mavproxy.expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        mavproxy.send("wp list")
        mavproxy.expect("18 3 43.0000000000 5.0000000000 -14.000000 p1=3.0 p2=0.0 p3=80.0")
        mavproxy.send("arm throttle")
        mavproxy.expect("Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
        mavproxy.send("mode auto")
        mavproxy.expect("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        mavproxy.expect("Mode AUTO")
        assert running.call(lambda v: (v.armed, v.mode, len(v.mission))) == (True, Mode.AUTO, 4)
        assert MissionStart(2, 3) in running.recorded()
        assert not any("fence breach" in line or "link 1 down" in line for line in mavproxy.lines)
    finally:
        mavproxy.close()
        if running is not None:
            running.close()
