"""The control loop's pacing with and without a MAVLink flood (issue 6, R1.2, R11.1).

    python -m tools.flood_bench [--rate 2000] [--seed 1]    # bench_flood_jitter(): quiet vs flooded

`fly_realtime` flies the example helix in real time through hub, plant and autopilot processes
while (if asked) a `python -m tools.flood` child floods the vehicle's udpin port, and returns the
loop figures (`RUN_DIR/autopilot_stats.json`), what the ground station saw (heartbeat gaps,
mission progress), the flood report and, from autopilot.csv, the control steps logged in the
flood window. `bench_flood_jitter` compares the same flight quiet and flooded.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.kernel.runtime import CommandParser, positive_float
from tools.demo import DEFAULT_MISSION, MissionRun
from tools.flood import FloodReport, finish_flood_process, go, start_flood_process, stop_flood_process
from tools.ground_station import GroundStation, StationLog
from tools.mission_files import read_mission

NOMINAL_PERIOD_S = 0.02
GCS_KEEPALIVE_S = 0.5  # the ground station's own HEARTBEAT while it watches


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] a process has used so far (Linux /proc); NaN if unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


@dataclass
class Flight:
    """What one real-time flight gave: wall times (time.monotonic) and what was seen."""

    seen: StationLog = field(default_factory=StationLog)
    armed_at: float = math.nan
    window: tuple[float, float] = (math.nan, math.nan)  # the flood window [wall s]
    ended: float = math.nan
    cpu_window: dict[str, float] = field(default_factory=dict)  # CPU seconds per process in the window
    report: FloodReport | None = None


def _fly(mission: MissionRun, flight: Flight, flood: Any, flight_seconds: float, flood_start: float,
         flood_seconds: float) -> None:
    """Upload, arm and start the helix, then watch the flight, starting the flood in its window."""
    gcs = GroundStation(mission.gcs_connection, printer=lambda text: None, keepalive=GCS_KEEPALIVE_S)
    flight.seen = gcs.seen
    try:
        gcs.wait_heartbeat(30.0)
        gcs.upload(read_mission(DEFAULT_MISSION))
        gcs.arm(True)
        gcs.start_mission()
        flight.armed_at = time.monotonic()
        flight.window = (flight.armed_at + flood_start, flight.armed_at + flood_start + flood_seconds)
        gcs.listen(flight.window[0] - time.monotonic())
        cpu_before = {c.name: cpu_seconds(c.pid) for c in mission.fleet.children}
        if flood is not None:
            go(flood)
        gcs.listen(flight.window[1] - time.monotonic())
        flight.cpu_window = {c.name: cpu_seconds(c.pid) - cpu_before[c.name] for c in mission.fleet.children}
        gcs.listen(flight.armed_at + flight_seconds - time.monotonic())
        flight.ended = time.monotonic()
        if flood is not None:
            flight.report = finish_flood_process(flood, timeout=flood_seconds + 30.0)
        gcs.arm(False)
    finally:
        gcs.close()


def _window_figures(run_dir: Path, flight: Flight, speedup: float) -> dict[str, Any]:
    """The control steps autopilot.csv logged in the flood window, and the distance the ground
    station saw the vehicle travel in it."""
    data = np.genfromtxt(run_dir / "autopilot.csv", delimiter=",", names=True)
    t = np.asarray(data["t"])
    # sim time of the window: the first logged step is the first one after arming
    t0 = t[0] + (flight.window[0] - flight.armed_at) * speedup
    t1 = t[0] + (flight.window[1] - flight.armed_at) * speedup
    in_window = (t >= t0) & (t <= t1)
    steps = np.round(np.diff(t[in_window]) / NOMINAL_PERIOD_S).astype(int)
    positions = np.array([(x, y) for tp, x, y, _ in flight.seen.positions
                          if flight.window[0] <= tp <= flight.window[1]])
    travelled = float(np.sum(np.hypot(*np.diff(positions, axis=0).T))) if len(positions) > 1 else 0.0
    return {
        "window_steps_logged": int(np.count_nonzero(in_window)),
        "window_steps_nominal": int(round((t1 - t0) / NOMINAL_PERIOD_S)),
        "window_steps_missed": int(np.sum(np.maximum(steps - 1, 0))) if steps.size else 0,
        "window_off_track_max_m": float(np.max(data["off_track"][in_window])) if in_window.any() else math.nan,
        "window_travelled_m": travelled,
    }


def _loop_figures(run_dir: Path) -> dict[str, Any]:
    """The autopilot's loop figures and the plant's health, from their stats files."""
    stats = json.loads((run_dir / "autopilot_stats.json").read_text())
    extra = stats.get("extra") or {}
    plant = json.loads((run_dir / "plant_stats.json").read_text()).get("extra") or {}
    return {
        **{key: stats[key] for key in ("period_p50_ms", "period_p99_ms", "period_max_ms", "jitter_p99_ms",
                                        "overruns", "steps", "wall_time_s")},
        "compute_p99_ms": extra.get("compute_p99_ms", math.nan),
        "plant_lost_events": extra.get("plant_lost_events"),
        "zero_force_commands": extra.get("zero_force_commands"),
        "plant_diverged": plant.get("diverged"),
        "plant_stale_commands": plant.get("stale_commands"),
    }


def _seen_figures(flight: Flight, flood_seconds: float) -> dict[str, Any]:
    """What the ground station saw, the CPU share per process in the window, the flood report."""
    seen, report = flight.seen, flight.report
    return {
        "heartbeat_max_gap_s": seen.max_heartbeat_gap(flight.armed_at, flight.ended),
        "heartbeats": len(seen.heartbeats),
        "mission_current": sorted({seq for _, seq, _ in seen.mission_current}),
        "mission_states": sorted({state for _, _, state in seen.mission_current}),
        "statustexts": len(seen.statustexts),
        "window_cpu_share": {name: round(cpu / flood_seconds, 3) for name, cpu in flight.cpu_window.items()},
        "flood": None if report is None else {"sent": report.total, "seconds": report.seconds,
                                              "replies": sum(report.replies.values())},
    }


def fly_realtime(run_dir: Path, flight_seconds: float = 22.0, flood_rate: float = 2000.0,
                 flood_seconds: float = 10.0, flood_start: float = 6.0, seed: int = 1,
                 speedup: float = 1.0, flood_args: list[str] | None = None) -> dict[str, Any]:
    """Fly the example helix in real time for `flight_seconds` of wall time after MISSION_START
    while (if flood_rate > 0) a `python -m tools.flood` child floods the vehicle's udpin port at
    `flood_rate` packets/s for `flood_seconds` from `flood_start` s on. Returns the figures:
    the autopilot's loop stats, what the GCS saw (heartbeat gaps, mission progress), the flood
    report and, from autopilot.csv, the control steps logged in the flood window."""
    mission = MissionRun(run_dir, lockstep=False, speedup=speedup, rerun=False)
    flight, flood = Flight(), None
    try:
        mission.start()
        if flood_rate > 0:
            flood = start_flood_process(["--mavlink", f"udp:127.0.0.1:{mission.vehicle_port}",
                                         "--count", str(int(flood_rate * flood_seconds)),
                                         "--seconds", str(flood_seconds), "--rate", str(flood_rate),
                                         "--seed", str(seed), *(flood_args or [])])
        _fly(mission, flight, flood, flight_seconds, flood_start, flood_seconds)
    finally:
        stop_flood_process(flood)
        mission.stop()
    return {"flood_rate": flood_rate, "flood_seconds": flood_seconds, "speedup": speedup,
            **_loop_figures(run_dir), **_window_figures(run_dir, flight, speedup),
            **_seen_figures(flight, flood_seconds)}


def bench_flood_jitter(rate: float = 2000.0, flood_seconds: float = 10.0, flight_seconds: float = 22.0,
                       seed: int = 1, run_root: Path | None = None) -> dict[str, dict[str, Any]]:
    """The control loop's pacing with and without a MAVLink flood: the helix flown in real time
    (speedup 1) twice, quiet and flooded at `rate` packets/s for `flood_seconds`; returns the
    figures of `fly_realtime` for both ({"quiet": ..., "flood": ...})."""
    root = Path(run_root) if run_root is not None else Path(tempfile.mkdtemp(prefix="auv-flood-bench-"))
    return {
        "quiet": fly_realtime(root / "quiet", flight_seconds, 0.0, flood_seconds, seed=seed),
        "flood": fly_realtime(root / "flood", flight_seconds, rate, flood_seconds, seed=seed),
    }


def main(argv: list[str] | None = None) -> int:
    p = CommandParser(prog="python -m tools.flood_bench", description=__doc__)
    p.add_argument("--rate", type=positive_float, default=2000.0, help="flood packets per second")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    print(json.dumps(bench_flood_jitter(rate=args.rate, seed=args.seed), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
