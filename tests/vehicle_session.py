"""What the MAVLink vehicle's tests share: a vehicle polled by a thread over real UDP sockets on
127.0.0.1 (`Running`), a vehicle on an injected clock polled by the test (`clocked_vehicle`), and
the ground-station side (pymavlink clients: `wait_for`, `command`, `upload`, `download`).

The control loop is not part of these tests: a small thread stands in for it, calling
`update_telemetry` and `poll` as the loop does, and runs the test's calls to the vehicle
in that same thread (the vehicle is single-threaded by design).
"""

from __future__ import annotations

import math
import os
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"  # pymavlink.mavutil picks its wire protocol from this
from pymavlink import mavutil, mavwp  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

mavutil.set_dialect("ardupilotmega")  # MAVLink 2 clients even if mavutil was imported before

from autopilot.mavlink.telemetry import TelemetrySnapshot  # noqa: E402
from autopilot.mavlink.vehicle import MavlinkVehicle  # noqa: E402
from link.wire import VehicleState  # noqa: E402
from tests.stations import RawStation  # noqa: E402
from tests.support.clock import FakeClock  # noqa: E402
from tests.support.home import HOME  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SNAPSHOT = TelemetrySnapshot(time=0.0, state=VehicleState(x=90.0, y=-5.0, z=55.0, theta=0.02, psi=3 * math.pi / 4,
                                                          u=3.0, v=0.1, w=-0.05, q=0.01, r=-0.02),
                             speed_d=4.5, theta_d=0.03, psi_d=2.4, cross_track=1.25, vertical_track=-0.5,
                             wp_dist=42.0, tau_u=1000.0, tau_q=-2500.0, tau_r=5000.0)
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


def running_vehicle(tmp_path: Path, identity: str) -> Iterator[Running]:
    """A `Running` vehicle of `identity`, closed after the test."""
    running = Running(tmp_path, identity)
    yield running
    running.close()


@pytest.fixture
def ardusub(tmp_path: Path) -> Iterator[Running]:
    yield from running_vehicle(tmp_path, "ardusub")


@pytest.fixture
def generic(tmp_path: Path) -> Iterator[Running]:
    yield from running_vehicle(tmp_path, "generic")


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


def deliver(vehicle: MavlinkVehicle, station: RawStation, *msgs: Any) -> list[Any]:
    """Send `msgs`, let the vehicle poll them, and return what it sent back."""
    for msg in msgs:
        station.send(msg)
    time.sleep(0.05)  # let the datagrams land
    vehicle.poll()
    return station.received()


def statustexts(received: list[Any]) -> list[str]:
    return [m.text for m in received if m.get_type() == "STATUSTEXT"]
