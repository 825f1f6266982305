"""Crash-safe state files: atomic writes, corrupt files detected and moved aside, missions and
parameters persisted before they are acknowledged (autopilot/persist.py, mission.py,
param_store.py)."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pytest

from autopilot.mission import Mission, MissionItem, MissionStore
from autopilot.param_store import ParamRejected, ParamStore
from autopilot.params import Gains
from autopilot.persist import atomic_write, read_document, write_document

SCHEMA = "test/doc"
FIXED_WALL_CLOCK = 1_700_000_000.0  # 2023-11-14T22:13:20Z


def _ident(payload: object) -> object:
    return payload


def _bits(value: float) -> bytes:
    return struct.pack("<f", value)


def test_atomic_write_replaces_the_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "state" / "file.bin"
    atomic_write(target, b"one")
    atomic_write(target, b"two")
    assert target.read_bytes() == b"two"
    assert sorted(p.name for p in target.parent.iterdir()) == ["file.bin"]


def test_atomic_write_that_fails_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "file.bin"
    atomic_write(target, b"old")
    with pytest.raises(TypeError):
        atomic_write(target, "not bytes")  # type: ignore[arg-type]
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["file.bin"]


def test_document_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "doc.json"
    write_document(path, SCHEMA, {"a": [1, 2.5, "nan"]})
    loaded = read_document(path, SCHEMA, _ident)
    assert loaded.value == {"a": [1, 2.5, "nan"]}
    assert loaded.problem is None


def test_missing_document_is_not_a_problem(tmp_path: Path) -> None:
    loaded = read_document(tmp_path / "absent.json", SCHEMA, _ident)
    assert loaded.value is None and loaded.problem is None


@pytest.mark.parametrize("damage", ["truncate", "checksum", "schema", "garbage", "parse"])
def test_corrupt_document_is_reported_moved_aside_and_not_loaded(tmp_path: Path,
                                                                 damage: str) -> None:
    path = tmp_path / "doc.json"
    write_document(path, SCHEMA, {"values": [1.0, 2.0, 3.0]})
    text = path.read_text()
    parse = _ident
    if damage == "truncate":
        path.write_text(text[: len(text) // 2])
    elif damage == "checksum":
        path.write_text(text.replace("2.0", "2.5"))
    elif damage == "schema":
        write_document(path, "other/schema", {"values": []})
    elif damage == "garbage":
        path.write_bytes(b"\xff\x00\x13 not json")
    else:
        def parse(payload: object) -> object:
            raise ValueError("values must be integers")
    loaded = read_document(path, SCHEMA, parse, wall_clock=lambda: FIXED_WALL_CLOCK)
    assert loaded.value is None
    assert loaded.problem is not None and "corrupt" in loaded.problem
    assert not path.exists()
    assert loaded.moved_to == tmp_path / "doc.json.corrupt-20231114T221320Z"
    assert loaded.moved_to.exists()


def test_second_corrupt_file_in_the_same_second_gets_its_own_name(tmp_path: Path) -> None:
    path = tmp_path / "doc.json"
    moved = []
    for _ in range(2):
        path.write_text("{")
        moved.append(read_document(path, SCHEMA, _ident,
                                   wall_clock=lambda: FIXED_WALL_CLOCK).moved_to)
    assert moved[0] != moved[1] and all(p is not None and p.exists() for p in moved)


def test_stale_temporary_files_are_removed_on_load(tmp_path: Path) -> None:
    path = tmp_path / "doc.json"
    write_document(path, SCHEMA, {})
    stale = tmp_path / ".doc.json.abc123.tmp"
    stale.write_bytes(b"half")
    assert read_document(path, SCHEMA, _ident).value == {}
    assert not stale.exists()


def _item(seq: int, **kw: float) -> MissionItem:
    fields = dict(frame=3, command=16, current=0, autocontinue=1, param1=0.0, param2=0.0,
                  param3=0.0, param4=math.nan, x=430007201, y=50000000, z=-50.0)
    fields.update(kw)
    return MissionItem(seq, **fields)  # type: ignore[arg-type]


def test_mission_store_persists_items_bit_exact(tmp_path: Path) -> None:
    store = MissionStore(tmp_path)
    mission = Mission((_item(0), _item(1, param1=0.1, z=-12.345678), _item(2, param3=math.inf)))
    store.replace(mission)
    again = MissionStore(tmp_path)
    assert again.load_problem is None
    assert len(again.mission) == 3
    for a, b in zip(mission.items, again.mission.items):
        for name in ("param1", "param2", "param3", "param4", "z"):
            assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name
        assert (a.x, a.y, a.frame, a.command) == (b.x, b.y, b.frame, b.command)


def test_mission_store_with_corrupt_file_starts_empty_and_says_why(tmp_path: Path) -> None:
    MissionStore(tmp_path).replace(Mission((_item(0), _item(1))))
    path = tmp_path / MissionStore.FILENAME
    data = json.loads(path.read_text())
    data["payload"]["items"][1]["seq"] = 5  # seq gap: a schema error even with a good checksum
    write_document(path, "auv-autopilot/mission", data["payload"])
    store = MissionStore(tmp_path)
    assert len(store.mission) == 0
    assert store.load_problem is not None and "seq" in store.load_problem
    assert list(tmp_path.glob("mission.json.corrupt-*"))


def test_param_set_is_persisted_and_reloaded(tmp_path: Path) -> None:
    store = ParamStore(tmp_path)
    assert store.set("GUI_KX", 0.4) == 0.4
    assert store.gains().k_x == 0.4
    assert ParamStore(tmp_path).gains().k_x == 0.4


@pytest.mark.parametrize(("name", "value", "reason"), [
    ("GUI_KX", math.nan, "NaN"),
    ("GUI_KX", 11.0, "outside"),
    ("FUZ_SIGMA", 0.3, "Table 2"),  # |sigma| < c/6 = 0.2236 for lambda = 0.5
    ("NO_SUCH_PARAM", 1.0, "unknown"),
    ("FS_GCS_ACTION", 2.9999, "whole number"),  # issue 12: it acted as 2
    ("MIS_END_ACTION", 0.5, "whole number"),
])
def test_refused_param_set_changes_nothing(tmp_path: Path, name: str, value: float,
                                           reason: str) -> None:
    store = ParamStore(tmp_path)
    before = store.gains()
    with pytest.raises(ParamRejected, match=reason):
        store.set(name, value)
    assert store.gains() == before and store.version == 0
    assert not (tmp_path / ParamStore.FILENAME).exists()


def test_cross_field_check_applies_to_the_combination(tmp_path: Path) -> None:
    store = ParamStore(tmp_path)
    store.set("FUZ_SIGMA", -0.2)  # inside (-0.2236, 0.2236) for lambda = 0.5
    with pytest.raises(ParamRejected, match="FUZ_SIGMA"):
        store.set("FUZ_LAMBDA", 5.0)  # c/6 = 0.1307 for lambda = 5: sigma would be outside
    assert store.value("FUZ_LAMBDA") == 0.5


def test_corrupt_params_file_falls_back_to_defaults(tmp_path: Path) -> None:
    write_document(tmp_path / ParamStore.FILENAME, "auv-autopilot/params",
                   {"values": {"GUI_KX": 0.4, "GUI_KY": 1e9}})  # GUI_KY out of range
    store = ParamStore(tmp_path)
    assert store.gains() == Gains()  # nothing half-loaded: GUI_KX stays at its default too
    assert store.load_problem is not None and "GUI_KY" in store.load_problem
    assert list(tmp_path.glob("params.json.corrupt-*"))


def test_a_deeply_nested_state_file_is_corrupt_not_a_crash(tmp_path: Path) -> None:
    """What was seen (issue 12): '[' * 200000 in mission.json gave RecursionError at every start."""
    (tmp_path / MissionStore.FILENAME).write_text("[" * 200_000)
    store = MissionStore(tmp_path)
    assert len(store.mission) == 0
    assert store.load_problem is not None and "nested too deeply" in store.load_problem
    assert list(tmp_path.glob("mission.json.corrupt-*"))


def test_a_directory_in_place_of_the_state_file_starts_from_defaults_and_says_why(tmp_path: Path) -> None:
    (tmp_path / MissionStore.FILENAME).mkdir()
    store = MissionStore(tmp_path)
    assert len(store.mission) == 0
    assert store.load_problem is not None and "cannot be read" in store.load_problem


def test_a_corrupt_file_that_cannot_be_moved_aside_still_loads_defaults(tmp_path: Path, monkeypatch) -> None:
    import autopilot.persist as persist

    path = tmp_path / "doc.json"
    path.write_text("{not json")

    def refuse(*_args, **_kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(persist.os, "replace", refuse)
    loaded = read_document(path, "s", lambda payload: payload)
    assert loaded.value is None and loaded.moved_to is None
    assert "could not be moved aside" in loaded.problem and path.exists()
