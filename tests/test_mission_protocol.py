"""The mission protocol state machine (autopilot/mission_protocol.py) with an injected clock:
docs/mavlink-clients.md R4 (upload), R5 (download), R6 (clear, set current, progress)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import CurrentItemSet, MissionReplaced
from autopilot.mission import Mission, MissionStore, ned_to_geodetic
from autopilot.mission_protocol import ACTIVE, NO_MISSION, NOT_STARTED, MissionProtocol, Notice, Outgoing, Peer
from autopilot.params import VehicleConfig
from tests.support.home import HOME

GCS = Peer(255, 190, "gcs-address")
OTHER = Peer(245, 190, "other-address")
R = mavlink  # MAV_MISSION_* result codes


def lat_lon(north: float, east: float) -> tuple[int, int]:
    lat, lon = ned_to_geodetic(north, east, HOME)
    return round(lat * 1e7), round(lon * 1e7)


def item(seq: int, command: int = 16, frame: int = 3, p1: float = 0.0, p2: float = 0.0,
         p3: float = 0.0, p4: float = math.nan, x: int | None = None, y: int | None = None,
         z: float = -20.0, mission_type: int = 0, current: int = 0):
    default_x, default_y = lat_lon(40.0 * seq, 10.0)
    x = default_x if x is None else x
    y = default_y if y is None else y
    return mavlink.MAVLink_mission_item_int_message(1, 1, seq, frame, command, current, 1,
                                                    p1, p2, p3, p4, x, y, z, mission_type)


def helix_mission() -> list:
    """Home, DO_CHANGE_SPEED (z NaN as MAVSDK sends it), entry waypoint, LOITER_TURNS."""
    cx, cy = lat_lon(0.0, 0.0)
    return [item(0, frame=0, p4=0.0, x=cx, y=cy, z=0.0, current=1),
            item(1, command=178, frame=2, p1=1.0, p2=4.5, p3=-1.0, p4=0.0, x=0, y=0,
                 z=math.nan),
            item(2, p2=15.0, z=-50.0),
            item(3, command=18, p1=3.0, p3=80.0, x=cx, y=cy, z=-14.0)]


def make(tmp_path: Path, **kw) -> MissionProtocol:
    return MissionProtocol(MissionStore(tmp_path), home=HOME, **kw)


def only(out: list[Outgoing], kind: str, to: Peer | None = GCS):
    assert len(out) == 1, out
    assert out[0].msg.get_type() == kind, out[0].msg
    assert out[0].to == to
    return out[0].msg


def upload(proto: MissionProtocol, items: list, peer: Peer = GCS, t: float = 0.0):
    """Run an upload to completion; returns the final MISSION_ACK."""
    req = only(proto.handle(mavlink.MAVLink_mission_count_message(1, 1, len(items), 0), peer, t),
               "MISSION_REQUEST_INT", peer)
    while True:
        assert (req.target_system, req.target_component) == peer.ids  # R4.1
        out = proto.handle(items[req.seq], peer, t)
        msg = only(out, out[0].msg.get_type(), peer)
        if msg.get_type() == "MISSION_ACK":
            return msg
        req = msg


def bits(msg) -> tuple:
    return (msg.seq, msg.frame, msg.command, msg.autocontinue, msg.x, msg.y, msg.mission_type,
            *(struct.pack("<f", getattr(msg, f)) for f in ("param1", "param2", "param3",
                                                          "param4", "z")))


def test_upload_requests_each_item_and_accepts_only_after_the_last(tmp_path: Path) -> None:
    proto = make(tmp_path)
    items = helix_mission()
    out = proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), GCS, 0.0)
    for seq in range(4):
        req = only(out, "MISSION_REQUEST_INT")
        assert req.seq == seq and req.mission_type == 0
        assert len(proto.mission) == 0  # nothing replaced yet
        out = proto.handle(items[seq], GCS, 0.1 * seq)
    ack = only(out, "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    # persisted before the ACK was produced
    saved = json.loads((tmp_path / "mission.json").read_text())["payload"]["items"]
    assert len(saved) == 4 and saved[3]["param3"] == 80.0
    assert [bits(i.to_mavlink(1, 1)) for i in proto.mission.items] == [bits(i) for i in items]
    events = proto.drain_events()
    assert any(isinstance(e, MissionReplaced) and len(e.mission) == 4 for e in events)
    assert proto.mission_state() == NOT_STARTED and proto.current == 2


INVALID = [
    ("unsupported command", dict(command=65000), R.MAV_MISSION_UNSUPPORTED),
    ("unsupported frame", dict(frame=99), R.MAV_MISSION_UNSUPPORTED_FRAME),
    ("frame without position", dict(frame=2), R.MAV_MISSION_UNSUPPORTED_FRAME),
    ("infinite hold time", dict(p1=math.inf), R.MAV_MISSION_INVALID_PARAM1),
    ("negative acceptance radius", dict(p2=-3.0), R.MAV_MISSION_INVALID_PARAM2),
    ("loiter turns zero", dict(command=18, p1=0.0, p3=50.0), R.MAV_MISSION_INVALID_PARAM1),
    ("loiter turns NaN", dict(command=18, p1=math.nan, p3=50.0), R.MAV_MISSION_INVALID_PARAM1),
    ("loiter radius NaN", dict(command=18, p1=2.0, p3=math.nan), R.MAV_MISSION_INVALID_PARAM3),
    ("loiter radius zero", dict(command=18, p1=2.0, p3=0.0), R.MAV_MISSION_INVALID_PARAM3),
    ("latitude out of range", dict(x=910000000), R.MAV_MISSION_INVALID_PARAM5_X),
    ("longitude out of range", dict(y=1810000000), R.MAV_MISSION_INVALID_PARAM6_Y),
    ("z NaN", dict(z=math.nan), R.MAV_MISSION_INVALID_PARAM7),
    ("too deep", dict(z=-301.0), R.MAV_MISSION_INVALID_PARAM7),
    ("above the surface", dict(z=5.0), R.MAV_MISSION_INVALID_PARAM7),
    ("wrong item mission_type", dict(mission_type=1), R.MAV_MISSION_INVALID),
    ("MAVProxy 1e7-scaled local item", dict(frame=1, x=100000000, y=50000000, z=3.0),
     R.MAV_MISSION_INVALID_PARAM5_X),
    ("too far from home", dict(x=lat_lon(6000.0, 0.0)[0]), R.MAV_MISSION_INVALID_PARAM5_X),
    ("speed out of range", dict(command=178, frame=2, p2=50.0), R.MAV_MISSION_INVALID_PARAM2),
    ("speed NaN", dict(command=178, frame=2, p2=math.nan), R.MAV_MISSION_INVALID_PARAM2),
    ("time-of-day delay", dict(command=93, frame=2, p1=-1.0), R.MAV_MISSION_INVALID_PARAM1),
]


@pytest.mark.parametrize(("label", "bad", "code"), INVALID, ids=[c[0] for c in INVALID])
def test_invalid_item_is_refused_with_its_code_and_the_old_mission_stays(
        tmp_path: Path, label: str, bad: dict, code: int) -> None:
    proto = make(tmp_path)
    assert upload(proto, helix_mission()).type == R.MAV_MISSION_ACCEPTED
    old = proto.mission
    proto.drain_events()
    items = helix_mission()[:2] + [item(2, **bad)]
    ack = upload(proto, items, t=5.0)
    assert ack.type == code, label
    assert proto.mission is old
    on_file = MissionStore(tmp_path).mission  # the file still holds the old mission
    assert [bits(i.to_mavlink(1, 1)) for i in on_file.items] == [
        bits(i.to_mavlink(1, 1)) for i in old.items]
    notices = [e.text for e in proto.drain_events() if isinstance(e, Notice)]
    assert any("mission item 2" in text for text in notices), notices


def test_radius_nan_message_names_the_item(tmp_path: Path) -> None:
    proto = make(tmp_path)
    upload(proto, [item(0), item(1, command=18, p1=1.0, p3=math.nan)])
    texts = [e.text for e in proto.drain_events() if isinstance(e, Notice)]
    assert "mission item 1: NAV_LOITER_TURNS radius is NaN" in texts[0]


@pytest.mark.parametrize(("field", "code"), [("x", R.MAV_MISSION_INVALID_PARAM5_X),
                                             ("y", R.MAV_MISSION_INVALID_PARAM6_Y)])
def test_float_mission_item_with_nan_position_is_refused(tmp_path: Path, field: str,
                                                         code: int) -> None:
    proto = make(tmp_path)
    good = dict(x=43.0001, y=5.0001)
    good[field] = math.nan
    float_item = mavlink.MAVLink_mission_item_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0,
                                                      good["x"], good["y"], -10.0, 0)
    assert upload(proto, [item(0), float_item]).type == code
    assert len(proto.mission) == 0


def test_float_mission_item_is_accepted_and_stored_as_int(tmp_path: Path) -> None:
    proto = make(tmp_path)
    float_item = mavlink.MAVLink_mission_item_message(1, 1, 1, 3, 16, 0, 1, 0, 0, 0, 0,
                                                      43.0001234, 5.0004321, -10.0, 0)
    assert upload(proto, [item(0), float_item]).type == R.MAV_MISSION_ACCEPTED
    stored = proto.mission.items[1]
    assert (stored.x, stored.y) == (430001234, 50004321)


def test_count_over_capacity_is_no_space(tmp_path: Path) -> None:
    proto = make(tmp_path, config=lambda: VehicleConfig(capacity=10))
    ack = only(proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 11, 0), GCS, 0.0),
               "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_NO_SPACE and not proto.uploading


def test_wrong_or_duplicate_seq_re_requests_the_expected_one(tmp_path: Path) -> None:
    proto = make(tmp_path)
    items = helix_mission()
    proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), GCS, 0.0)
    assert only(proto.handle(items[0], GCS, 0.1), "MISSION_REQUEST_INT").seq == 1
    assert only(proto.handle(items[2], GCS, 0.2), "MISSION_REQUEST_INT").seq == 1  # skipped
    assert only(proto.handle(items[0], GCS, 0.3), "MISSION_REQUEST_INT").seq == 1  # duplicate
    for seq in (1, 2):
        assert only(proto.handle(items[seq], GCS, 0.4), "MISSION_REQUEST_INT").seq == seq + 1
    assert only(proto.handle(items[3], GCS, 0.5), "MISSION_ACK").type == R.MAV_MISSION_ACCEPTED


def second_upload(tmp_path: Path, first_item_at: float) -> tuple[MissionProtocol, Mission]:
    """A vehicle with the helix mission, and a 3-item upload begun at t = 100 s whose item 0
    came at `first_item_at`: (protocol, the helix mission)."""
    proto = make(tmp_path)
    upload(proto, helix_mission())
    old = proto.mission
    proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 3, 0), GCS, 100.0)
    proto.handle(item(0), GCS, first_item_at)
    return proto, old


def test_silence_is_retried_five_times_then_cancelled(tmp_path: Path) -> None:
    proto, old = second_upload(tmp_path, 100.2)  # then nothing more arrives
    assert proto.tick(101.69) == []
    times = [100.2 + 1.5 * k for k in range(1, 6)]
    for t in times:
        assert proto.tick(t - 0.01) == []
        assert only(proto.tick(t), "MISSION_REQUEST_INT").seq == 1
    ack = only(proto.tick(times[-1] + 1.5), "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_OPERATION_CANCELLED
    assert proto.mission is old and not proto.uploading
    assert proto.tick(200.0) == []


def test_wrong_items_are_not_progress_and_cannot_hold_the_upload(tmp_path: Path) -> None:
    proto, old = second_upload(tmp_path, 100.2)
    for step in range(1, 33):  # the uploader only ever sends item 0 again, 20 a second, for 1.6 s
        assert only(proto.handle(item(0), GCS, 100.2 + 0.05 * step), "MISSION_REQUEST_INT").seq == 1
    t = 100.2 + 0.05 * 32  # no progress for more than retry_timeout: another station may take over ...
    assert proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), OTHER, t)[0].to == GCS
    proto.handle(mavlink.MAVLink_mission_clear_all_message(1, 1, 0), OTHER, t)
    assert proto.mission is not old  # ... and did (cleared the mission)


def test_wrong_items_alone_end_in_cancellation_after_the_retries(tmp_path: Path) -> None:
    proto, old = second_upload(tmp_path, 100.25)
    acks, t = [], 100.25
    while not acks and t < 120.0:
        t += 0.25  # exact in binary: the retry instants are not blurred by rounding
        proto.handle(item(2), GCS, t)
        acks = [o.msg for o in proto.tick(t) if o.msg.get_type() == "MISSION_ACK"]
    assert acks[0].type == R.MAV_MISSION_OPERATION_CANCELLED
    assert t == 100.25 + 6 * 1.5  # 5 retries 1.5 s apart, then cancelled: as if it had been silent
    assert proto.mission is old and not proto.uploading


def test_another_station_is_denied_while_an_upload_progresses_and_takes_over_a_stalled_one(
        tmp_path: Path) -> None:
    proto = make(tmp_path)
    proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), GCS, 0.0)
    proto.handle(helix_mission()[0], GCS, 1.0)
    ack = only(proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), OTHER, 2.0),
               "MISSION_ACK", OTHER)
    assert ack.type == R.MAV_MISSION_DENIED
    out = proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), OTHER, 2.6)
    assert [(o.msg.get_type(), o.to) for o in out] == [("MISSION_ACK", GCS),
                                                      ("MISSION_REQUEST_INT", OTHER)]
    assert out[0].msg.type == R.MAV_MISSION_OPERATION_CANCELLED
    assert proto.handle(helix_mission()[1], GCS, 2.7) == []  # the stalled sender is ignored
    only(proto.handle(item(0), OTHER, 2.8), "MISSION_REQUEST_INT", OTHER)
    assert only(proto.handle(item(1), OTHER, 2.9), "MISSION_ACK", OTHER).type == 0
    assert len(proto.mission) == 2


def test_same_station_restarting_an_upload_restarts_it(tmp_path: Path) -> None:
    proto = make(tmp_path)
    proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), GCS, 0.0)
    proto.handle(helix_mission()[0], GCS, 0.1)
    assert upload(proto, [item(0), item(1)], t=0.2).type == R.MAV_MISSION_ACCEPTED
    assert len(proto.mission) == 2


@pytest.mark.parametrize("mission_type", [1, 2])
def test_fence_and_rally_are_unsupported(tmp_path: Path, mission_type: int) -> None:
    proto = make(tmp_path)
    for msg in (mavlink.MAVLink_mission_count_message(1, 1, 3, mission_type),
                mavlink.MAVLink_mission_request_list_message(1, 1, mission_type),
                mavlink.MAVLink_mission_clear_all_message(1, 1, mission_type)):
        ack = only(proto.handle(msg, GCS, 0.0), "MISSION_ACK")
        assert (ack.type, ack.mission_type) == (R.MAV_MISSION_UNSUPPORTED, mission_type)
    assert not proto.uploading


def test_count_zero_clears(tmp_path: Path) -> None:
    proto = make(tmp_path)
    upload(proto, helix_mission())
    ack = only(proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 0, 0), GCS, 1.0),
               "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_ACCEPTED and len(proto.mission) == 0
    assert proto.mission_state() == NO_MISSION
    assert len(MissionStore(tmp_path).mission) == 0


def test_mavsdk_placeholder_upload_is_accepted_as_clear(tmp_path: Path) -> None:
    proto = MissionProtocol(MissionStore(tmp_path), home=HOME, home_is_item0=False)
    upload(proto, helix_mission())
    placeholder = item(0, frame=3, command=16, current=1, x=0, y=0, z=0.0, p4=0.0)
    assert upload(proto, [placeholder]).type == R.MAV_MISSION_ACCEPTED
    assert len(proto.mission) == 1 and not proto.has_flown_items()
    assert proto.mission_state() == NO_MISSION


def test_lost_final_ack_is_repeated(tmp_path: Path) -> None:
    proto = make(tmp_path)
    items = helix_mission()
    upload(proto, items)
    ack = only(proto.handle(items[3], GCS, 1.0), "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_ACCEPTED
    assert proto.handle(items[3], OTHER, 1.0) == []


def test_ground_station_ack_during_upload_abandons_it(tmp_path: Path) -> None:
    proto = make(tmp_path)
    proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), GCS, 0.0)
    assert proto.handle(mavlink.MAVLink_mission_ack_message(1, 1, 3, 0), GCS, 0.1) == []
    assert not proto.uploading and proto.tick(10.0) == []


def test_download_answers_pipelined_out_of_order_requests_bit_exact(tmp_path: Path) -> None:
    proto = make(tmp_path)
    items = helix_mission()
    upload(proto, items)
    count = only(proto.handle(mavlink.MAVLink_mission_request_list_message(1, 1, 0), GCS, 1.0),
                 "MISSION_COUNT")
    assert count.count == 4 and (count.target_system, count.target_component) == GCS.ids
    out = []
    for seq in (3, 1, 0, 2, 1):  # all at once, out of order, one repeated (MAVProxy does 5)
        out += proto.handle(mavlink.MAVLink_mission_request_int_message(1, 1, seq, 0), GCS, 1.0)
    got = {o.msg.seq: o.msg for o in out}
    assert all(o.msg.get_type() == "MISSION_ITEM_INT" and o.to == GCS for o in out)
    assert [bits(got[s]) for s in range(4)] == [bits(i) for i in items]
    assert math.isnan(got[1].z) and math.isnan(got[3].param4)  # NaN stays NaN
    assert [got[s].current for s in range(4)] == [0, 0, 1, 0]  # the current item is marked


def test_float_request_is_answered_with_an_int_item(tmp_path: Path) -> None:
    proto = make(tmp_path)
    upload(proto, helix_mission())
    out = proto.handle(mavlink.MAVLink_mission_request_message(1, 1, 2, 0), GCS, 1.0)
    assert only(out, "MISSION_ITEM_INT").seq == 2


def test_request_out_of_range_is_invalid_sequence(tmp_path: Path) -> None:
    proto = make(tmp_path)
    upload(proto, helix_mission())
    ack = only(proto.handle(mavlink.MAVLink_mission_request_int_message(1, 1, 4, 0), GCS, 1.0),
               "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_INVALID_SEQUENCE


def test_clear_all_clears_and_acknowledges(tmp_path: Path) -> None:
    proto = make(tmp_path)
    upload(proto, helix_mission())
    ack = only(proto.handle(mavlink.MAVLink_mission_clear_all_message(1, 1, 0), GCS, 1.0),
               "MISSION_ACK")
    assert ack.type == R.MAV_MISSION_ACCEPTED and len(proto.mission) == 0


def test_set_current_answers_mission_current_with_the_new_seq(tmp_path: Path) -> None:
    proto = make(tmp_path)
    upload(proto, helix_mission())
    proto.drain_events()
    current = only(proto.handle(mavlink.MAVLink_mission_set_current_message(1, 1, 3), GCS, 1.0),
                   "MISSION_CURRENT", None)
    assert current.seq == 3 and current.total == 3  # ardusub: home excluded, seq == total
    assert proto.drain_events() == [CurrentItemSet(3)]
    current = only(proto.handle(mavlink.MAVLink_mission_set_current_message(1, 1, 9), GCS, 1.1),
                   "MISSION_CURRENT", None)
    assert current.seq == 3  # unchanged: item 9 does not exist
    assert isinstance(proto.drain_events()[0], Notice)


def test_mission_current_reports_state_and_mode(tmp_path: Path) -> None:
    proto = MissionProtocol(MissionStore(tmp_path), home=HOME, home_is_item0=False)
    empty = proto.mission_current()
    assert (empty.total, empty.mission_state) == (65535, NO_MISSION)
    # generic: item 0 is flown, so it is a waypoint at the entry depth (not home at the surface,
    # from where the dive to item 2 would be steeper than MIS_MAX_ELEV)
    assert upload(proto, [item(0, z=-50.0)] + helix_mission()[1:]).type == R.MAV_MISSION_ACCEPTED
    proto.progress, proto.in_mission_mode = ACTIVE, True
    current = proto.mission_current()
    assert (current.total, current.mission_state, current.mission_mode) == (4, ACTIVE, 1)
    reached = proto.item_reached(2)
    assert reached.to is None and reached.msg.seq == 2


def test_the_vehicles_own_retries_do_not_keep_a_stalled_upload_from_being_taken_over(tmp_path: Path) -> None:
    """Issue 12: each re-request reset the stall timer, so a second station could never take over
    an upload whose sender went silent (the vehicle retries every 1.5 s for 7.5 s)."""
    proto = make(tmp_path)
    proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 4, 0), GCS, 0.0)
    retried = [o.msg for o in proto.tick(1.6)]
    assert [m.get_type() for m in retried] == ["MISSION_REQUEST_INT"]  # the vehicle asks again at 1.6 s
    out = proto.handle(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), OTHER, 2.0)  # 0.4 s after the retry
    assert [(o.msg.get_type(), o.to) for o in out] == [("MISSION_ACK", GCS), ("MISSION_REQUEST_INT", OTHER)]
    assert out[0].msg.type == R.MAV_MISSION_OPERATION_CANCELLED
