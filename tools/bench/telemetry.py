"""Benchmarks of the vehicle's ground-side I/O (`tools.bench`): a MAVLink mission upload over UDP
loopback and the per-step cost of Rerun telemetry."""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot.control import Controller
from plant.plant import Plant
from tools.bench.figures import Figure, make_figure, require
from tools.cases import helix_case


def _mission_items(mavlink: Any, home: Any, ned_to_geodetic: Callable, count: int) -> list[Any]:
    items = []
    for seq in range(count):
        lat, lon = ned_to_geodetic(10.0 * seq, 5.0 * (seq % 2), home)
        items.append(mavlink.MAVLink_mission_item_int_message(
            1, 1, seq, 3, 16, int(seq == 0), 1, 0.0, 2.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7),
            -10.0 - 0.5 * seq, 0))
    return items


def bench_mission_upload(repeats: int, count: int = 100) -> list[Figure]:
    """A `count`-item mission uploaded the way MAVSDK does it (one MISSION_ITEM_INT per
    MISSION_REQUEST_INT) over UDP loopback to a MavlinkVehicle polled by its own thread, as
    the control loop would: wall time from MISSION_COUNT to MISSION_ACK (persistence included)."""
    import threading

    vehicle_mod = require("autopilot.mavlink.vehicle", "the MAVLink vehicle")
    mission_mod = require("autopilot.mission", "mission items")
    mavutil = require("pymavlink.mavutil", "the ground-station side")
    mavlink = require("pymavlink.dialects.v20.ardupilotmega", "MAVLink 2 messages")
    home = mission_mod.Home(43.0, 5.0, 0.0)
    items = _mission_items(mavlink, home, mission_mod.ned_to_geodetic, count)
    samples = []
    for _ in range(max(1, repeats // 2)):
        with tempfile.TemporaryDirectory(prefix="auv-bench-mission-") as tmp:
            vehicle = vehicle_mod.MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=Path(tmp), home=home)
            stop = threading.Event()

            def poll(vehicle: Any = vehicle, stop: threading.Event = stop) -> None:
                while not stop.is_set():
                    vehicle.poll(wait=0.005)

            thread = threading.Thread(target=poll, daemon=True)
            thread.start()
            gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.local_addresses[0][1]}",
                                             source_system=255, source_component=190)
            try:
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0) is None:
                    raise RuntimeError("the MAVLink vehicle sent no HEARTBEAT within 5 s")
                t0 = time.perf_counter()
                gcs.mav.mission_count_send(1, 1, count, 0)
                while True:
                    msg = gcs.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5.0)
                    if msg is None:
                        raise RuntimeError("mission upload stalled: no MISSION_REQUEST_INT or ACK within 5 s")
                    if msg.get_type() == "MISSION_ACK":
                        break
                    gcs.mav.send(items[msg.seq])
                samples.append(time.perf_counter() - t0)
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise RuntimeError(f"the vehicle refused the {count}-item mission: MISSION_ACK type {msg.type}")
            finally:
                stop.set()
                thread.join(5.0)
                gcs.close()
                vehicle.close()
    return [make_figure(f"MAVLink {count}-item mission upload", "s", samples, 1.0, "< 5 s",
                    "UDP loopback, vehicle polled at up to 200 Hz, mission persisted before the ACK")]


def bench_telemetry_step(repeats: int, steps: int = 1000) -> list[Figure]:
    """Rerun telemetry of one control step (autopilot_step + plant_step, role "inprocess", to an
    .rrd file): what the control loop pays with the background sender, and the whole cost with
    the batches built and sent inline (threaded=False)."""
    tel_mod = require("tools.recording", "Rerun telemetry")
    require("rerun", "the Rerun SDK")
    case = helix_case()
    ctl = Controller(case.path)
    plant = Plant(case.initial, profile=case.profile)
    samples = []
    for k in range(steps):
        s = plant.state
        out = ctl.step(s)
        samples.append((k * 0.02, s, out, plant.disturbance(k * 0.02)))
        plant.advance(out.wrench, 0.02)
    caller, total = [], []
    for _ in range(max(1, repeats // 3)):
        for threaded, sink in ((True, caller), (False, total)):
            with tempfile.TemporaryDirectory(prefix="auv-bench-rerun-") as tmp:
                tel = tel_mod.RerunTelemetry(role="inprocess", rrd_path=Path(tmp) / "bench.rrd", threaded=threaded)
                tel.log_path(case.path)
                t0 = time.perf_counter()
                for t, s, out, tau_e in samples:
                    tel.autopilot_step(t, out, 4.5, s)
                    tel.plant_step(t, s, out.wrench, tau_e)
                sink.append((time.perf_counter() - t0) / steps)
                tel.close()
    return [make_figure("telemetry per step, caller side", "us", caller, 1e6, "", "background sender, flush every 50"),
            make_figure("telemetry per step, sending inline", "us", total, 1e6, "", "threaded=False: all the work")]
