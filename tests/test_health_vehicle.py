"""Honest health (docs/health.md), the vehicle's side: its condition API, and how HEARTBEAT,
SYS_STATUS, STATUSTEXT and the Rerun events report each condition.

The tests poll a MavlinkVehicle on an injected clock and read what a bare UDP station on
127.0.0.1 received.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil, mavwp  # noqa: E402

mavutil.set_dialect("ardupilotmega")  # MAVLink 2 items from mavwp even if mavutil was imported before
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from autopilot.mavlink.statustext import TEXT_BURST  # noqa: E402
from autopilot.mavlink.telemetry import TelemetrySnapshot, system_status  # noqa: E402
from autopilot.mavlink.vehicle import MavlinkVehicle  # noqa: E402
from autopilot.mission import Mission, MissionItem  # noqa: E402
from autopilot.modes import Mode  # noqa: E402
from link.wire import VehicleState  # noqa: E402
from tests.stations import RawStation, last, texts  # noqa: E402
from tests.support.clock import FakeClock  # noqa: E402
from tests.support.home import HOME  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
CRITICAL, EMERGENCY, NOTICE, WARNING = (mavlink.MAV_SEVERITY_CRITICAL, mavlink.MAV_SEVERITY_EMERGENCY,
                                        mavlink.MAV_SEVERITY_NOTICE, mavlink.MAV_SEVERITY_WARNING)
SNAPSHOT = TelemetrySnapshot(time=0.0, state=VehicleState(x=1.0, y=2.0, z=10.0, theta=0.0, psi=0.0, u=1.0,
                                                          v=0.0, w=0.0, q=0.0, r=0.0))
NAVIGATION_BITS = (mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
                   | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)


# --------------------------------------------------------------------------- helpers

def clocked_vehicle(tmp_path: Path) -> tuple[MavlinkVehicle, RawStation, FakeClock]:
    clock = FakeClock()
    vehicle = MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=tmp_path, home=HOME, clock=clock)
    station = RawStation(vehicle.local_addresses[0][1])
    station.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
    time.sleep(0.05)  # let the datagram land: the vehicle then knows the station
    vehicle.update_telemetry(SNAPSHOT)
    vehicle.poll()
    station.received()  # the first stream of telemetry
    return vehicle, station, clock


class Recorder:
    """Stands in for RerunTelemetry.event."""

    def __init__(self) -> None:
        self.events: list[tuple[float, str, str]] = []

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        self.events.append((t, text, level))



def test_a_condition_is_announced_once_per_severity_and_its_recovery_once(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        for _ in range(3):  # the loop calls it every step while it holds
            vehicle.set_condition("plant", CRITICAL, "plant fault: NON_FINITE")
        got = station.received()
        assert texts(got) == [(CRITICAL, "plant fault: NON_FINITE")]
        assert last(got, "HEARTBEAT").system_status == mavlink.MAV_STATE_CRITICAL  # at once, not at 1 Hz
        vehicle.set_condition("plant", CRITICAL, "plant fault: NON_FINITE, RX_TIMEOUT")  # text alone: kept
        assert texts(station.received()) == []
        assert vehicle.conditions == {"plant": (CRITICAL, "plant fault: NON_FINITE, RX_TIMEOUT")}
        vehicle.set_condition("plant", EMERGENCY, "plant lost")
        got = station.received()
        assert texts(got) == [(EMERGENCY, "plant lost")]
        assert last(got, "HEARTBEAT").system_status == mavlink.MAV_STATE_EMERGENCY
        vehicle.clear_condition("plant", "plant status clean again")
        vehicle.clear_condition("plant", "plant status clean again")  # not active: nothing
        got = station.received()
        assert texts(got) == [(NOTICE, "plant status clean again")]
        assert last(got, "HEARTBEAT").system_status == mavlink.MAV_STATE_STANDBY
        assert vehicle.conditions == {}
    finally:
        station.close()
        vehicle.close()


def test_critical_conditions_pass_the_statustext_rate_limit(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        for n in range(TEXT_BURST + 10):
            vehicle.statustext(WARNING, f"refused {n}")
        vehicle.set_condition("navigation", CRITICAL, "navigation state lost: zero forces")
        got = texts(station.received())
        assert got[-1] == (CRITICAL, "navigation state lost: zero forces")
        assert vehicle.stats["statustext_suppressed"] == 10
    finally:
        station.close()
        vehicle.close()


@pytest.mark.parametrize("conditions, armed, failsafe, expected", [
    ({}, False, False, mavlink.MAV_STATE_STANDBY),
    ({}, True, False, mavlink.MAV_STATE_ACTIVE),
    ({}, True, True, mavlink.MAV_STATE_CRITICAL),
    ({"mission": (WARNING, "x")}, True, False, mavlink.MAV_STATE_ACTIVE),
    ({"timing": (CRITICAL, "x")}, False, False, mavlink.MAV_STATE_CRITICAL),
    ({"x": (mavlink.MAV_SEVERITY_ALERT, "x")}, True, False, mavlink.MAV_STATE_CRITICAL),
    ({"a": (CRITICAL, "x"), "b": (EMERGENCY, "y")}, True, False, mavlink.MAV_STATE_EMERGENCY),
])
def test_heartbeat_system_status_follows_the_worst_condition(conditions, armed, failsafe, expected) -> None:
    assert system_status(conditions, armed, failsafe) == expected


@pytest.mark.parametrize("key, unhealthy, healthy", [
    ("navigation", NAVIGATION_BITS | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL,
     mavlink.MAV_SYS_STATUS_GEOFENCE),
    ("plant", NAVIGATION_BITS, mavlink.MAV_SYS_STATUS_PREARM_CHECK),
    ("plant_stalled", NAVIGATION_BITS, mavlink.MAV_SYS_STATUS_PREARM_CHECK),
    ("attitude", mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION, NAVIGATION_BITS),
    ("failsafe", mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL, NAVIGATION_BITS),
])
def test_sys_status_health_bits_follow_the_conditions(tmp_path: Path, key: str, unhealthy: int, healthy: int) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        before = last(station.received() or _next_second(vehicle, station, clock), "SYS_STATUS")
        assert before.onboard_control_sensors_health & (unhealthy | healthy) == unhealthy | healthy
        assert before.onboard_control_sensors_present & unhealthy == unhealthy
        vehicle.set_condition(key, CRITICAL, f"{key} problem")
        status = last(station.received(), "SYS_STATUS")  # sent at once with the announcement
        assert status.onboard_control_sensors_health & unhealthy == 0
        assert status.onboard_control_sensors_health & healthy == healthy
        vehicle.clear_condition(key, f"{key} fine")
        status = last(station.received(), "SYS_STATUS")
        assert status.onboard_control_sensors_health & unhealthy == unhealthy
    finally:
        station.close()
        vehicle.close()


def _next_second(vehicle: MavlinkVehicle, station: RawStation, clock: FakeClock) -> list[Any]:
    clock.t += 1.0
    vehicle.poll()
    return station.received()


def test_sys_status_load_is_the_loops_own_figure_clamped_to_1000(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        vehicle.set_loop_load(0.25)
        assert last(_next_second(vehicle, station, clock), "SYS_STATUS").load == 250
        vehicle.set_loop_load(3.7)  # a loop three times over its period
        assert last(_next_second(vehicle, station, clock), "SYS_STATUS").load == 1000
    finally:
        station.close()
        vehicle.close()


def test_each_activation_and_clearing_is_a_rerun_event(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    vehicle.telemetry = recorder = Recorder()
    try:
        vehicle.set_condition("timing", CRITICAL, "loop late")
        vehicle.set_condition("timing", CRITICAL, "loop late")
        vehicle.set_condition("mission", WARNING, "mission cannot be flown")
        clock.t += 2.0
        vehicle.poll()
        vehicle.clear_condition("timing", "loop on time")
        assert recorder.events == [(1000.0, "loop late", "CRITICAL"), (1000.0, "mission cannot be flown", "WARN"),
                                   (1002.0, "loop on time", "INFO")]
    finally:
        station.close()
        vehicle.close()


def helix_mission() -> Mission:
    loader = mavwp.MAVWPLoader()
    loader.load(str(EXAMPLES / "helix.waypoints"))
    items = []
    for i in range(loader.count()):
        wp = loader.wp(i)
        items.append(MissionItem.from_mavlink(mavlink.MAVLink_mission_item_int_message(
            1, 1, wp.seq, wp.frame, wp.command, 0, wp.autocontinue, wp.param1, wp.param2, wp.param3,
            wp.param4, int(wp.x * 1e7), int(wp.y * 1e7), wp.z, 0)))
    return Mission(tuple(items))


def test_disarming_clears_the_mission_progress_so_auto_flies_from_the_start(tmp_path: Path) -> None:
    vehicle, station, clock = clocked_vehicle(tmp_path)
    try:
        vehicle.missions.store.replace(helix_mission())
        first = vehicle.mission.flown_seqs(True)[0]
        vehicle.set_mode(Mode.MANUAL)
        station.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))  # arm
        time.sleep(0.05)
        vehicle.poll()
        assert vehicle.armed
        assert vehicle.set_mode(Mode.AUTO)
        vehicle.set_current_item(first + 1)  # the loop flew on
        station.received()
        station.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 0.0, 0, 0, 0, 0, 0, 0))  # disarm
        time.sleep(0.05)
        vehicle.poll()
        current = last(station.received(), "MISSION_CURRENT")
        assert (current.seq, current.mission_state) == (first, mavlink.MISSION_STATE_NOT_STARTED)
        assert vehicle.mode is Mode.MANUAL
        station.send(mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0))
        time.sleep(0.05)
        vehicle.poll()
        events = []
        assert vehicle.set_mode(Mode.AUTO)
        events = vehicle.poll()
        assert [(e.first, e.last) for e in events if type(e).__name__ == "MissionStart"] == [
            (first, len(vehicle.mission) - 1)]
    finally:
        station.close()
        vehicle.close()
