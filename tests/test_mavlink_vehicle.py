"""The MAVLink vehicle end to end over real UDP sockets on 127.0.0.1, with pymavlink clients
and, when installed, real MAVProxy (docs/mavlink-clients.md R1-R9, R11).

The control loop is not part of this module: a small thread stands in for it, calling
`update_telemetry` and `poll` as the loop does, and runs the test's calls to the vehicle
in that same thread (the vehicle is single-threaded by design).
"""

from __future__ import annotations

import hashlib
import math
import os
import queue
import random
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"  # pymavlink.mavutil picks its wire protocol from this
from pymavlink import mavutil, mavwp  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

mavutil.set_dialect("ardupilotmega")  # MAVLink 2 clients even if mavutil was imported before

from autopilot.mavlink_vehicle import (  # noqa: E402
    TEXT_BURST,
    TEXT_RATE,
    ArmedChanged,
    MavlinkVehicle,
    MissionStart,
    ModeChanged,
    ParamChanged,
    TelemetrySnapshot,
)
from autopilot.mission import Home, ned_to_geodetic  # noqa: E402
from autopilot.modes import Mode  # noqa: E402
from autopilot.params import Gains  # noqa: E402
from link.mavlink.signing import enable_outgoing  # noqa: E402
from tests.stations import RawStation  # noqa: E402
from tests.support.clock import FakeClock  # noqa: E402

HOME = Home(43.0, 5.0, 0.0)
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SNAPSHOT = TelemetrySnapshot(time=0.0, x=90.0, y=-5.0, z=55.0, theta=0.02, psi=3 * math.pi / 4,
                             u=3.0, v=0.1, w=-0.05, q=0.01, r=-0.02, speed_d=4.5, theta_d=0.03,
                             psi_d=2.4, cross_track=1.25, vertical_track=-0.5, wp_dist=42.0,
                             tau_u=1000.0, tau_q=-2500.0, tau_r=5000.0)
ACCEPTED, DENIED, UNSUPPORTED = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                                 mavlink.MAV_RESULT_UNSUPPORTED)
PX4_AUTO_MISSION = 4 << 16 | 4 << 24
PX4_AUTO_LOITER = 4 << 16 | 3 << 24


class Running:
    """A vehicle polled by a thread at about 200 Hz, as the control loop would."""

    def __init__(self, state_dir: Path, identity: str = "ardusub",
                 connections: list[str] | None = None,
                 snapshot: TelemetrySnapshot | None = SNAPSHOT,
                 period: float | None = None) -> None:
        """period None: poll(wait=5 ms), handling input as it arrives; else poll() without
        waiting once per `period` seconds, as a fixed-rate loop that sleeps in between."""
        self.period = period
        self.vehicle = MavlinkVehicle(connections or ["udpin:127.0.0.1:0"], identity=identity,
                                      state_dir=state_dir, home=HOME)
        address = self.vehicle.local_addresses[0]
        self.port = address[1] if address else None
        self.snapshot = snapshot
        self.events: list[Any] = []
        self._calls: queue.Queue = queue.Queue()
        self._stop = threading.Event()
        self._clients: list[Any] = []
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.snapshot is not None:
                self.vehicle.update_telemetry(self.snapshot)
            if self.period is None:
                self.events.extend(self.vehicle.poll(wait=0.005))
            else:
                self.events.extend(self.vehicle.poll())
                time.sleep(self.period)
            while not self._calls.empty():
                fn, box = self._calls.get()
                box.put(fn(self.vehicle))

    def recorded(self) -> list[Any]:
        """Events returned by every poll so far (read in the polling thread, so a message
        the test has received comes with the events of the poll that sent it)."""
        return self.call(lambda v: list(self.events))

    def call(self, fn: Callable[[MavlinkVehicle], Any]) -> Any:
        """Run fn(vehicle) in the polling thread and return its result."""
        box: queue.Queue = queue.Queue()
        self._calls.put((fn, box))
        return box.get(timeout=5)

    def client(self, sysid: int = 255, compid: int = 190) -> Any:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}",
                                          source_system=sysid, source_component=compid)
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self._clients.append(conn)
        assert wait_for(conn, "HEARTBEAT") is not None
        return conn

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for conn in self._clients:
            conn.close()
        self.vehicle.close()
        assert self.vehicle.stats["handler_errors"] == 0


@pytest.fixture
def ardusub(tmp_path: Path):
    running = Running(tmp_path, "ardusub")
    yield running
    running.close()


@pytest.fixture
def generic(tmp_path: Path):
    running = Running(tmp_path, "generic")
    yield running
    running.close()


def wait_for(conn: Any, kind: str | list[str], pred: Callable[[Any], bool] = lambda m: True,
             timeout: float = 2.0) -> Any:
    """The next message of `kind` from the vehicle (sysid 1, compid 1) satisfying pred."""
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type=kind, blocking=True, timeout=remaining)
        if msg is not None and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 1) \
                and pred(msg):
            return msg
    return None


