"""The one ground-station client (`tools.ground_station.GroundStation`) against the real vehicle:
a `MavlinkVehicle` over UDP on 127.0.0.1, served on a thread of its own as its process serves it.

Property (hypothesis, bounded and derandomized): any valid mission of 1..N items (waypoints in the
local and the global frame, speed changes, a closing helix; for ArduSub behind the planned home
at item 0) uploaded with `upload` comes back from `download` item for item, every field bit for
bit as MAVLink carries it (R5.4), and the client's own comparison (`same_item`) agrees.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.vehicle import MavlinkVehicle
from tests.support.bits import item_fingerprint
from tests.support.home import HOME
from tools.ground_station import GroundStation
from tools.mission_files import Item, same_item
from tools.ports import free_udp_port

EXAMPLES = 25  # per identity (each upload and download takes tens of ms)
MAX_ITEMS = 8
M_PER_DEG_LAT = 111_320.0
START_DEPTH = 20.0


class ServedVehicle:
    """A MavlinkVehicle polled on its own thread (as its process's loop would) and a
    GroundStation talking to it the way `auv-gcs` does."""

    def __init__(self, state_dir: Path, identity: str) -> None:
        gcs_port, vehicle_port = free_udp_port(), free_udp_port()
        self.vehicle = MavlinkVehicle([f"udpout:127.0.0.1:{gcs_port}", f"udpin:127.0.0.1:{vehicle_port}"],
                                      identity=identity, state_dir=state_dir, home=HOME)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"vehicle-{identity}", daemon=True)
        self._thread.start()
        self.gcs = GroundStation(f"udpin:127.0.0.1:{gcs_port}", printer=lambda text: None, timeout=10.0)
        self.gcs.wait_heartbeat()

    def _serve(self) -> None:
        while not self._stop.is_set():
            self.vehicle.poll(wait=0.005)

    def close(self) -> None:
        self.gcs.close()
        self._stop.set()
        self._thread.join(10.0)
        self.vehicle.close()


@pytest.fixture(scope="module", params=["ardusub", "generic"])
def served(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServedVehicle]:
    served = ServedVehicle(tmp_path_factory.mktemp(f"gcs-{request.param}"), request.param)
    try:
        yield served
    finally:
        served.close()


def _position(draw, previous: tuple[float, float, float]) -> tuple[float, float, float]:
    """North, east, depth [m] 60..200 m from `previous`, never steeper than about 11 deg
    (MIS_MAX_ELEV is 20 deg) and within [5, 250] m of depth."""
    distance = draw(st.floats(60.0, 200.0))
    heading = draw(st.floats(-math.pi, math.pi))
    depth = min(250.0, max(5.0, previous[2] + draw(st.floats(-0.2, 0.2)) * distance))
    return previous[0] + distance * math.cos(heading), previous[1] + distance * math.sin(heading), depth


def _waypoint(draw, where: tuple[float, float, float]) -> tuple[int, int, tuple[float, ...], tuple[float, ...]]:
    north, east, depth = where
    params = (draw(st.sampled_from([0.0, 5.0, 12.5])), draw(st.floats(0.0, 10.0)), 0.0, math.nan)
    if draw(st.booleans()):  # local NED, metres from home
        return mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, params, (north, east, depth)
    lat = HOME.lat + north / M_PER_DEG_LAT
    lon = HOME.lon + east / (M_PER_DEG_LAT * math.cos(math.radians(HOME.lat)))
    return mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_WAYPOINT, params, (lat, lon, -depth)


@st.composite
def missions(draw, home_item: bool) -> list[Item]:
    """1..MAX_ITEMS items (module docstring) as a mission file would hold them."""
    rows = []
    where = (0.0, 0.0, START_DEPTH)
    for _ in range(draw(st.integers(1, MAX_ITEMS))):
        if draw(st.integers(0, 3)) == 0:
            rows.append((mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_DO_CHANGE_SPEED,
                         (1.0, draw(st.floats(2.0, 5.0)), -1.0, 0.0), (0.0, 0.0, 0.0)))
        else:
            where = _position(draw, where)
            rows.append(_waypoint(draw, where))
    if draw(st.booleans()):  # a closing helix, centred where the last leg ended
        turns, radius = draw(st.floats(0.5, 3.0)), draw(st.floats(50.0, 120.0)) * draw(st.sampled_from([1, -1]))
        rows.append((mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_LOITER_TURNS, (turns, 0.0, radius, 0.0),
                     (where[0], where[1], where[2])))
    if home_item:
        rows.insert(0, (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0),
                        (HOME.lat, HOME.lon, HOME.alt)))
    return [Item(seq, int(seq == 0), frame, command, *params, *xyz)
            for seq, (frame, command, params, xyz) in enumerate(rows)]


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True, print_blob=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
def test_any_valid_mission_uploaded_comes_back_item_for_item(served: ServedVehicle, data: st.DataObject) -> None:
    home_item = served.vehicle.identity.home_is_item0
    items = data.draw(missions(home_item), label="mission")
    served.gcs.upload(items)  # GcsError (with the vehicle's reason) if it was refused
    back = served.gcs.download()
    assert [item_fingerprint(item) for item in back] == [item_fingerprint(item) for item in items]
    assert all(same_item(a, b) for a, b in zip(items, back, strict=True))


def test_a_listening_station_keeps_a_bounded_window_of_each_record_and_its_newest_entries():
    from tools.ground_station import StationLog

    log = StationLog(window=10)
    for n in range(1000):
        message = mavlink.MAVLink_nav_controller_output_message(0, 0, 0, 0, 0, float(n), 0.0, 0.5)
        log.record(float(n), message, vehicle_component=1)
    assert log.messages == 1000
    assert 10 <= len(log.nav) < 20                              # bounded, however long the watch
    assert log.nav[-1] == (999.0, 0.5, 999.0)                   # (t, xtrack_error, alt_error)
    assert [t for t, _, _ in log.nav] == [float(n) for n in range(1000 - len(log.nav), 1000)]  # the newest, in order
