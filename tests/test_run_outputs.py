"""What a finished run leaves, read as other programs read it: stats JSON that a strict parser
accepts (no NaN), and logs of a normal start and end without a WARNING."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.kernel.loop import json_safe

ROOT = Path(__file__).resolve().parents[1]


def strict_json(text: str):
    """json.loads that refuses NaN and Infinity, as JavaScript's JSON.parse and jq do."""
    def refuse(constant: str):
        raise ValueError(f"{constant} is not JSON")
    return json.loads(text, parse_constant=refuse)


def test_json_safe_replaces_every_non_finite_number_with_null() -> None:
    data = {"a": float("nan"), "b": [1.0, float("inf"), {"c": -float("inf")}], "d": None, "e": 2}
    assert json_safe(data) == {"a": None, "b": [1.0, None, {"c": None}], "d": None, "e": 2}
    with pytest.raises(ValueError):
        strict_json(json.dumps({"a": float("nan")}))


def test_a_short_mission_ends_with_strict_stats_and_no_warning(tmp_path: Path) -> None:
    mission = tmp_path / "short.waypoints"  # home, and one waypoint 70 m ahead of the start
    mission.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t43.0\t5.0\t0.0\t1\n"
                       "1\t0\t1\t16\t0\t0\t0\t0\t160\t-5\t55\t1\n")
    script = Path(sys.executable).parent / "auv-demo"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "tools.demo"]
    run_dir = tmp_path / "run"
    done = subprocess.run([*cmd, "--mission", str(mission), "--run-dir", str(run_dir), "--environment", "calm",
                           "--no-rerun"], cwd=ROOT, capture_output=True, text=True, timeout=240,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert done.returncode == 0, done.stdout + done.stderr
    assert "mission complete" in done.stdout
    for role in ("autopilot", "plant"):
        stats = strict_json((run_dir / f"{role}_stats.json").read_text())
        assert stats["mode"] == "lockstep" and stats["period_p50_ms"] is None  # not measured in lockstep
    for name in ("hub.log", "plant.log", "autopilot.log"):
        warnings = [line for line in (run_dir / name).read_text().splitlines() if " WARNING " in line]
        assert warnings == [], f"{name}: {warnings}"
