"""`auv-gcs` as a person at a terminal uses it, against the three processes: QGroundControl
`.plan` files both ways, refusals with the vehicle's reason, modes, parameters, `watch`, and
`--timeout` on every wait."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.params import PARAM_TABLE
from tools.demo import MissionRun
from tools.mission_files import GcsError, read_mission, same_item

ROOT = Path(__file__).resolve().parents[1]
HELIX_PLAN = ROOT / "examples" / "helix.plan"
HELIX_WAYPOINTS = ROOT / "examples" / "helix.waypoints"


def gcs(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    script = Path(sys.executable).parent / "auv-gcs"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "tools.gcs"]
    return subprocess.run([*cmd, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})


def plan(items: list[dict], home: object = (43.0, 5.0, 0.0)) -> dict:
    mission = {"items": items, "version": 2}
    if home is not None:
        mission["plannedHomePosition"] = list(home)  # type: ignore[arg-type]
    return {"fileType": "Plan", "version": 1, "mission": mission}


WAYPOINT = {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
            "params": [0, 0, 0, None, 43.0007, 5.0, -20.0]}


def test_the_helix_plan_is_the_helix_waypoints_with_the_same_numbering() -> None:
    from_plan, from_text = read_mission(HELIX_PLAN), read_mission(HELIX_WAYPOINTS)
    assert [it.seq for it in from_plan] == [0, 1, 2, 3]  # the first plan item is 1: 0 is the planned home
    assert all(same_item(a, b) for a, b in zip(from_plan, from_text, strict=True))


@pytest.mark.parametrize(("document", "expected"), [
    (plan([WAYPOINT, {k: v for k, v in WAYPOINT.items() if k != "command"}]),
     "mission.items[1] (item 2): missing 'command'"),
    (plan([{**WAYPOINT, "params": [0, 0, 0, 43.0, 5.0]}]),
     "mission.items[0] (item 1): params must hold 7 values (p1-p4, x, y, z), got 5"),
    (plan([WAYPOINT], home=None), "mission.plannedHomePosition must be [latitude, longitude, altitude], got None"),
    (plan([{"type": "ComplexItem", "complexItemType": "survey"}]),
     "mission.items[0] (item 1): only SimpleItem is supported, got 'survey'"),
])
def test_a_bad_plan_is_one_line_naming_the_item_before_any_wait(tmp_path: Path, document: dict,
                                                                 expected: str, udp_port: int) -> None:
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(document))
    # no vehicle on this port: the file is checked before the wait for a heartbeat
    result = gcs("--connect", f"udpin:127.0.0.1:{udp_port}", "upload", str(path))
    assert result.returncode == 2
    assert result.stderr.splitlines()[0] == f"auv-gcs: {path}: {expected}"


def test_timeout_bounds_the_wait_for_a_vehicle_that_is_not_there(udp_port: int) -> None:
    started = time.monotonic()
    result = gcs("--connect", f"udpin:127.0.0.1:{udp_port}", "--timeout", "1", "mode")
    assert result.returncode == 1
    assert result.stderr.splitlines()[0].startswith("auv-gcs: no HEARTBEAT from system 1 within 1 s")
    assert time.monotonic() - started < 30.0  # the wait itself is 1 s; the rest is start-up


def _missions_both_ways(connect: list[str], tmp_path: Path) -> None:
    """Upload a .plan, download it as WPL text and as a .plan, and a refused upload with its reason."""
    assert gcs(*connect, "upload", str(HELIX_PLAN)).returncode == 0
    as_text, as_plan = tmp_path / "back.waypoints", tmp_path / "back.plan"
    assert gcs(*connect, "download", str(as_text)).returncode == 0
    assert gcs(*connect, "download", str(as_plan)).returncode == 0
    # the vehicle holds what QGroundControl means: home at 0, the plan's first item at 1
    assert all(same_item(a, b) for a, b in zip(read_mission(as_text), read_mission(HELIX_WAYPOINTS),
                                               strict=True))
    document = json.loads(as_plan.read_text())
    assert document["fileType"] == "Plan" and document["version"] == 1
    assert {"geoFence", "rallyPoints", "mission"} <= set(document)
    assert {"items", "plannedHomePosition", "cruiseSpeed", "firmwareType", "vehicleType",
            "version"} <= set(document["mission"])
    assert document["mission"]["firmwareType"] == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert document["mission"]["plannedHomePosition"] == pytest.approx([43.0, 5.0, 0.0], abs=1e-6)
    assert all(same_item(a, b) for a, b in zip(read_mission(as_plan), read_mission(HELIX_PLAN), strict=True))

    steep = tmp_path / "steep.waypoints"
    steep.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t43.0\t5.0\t0.0\t1\n"
                     "1\t0\t1\t16\t0\t0\t0\t0\t100\t0\t10\t1\n2\t0\t1\t16\t0\t0\t0\t0\t110\t0\t60\t1\n")
    refused = gcs(*connect, "upload", str(steep))
    assert refused.returncode == 1
    first = refused.stderr.splitlines()[0]
    assert first.startswith("auv-gcs: mission upload refused: INVALID_PARAM7 (") and "item 2" in first, first


def _parameters(connect: list[str]) -> None:
    """get, set (case-insensitive name), a refused set with the vehicle's reason, list."""
    got = gcs(*connect, "param", "get", "NAV_SPEED")
    assert (got.returncode, got.stdout.strip()) == (0, "NAV_SPEED = 4.5")
    got = gcs(*connect, "param", "set", "nav_speed", "3")
    assert (got.returncode, got.stdout.strip()) == (0, "NAV_SPEED = 3")
    got = gcs(*connect, "param", "set", "FUZ_SIGMA", "0.45")
    assert got.returncode == 1
    assert got.stderr.splitlines()[0].startswith("auv-gcs: parameter FUZ_SIGMA: 0.45 refused, value stays")
    assert "FUZ_LAMBDA" in got.stderr.splitlines()[0]  # the vehicle's reason
    listed = gcs(*connect, "param", "list")
    assert listed.returncode == 0
    values = dict(line.split() for line in listed.stdout.splitlines())
    assert {spec.name for spec in PARAM_TABLE} <= set(values) and values["NAV_SPEED"] == "3"


