"""`kill -9` of the autopilot process loses nothing that was acknowledged (issue 6, R4.4, autopilot.persist).

Hub, plant and autopilot run as processes (lockstep, disarmed: the plant waits and costs nothing);
a pymavlink ground station uploads missions and sets parameters, the autopilot is killed with SIGKILL
at chosen or seeded random moments and started again on the same state dir
(`MissionRun.start_autopilot`), and the ground station checks what the new process serves:
the mission by download (every field bit for bit) and the parameters by PARAM_REQUEST_READ /
PARAM_REQUEST_LIST. Corrupt or truncated state files written between two runs must be reported
(STATUSTEXT), moved aside, and the vehicle must start with no mission and default parameters.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.param_store import ParamStore
from tests.support.bits import float32_bits, item_fingerprint, mission_fingerprints, param_bits
from tools.demo import DEFAULT_MISSION, MissionRun
from tools.ground_station import GroundStation
from tools.mission_files import Item, read_mission

ROUNDS = 8  # seeded random kills during uploads
PARAM_ROUNDS = 3  # seeded random kills during bursts of PARAM_SET
SEED = 20260612


class Bench:
    """The processes and a ground station, with kill -9 and restart of the autopilot."""

    def __init__(self, run_dir: Path) -> None:
        self.run = MissionRun(run_dir, rerun=False)
        self.run.start()
        self.gcs = GroundStation(self.run.gcs_connection, printer=lambda text: None, keepalive=0.5)
        self.gcs.wait_heartbeat(30.0)
        self.restarts = 0

    @property
    def state_dir(self) -> Path:
        return self.run.state_dir

    @property
    def autopilot(self):
        return [c for c in self.run.fleet.children if c.name.startswith("autopilot")][-1]

    def kill(self) -> None:
        """SIGKILL the autopilot, reap it, and forget whatever it sent before dying."""
        child = self.autopilot
        os.kill(child.pid, signal.SIGKILL)
        child.proc.wait(10.0)
        assert child.proc.returncode == -signal.SIGKILL
        while self.gcs.conn.recv_match(blocking=False) is not None:
            pass

    def restart(self) -> None:
        """Start a new autopilot on the same state dir and wait for its first HEARTBEAT."""
        self.restarts += 1
        self.run.start_autopilot(f"autopilot-{self.restarts + 1}")
        seen = len(self.gcs.seen.heartbeats)
        assert self.gcs.listen(30.0, until=lambda: len(self.gcs.seen.heartbeats) > seen), "no HEARTBEAT"

    def kill_and_restart(self) -> None:
        self.kill()
        self.restart()

    def upload(self, items: list[Item]) -> None:
        self.gcs.upload(items)

    def mission(self) -> list[tuple]:
        return mission_fingerprints(self.gcs)

    def set_param(self, name: str, value: float, timeout: float = 3.0) -> float:
        """PARAM_SET and wait for the PARAM_VALUE confirming `value`; returns the confirmed value."""
        self.gcs.conn.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.gcs.conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
            if msg is not None and msg.param_id.split("\x00")[0] == name:
                assert float32_bits(msg.param_value) == float32_bits(value), f"{name} refused"
                return msg.param_value
        raise AssertionError(f"no PARAM_VALUE for {name}")

    def close(self) -> None:
        self.gcs.close()
        self.run.stop()


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Bench]:
    bench = Bench(tmp_path_factory.mktemp("kill"))
    try:
        yield bench
    finally:
        bench.close()


def fingerprints(items: list[Item]) -> list[tuple]:
    return [item_fingerprint(item) for item in items]


def variant(index: int) -> list[Item]:
    """A mission unlike the example and unlike every other variant: 0..2 extra waypoints before
    the helix, whose turns and radius depend on `index` (every leg inside MIS_MAX_ELEV)."""
    base = read_mission(DEFAULT_MISSION)
    helix = replace(base[-1], param1=1.0 + index, param3=60.0 + index)
    extra = [Item(0, 0, 3, 16, 0.0, 5.0, 0.0, math.nan, 43.0003 + 1e-4 * j, 5.0001 * (1 + index * 1e-5), -52.0 - j)
             for j in range(index % 3)]
    items = [*base[:-1], *extra, helix]
    return [replace(item, seq=seq) for seq, item in enumerate(items)]


def stray_temporaries(state_dir: Path) -> list[Path]:
    return sorted(state_dir.glob(".*.tmp"))


def default_params() -> dict[str, int]:
    return {spec.name: float32_bits(spec.default) for spec in ParamStore(None).specs}


# --------------------------------------------------------------------------- acknowledged, then killed

def test_mission_acknowledged_then_kill_9_is_served_bit_exact_after_the_restart(bench):
    for items in (read_mission(DEFAULT_MISSION), variant(4)):  # a first mission, then a replacement
        bench.upload(items)  # returns on MISSION_ACK ACCEPTED
        bench.kill()
        bench.restart()
        assert bench.mission() == fingerprints(items)


def test_param_value_of_an_accepted_set_then_kill_9_survives_the_restart(bench):
    before = param_bits(bench.gcs)
    confirmed = {"GUI_KX": bench.set_param("GUI_KX", 0.625), "NAV_SPEED": bench.set_param("NAV_SPEED", 3.75)}
    bench.kill()
    bench.restart()
    for name, value in confirmed.items():
        assert float32_bits(bench.gcs.param_get(name, timeout=2.0, tries=3)) == float32_bits(value)
    assert param_bits(bench.gcs) == {**before, **{n: float32_bits(v) for n, v in confirmed.items()}}


# --------------------------------------------------------------------------- killed at random moments

def upload_killed(bench: Bench, items: list[Item], kill_after_item: int, delay: float) -> bool:
    """Serve the upload of `items` up to item `kill_after_item`, wait `delay` s (listening), then
    kill -9 the autopilot; True if MISSION_ACK ACCEPTED arrived before the kill."""
    conn = bench.gcs.conn
    conn.mav.mission_count_send(1, 1, len(items), 0)
    acked = False
    kill_at = None
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and (kill_at is None or time.monotonic() < kill_at):
        wait = 0.1 if kill_at is None else max(0.0, kill_at - time.monotonic())
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True,
                              timeout=wait)
        if msg is None or msg.get_srcSystem() != 1:
            continue
        if msg.get_type() == "MISSION_ACK":
            acked = msg.type == mavlink.MAV_MISSION_ACCEPTED
            if kill_at is None:
                kill_at = time.monotonic() + delay
            continue
        if kill_at is None and msg.seq <= kill_after_item:
            conn.mav.send(items[msg.seq].message(1, 1))
            if msg.seq == kill_after_item:
                kill_at = time.monotonic() + delay
    bench.kill()
    return acked


def test_kill_9_at_random_moments_of_uploads_leaves_the_old_or_the_new_mission_whole(bench):
    rng = random.Random(SEED)
    current = read_mission(DEFAULT_MISSION)
    bench.upload(current)
    outcomes = []
    for index in range(ROUNDS):
        new = variant(index)
        # kill after any item, most often after the last one (the write happens then), 0..80 ms later
        # (the vehicle polls MAVLink every <= 50 ms while disarmed in lockstep)
        after = rng.choice([*range(len(new)), *[len(new) - 1] * len(new)])
        delay = rng.uniform(0.0, 0.08)
        acked = upload_killed(bench, new, after, delay)
        bench.restart()
        served = bench.mission()
        assert served in (fingerprints(current), fingerprints(new)), f"round {index}: a mission of neither"
        if acked:
            assert served == fingerprints(new), f"round {index}: ACCEPTED, then the old mission came back"
        assert not stray_temporaries(bench.state_dir)  # a write cut short leaves no debris
        outcomes.append(("new" if served == fingerprints(new) else "old", acked, after, len(new), round(delay, 4)))
        current = new if served == fingerprints(new) else current
    print(f"\nkill during upload (served, acked, after item, items, delay s): {outcomes}")


def test_kill_9_during_a_burst_of_param_sets_keeps_each_value_old_or_new(bench):
    rng = random.Random(SEED + 1)
    names = ("GUI_KY", "GUI_KZ", "CTL_KTHETA", "CTL_KPSI", "CTL_KF_U", "WP_RADIUS")
    for round_ in range(PARAM_ROUNDS):
        old = param_bits(bench.gcs)
        values = {name: 1.0 + 0.125 * (round_ + 1) + 0.0625 * i for i, name in enumerate(names)}  # exact in float32
        new = {name: float32_bits(value) for name, value in values.items()}
        conn = bench.gcs.conn
        for name, value in values.items():
            conn.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
        confirmed = set()
        deadline = time.monotonic() + rng.uniform(0.0, 0.08)
        while (remaining := deadline - time.monotonic()) > 0:
            msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=remaining)
            if msg is not None and float32_bits(msg.param_value) == new.get(msg.param_id.split("\x00")[0]):
                confirmed.add(msg.param_id.split("\x00")[0])
        bench.kill()
        bench.restart()
        after = param_bits(bench.gcs)
        for name in names:
            assert after[name] in (old[name], new[name]), f"round {round_}: {name} is neither old nor new"
        assert all(after[name] == new[name] for name in confirmed), f"round {round_}: a confirmed set was lost"
        assert {n: v for n, v in after.items() if n not in names} == {n: v for n, v in old.items() if n not in names}
        assert not any("corrupt" in text for text in bench.gcs.seen.texts())
        print(f"\nparam burst round {round_}: {len(confirmed)} of {len(names)} confirmed before the kill, "
              f"{sum(after[n] == new[n] for n in names)} new after the restart")


# --------------------------------------------------------------------------- corrupt state files

def _checksum_mismatch(data: bytes) -> bytes:
    """A well-formed envelope whose payload was edited after the checksum was computed."""
    document = json.loads(data)
    document["payload"]["edited"] = True
    return json.dumps(document).encode()


CORRUPTIONS = {
    "garbage": lambda data: random.Random(7).randbytes(300),
    "truncated": lambda data: data[:len(data) // 2],
    "checksum": _checksum_mismatch,
    "empty": lambda data: b"",
    "not_an_envelope": lambda data: b'{"items": []}',
}


@pytest.mark.parametrize("corruption", sorted(CORRUPTIONS))
def test_corrupt_state_files_are_reported_moved_aside_and_the_vehicle_starts_empty_with_defaults(bench, corruption):
    bench.upload(read_mission(DEFAULT_MISSION))
    bench.set_param("GUI_KX", 0.625)
    bench.kill()
    written = {}
    for name in ("mission.json", "params.json"):
        path = bench.state_dir / name
        written[name] = CORRUPTIONS[corruption](path.read_bytes())
        path.write_bytes(written[name])
    texts_before = len(bench.gcs.seen.statustexts)
    bench.restart()
    assert bench.mission() == []
    assert param_bits(bench.gcs) == default_params()
    bench.gcs.listen(3.0, until=lambda: sum("moved aside" in t for t in bench.gcs.seen.texts()[texts_before:]) >= 2)
    texts = bench.gcs.seen.texts()[texts_before:]
    for name, data in written.items():
        assert any(f"{name} is corrupt" in t and "moved aside" in t for t in texts), f"no STATUSTEXT for {name}"
        assert not (bench.state_dir / name).exists()
        aside = sorted(bench.state_dir.glob(f"{name}.corrupt-*"), key=lambda p: p.stat().st_mtime)
        assert aside and aside[-1].read_bytes() == data  # kept as it was, for inspection
    # and the vehicle works again: a new upload is accepted and survives the next kill
    bench.upload(read_mission(DEFAULT_MISSION))
    bench.kill_and_restart()
    assert bench.mission() == fingerprints(read_mission(DEFAULT_MISSION))
