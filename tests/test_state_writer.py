"""State files written off the control thread (issue 12: 600 PARAM_SETs, each fsynced on the
control thread, stalled the loop): `persist.DurableWriter`, and the parameter and mission stores
that answer only once their file is durable."""

from __future__ import annotations

import threading
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mission import Home, Mission, MissionItem, MissionStore
from autopilot.mission_protocol import MissionProtocol, Peer
from autopilot.param_store import ParamStore, handle_param_message
from autopilot.persist import DurableWriter, atomic_write
from tests.test_param_encoding import param_set

WRITER_HOME = (47.0, 8.0, 0.0)  # not tests.support.home.HOME: item coordinates offset from it by seq


class GatedDisk:
    """atomic_write that waits for `open()` and can be told to fail: the disk under test."""

    def __init__(self) -> None:
        self.gate = threading.Event()
        self.fail: OSError | None = None
        self.writes: list[tuple[Path, bytes]] = []

    def write(self, path: Path, data: bytes) -> None:
        assert self.gate.wait(10.0), "the test never opened the gate"
        if self.fail is not None:
            raise self.fail
        atomic_write(path, data)
        self.writes.append((path, data))


def test_contents_for_one_path_are_coalesced_and_every_ticket_completes(tmp_path: Path) -> None:
    disk = GatedDisk()
    writer = DurableWriter(disk.write)
    target = tmp_path / "a.json"
    first = writer.submit(target, b"1")  # taken by the thread, blocked at the gate
    later = [writer.submit(target, data) for data in (b"2", b"3", b"4")]
    assert writer.completed() == []
    disk.gate.set()
    assert writer.idle(10.0)
    assert [ticket for ticket, error in writer.completed() if error is None] == [first, *later]
    assert target.read_bytes() == b"4"
    assert len(disk.writes) <= 2  # "1", then at most one write for "2".."4"
    assert writer.close()


def test_a_failed_write_fails_what_was_built_on_it_until_resumed(tmp_path: Path) -> None:
    disk = GatedDisk()
    disk.fail = OSError(28, "No space left on device")
    writer = DurableWriter(disk.write)
    target = tmp_path / "a.json"
    first = writer.submit(target, b"1")
    disk.gate.set()
    assert writer.idle(10.0)
    second = writer.submit(target, b"2")  # after the failure, before resume: refused too
    done = dict(writer.completed())
    assert set(done) == {first, second} and all(isinstance(e, OSError) for e in done.values())
    disk.fail = None
    writer.resume(target)
    third = writer.submit(target, b"3")
    assert writer.idle(10.0)
    assert writer.completed() == [(third, None)]
    assert target.read_bytes() == b"3"
    writer.close()


def _param_set(name: str, value: float) -> mavlink.MAVLink_param_set_message:
    return param_set(name, value, mavlink.MAV_PARAM_TYPE_REAL32)


def test_a_param_set_takes_effect_and_is_answered_only_once_durable(tmp_path: Path) -> None:
    disk = GatedDisk()
    writer = DurableWriter(disk.write)
    store = ParamStore(tmp_path, writer=writer)
    before = store.value("GUI_KX")
    reply = handle_param_message(store, _param_set("GUI_KX", 0.4))
    assert reply.ticket is not None and reply.messages == []  # no PARAM_VALUE before the disk has it
    assert store.value("GUI_KX") == before and store.version == 0
    # a second set is checked against the accepted (not yet durable) values
    assert handle_param_message(store, _param_set("GUI_KY", 0.5)).ticket is not None
    disk.gate.set()
    assert writer.idle(10.0)
    for ticket, error in writer.completed():
        assert store.settle(ticket, error)
    assert abs(store.value("GUI_KX") - 0.4) < 1e-6 and abs(store.value("GUI_KY") - 0.5) < 1e-6
    assert ParamStore(tmp_path).value("GUI_KY") == store.value("GUI_KY")  # on disk
    writer.close()


def test_a_param_set_that_cannot_be_saved_leaves_the_value_and_later_sets_start_from_disk(tmp_path: Path) -> None:
    disk = GatedDisk()
    disk.fail = OSError(5, "Input/output error")
    writer = DurableWriter(disk.write)
    store = ParamStore(tmp_path, writer=writer)
    before = store.value("GUI_KX")
    reply = handle_param_message(store, _param_set("GUI_KX", 0.4))
    disk.gate.set()
    assert writer.idle(10.0)
    [(ticket, error)] = writer.completed()
    assert ticket == reply.ticket and isinstance(error, OSError)
    assert store.settle(ticket, error)
    assert store.value("GUI_KX") == before
    disk.fail = None
    reply = handle_param_message(store, _param_set("GUI_KY", 0.5))
    assert writer.idle(10.0)
    for ticket, error in writer.completed():
        store.settle(ticket, error)
    assert store.value("GUI_KX") == before and abs(ParamStore(tmp_path).value("GUI_KY") - 0.5) < 1e-6
    writer.close()


def test_a_mission_upload_is_acknowledged_only_once_its_file_is_durable(tmp_path: Path) -> None:
    disk = GatedDisk()
    writer = DurableWriter(disk.write)
    protocol = MissionProtocol(MissionStore(tmp_path, writer=writer), home=Home(*WRITER_HOME))
    gcs = Peer(255, 190, ("127.0.0.1", 14550))
    assert protocol.handle(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), gcs, 0.0)
    out: list = []
    for seq in range(2):
        item = MissionItem(seq=seq, frame=0, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0,
                           param3=0.0, param4=0.0, x=int(WRITER_HOME[0] * 1e7) + seq, y=int(WRITER_HOME[1] * 1e7),
                           z=0.0)
        out = protocol.handle(item.to_mavlink(1, 1, 0), gcs, 0.1 * seq)
    assert out == [] and len(protocol.mission) == 0  # the last item is in, the file is not yet
    # a download meanwhile (MAVProxy lists before the ACK) gets the mission being saved
    [count] = protocol.handle(mavlink.MAVLink_mission_request_list_message(1, 1, 0), gcs, 0.2)
    assert count.msg.count == 2
    disk.gate.set()
    assert writer.idle(10.0)
    [(ticket, error)] = writer.completed()
    [ack] = protocol.settle(ticket, error)
    assert ack.msg.get_type() == "MISSION_ACK" and ack.msg.type == mavlink.MAV_MISSION_ACCEPTED
    assert len(protocol.mission) == 2 and len(MissionStore(tmp_path).mission) == 2
    writer.close()


def test_a_store_without_a_writer_answers_at_once(tmp_path: Path) -> None:
    store = MissionStore(tmp_path)
    assert store.submit(Mission()) is None and len(store.mission) == 0
    reply = handle_param_message(ParamStore(tmp_path), _param_set("GUI_KX", 0.4))
    assert reply.ticket is None and reply.changed == "GUI_KX" and reply.messages
