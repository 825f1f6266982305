"""link.mavlink.tlog.TelemetryLog: MAVProxy's .tlog format, written off the control loop's back."""

from __future__ import annotations

import struct
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from link.mavlink.tlog import TelemetryLog
from tests.support.clock import FakeClock


def packet(seq: int) -> bytes:
    encoder = mavlink.MAVLink(None, 1, 1)
    encoder.seq = seq
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_SUBMARINE, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             0, 0, 0, 3).pack(encoder)


def test_packets_are_buffered_flushed_each_interval_and_read_back_by_pymavlink_with_their_times(tmp_path) -> None:
    clock = FakeClock(1_800_000_000.0)
    path = tmp_path / "run" / "autopilot.tlog"
    tlog = TelemetryLog(path, flush_interval=1.0, clock=clock)
    tlog.packet(packet(0))
    assert path.stat().st_size == 0  # in the buffer: the loop did not wait for the disk
    clock.t += 0.25
    tlog.packet(packet(1))
    assert path.stat().st_size == 0
    clock.t += 1.0
    tlog.packet(packet(2))
    raw = path.read_bytes()
    assert len(raw) == 3 * (8 + len(packet(0)))  # flushed once the interval passed
    assert struct.unpack(">Q", raw[:8])[0] == 1_800_000_000_000_000  # big-endian UNIX microseconds
    clock.t += 0.1
    tlog.packet(packet(3))
    tlog.close()
    log = mavutil.mavlink_connection(str(path))
    read = []
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        read.append((msg.get_seq(), round(log.timestamp - 1_800_000_000.0, 3)))
    assert read == [(0, 0.0), (1, 0.25), (2, 1.25), (3, 1.35)]
    assert tlog.packets == 4


def test_a_full_disk_stops_logging_instead_of_stopping_the_vehicle() -> None:
    tlog = TelemetryLog(Path("/dev/full"), flush_interval=0.0)  # every write: ENOSPC
    tlog.packet(packet(0))
    tlog.packet(packet(1))
    assert tlog.failed is not None and "/dev/full" in tlog.failed and tlog.packets == 0
    tlog.close()
