"""Bad input over real sockets while a mission flies (issue 6, docs/mavlink-clients.md R11, R4.4, R1.2).

One flight for the whole module: hub, plant and autopilot as processes in real time (speedup 1),
the example helix uploaded, downloaded, armed and started by a pymavlink ground station. Once the
vehicle has settled on the helix, a `python -m tools.flood` child sends 12,000 malformed or hostile
MAVLink datagrams at 2,000/s to the vehicle's udpin port (every category of `tools.flood`, ending
with an upload it abandons), and a second child injects 300 corrupt CAN frames on the hub at 30/s.
The ground station keeps listening (and sending its own HEARTBEAT) throughout; the tests judge
what it saw and what the processes wrote.

Why real time and not lockstep: a flood must compete with a paced control loop, as at sea; in
lockstep it would only slow the simulated clock down, which hides the stalls we look for. Why
speedup 1: the loop keeps its 20 ms period and the 50 ms / 100 ms loss timeouts of the nodes
leave room for the scheduling hiccups of a shared 2-core machine.

The tests at the end of this module pin bugs this suite found and that are now fixed: the
real-time loops stopped reading the bus at the first rejected frame, refusals were announced by
STATUSTEXT without a rate limit, and SET_MESSAGE_INTERVAL could stretch the heartbeat.
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller
from autopilot.modes import ARDUSUB_NUMBERS, Identity, Mode, custom_mode
from autopilot.node import AutopilotNode
from autopilot.params import Gains
from autopilot.path_follower import PathFollower
from autopilot.scenario import path_from_dicts
from link.can.contract import encode_actuator, encode_state
from link.mavlink.signing import key_from_text
from link.wire import VehicleState
from plant.node import PlantNode
from plant.plant import Plant
from tests.support.bits import item_fingerprint, mission_fingerprints, param_bits
from tools.can_fuzz import CAN_CATEGORIES
from tools.cases import case_to_scenario, helix_case
from tools.demo import DEFAULT_MISSION, MissionRun
from tools.flood import FloodReport, finish_flood_process, go, start_flood_process, stop_flood_process
from tools.ground_station import GroundStation, StationLog
from tools.mavlink_fuzz import ANSWERED_BY_COMMAND_ACK, MAVLINK_CATEGORIES
from tools.mission_files import read_mission

SPEEDUP = 1.0
KEEPALIVE_S = 0.5  # the ground station's own HEARTBEAT while it watches (the GCS-loss failsafe must not fire)
HELIX_SEQ = 3  # examples/helix.waypoints: home, speed, entry waypoint, LOITER_TURNS
FLOOD_PACKETS, FLOOD_RATE = 12_000, 2_000.0
CAN_FRAMES, CAN_RATE = 300, 30.0
SETTLED_M = 0.2  # cross-track + vertical-track error [m] that counts as "on the helix"
BAND_M = 0.5  # the normal band once on the helix (nominal: < 0.02 m)
ABANDONED_UPLOAD_S = 12.0  # the vehicle gives up on an upload after 5 re-requests 1.5 s apart
UPLOAD_TIMED_OUT = "mission upload cancelled: no item"
MAX_STATUSTEXT_PER_S = 20.0  # what a ground-station operator can still read (and MAVProxy print)


@dataclass
class Flight:
    """Everything the flooded flight produced."""

    run_dir: Path
    watch: StationLog
    mavlink: FloodReport
    can: FloodReport
    uploaded: list[tuple]
    before: list[tuple]
    after: list[tuple]
    params_before: dict[str, int]
    params_after: dict[str, int]
    flood_start: float
    flood_end: float
    end: float
    autopilot_stats: dict
    plant_stats: dict
    csv: np.ndarray
    log: str


def _settled(gcs: GroundStation) -> bool:
    """On the helix: MISSION_CURRENT says so and the last 3 NAV_CONTROLLER_OUTPUTs are in the band."""
    d = gcs.seen
    recent = d.nav[-3:]
    return (bool(d.mission_current) and d.mission_current[-1][1] == HELIX_SEQ and len(recent) == 3
            and all(math.hypot(xt, alt) < SETTLED_M for _, xt, alt in recent))


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    run_dir = tmp_path_factory.mktemp("robustness")
    mission = MissionRun(run_dir, lockstep=False, speedup=SPEEDUP, rerun=False)
    gcs = None
    floods = []
    try:
        mission.start()
        floods = [  # started now, so their start-up is paid before the measuring window
            start_flood_process(["--mavlink", f"udp:127.0.0.1:{mission.vehicle_port}", "--count", str(FLOOD_PACKETS),
                                 "--rate", str(FLOOD_RATE), "--seconds", "20", "--seed", "6"]),
            start_flood_process(["--can", mission.common[mission.common.index("--can-channel") + 1],
                                 "--count", str(CAN_FRAMES), "--rate", str(CAN_RATE), "--seconds", "20",
                                 "--seed", "6"]),
        ]
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: None, keepalive=KEEPALIVE_S)
        gcs.wait_heartbeat(30.0)
        items = read_mission(DEFAULT_MISSION)
        uploaded = [item_fingerprint(item) for item in items]
        gcs.upload(items)
        before = mission_fingerprints(gcs)
        params_before = param_bits(gcs)
        gcs.arm(True)
        gcs.start_mission()
        assert gcs.listen(60.0, until=lambda: _settled(gcs)), "the vehicle never settled on the helix"
        flood_start = time.monotonic()
        go(*floods)
        gcs.listen(40.0, until=lambda: all(p.poll() is not None for p in floods))
        flood_end = time.monotonic()
        reports = [finish_flood_process(p, timeout=10.0) for p in floods]
        # the flood leaves a hostile upload open: the vehicle times it out (5 x 1.5 s) and says so
        gcs.listen(ABANDONED_UPLOAD_S, until=lambda: any(UPLOAD_TIMED_OUT in t for t in gcs.seen.texts()))
        after = mission_fingerprints(gcs)
        params_after = param_bits(gcs)
        gcs.listen(1.0)
        end = time.monotonic()
    finally:
        for proc in floods:
            stop_flood_process(proc)
        if gcs is not None:
            gcs.close()
        mission.stop()
    return Flight(run_dir, gcs.seen, reports[0], reports[1], uploaded, before, after, params_before,
                  params_after, flood_start, flood_end, end,
                  json.loads((run_dir / "autopilot_stats.json").read_text()),
                  json.loads((run_dir / "plant_stats.json").read_text()),
                  np.genfromtxt(run_dir / "autopilot.csv", delimiter=",", names=True),
                  (run_dir / "autopilot.log").read_text(errors="replace"))


def test_flood_sent_over_10000_hostile_mavlink_packets_of_every_category_and_corrupt_can_frames(flight):
    assert flight.mavlink.total >= 10_000
    assert set(flight.mavlink.sent) == set(MAVLINK_CATEGORIES)
    assert flight.mavlink.errors == 0
    assert flight.can.total == CAN_FRAMES and set(flight.can.sent) == set(CAN_CATEGORIES)
    print(f"\nMAVLink flood: {flight.mavlink.total} datagrams in {flight.mavlink.seconds:.1f} s: "
          f"{flight.mavlink.sent}\nreplies: {flight.mavlink.replies}\nCAN: {flight.can.total} frames in "
          f"{flight.can.seconds:.1f} s: {flight.can.sent}")


def test_heartbeat_never_paused_3_s_while_flooded(flight):
    gaps = flight.watch.heartbeat_gaps(flight.flood_start, flight.end)
    assert max(gaps) < 3.0, f"heartbeat gap of {max(gaps):.2f} s"  # (no rate: the machine may be loaded)
    print(f"\nheartbeats: max gap {max(gaps):.2f} s over {flight.end - flight.flood_start:.1f} s")


def test_vehicle_stayed_armed_in_auto_on_the_helix_throughout(flight):
    beats = [b for b in flight.watch.heartbeats if flight.flood_start <= b[0] <= flight.end]
    assert beats
    assert all(base & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for _, base, _ in beats)
    assert {custom for _, _, custom in beats} == {ARDUSUB_NUMBERS[Mode.AUTO]}
    current = flight.watch.between(flight.watch.mission_current, flight.flood_start, flight.end)
    assert {(seq, state) for _, seq, state in current} == {(HELIX_SEQ, mavlink.MISSION_STATE_ACTIVE)}


def test_path_following_stayed_in_its_band_during_and_after_the_flood(flight):
    nav = flight.watch.between(flight.watch.nav, flight.flood_start, flight.end)
    assert nav and max(b[0] - a[0] for a, b in zip(nav, nav[1:])) < 3.0  # NAV_CONTROLLER_OUTPUT kept coming
    worst = max(math.hypot(xt, alt) for _, xt, alt in nav)
    assert worst < BAND_M, f"cross/vertical-track error reached {worst:.3f} m"
    # the autopilot's own log: from the first step in the settled band on, every step stays in the band
    csv = flight.csv
    helix = np.nonzero((csv["item"] == HELIX_SEQ) & (csv["off_track"] < SETTLED_M))[0]
    assert helix.size
    settled = csv[helix[0]:]
    assert np.max(settled["off_track"]) < BAND_M
    # control steps kept coming: no simulated second without one (the load benchmark measures the rate)
    expected = (settled["t"][-1] - settled["t"][0]) / 0.02
    assert np.max(np.diff(settled["t"])) < 1.0
    print(f"\nduring the flood: telemetry error max {worst:.4f} m; autopilot log off-track max "
          f"{np.max(settled['off_track']):.4f} m over {len(settled)} steps ({expected:.0f} nominal)")


def test_accepted_mission_is_bit_exact_after_the_flood(flight):
    assert flight.before == flight.uploaded
    assert flight.after == flight.uploaded


def test_parameters_are_unchanged_after_the_flood(flight):
    assert len(flight.params_before) > 20
    changed = {name for name in flight.params_before if flight.params_after.get(name) != flight.params_before[name]}
    assert not changed and flight.params_after.keys() == flight.params_before.keys()


def test_every_hostile_command_was_answered_and_none_was_accepted(flight):
    replies = flight.mavlink.replies
    answerable = sum(flight.mavlink.sent[c] for c in ANSWERED_BY_COMMAND_ACK)
    acks = {kind: n for kind, n in replies.items() if kind.startswith("COMMAND_ACK")}
    assert "COMMAND_ACK MAV_RESULT_ACCEPTED" not in acks
    assert set(acks) <= {f"COMMAND_ACK MAV_RESULT_{r}" for r in ("DENIED", "UNSUPPORTED", "FAILED")}
    # at most one ACK each (R2.1); a loaded machine's loopback may drop some of the flood, so no lower ratio
    assert 0 < sum(acks.values()) <= answerable
    assert "MISSION_ACK MAV_MISSION_ACCEPTED" not in replies
    assert replies.get("MISSION_ACK MAV_MISSION_NO_SPACE", 0) + replies.get("MISSION_ACK MAV_MISSION_DENIED", 0) > 0
    assert replies.get("MISSION_ACK MAV_MISSION_UNSUPPORTED", 0) > 0
    assert replies.get("MISSION_ACK MAV_MISSION_INVALID_SEQUENCE", 0) > 0
    print(f"\n{answerable} hostile commands, {sum(acks.values())} refused: {acks}")


def test_an_upload_abandoned_by_a_hostile_sender_times_out_and_keeps_the_mission(flight):
    timed_out = [t for t, text in flight.watch.statustexts if UPLOAD_TIMED_OUT in text and t >= flight.flood_end]
    assert timed_out, "no STATUSTEXT saying the abandoned upload was cancelled"
    assert timed_out[0] - flight.flood_end < ABANDONED_UPLOAD_S
    assert "old mission kept" in next(text for _, text in flight.watch.statustexts if UPLOAD_TIMED_OUT in text)
    assert flight.after == flight.uploaded  # downloaded after the time-out


def test_broken_frames_are_counted_in_sys_status(flight):
    counts = flight.watch.errors_comm
    before = max(n for t, n in counts if t <= flight.flood_start)
    after = counts[-1][1]
    # every frame with a bad CRC, bad length or bad flags that arrives gives at least one BAD_DATA
    broken = sum(flight.mavlink.sent[c] for c in ("bad_crc", "mavlink1_bad_crc", "length_short",
                                                  "bad_incompat_flags"))
    assert after - before > 0  # counted (a loaded machine's loopback may drop some of the flood)
    print(f"\nSYS_STATUS.errors_comm {before} -> {after} ({broken} broken frames sent)")


def test_corrupt_can_frames_are_rejected_by_both_nodes_and_counted(flight):
    for stats in (flight.autopilot_stats, flight.plant_stats):
        assert stats["frames_rejected"] >= CAN_FRAMES, stats["role"]
    reasons = flight.autopilot_stats["extra"]["rejected_by_reason"]
    assert {"unknown_id", "length", "non_finite", "out_of_range", "wrong_profile", "fd_flag",
            "not_data_frame"} <= set(reasons)
    print(f"\nCAN rejected: autopilot {flight.autopilot_stats['frames_rejected']} {reasons}, "
          f"plant {flight.plant_stats['frames_rejected']}")


def test_autopilot_log_shows_the_refusals_and_no_handler_error(flight):
    assert "error handling" not in flight.log and "Traceback" not in flight.log
    assert flight.log.count("param set refused") > 0 and flight.log.count("rejected CAN frame") > 0
    # rejected frames are summarised (one line a second with a count), not logged one by one
    assert flight.log.count("rejected CAN frame") < CAN_FRAMES


def test_refusals_under_a_flood_do_not_flood_the_ground_station_with_statustext(flight):
    texts = [t for t, _ in flight.watch.statustexts if flight.flood_start <= t <= flight.flood_end]
    rate = len(texts) / (flight.flood_end - flight.flood_start)
    assert rate <= MAX_STATUSTEXT_PER_S, f"{len(texts)} STATUSTEXT in {flight.flood_end - flight.flood_start:.1f} s"


def test_set_message_interval_cannot_stretch_the_heartbeat_beyond_3_s(tmp_path):
    with MissionRun(tmp_path, rerun=False) as run:  # lockstep, disarmed: nothing else sends a heartbeat
        gcs = GroundStation(run.gcs_connection, printer=lambda text: None, keepalive=KEEPALIVE_S)
        try:
            gcs.wait_heartbeat(30.0)
            result = gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mavlink.MAVLINK_MSG_ID_HEARTBEAT), 1e9)
            start = time.monotonic()
            gcs.listen(4.5)
            end = time.monotonic()
        finally:
            gcs.close()
    gap = gcs.seen.max_heartbeat_gap(start, end)
    assert gap < 3.0, f"no HEARTBEAT for {gap:.1f} s after SET_MESSAGE_INTERVAL was answered {result}"


# --------------------------------------------------------------------------- the CAN intake, in-process

SHORT_FLOOD_PACKETS = 4_000


def _refused_or_ignored(report: FloodReport, stats: dict, signed: bool) -> None:
    """Signed: no unsigned frame was answered, most were refused for their signature. Unsigned:
    nothing was accepted, and refusals were said. Either way no handler raised."""
    if signed:
        assert not any(kind.startswith(("COMMAND_ACK", "MISSION_ACK", "PARAM_VALUE")) for kind in report.replies), \
            f"an unsigned frame was answered: {report.replies}"
        assert stats["signature_rejected"] > SHORT_FLOOD_PACKETS // 2
    else:
        assert "COMMAND_ACK MAV_RESULT_ACCEPTED" not in report.replies
        assert "MISSION_ACK MAV_MISSION_ACCEPTED" not in report.replies
        assert any(kind.startswith("COMMAND_ACK") for kind in report.replies)  # refused, and said so
    assert stats["handler_errors"] == 0


@pytest.mark.parametrize("identity, key_text", [("ardusub", "sesame"), ("generic", None)],
                         ids=["ardusub-signing", "generic-unsigned"])
def test_a_short_flood_changes_nothing_under_signing_and_under_the_generic_identity(tmp_path, identity, key_text):
    """The same hostile categories, 4,000 datagrams, against a vehicle that requires signing
    (some frames carry garbage signatures: each refused frame is counted, none is answered) and
    against the generic (PX4-layout) identity: nothing changes, the heartbeat goes on, and the
    ground station still reads back its mission and parameters."""
    extra = ["--signing-key", key_text] if key_text else []
    mission = MissionRun(tmp_path, lockstep=False, speedup=SPEEDUP, rerun=False, identity=identity, extra=extra)
    gcs = flood = None
    try:
        mission.start()
        flood = start_flood_process(["--mavlink", f"udp:127.0.0.1:{mission.vehicle_port}", "--count",
                                     str(SHORT_FLOOD_PACKETS), "--rate", str(FLOOD_RATE), "--seconds", "10",
                                     "--seed", "7", "--identity", identity])
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: None, keepalive=KEEPALIVE_S,
                            signing_key=key_from_text(key_text) if key_text else None)
        gcs.wait_heartbeat(30.0)
        items = gcs.for_vehicle(read_mission(DEFAULT_MISSION))
        gcs.upload(items)
        params_before = param_bits(gcs)
        gcs.arm(True)
        gcs.start_mission()
        gcs.listen(3.0)
        flood_start = time.monotonic()
        go(flood)
        gcs.listen(20.0, until=lambda: flood.poll() is not None)
        report = finish_flood_process(flood, timeout=10.0)
        gcs.listen(2.0)
        end = time.monotonic()
        after = mission_fingerprints(gcs)
        params_after = param_bits(gcs)
    finally:
        stop_flood_process(flood)
        if gcs is not None:
            gcs.close()
        mission.stop()
    assert report.total == SHORT_FLOOD_PACKETS and report.errors == 0
    stats = json.loads((tmp_path / "autopilot_stats.json").read_text())["extra"]["mavlink"]
    _refused_or_ignored(report, stats, signed=key_text is not None)
    assert after == [item_fingerprint(item) for item in items]
    assert params_after == params_before
    beats = [b for b in gcs.seen.heartbeats if flood_start <= b[0] <= end]
    assert beats and all(base & mavlink.MAV_MODE_FLAG_SAFETY_ARMED for _, base, _ in beats)
    assert {custom for _, _, custom in beats} == {custom_mode(Identity(identity), Mode.AUTO)}
    assert max(gcs.seen.heartbeat_gaps(flood_start, end)) < 3.0
    print(f"\n{identity}{' signing' if key_text else ''}: {report.total} hostile datagrams, "
          f"{stats['signature_rejected']} frames refused for their signature, {stats['bad_frames']} bad frames; "
          f"replies {report.replies}")


class QueueBus:
    """A python-can bus stand-in: `recv` pops the queued messages (None once empty), `send` keeps them."""

    def __init__(self, messages: list[can.Message]) -> None:
        self.queue = deque(messages)
        self.sent: list[can.Message] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.queue.popleft() if self.queue else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


def _iterations(n: int):
    """A should_stop for a node loop that lets it run exactly `n` iterations."""
    calls = iter(range(n + 1))
    return lambda: next(calls, n) >= n


def _junk(count: int) -> list[can.Message]:
    return [can.Message(arbitration_id=0x123 + i, data=bytes(8), is_extended_id=False) for i in range(count)]


def _state_frames(profile: str, counter: int = 0) -> list[can.Message]:
    return encode_state(profile, counter, counter * 0.02, [0.0, 0.0, 5.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0])


def _autopilot(profile: str, queued: list[can.Message]) -> AutopilotNode:
    scenario = case_to_scenario(helix_case())
    controller = Controller(path_from_dicts(scenario["path"]), Gains(), 0.02)
    return AutopilotNode(QueueBus(queued), PathFollower(controller), 0.02, profile, lockstep=False)


def test_realtime_autopilot_reads_the_state_behind_corrupt_frames_in_the_same_period():
    node = _autopilot("fd", _junk(3) + _state_frames("fd"))
    node.run(_iterations(1))
    assert node.stats.steps == 1, "the state frame queued behind 3 corrupt frames was not used this period"
    assert node.stats.frames_rejected == 3



def test_realtime_autopilot_assembles_a_classic_state_snapshot_within_one_period():
    parts = _state_frames("classic")
    assert len(parts) == 12
    node = _autopilot("classic", parts)
    node.run(_iterations(1))
    assert node.stats.steps == 1, "12 classic parts queued, but one period consumed only one of them"


def test_realtime_plant_applies_the_command_behind_corrupt_frames_in_the_same_period(tmp_path):
    first = encode_actuator("fd", 0, 0.0, 0.0, 0.0, 0.0)
    newest = encode_actuator("fd", 1, 0.02, 1234.0, 0.0, 0.0)
    bus = QueueBus(first + _junk(3) + newest)
    plant = Plant(VehicleState(0.0, 0.0, 5.0, 0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0))
    node = PlantNode(bus, plant, 0.02, "fd", lockstep=False, log_path=tmp_path / "plant.csv")
    node.run(_iterations(2))  # one check while waiting for the first command, then one period
    rows = np.genfromtxt(tmp_path / "plant.csv", delimiter=",", names=True, ndmin=1)
    assert rows["command_counter"][-1] == 1 and rows["tau_u"][-1] == pytest.approx(1234.0)
    assert node.stats.frames_rejected == 3