def _modes_and_watch(connect: list[str]) -> None:
    assert gcs(*connect, "mode", "poshold").stdout.strip() == "POSHOLD"
    assert gcs(*connect, "mode").stdout.strip() == "POSHOLD"
    bad = gcs(*connect, "mode", "ACRO")
    assert bad.returncode == 1 and bad.stderr.startswith("auv-gcs: unknown mode 'ACRO'; modes: MANUAL")

    watched = gcs(*connect, "watch", "--count", "2")
    assert watched.returncode == 0, watched.stderr
    lines = watched.stdout.splitlines()
    assert len(lines) == 2
    assert all(line.startswith("POSHOLD | disarmed | 43.") and "depth" in line and "speed" in line
               and "item" in line and "health" in line for line in lines), lines


def test_gcs_session_against_the_vehicle(tmp_path: Path) -> None:
    with MissionRun(tmp_path / "run", rerun=False) as mission:
        connect = ["--connect", mission.gcs_connection, "--timeout", "15"]
        _missions_both_ways(connect, tmp_path)
        _parameters(connect)
        _modes_and_watch(connect)


def test_a_plan_goes_to_a_px4_style_vehicle_without_its_home_and_comes_back_with_it(tmp_path: Path) -> None:
    with MissionRun(tmp_path / "run", identity="generic", rerun=False) as mission:
        connect = ["--connect", mission.gcs_connection, "--timeout", "15"]
        assert gcs(*connect, "upload", str(HELIX_PLAN)).returncode == 0
        as_text, as_plan = tmp_path / "back.waypoints", tmp_path / "back.plan"
        assert gcs(*connect, "download", str(as_text)).returncode == 0
        assert gcs(*connect, "download", str(as_plan)).returncode == 0
    held = read_mission(as_text)  # no home item: the plan's items at 0..2
    assert [it.command for it in held] == [178, 16, 18]
    document = json.loads(as_plan.read_text())
    assert document["mission"]["plannedHomePosition"] == pytest.approx([43.0, 5.0, 0.0], abs=1e-6)
    assert all(same_item(a, b) for a, b in zip(read_mission(as_plan), read_mission(HELIX_PLAN), strict=True))


def test_reading_a_plan_without_items_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "x.plan"
    path.write_text(json.dumps({"fileType": "Plan", "mission": {}}))
    with pytest.raises(GcsError, match="mission.items must be a list"):
        read_mission(path)
