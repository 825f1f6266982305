"""The MAVLink vehicle's links and signing: udpout, a TCP stream, hostile datagrams, and only
verified frames obeyed once a key is installed (docs/mavlink-clients.md R10, R11)."""

from __future__ import annotations

import hashlib
import math
import random
import socket
import threading
import time
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.vehicle import MavlinkVehicle
from link.mavlink.signing import enable_outgoing
from tests import vehicle_session as vs
from tests.stations import RawStation
from tests.support.clock import FakeClock
from tools.ports import free_tcp_port

ardusub = vs.ardusub  # the fixture


def test_udpout_reaches_a_listening_ground_station(tmp_path: Path) -> None:
    station = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255,
                                         source_component=190)
    port = station.port.getsockname()[1]
    running = vs.Running(tmp_path, connections=[f"udpout:127.0.0.1:{port}"])
    try:
        assert vs.wait_for(station, "HEARTBEAT") is not None  # it sends first, like SITL
        assert vs.command(station, 400, 1.0).result == vs.ACCEPTED  # the reply finds its way back
    finally:
        running.close()
        station.close()


def test_tcp_connection_is_parsed_as_a_stream(tmp_path: Path) -> None:
    port = free_tcp_port()
    running = vs.Running(tmp_path, connections=[f"tcpin:127.0.0.1:{port}"])
    station = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255,
                                         source_component=190)
    try:
        station.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert vs.wait_for(station, "HEARTBEAT", timeout=3.0) is not None
        assert vs.command(station, 400, 1.0).result == vs.ACCEPTED
    finally:
        station.close()
        running.close()


# --------------------------------------------------------------------------- missions (R4-R6)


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


def test_hostile_datagrams_do_not_stop_heartbeats_or_commands(ardusub: vs.Running) -> None:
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
            if vs.wait_for(conn, "HEARTBEAT", timeout=3.0) is not None:
                beats.append(time.monotonic())
        gaps = [b - a for a, b in zip(beats, beats[1:])]
        assert len(beats) >= 3 and max(gaps) < 1.6, gaps  # R1.2: 1 Hz, whatever arrives
        assert vs.command(conn, 410).result == vs.ACCEPTED  # commands still answered during the flood
    finally:
        stop.set()
        thread.join()
        flood.close()
    stats = ardusub.call(lambda v: dict(v.stats))
    assert stats["bad_frames"] > 100 and stats["ignored"] > 0 and stats["handler_errors"] == 0


def test_a_short_datagram_claiming_255_bytes_does_not_swallow_the_next(ardusub: vs.Running) -> None:
    """R11.2: each datagram is parsed on its own."""
    conn = ardusub.client()
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        raw.sendto(b"\xfd\xff\x00\x00\x00\xff\xbe\x4c\x00\x00", ("127.0.0.1", ardusub.port))
        time.sleep(0.05)
        assert vs.command(conn, 410, timeout=0.5).result == vs.ACCEPTED
    finally:
        raw.close()


# --------------------------------------------------------------------------- real MAVProxy


def test_setup_signing_is_honoured_only_when_signed_with_the_current_key(tmp_path: Path) -> None:
    old, new = hashlib.sha256(b"old").digest(), hashlib.sha256(b"new").digest()
    vehicle, station, _ = vs.clocked_vehicle(tmp_path, signing_key=old)
    setup = mavlink.MAVLink_setup_signing_message(1, 1, new, 0)
    try:
        vs.deliver(vehicle, station, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))  # allowed unsigned
        vs.deliver(vehicle, station, setup)
        assert vehicle.signing.key == old  # an unsigned request changes nothing
        assert vehicle.stats["signature_rejected"] == 1
        enable_outgoing(station.encoder, old)
        assert "signing key installed" in vs.statustexts(vs.deliver(vehicle, station, setup))
        assert vehicle.signing.key == new
        accepted = vehicle.signing.accepted
        vs.deliver(vehicle, station, mavlink.MAVLink_param_request_read_message(1, 1, b"GUI_KX", -1))
        assert vehicle.stats["signature_rejected"] == 2 and vehicle.signing.accepted == accepted  # old key now
        enable_outgoing(station.encoder, new)
        off = mavlink.MAVLink_setup_signing_message(1, 1, bytes(32), 0)
        assert "signing disabled" in vs.statustexts(vs.deliver(vehicle, station, off))
        assert vehicle.signing is None
    finally:
        station.close()
        vehicle.close()


def test_unsigned_setup_signing_installs_a_key_only_over_a_trusted_link(tmp_path: Path) -> None:
    key = hashlib.sha256(b"sesame").digest()
    for trusted, installed in (((), False), ((0,), True)):  # link 0: the vehicle's first connection
        vehicle, station, _ = vs.clocked_vehicle(tmp_path, trusted_links=trusted)
        try:
            texts = vs.statustexts(vs.deliver(vehicle, station, mavlink.MAVLink_setup_signing_message(1, 1, key, 0)))
            assert (vehicle.signing is not None and vehicle.signing.key == key) == installed
            assert ("signing key installed" if installed else "SETUP_SIGNING refused: not signed with the "
                    "current key") in "".join(texts)  # long texts come in 50-character chunks
        finally:
            station.close()
            vehicle.close()


def test_with_signing_only_a_signed_gcs_heartbeat_keeps_the_gcs_failsafe_quiet(tmp_path: Path) -> None:
    key = hashlib.sha256(b"sesame").digest()
    vehicle, station, clock = vs.clocked_vehicle(tmp_path, signing_key=key)
    gcs_heartbeat = mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
    try:
        received = vs.deliver(vehicle, station, gcs_heartbeat)
        assert "HEARTBEAT" in [m.get_type() for m in received]  # unsigned: it gets telemetry ...
        assert vehicle.last_gcs_heartbeat is None  # ... but no say in the failsafe
        enable_outgoing(station.encoder, key)
        clock.t += 1.0
        vs.deliver(vehicle, station, gcs_heartbeat)
        assert vehicle.last_gcs_heartbeat == clock.t
    finally:
        station.close()
        vehicle.close()


def test_a_signed_command_captured_before_a_restart_is_refused_after_it(tmp_path: Path) -> None:
    """Issue 12: a signed MISSION_CLEAR_ALL captured before a kill -9 was obeyed after the restart
    (stream timestamps lived only in memory). The signing timestamp is kept in the state dir."""
    key = hashlib.sha256(b"sesame").digest()
    vehicle, station, _ = vs.clocked_vehicle(tmp_path, signing_key=key)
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
    restarted = MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=tmp_path, home=vs.HOME, clock=FakeClock(),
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
    vehicle, signed, clock = vs.clocked_vehicle(tmp_path, signing_key=key)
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