def command(conn: Any, cmd: int, *params: float, target: tuple[int, int] = (1, 1),
            timeout: float = 2.0) -> Any:
    """Send COMMAND_LONG and return its COMMAND_ACK (None if there is none)."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target[0], target[1], cmd, 0, *p)
    return wait_for(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout)


def heartbeat_after(conn: Any, pred: Callable[[Any], bool], timeout: float = 2.0) -> Any:
    return wait_for(conn, "HEARTBEAT", pred, timeout)


def as_int_item(wp: Any) -> Any:
    """A QGC WPL item (float MISSION_ITEM) as MISSION_ITEM_INT, the way MAVProxy converts it."""
    has_location = mavlink.enums["MAV_CMD"][wp.command].has_location
    x, y = (round(wp.x * 1e7), round(wp.y * 1e7)) if has_location else (int(wp.x), int(wp.y))
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, wp.seq, wp.frame, wp.command, wp.current, wp.autocontinue, wp.param1, wp.param2,
        wp.param3, wp.param4, x, y, wp.z, 0)


def wpl_items(name: str, home_item: bool = True) -> list[Any]:
    """The items of an example file. `home_item=False` drops its item 0 (ArduPilot's home, at
    the surface) and renumbers, as a PX4-style (generic) mission has none: flown, that surface
    point would start a dive steeper than MIS_MAX_ELEV, which the vehicle refuses."""
    loader = mavwp.MAVWPLoader()
    loader.load(str(EXAMPLES / name))
    items = [as_int_item(loader.wp(i)) for i in range(loader.count())]
    if not home_item:
        items = items[1:]
        for seq, item in enumerate(items):
            item.seq = seq
    return items


def upload(conn: Any, items: list[Any], timeout: float = 5.0) -> Any:
    """Upload as MAVSDK does: one MISSION_ITEM_INT per MISSION_REQUEST_INT; returns the ACK."""
    conn.mav.mission_count_send(1, 1, len(items), 0)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = wait_for(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=1.0)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            return msg
        assert (msg.target_system, msg.target_component) == (conn.mav.srcSystem,
                                                              conn.mav.srcComponent)
        item = items[msg.seq]
        item.target_system, item.target_component = 1, 1
        conn.mav.send(item)
    raise AssertionError("upload did not finish")


def download(conn: Any, pipelined: bool = True, timeout: float = 5.0) -> list[Any]:
    """Download; pipelined requests every item at once (as MAVProxy does, up to 5 at once)."""
    conn.mav.mission_request_list_send(1, 1, 0)
    count = wait_for(conn, "MISSION_COUNT").count
    got: dict[int, Any] = {}
    pending = list(range(count))
    deadline = time.monotonic() + timeout
    while pending and time.monotonic() < deadline:
        batch = pending if pipelined else pending[:1]
        for seq in batch:
            conn.mav.mission_request_int_send(1, 1, seq, 0)
        for _ in batch:
            msg = wait_for(conn, "MISSION_ITEM_INT", timeout=1.0)
            if msg is not None:
                got[msg.seq] = msg
        pending = [s for s in range(count) if s not in got]
    assert not pending, f"items {pending} never arrived"
    return [got[s] for s in range(count)]


def bits(msg: Any) -> tuple:
    return (msg.seq, msg.frame, msg.command, msg.autocontinue, msg.x, msg.y, msg.mission_type,
            *(struct.pack("<f", getattr(msg, f)) for f in ("param1", "param2", "param3",
                                                          "param4", "z")))


# --------------------------------------------------------------------------- injected clock

def clocked_vehicle(tmp_path: Path, **options: Any) -> tuple[MavlinkVehicle, RawStation, FakeClock]:
    """A vehicle on the injected clock, polled by the test itself, and a station talking to it."""
    clock = FakeClock()
    vehicle = MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=tmp_path, home=HOME, clock=clock, **options)
    return vehicle, RawStation(vehicle.local_addresses[0][1]), clock


def _deliver(vehicle: MavlinkVehicle, station: RawStation, *msgs: Any) -> list[Any]:
    """Send `msgs`, let the vehicle poll them, and return what it sent back."""
    for msg in msgs:
        station.send(msg)
    time.sleep(0.05)  # let the datagrams land
    vehicle.poll()
    return station.received()


def _texts(received: list[Any]) -> list[str]:
    return [m.text for m in received if m.get_type() == "STATUSTEXT"]


def test_stream_rates_follow_the_injected_clock(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        station.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        time.sleep(0.05)  # let the datagram land; no other waiting: time is the fake clock's
        for step in range(101):  # 5 s of 20 Hz polls
            clock.t = 1000.0 + 0.05 * step
            vehicle.update_telemetry(SNAPSHOT)
            vehicle.poll()
        kinds = [m.get_type() for m in station.received()]
        assert kinds.count("HEARTBEAT") == 6  # t = 0, 1, ..., 5 s
        assert kinds.count("SYS_STATUS") == 6
        assert kinds.count("ATTITUDE") == 51  # 10 Hz
        assert kinds.count("GLOBAL_POSITION_INT") == 26  # 5 Hz
        assert "HOME_POSITION" not in kinds  # on request only
    finally:
        station.close()
        vehicle.close()


def test_statustext_below_critical_is_rate_limited_and_the_suppressed_count_announced(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        _deliver(vehicle, station, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # and its first heartbeat
        for n in range(100):  # a burst of refusals, all at one instant
            vehicle.statustext(mavlink.MAV_SEVERITY_WARNING, f"refused {n}")
        texts = _texts(station.received())
        assert texts == [f"refused {n}" for n in range(TEXT_BURST)]
        assert vehicle.stats["statustext_suppressed"] == 100 - TEXT_BURST
        vehicle.statustext(mavlink.MAV_SEVERITY_CRITICAL, "depth limit")  # never held back
        texts = _texts(station.received())
        assert texts == [f"{100 - TEXT_BURST} messages suppressed (rate limit)", "depth limit"]
        clock.t += 1.0  # one second (seen by the next poll) refills TEXT_RATE tokens
        vehicle.poll()
        for n in range(int(TEXT_RATE) + 5):
            vehicle.statustext(mavlink.MAV_SEVERITY_INFO, f"later {n}")
        clock.t += 1.0
        vehicle.poll()
        vehicle.statustext(mavlink.MAV_SEVERITY_INFO, "after")
        texts = _texts(station.received())
        assert texts == [f"later {n}" for n in range(int(TEXT_RATE))] + ["5 messages suppressed (rate limit)", "after"]
        assert vehicle.stats["statustext_suppressed"] == 100 - TEXT_BURST + 5
    finally:
        station.close()
        vehicle.close()


def test_setup_signing_is_honoured_only_when_signed_with_the_current_key(tmp_path: Path) -> None:
    old, new = hashlib.sha256(b"old").digest(), hashlib.sha256(b"new").digest()
    vehicle, station, _ = clocked_vehicle(tmp_path, signing_key=old)
    setup = mavlink.MAVLink_setup_signing_message(1, 1, new, 0)
    try:
        _deliver(vehicle, station, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # allowed unsigned
        _deliver(vehicle, station, setup)
        assert vehicle.signing.key == old  # an unsigned request changes nothing
        assert vehicle.stats["signature_rejected"] == 1
        enable_outgoing(station.encoder, old)
        assert "signing key installed" in _texts(_deliver(vehicle, station, setup))
        assert vehicle.signing.key == new
        accepted = vehicle.signing.accepted
        _deliver(vehicle, station, mavlink.MAVLink_param_request_read_message(1, 1, b"GUI_KX", -1))
        assert vehicle.stats["signature_rejected"] == 2 and vehicle.signing.accepted == accepted  # old key now
        enable_outgoing(station.encoder, new)
        off = mavlink.MAVLink_setup_signing_message(1, 1, bytes(32), 0)
        assert "signing disabled" in _texts(_deliver(vehicle, station, off))
        assert vehicle.signing is None
    finally:
        station.close()
        vehicle.close()


def test_unsigned_setup_signing_installs_a_key_only_over_a_trusted_link(tmp_path: Path) -> None:
    key = hashlib.sha256(b"sesame").digest()
    for trusted, installed in (((), False), ((0,), True)):  # link 0: the vehicle's first connection
        vehicle, station, _ = clocked_vehicle(tmp_path, trusted_links=trusted)
        try:
            texts = _texts(_deliver(vehicle, station, mavlink.MAVLink_setup_signing_message(1, 1, key, 0)))
            assert (vehicle.signing is not None and vehicle.signing.key == key) == installed
            assert ("signing key installed" if installed else "SETUP_SIGNING refused: not signed with the "
                    "current key") in "".join(texts)  # long texts come in 50-character chunks
        finally:
            station.close()
            vehicle.close()


def test_with_signing_only_a_signed_gcs_heartbeat_keeps_the_gcs_failsafe_quiet(tmp_path: Path) -> None:
    key = hashlib.sha256(b"sesame").digest()
    vehicle, station, clock = clocked_vehicle(tmp_path, signing_key=key)
    gcs_heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
    try:
        received = _deliver(vehicle, station, gcs_heartbeat)
        assert "HEARTBEAT" in [m.get_type() for m in received]  # unsigned: it gets telemetry ...
        assert vehicle.last_gcs_heartbeat is None  # ... but no say in the failsafe
        enable_outgoing(station.encoder, key)
        clock.t += 1.0
        _deliver(vehicle, station, gcs_heartbeat)
        assert vehicle.last_gcs_heartbeat == clock.t
    finally:
        station.close()
        vehicle.close()


def test_a_snapshot_of_nans_never_breaks_poll(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    nan = math.nan
    try:
        station.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        time.sleep(0.05)
        for step in range(30):
            clock.t = 1000.0 + 0.1 * step
            vehicle.update_telemetry(TelemetrySnapshot(clock.t, nan, nan, nan, nan, nan, nan,
                                                       nan, nan, nan, nan, tau_u=nan,
                                                       tau_q=math.inf, tau_r=-math.inf))
            vehicle.poll()
        kinds = [m.get_type() for m in station.received()]
        assert kinds.count("HEARTBEAT") == 3 and "ATTITUDE" in kinds
        assert "GLOBAL_POSITION_INT" not in kinds  # no position, no message
        assert vehicle.stats["handler_errors"] == 0
    finally:
        station.close()
        vehicle.close()


def test_a_corrupt_state_file_is_announced(tmp_path: Path) -> None:
    (tmp_path / "mission.json").write_text('{"schema": "auv-autopilot/mission", "payl')
    vehicle, station, _ = clocked_vehicle(tmp_path)
    try:
        texts = _texts(_deliver(vehicle, station, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)))
        assert any("mission.json" in t for t in texts), texts
        assert len(vehicle.mission) == 0 and list(tmp_path.glob("mission.json.corrupt-*"))
    finally:
        station.close()
        vehicle.close()


# --------------------------------------------------------------------------- identity (R1)

@pytest.mark.parametrize(("identity", "autopilot", "manual"),
                         [("ardusub", 3, 19), ("generic", 0, 1 << 16)])
def test_heartbeat_announces_a_submarine_autopilot_on_mavlink2(tmp_path: Path, identity: str,
                                                               autopilot: int,
                                                               manual: int) -> None:
    running = Running(tmp_path, identity)
    try:
        conn = running.client()
        hb = wait_for(conn, "HEARTBEAT")
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert (hb.type, hb.autopilot, hb.mavlink_version) == (12, autopilot, 3)
        assert hb.base_mode == mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert hb.custom_mode == manual
        assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame
        # (the 1 Hz rate is checked against the injected clock above)
    finally:
        running.close()


def test_arming_is_acked_to_the_sender_and_shown_in_an_extra_heartbeat(ardusub: Running) -> None:
    conn = ardusub.client()
    ack = command(conn, 400, 1.0)
    sent = time.monotonic()
    assert (ack.result, ack.target_system, ack.target_component) == (ACCEPTED, 255, 190)
    hb = heartbeat_after(conn, lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and time.monotonic() - sent < 0.5  # not the 1 Hz one (R1.3)
    assert ardusub.call(lambda v: v.armed)
    ack = command(conn, 400, 0.0, target=(1, 0))  # MAVProxy disarms with compid 0 (R1.7)
    assert ack.result == ACCEPTED
    assert heartbeat_after(conn, lambda m: not m.base_mode & 128) is not None
    assert [e for e in ardusub.recorded() if isinstance(e, ArmedChanged)] == [
        ArmedChanged(True), ArmedChanged(False)]


def test_arm_with_nan_is_denied_and_does_not_arm(generic: Running) -> None:
    conn = generic.client(245, 190)  # MAVSDK sends NaN for unused params under GENERIC
    ack = command(conn, 400, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                  math.nan)
    assert (ack.result, ack.target_system, ack.target_component) == (DENIED, 245, 190)
    text = wait_for(conn, "STATUSTEXT")
    assert "param1" in text.text
    assert not generic.call(lambda v: v.armed)
    ack = command(conn, 400, 1.0, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == ACCEPTED


def test_arming_is_refused_while_the_loop_reports_not_ready(tmp_path: Path) -> None:
    running = Running(tmp_path, snapshot=TelemetrySnapshot(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
                                                           prearm_ok=False,
                                                           prearm_reason="depth sensor"))
    try:
        conn = running.client()
        sys_status = wait_for(conn, "SYS_STATUS")
        assert not sys_status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert command(conn, 400, 1.0).result == DENIED
        assert "depth sensor" in wait_for(conn, "STATUSTEXT").text
        assert command(conn, 400, 1.0, 21196.0).result == ACCEPTED  # forced
    finally:
        running.close()


# --------------------------------------------------------------------------- modes (R3)

def test_modes_under_ardusub_identity(ardusub: Running) -> None:
    conn = ardusub.client()
    assert command(conn, 176, 1.0, 3.0).result == DENIED  # no mission
    assert upload(conn, wpl_items("helix.waypoints")).type == mavlink.MAV_MISSION_ACCEPTED
    assert command(conn, 176, 1.0, 3.0).result == DENIED  # AUTO while disarmed (R3.4)
    assert "arm first" in wait_for(conn, "STATUSTEXT", lambda m: "AUTO" in m.text).text
    assert command(conn, 400, 1.0).result == ACCEPTED
    assert command(conn, 176, 1.0, 3.0).result == ACCEPTED  # MAVProxy `mode auto`
    assert heartbeat_after(conn, lambda m: m.custom_mode == 3) is not None
    assert MissionStart(2, 3) in ardusub.recorded()
    assert command(conn, 176, 1.0, 1.0).result == DENIED  # ACRO is not a mode of this vehicle
    conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 16)  # SET_MODE (R3.5)
    ack = wait_for(conn, "COMMAND_ACK", lambda m: m.command == 11)
    assert (ack.result, ack.target_system) == (ACCEPTED, 255)
    assert heartbeat_after(conn, lambda m: m.custom_mode == 16) is not None
    conn.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_DECODE_POSITION_SAFETY, 1)  # safetyon
    assert wait_for(conn, "COMMAND_ACK", lambda m: m.command == 11).result == DENIED
    assert command(conn, 176, 1.0, 3.0).result == ACCEPTED  # back to AUTO
    assert command(conn, 400, 0.0).result == ACCEPTED  # disarm leaves AUTO (R3.4)
    hb = heartbeat_after(conn, lambda m: not m.base_mode & 128)
    assert hb.custom_mode == 19
    assert ardusub.call(lambda v: v.mode) is Mode.MANUAL


def test_modes_under_generic_identity_use_the_px4_layout(generic: Running) -> None:
    conn = generic.client(245, 190)
    assert command(conn, 176, 1.0, 4.0, 4.0).result == DENIED  # no mission yet
    assert upload(conn, wpl_items("helix.waypoints", home_item=False)).type == mavlink.MAV_MISSION_ACCEPTED
    # MAVSDK start_mission while disarmed: DO_SET_MODE(1, 4, 4)
    assert command(conn, 176, 1.0, 4.0, 4.0).result == ACCEPTED
    hb = heartbeat_after(conn, lambda m: m.custom_mode == PX4_AUTO_MISSION)
    assert not hb.base_mode & 128
    assert MissionStart(1, 2) in generic.recorded()  # generic: no home item; 0 is DO_CHANGE_SPEED
    # MAVSDK hold before arming: DO_SET_MODE(1, 4, 3) while disarmed (R2.4)
    assert command(conn, 176, 1.0, 4.0, 3.0).result == ACCEPTED
    assert heartbeat_after(conn, lambda m: m.custom_mode == PX4_AUTO_LOITER) is not None
    # MAVProxy `mode auto` sends the ArduSub number 3: PX4 POSCTL, a hold here (R3.2)
    assert command(conn, 176, 1.0, 3.0, 0.0).result == ACCEPTED
    assert generic.call(lambda v: v.mode) is Mode.POSHOLD
    assert command(conn, 176, 1.0, 1.0, math.nan).result == ACCEPTED  # MANUAL, p3 unset
    assert heartbeat_after(conn, lambda m: m.custom_mode == 1 << 16) is not None
    assert command(conn, 176, 1.0, 4.0, 5.0).result == DENIED  # AUTO.RTL: not supported
    assert command(conn, 176, 0.0, 4.0, 4.0).result == DENIED  # no custom-mode flag
    modes = [e.mode for e in generic.recorded() if isinstance(e, ModeChanged)]
    assert modes == [Mode.AUTO, Mode.POSHOLD, Mode.MANUAL]


@pytest.mark.parametrize("identity", ["ardusub", "generic"])
def test_mission_start_works_under_both_identities(tmp_path: Path, identity: str) -> None:
    running = Running(tmp_path, identity)
    try:
        conn = running.client()
        generic = identity == "generic"
        assert upload(conn, wpl_items("line.waypoints", home_item=not generic)).type == mavlink.MAV_MISSION_ACCEPTED
        assert command(conn, 400, 1.0).result == ACCEPTED
        assert command(conn, 300, 0.0, 0.0).result == ACCEPTED  # pymavlink set_mode_auto()
        auto = 3 if identity == "ardusub" else PX4_AUTO_MISSION
        assert heartbeat_after(conn, lambda m: m.custom_mode == auto) is not None
        first, last = (1, 2) if generic else (2, 3)  # the first flown item (0 is DO_CHANGE_SPEED)
        assert MissionStart(first, last) in running.recorded()
        current = wait_for(conn, "MISSION_CURRENT", lambda m: m.mission_state == 3)
        assert current.seq == first
        assert command(conn, 300, 3.0, 2.0).result == DENIED  # first > last
    finally:
        running.close()


# --------------------------------------------------------------------------- commands (R2)

def test_every_command_is_acked_to_its_own_sender(ardusub: Running) -> None:
    mavproxy, mavsdk = ardusub.client(255, 230), ardusub.client(245, 190)
    for conn, ids in ((mavproxy, (255, 230)), (mavsdk, (245, 190))):
        for cmd, params, result in [
            (512, (148,), ACCEPTED),                 # REQUEST_MESSAGE AUTOPILOT_VERSION
            (410, (), ACCEPTED),                     # GET_HOME_POSITION
            (511, (245, 1e6), ACCEPTED),             # SET_MESSAGE_INTERVAL EXTENDED_SYS_STATE
            (178, (1.0, 3.0, -1.0), ACCEPTED),       # DO_CHANGE_SPEED
            (178, (1.0, 99.0, -1.0), DENIED),
            (224, (40.0,), DENIED),                  # DO_SET_MISSION_CURRENT: no such item
            (300, (), DENIED),                       # MISSION_START: no mission
            (65000, (), UNSUPPORTED),                # unknown command
        ]:
            ack = command(conn, cmd, *params)
            assert ack is not None, cmd
            assert (ack.result, ack.target_system, ack.target_component) == (result, *ids), cmd
    # COMMAND_INT is served the same way
    mavsdk.mav.command_int_send(1, 1, 0, 512, 0, 0, 148.0, 0, 0, 0, 0, 0, 0)
    assert wait_for(mavsdk, "COMMAND_ACK", lambda m: m.command == 512).result == ACCEPTED
    version = wait_for(mavsdk, "AUTOPILOT_VERSION")
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT  # R1.5
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2


def test_commands_for_another_system_or_component_are_ignored(ardusub: Running) -> None:
    conn = ardusub.client()
    assert command(conn, 400, 1.0, target=(7, 1), timeout=0.5) is None
    assert command(conn, 400, 1.0, target=(1, 2), timeout=0.5) is None
    assert not ardusub.call(lambda v: v.armed)
    assert command(conn, 400, 1.0, target=(0, 0)).result == ACCEPTED


def test_home_position_is_sent_on_both_kinds_of_request(ardusub: Running) -> None:
    conn = ardusub.client()
    assert command(conn, 410, target=(1, 0)).result == ACCEPTED  # MAVProxy: compid 0 (R1.6)
    home = wait_for(conn, "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (430000000, 50000000, 0)
    assert command(conn, 512, 242.0).result == ACCEPTED  # MAVSDK
    assert wait_for(conn, "HOME_POSITION") is not None


def test_message_intervals_follow_set_message_interval(ardusub: Running) -> None:
    conn = ardusub.client()
    assert command(conn, 511, 30.0, 20000.0).result == ACCEPTED  # ATTITUDE at 50 Hz
    assert command(conn, 511, 33.0, -1.0).result == ACCEPTED  # GLOBAL_POSITION_INT off
    assert command(conn, 511, 0.0, -1.0).result == DENIED  # heartbeat stays
    assert command(conn, 511, 0.0, 2e6).result == DENIED  # and stays at 1 Hz or faster
    assert command(conn, 511, 9999.0, 1e6).result == UNSUPPORTED
    conn.mav.command_long_send(1, 1, 510, 0, 30.0, 0, 0, 0, 0, 0, 0)
    assert wait_for(conn, "MESSAGE_INTERVAL", lambda m: m.message_id == 30).interval_us == 20000
    time.sleep(0.2)
    counts = {"ATTITUDE": 0, "GLOBAL_POSITION_INT": 0}
    end = time.monotonic() + 1.0
    while (remaining := end - time.monotonic()) > 0:
        msg = conn.recv_match(type=list(counts), blocking=True, timeout=remaining)
        if msg is not None:
            counts[msg.get_type()] += 1
    assert counts["ATTITUDE"] >= 30 and counts["GLOBAL_POSITION_INT"] == 0
    assert command(conn, 511, 33.0, 0.0).result == ACCEPTED  # back to the default
    assert wait_for(conn, "GLOBAL_POSITION_INT") is not None


def test_telemetry_carries_the_snapshot(ardusub: Running) -> None:
    conn = ardusub.client()
    s = SNAPSHOT
    pos = wait_for(conn, "GLOBAL_POSITION_INT")
    lat, lon = ned_to_geodetic(s.x, s.y, HOME)
    assert (pos.lat, pos.lon) == (round(lat * 1e7), round(lon * 1e7))
    assert pos.relative_alt == -55000 and pos.alt == -55000 and pos.hdg == 13500
    local = wait_for(conn, "LOCAL_POSITION_NED")
    assert (local.x, local.y, local.z) == (90.0, -5.0, 55.0)
    att = wait_for(conn, "ATTITUDE")
    assert abs(att.pitch - 0.02) < 1e-6 and abs(att.yaw - 3 * math.pi / 4) < 1e-6
    nav = wait_for(conn, "NAV_CONTROLLER_OUTPUT")
    assert abs(nav.xtrack_error - 1.25) < 1e-6 and nav.wp_dist == 42
    g = Gains()  # servo and throttle are scaled by the LIM_TAU_* defaults
    servo = wait_for(conn, "SERVO_OUTPUT_RAW")
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw) == tuple(
        round(1500 + 500 * tau / limit) for tau, limit in ((1000.0, g.tau_u_max), (-2500.0, g.tau_q_max),
                                                           (5000.0, g.tau_r_max)))
    act = wait_for(conn, "ACTUATOR_OUTPUT_STATUS")
    assert act.actuator[:3] == [1000.0, -2500.0, 5000.0] and act.active == 0b111
    hud = wait_for(conn, "VFR_HUD")
    assert hud.alt == -55.0 and hud.heading == 135 and hud.throttle == round(100 * 1000.0 / g.tau_u_max)
    status = wait_for(conn, "SYS_STATUS")
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE
    assert wait_for(conn, "EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
    assert wait_for(conn, "MISSION_CURRENT").mission_state == mavlink.MISSION_STATE_NO_MISSION


def test_udpout_reaches_a_listening_ground_station(tmp_path: Path) -> None:
    station = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                         source_component=190)
    port = station.port.getsockname()[1]
    running = Running(tmp_path, connections=[f"udpout:127.0.0.1:{port}"])
    try:
        assert wait_for(station, "HEARTBEAT") is not None  # it sends first, like SITL
        assert command(station, 400, 1.0).result == ACCEPTED  # the reply finds its way back
    finally:
        running.close()
        station.close()


def test_tcp_connection_is_parsed_as_a_stream(tmp_path: Path) -> None:
    probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    running = Running(tmp_path, connections=[f"tcpin:127.0.0.1:{port}"])
    station = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                         source_component=190)
    try:
        station.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert wait_for(station, "HEARTBEAT", timeout=3.0) is not None
        assert command(station, 400, 1.0).result == ACCEPTED
    finally:
        station.close()
        running.close()


# --------------------------------------------------------------------------- missions (R4-R6)

def test_helix_mission_uploads_downloads_bit_exact_and_persists(tmp_path: Path) -> None:
    running = Running(tmp_path)
    try:
        conn = running.client()
        items = wpl_items("helix.waypoints")
        items[1].z = math.nan  # as MAVSDK's DO_CHANGE_SPEED
        assert upload(conn, items).type == mavlink.MAV_MISSION_ACCEPTED
        assert (tmp_path / "mission.json").exists()
        back = download(conn, pipelined=True)
        assert [bits(m) for m in back] == [bits(m) for m in items]
        assert math.isnan(back[1].z) and math.isnan(back[3].param4)
        assert [m.current for m in back] == [0, 0, 1, 0]
        plan = running.call(lambda v: v.plan((90.0, -5.0, 55.0)))
        assert plan.speeds == (4.5,) and plan.segments[0].radius == 80.0
    finally:
        running.close()
    again = Running(tmp_path)  # a restart loads the acknowledged mission
    try:
        assert [bits(m) for m in download(again.client(), pipelined=False)] == [
            bits(m) for m in items]
    finally:
        again.close()


def test_rejected_upload_keeps_the_old_mission(ardusub: Running) -> None:
    conn = ardusub.client()
    upload(conn, wpl_items("helix.waypoints"))
    bad = wpl_items("helix.waypoints")
    bad[3].param3 = math.nan
    ack = upload(conn, bad)
    assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM3
    text = wait_for(conn, "STATUSTEXT", lambda m: "radius" in m.text)
    assert "mission item 3" in text.text
    assert download(conn)[3].param3 == 80.0


def test_set_current_and_progress_are_streamed(ardusub: Running) -> None:
    conn = ardusub.client()
    upload(conn, wpl_items("helix.waypoints"))
    conn.mav.mission_set_current_send(1, 1, 3)  # MAVSDK
    assert wait_for(conn, "MISSION_CURRENT", lambda m: m.seq == 3, timeout=0.5) is not None
    assert command(conn, 224, 2.0).result == ACCEPTED  # MAVProxy `wp set 2`
    assert wait_for(conn, "MISSION_CURRENT", lambda m: m.seq == 2, timeout=0.5) is not None
    assert command(conn, 400, 1.0).result == ACCEPTED
    assert command(conn, 300).result == ACCEPTED
    ardusub.call(lambda v: v.item_reached(2))
    assert wait_for(conn, "MISSION_ITEM_REACHED").seq == 2
    ardusub.call(lambda v: v.set_current_item(3))
    assert wait_for(conn, "MISSION_CURRENT", lambda m: m.seq == 3 and m.mission_state == 3,
                    timeout=0.5) is not None
    ardusub.call(lambda v: v.mission_finished())
    done = wait_for(conn, "MISSION_CURRENT", lambda m: m.mission_state == 5, timeout=0.5)
    assert done.seq == 3
    assert heartbeat_after(conn, lambda m: m.custom_mode == 16) is not None  # POSHOLD (R3.4)


def test_clear_all_is_acknowledged(ardusub: Running) -> None:
    conn = ardusub.client()
    upload(conn, wpl_items("line.waypoints"))
    conn.mav.mission_clear_all_send(1, 1, 0)
    assert wait_for(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    conn.mav.mission_request_list_send(1, 1, 0)
    assert wait_for(conn, "MISSION_COUNT").count == 0


@pytest.mark.parametrize("period", [None, 0.02], ids=["poll-wait", "poll-50Hz"])
def test_upload_and_download_of_100_items_wall_time(tmp_path: Path,
                                                    period: float | None) -> None:
    running = Running(tmp_path, period=period)
    try:
        _upload_download_100(running, "poll(wait=5 ms)" if period is None else "poll() at 50 Hz")
    finally:
        running.close()


def _upload_download_100(running: Running, how: str) -> None:
    conn = running.client()
    items = []
    for seq in range(100):
        lat, lon = ned_to_geodetic(10.0 * seq, 5.0 * (seq % 2), HOME)
        items.append(mavlink.MAVLink_mission_item_int_message(
            1, 1, seq, 3, 16, int(seq == 0), 1, 0.0, 2.0, 0.0, math.nan, round(lat * 1e7),
            round(lon * 1e7), -10.0 - seq * 0.5, 0))
    start = time.perf_counter()
    assert upload(conn, items, timeout=20.0).type == mavlink.MAV_MISSION_ACCEPTED
    uploaded = time.perf_counter()
    back = download(conn, pipelined=False, timeout=20.0)
    done = time.perf_counter()
    assert [bits(m) for m in back] == [bits(m) for m in items]
    print(f"\n100 items over loopback, {how}: upload {uploaded - start:.3f} s, "
          f"download {done - uploaded:.3f} s (one request at a time)")
    assert uploaded - start < 8.0 and done - uploaded < 8.0


# --------------------------------------------------------------------------- params, FTP (R8)

def test_parameters_list_set_and_reject(ardusub: Running) -> None:
    conn = ardusub.client()
    conn.mav.param_request_list_send(1, 1)
    values = {}
    while (msg := wait_for(conn, "PARAM_VALUE", timeout=0.5)) is not None:
        values[msg.param_index] = msg
    count = ardusub.call(lambda v: len(v.params))
    assert sorted(values) == list(range(count))
    assert all(m.param_count == count and m.param_type == 9 for m in values.values())
    conn.mav.param_set_send(1, 1, b"GUI_KX", 0.4, 9)
    msg = wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "GUI_KX")
    assert abs(msg.param_value - 0.4) < 1e-7
    assert abs(ardusub.call(lambda v: v.params.gains().k_x) - 0.4) < 1e-7
    assert any(isinstance(e, ParamChanged) and e.name == "GUI_KX" for e in ardusub.recorded())
    for bad in (0.3, math.nan):  # FUZ_SIGMA 0.3 breaks Table 2 for FUZ_LAMBDA 0.5
        conn.mav.param_set_send(1, 1, b"FUZ_SIGMA", bad, 9)
        msg = wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "FUZ_SIGMA")
        assert abs(msg.param_value - 0.15) < 1e-7  # unchanged
        assert "FUZ_SIGMA" in wait_for(conn, "STATUSTEXT", lambda m: "refused" in m.text).text
    conn.mav.param_request_read_send(1, 1, b"NAV_SPEED", -1)
    assert wait_for(conn, "PARAM_VALUE", lambda m: m.param_id == "NAV_SPEED").param_value == 4.5
    conn.mav.param_request_read_send(1, 1, b"", 0)
    assert wait_for(conn, "PARAM_VALUE", lambda m: m.param_index == 0).param_id == "GUI_KX"


def test_every_mavftp_request_is_nacked(ardusub: Running) -> None:
    conn = ardusub.client()
    payload = [0] * 251
    payload[0:6] = [7, 0, 3, 5, 0, 0]  # seq 7, session 3, OpenFileRO
    conn.mav.file_transfer_protocol_send(0, 1, 1, payload)
    reply = wait_for(conn, "FILE_TRANSFER_PROTOCOL")
    p = reply.payload
    assert (p[0] | p[1] << 8, p[2], p[3], p[4], p[5], p[12]) == (8, 3, 129, 1, 5, 10)
    assert (reply.target_system, reply.target_component) == (255, 190)


# --------------------------------------------------------------------------- robustness (R11)

def _frame(msg: Any, sysid: int = 255, compid: int = 190) -> bytes:
    return msg.pack(mavlink.MAVLink(None, sysid, compid))


def hostile_datagrams(rng: random.Random) -> list[bytes]:
    """One of each kind of bad input of R11.1, plus valid frames with hostile values."""
    arm = _frame(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    bad_crc = bytearray(arm)
    bad_crc[-1] ^= 0xFF
    signed_no_signature = bytearray(arm)
    signed_no_signature[2] |= 0x01
    v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
        mavlink.MAVLink(None, 255, 190), force_mavlink1=True)
    unknown = bytearray(b"\xfd\x01\x00\x00\x00\xff\xbe\x39\x30\x00\x00\x00\x00")
    return [
        bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 400))),
        b"\xfd\xff\x00\x00\x00\xff\xbe\x4c\x00\x00",  # header claims 255 bytes, then nothing
        arm[: len(arm) // 2],  # truncated
        bytes(bad_crc),
        bytes(signed_no_signature),
        b"\x00\x11\x22" + arm[3:],  # bad magic
        v1,
        bytes(unknown),
        _frame(mavlink.MAVLink_mission_count_message(1, 1, 65535, 0)),
        _frame(mavlink.MAVLink_mission_item_int_message(1, 1, 7, 99, 65000, 0, 1, math.inf,
                                                        math.nan, 0, 0, 2**31 - 1, -2**31,
                                                        math.inf, 7)),
        _frame(mavlink.MAVLink_command_long_message(1, 1, 176, 0, math.inf, -1e30, math.nan,
                                                    0, 0, 0, 0)),
        _frame(mavlink.MAVLink_param_set_message(1, 1, b"\xff\xfe?", math.inf, 200)),
        _frame(mavlink.MAVLink_file_transfer_protocol_message(
            0, 1, 1, [rng.getrandbits(8) for _ in range(251)])),
        _frame(mavlink.MAVLink_command_long_message(9, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
        arm * 20,  # many frames in one datagram
    ]


def test_hostile_datagrams_do_not_stop_heartbeats_or_commands(ardusub: Running) -> None:
    conn = ardusub.client()
    rng = random.Random(11)
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stop = threading.Event()

    def flood_loop() -> None:
        while not stop.is_set():
            for data in hostile_datagrams(rng):
                flood.sendto(data, ("127.0.0.1", ardusub.port))
            time.sleep(0.02)  # about 750 datagrams per second

    thread = threading.Thread(target=flood_loop, daemon=True)
    thread.start()
    try:
        beats = []
        end = time.monotonic() + 3.5
        while time.monotonic() < end:
            if wait_for(conn, "HEARTBEAT", timeout=3.0) is not None:
                beats.append(time.monotonic())
        gaps = [b - a for a, b in zip(beats, beats[1:])]
        assert len(beats) >= 3 and max(gaps) < 1.6, gaps  # R1.2: 1 Hz, whatever arrives
        assert command(conn, 410).result == ACCEPTED  # commands still answered during the flood
    finally:
        stop.set()
        thread.join()
        flood.close()
    stats = ardusub.call(lambda v: dict(v.stats))
    assert stats["bad_frames"] > 100 and stats["ignored"] > 0 and stats["handler_errors"] == 0


def test_a_short_datagram_claiming_255_bytes_does_not_swallow_the_next(ardusub: Running) -> None:
    """R11.2: each datagram is parsed on its own."""
    conn = ardusub.client()
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        raw.sendto(b"\xfd\xff\x00\x00\x00\xff\xbe\x4c\x00\x00", ("127.0.0.1", ardusub.port))
        time.sleep(0.05)
        assert command(conn, 410, timeout=0.5).result == ACCEPTED
    finally:
        raw.close()


# --------------------------------------------------------------------------- real MAVProxy

MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")


@pytest.mark.skipif(not Path(MAVPROXY).exists(), reason="MAVProxy is not installed")
def test_real_mavproxy_loads_lists_arms_and_starts_the_helix(tmp_path: Path) -> None:
    """MAVProxy on stdin: `wp load` (QGC WPL with a helix), `wp list`, `arm throttle`,
    `mode auto`. MAVProxy always exits 1, so its output and the vehicle are judged."""
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    proc = subprocess.Popen(
        [sys.executable, MAVPROXY, f"--master=udpin:127.0.0.1:{port}", "--no-state",
         "--default-modules=link,wp,ftp,param,arm,mode,misc,cmdlong"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        cwd=tmp_path, env=dict(os.environ, MAVLINK20="1"), bufsize=1)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    running = None

    def expect(text: str, timeout: float = 10.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in line for line in list(lines)):
                return
            time.sleep(0.05)
        raise AssertionError(f"MAVProxy never printed {text!r}; output:\n" + "".join(lines))

    def send(line: str) -> None:
        proc.stdin.write(line + "\n")
        proc.stdin.flush()

    try:
        expect("Waiting for heartbeat")
        running = Running(tmp_path / "state", connections=[f"udpout:127.0.0.1:{port}"])
        expect("online system 1")
        expect("Received ")  # parameters, after the MAVFTP NAK fallback (R8)
        send(f"wp load {EXAMPLES / 'helix.waypoints'}")
        expect("Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
        send("wp list")
        expect("18 3 43.0000000000 5.0000000000 -14.000000 p1=3.0 p2=0.0 p3=80.0")
        send("arm throttle")
        expect("Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
        send("mode auto")
        expect("Got COMMAND_ACK: DO_SET_MODE: ACCEPTED")
        expect("Mode AUTO")
        assert running.call(lambda v: (v.armed, v.mode, len(v.mission))) == (True, Mode.AUTO, 4)
        assert MissionStart(2, 3) in running.recorded()
        assert not any("fence breach" in line or "link 1 down" in line for line in lines)
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if running is not None:
            running.close()


def test_a_signed_command_captured_before_a_restart_is_refused_after_it(tmp_path: Path) -> None:
    """Issue 12: a signed MISSION_CLEAR_ALL captured before a kill -9 was obeyed after the restart
    (stream timestamps lived only in memory). The signing timestamp is kept in the state dir."""
    key = hashlib.sha256(b"sesame").digest()
    vehicle, station, _ = clocked_vehicle(tmp_path, signing_key=key)
    enable_outgoing(station.encoder, key)
    clear = mavlink.MAVLink_mission_clear_all_message(1, 1, 0)
    captured = clear.pack(station.encoder)  # what an eavesdropper records
    try:
        station.sock.sendto(captured, ("127.0.0.1", station.port))
        time.sleep(0.05)
        vehicle.poll()
        assert vehicle.settle_storage()  # the clear is answered once mission.json is written
        assert any(m.get_type() == "MISSION_ACK" for m in station.received())  # obeyed once
    finally:
        vehicle.close()  # the process dies; only the state dir is left
    restarted = MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=tmp_path, home=HOME, clock=FakeClock(),
                               signing_key=key)
    replay = RawStation(restarted.local_addresses[0][1])
    try:
        replay.sock.sendto(captured, ("127.0.0.1", replay.port))
        time.sleep(0.05)
        restarted.poll()
        assert not any(m.get_type() == "MISSION_ACK" for m in replay.received())
        assert restarted.stats["signature_rejected"] == 1 and restarted.signing.rejected["replay"] == 1
    finally:
        replay.close()
        restarted.close()
        station.close()


def test_unsigned_heartbeats_cannot_evict_a_signed_station_from_the_peers(tmp_path: Path) -> None:
    """Issue 12: with signing on, 20 sockets sending unsigned HEARTBEATs (allowed, for telemetry)
    evicted the signed station from the 16 peers, which then received no telemetry."""
    key = hashlib.sha256(b"sesame").digest()
    vehicle, signed, clock = clocked_vehicle(tmp_path, signing_key=key)
    enable_outgoing(signed.encoder, key)
    crowd = [RawStation(signed.port) for _ in range(20)]
    try:
        clock.t = 1000.0
        signed.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
        time.sleep(0.05)
        vehicle.poll()
        for _ in range(3):  # the crowd keeps talking, newer than the signed station
            clock.t += 0.5
            for station in crowd:
                station.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            time.sleep(0.05)
            vehicle.poll()
        signed.received()  # drop what came before
        for _ in range(30):  # 3 s of polls
            clock.t += 0.1
            vehicle.poll()
        assert any(m.get_type() == "HEARTBEAT" for m in signed.received())
    finally:
        for station in crowd:
            station.close()
        signed.close()
        vehicle.close()


def test_every_new_station_is_told_of_a_corrupt_state_file_and_the_active_conditions(tmp_path: Path) -> None:
    """Issue 12: a corrupt state file was announced once; a station that connected later never
    knew the vehicle had started from defaults."""
    (tmp_path / "mission.json").write_text("{corrupt")
    vehicle, first, clock = clocked_vehicle(tmp_path)
    gcs = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    try:
        clock.t += 10.0
        assert any("mission.json is corrupt" in t for t in _texts(_deliver(vehicle, first, gcs)))
        vehicle.set_condition("navigation", mavlink.MAV_SEVERITY_CRITICAL, "navigation state lost")
        clock.t += 60.0  # long after: the rate limit has refilled
        later = RawStation(first.port)
        try:
            texts = _texts(_deliver(vehicle, later, gcs))
        finally:
            later.close()
        assert any("mission.json is corrupt" in t for t in texts), texts
        assert any("navigation state lost" in t for t in texts), texts
    finally:
        first.close()
        vehicle.close()
