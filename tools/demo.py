"""The main job (`auv-demo`, `python3 dev.py demo`): the paper's helix flown as a MAVLink mission.

Starts the CAN hub, the plant and the autopilot as separate processes, acts as the ground
station over MAVLink (upload `examples/helix.waypoints`, download and compare it, arm,
MISSION_START), follows the mission to its end, disarms, stops everything and prints the
path-following figures with the paths of the files it wrote. Lockstep by default (deterministic,
as fast as the machine allows); `--realtime` and `--speedup N` run on the wall clock.

Every option and the mission file are checked before any process starts (a bad one is one line
naming it, exit 2); a process that stops during the run is named with the last lines of its log
(exit 1).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from autopilot.kernel.runtime import CommandParser
from autopilot.param_store import ParamRejected, ParamStore, parse_param_assignments
from autopilot.record import COLUMNS
from link.rerun_sink import new_recording_id
from plant.process import add_environment_arguments
from tools.cases import case_to_scenario, helix_case
from tools.gcs import fly
from tools.ground_station import GroundStation
from tools.launch import (
    Child,
    Fleet,
    check_environment,
    death_report,
    environment_args,
    merge_recordings,
    rerun_args,
    speedup_lines,
    start_hub,
)
from tools.metrics import format_steady, steady_figures
from tools.mission_files import GcsError, Item, read_mission
from tools.ports import free_udp_port
from tools.simulate import Run

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MISSION = ROOT / "examples" / "helix.waypoints"


def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="auv-demo", description=__doc__)
    p.add_argument("--mission", type=Path, default=DEFAULT_MISSION, help="QGC WPL 110 or .plan file")
    p.add_argument("--run-dir", type=Path, default=None, help="default runs/mission-<time>")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", dest="lockstep", action="store_true", default=True)
    clock.add_argument("--realtime", dest="lockstep", action="store_false")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--identity", choices=("ardusub", "generic"), default="ardusub")
    p.add_argument("--home", default="43.0,5.0,0.0", help="LAT,LON,ALT of home (the mission file's frame)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall seconds for the whole mission")
    p.add_argument("--can-fd", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a vehicle parameter before the mission, e.g. NAV_SPEED=3 (repeatable)")
    p.add_argument("--no-rerun", action="store_true", help="no Rerun recording")
    p.add_argument("--rerun-connect", default=None, metavar="URL",
                   help="also stream live to a viewer you started (rerun+http://127.0.0.1:9876/proxy; default: none)")
    add_environment_arguments(p)
    return p


def check_options(args: argparse.Namespace) -> list[Item]:
    """The mission's items when every option can work; ValueError with one line naming the
    option otherwise. Nothing is started and nothing is written but the run folder."""
    if not (math.isfinite(args.speedup) and args.speedup > 0):
        raise ValueError(f"--speedup must be a positive number (1 = real time), got {args.speedup:g}")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f"--timeout must be a positive number of seconds, got {args.timeout:g}")
    try:
        lat, lon, alt = (float(v) for v in args.home.split(","))
    except ValueError:
        raise ValueError(f"--home expects LAT,LON,ALT in degrees, degrees, metres, got {args.home!r}") from None
    if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
        raise ValueError(f"--home {args.home}: latitude must be within +-90, longitude within +-180 deg")
    store = ParamStore(None)  # the values in the order the autopilot sets them, cross-checks included
    for name, value in parse_param_assignments(args.param, "--param").items():
        try:
            store.set(name, value)
        except ParamRejected as exc:
            raise ValueError(f"--param {name}={value:g}: {exc}") from None
    check_environment(args)
    try:
        items = read_mission(args.mission)
    except GcsError as exc:
        raise ValueError(f"--mission: {exc}") from None
    if not items:
        raise ValueError(f"--mission {args.mission}: the file holds no mission item")
    try:
        args.run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--run-dir {args.run_dir}: cannot create it ({exc.strerror or exc})") from None
    return items


def stopped_child(fleet: Fleet) -> Child | None:
    """The first process of the run that has stopped (every one should run until the end)."""
    dead = fleet.dead()
    return dead[0] if dead else None


def mission_figures(csv_path: Path, settle: float = 60.0) -> list[str]:
    """Path-following figures of the last mission item flown (the helix), after `settle` s on it."""
    try:
        with csv_path.open() as f:
            if len(f.readlines()) < 3:  # a header and at least two control steps
                return ["no control steps were logged"]
        data = np.genfromtxt(csv_path, delimiter=",", names=True)
    except (OSError, ValueError) as exc:
        return [f"cannot read {csv_path}: {exc}"]
    if data.size < 2 or data.dtype.names is None or not set(COLUMNS) <= set(data.dtype.names):
        return ["no control steps were logged"]
    run = Run("mission", {name: np.asarray(data[name]) for name in COLUMNS})
    flown = run["item"][run["item"] >= 0]
    if flown.size == 0:
        return ["no mission item was flown"]
    last = flown[-1]
    on_item = run["t"][run["item"] == last]
    lines = [f"item {last:.0f} flown from t = {on_item[0]:.1f} s to {on_item[-1]:.1f} s (simulated)"]
    if on_item[-1] > on_item[0] + settle + 10.0:
        rows = run["item"] == last
        settled = Run("item", {k: v[rows] for k, v in run.data.items()})
        lines.append(format_steady(steady_figures(settled, on_item[0] + settle)))
    return lines


class ProcessStopped(GcsError):
    """A process of the run stopped before the mission ended (the message says which and why)."""


class MissionRun:
    """Hub, plant and autopilot started for a MAVLink mission; a ground station connects to
    `gcs_connection` (the vehicle sends its telemetry there). Use as a context manager."""

    def __init__(self, run_dir: Path, lockstep: bool = True, speedup: float = 1.0, identity: str = "ardusub",
                 home: str = "43.0,5.0,0.0", can_fd: bool = True, extra: list[str] | None = None,
                 state_dir: Path | None = None, rerun: bool = True, rerun_connect: str | None = None,
                 plant_extra: list[str] | None = None) -> None:
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        scenario = case_to_scenario(helix_case())  # the paper's start state and disturbance
        scenario["duration"] = None
        self.scenario_path = run_dir / "scenario.json"
        self.scenario_path.write_text(json.dumps(scenario, indent=2))
        self.gcs_port = free_udp_port()
        self.vehicle_port = free_udp_port()
        self.clock = ["--lockstep"] if lockstep else ["--realtime", "--speedup", str(speedup)]
        self.can = [] if can_fd else ["--no-can-fd"]
        self.identity, self.home = identity, home
        self.extra = extra or []
        self.plant_extra = plant_extra or []  # e.g. the water options (tools.launch.environment_args)
        self.state_dir = state_dir or run_dir / "state"
        self.fleet = Fleet(run_dir)
        self.rerun = rerun_args(argparse.Namespace(no_rerun=not rerun, rerun_connect=rerun_connect,
                                                   recording_id=new_recording_id() if rerun else None))
        self.recording: Path | None = None

    @property
    def gcs_connection(self) -> str:
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def start(self) -> MissionRun:
        url = start_hub(self.fleet)
        self.common = ["--scenario", str(self.scenario_path), "--run-dir", str(self.run_dir),
                       "--can-interface", "remote", "--can-channel", url, *self.clock, *self.can, *self.rerun]
        self.fleet.start("plant", ["-m", "plant.process", *self.common, *self.plant_extra])
        self.start_autopilot()
        return self

    def start_autopilot(self, name: str = "autopilot"):
        return self.fleet.start(name, ["-m", "autopilot.process", *self.common, "--identity", self.identity,
                                       "--home", self.home, "--state-dir", str(self.state_dir),
                                       "--mavlink", f"udpout:127.0.0.1:{self.gcs_port}",
                                       "--mavlink", f"udpin:127.0.0.1:{self.vehicle_port}", *self.extra])

    def stop(self) -> None:
        self.fleet.stop()
        if "--no-rerun" not in self.rerun and self.recording is None:
            self.recording = merge_recordings(self.run_dir)

    def __enter__(self) -> MissionRun:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _fly_mission(mission: MissionRun, items: list, timeout: float) -> int:
    """Start the processes, fly `items` as the ground station, stop everything; the exit status."""
    gcs = None

    def every_process_runs() -> None:
        child = stopped_child(mission.fleet)
        if child is not None:
            raise ProcessStopped(death_report(child, when=" before the mission ended"))

    try:
        mission.start()
        print("started " + ", ".join(f"{c.name} (pid {c.pid})" for c in mission.fleet.children), flush=True)
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: print(f"gcs: {text}", flush=True),
                            timeout=30.0)
        gcs.watchdog = every_process_runs
        gcs.wait_heartbeat(30.0)
        figures = fly(gcs, items, timeout)
        print(f"mission of {len(items)} items flown; items reached: {figures['reached']}")
        return 0
    except (GcsError, RuntimeError) as exc:
        child = stopped_child(mission.fleet)  # a stopped process explains a lost vehicle best
        if child is None or isinstance(exc, ProcessStopped):
            message = str(exc)
        else:
            message = death_report(child, when=" before the mission ended")
        print(f"auv-demo: {message}", file=sys.stderr)
    except KeyboardInterrupt:
        print("auv-demo: interrupted", file=sys.stderr)
    finally:
        if gcs is not None:
            gcs.close()
        mission.stop()
    return 1


def _print_outputs(mission: MissionRun, run_dir: Path) -> None:
    """The plant's clock, the mission's figures and the files the run wrote."""
    stats_path = run_dir / "plant_stats.json"
    if stats_path.exists():
        print("\n".join(["plant clock:", *speedup_lines(json.loads(stats_path.read_text()))]))
    csv_path = run_dir / "autopilot.csv"
    if csv_path.exists():
        print("\n".join(mission_figures(csv_path)))
    for name in ("autopilot.csv", "plant.csv", "autopilot.log", "plant.log", "hub.log", "scenario.json", "run.rrd"):
        if (run_dir / name).exists():
            print(f"wrote {run_dir / name}")
    if mission.recording is not None:
        print(f"open the Rerun recording with: rerun {mission.recording}")


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    args.run_dir = args.run_dir or Path("runs") / f"mission-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        items = check_options(args)
    except ValueError as exc:
        print(f"auv-demo: {exc}", file=sys.stderr)
        return 2
    run_dir = args.run_dir
    extra = [arg for item in args.param for arg in ("--param", item)]
    mission = MissionRun(run_dir, args.lockstep, args.speedup, args.identity, args.home, args.can_fd,
                         extra=extra, rerun=not args.no_rerun, rerun_connect=args.rerun_connect,
                         plant_extra=environment_args(args))
    started = time.monotonic()
    result = _fly_mission(mission, items, args.timeout)
    print(f"wall time {time.monotonic() - started:.1f} s; run folder {run_dir}")
    _print_outputs(mission, run_dir)
    return result

if __name__ == "__main__":
    raise SystemExit(main())
