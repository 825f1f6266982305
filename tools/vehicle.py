"""`auv-vehicle`: a vehicle that stays up for a ground station, as ArduPilot's `sim_vehicle.py`.

Starts the CAN hub, the plant and the autopilot (tools/launch.py's machinery), prints the
connection strings for MAVProxy, QGroundControl, MAVSDK and pymavlink, and keeps them running
until Ctrl-C or SIGTERM, which stop every child cleanly by PID (logs, stats, the Rerun recording
and the .tlog written). If a child dies, it says which and why (the end of its log) and exits 1.
The vehicle starts where the paper's helix case starts, in the water the options choose.

The mission and the parameters persist in the state directory across restarts: by default
$XDG_STATE_HOME/auv-autopilot/<identity>-sysid<N> (~/.local/state/... when XDG_STATE_HOME is
unset), one per identity and system id, since the identities number mission items differently.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

from autopilot.kernel.runtime import CommandParser, StopFlag, make_run_dir, positive_float
from autopilot.mavlink.signing_store import SIGNING_FILE
from autopilot.mavlink.vehicle import DEFAULT_CONNECTIONS
from autopilot.mission import MissionStore
from autopilot.modes import Identity
from autopilot.param_store import ParamStore, parse_param_assignments
from link.rerun_sink import new_recording_id
from plant.process import add_environment_arguments
from tools.cases import case_to_scenario, helix_case
from tools.launch import (
    Fleet,
    add_can_choice,
    check_can,
    check_environment,
    death_report,
    log_tail,
    merge_recordings,
    node_args,
    probe_can,
    start_hub,
    uses_hub,
)

PROG = "auv-vehicle"

#: what the vehicle keeps in its state dir (--wipe removes these and nothing else)
STATE_FILES = (MissionStore.FILENAME, ParamStore.FILENAME, SIGNING_FILE)


def default_state_dir(identity: str, sysid: int) -> Path:
    """Where the mission and parameters of this identity and system id live between runs."""
    base = Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state")
    return base / "auv-autopilot" / f"{identity}-sysid{sysid}"


def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog=PROG, description=__doc__)
    v = p.add_argument_group("vehicle")
    v.add_argument("--home", default="43.0,5.0,0.0", metavar="LAT,LON,ALT",
                   help="home [deg, deg, m AMSL]: the origin of global mission frames")
    v.add_argument("--identity", choices=[i.value for i in Identity], default=Identity.ARDUSUB.value,
                   help="ardusub: ArduSub modes, item 0 is home (MAVProxy, QGroundControl); generic: PX4 layout "
                        "(MAVSDK)")
    v.add_argument("--sysid", type=int, default=1, help="MAVLink system id (1..255)")
    v.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter of the table before the vehicle starts (repeatable; persisted in the "
                        "state dir; default: the stored values, else the table's)")
    v.add_argument("--state-dir", type=Path, default=None,
                   help="mission, parameters and signing state, kept across restarts (default "
                        "$XDG_STATE_HOME/auv-autopilot/<identity>-sysid<N>, else ~/.local/state/...)")
    v.add_argument("-w", "--wipe", action="store_true",
                   help="forget the stored mission, parameters and signing state first (sim_vehicle.py's -w)")
    v.add_argument("--mavlink", action="append", default=None, metavar="CONNECTION",
                   help="the vehicle's pymavlink connection strings, repeatable (default: "
                        f"{' and '.join(DEFAULT_CONNECTIONS)}, as ArduPilot SITL)")
    v.add_argument("--out", action="append", default=[], metavar="HOST:PORT",
                   help="also send to this UDP address, repeatable, as sim_vehicle.py's --out: one per extra "
                        "ground station (default: none)")
    v.add_argument("--autopilot-arg", action="append", default=[], metavar="ARG",
                   help="extra auv-autopilot argument, e.g. --autopilot-arg=--signing-key=... (default: none)")
    r = p.add_argument_group("run")
    clock = r.add_mutually_exclusive_group()
    clock.add_argument("--realtime", dest="lockstep", action="store_false", default=False,
                       help="wall-clock paced (the default)")
    clock.add_argument("--lockstep", dest="lockstep", action="store_true",
                       help="deterministic lockstep: simulated time runs only while armed, as fast as the "
                            "machine allows (scripts, tests)")
    r.add_argument("--speedup", type=positive_float, default=1.0, help="real time: run N times faster")
    r.add_argument("--run-dir", type=Path, default=None,
                   help="logs, CSVs, .tlog and Rerun recording (default runs/vehicle-<time>)")
    r.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="of the processes' logs (RUN_DIR/<process>.log)")
    r.add_argument("--start-timeout", type=positive_float, default=30.0,
                   help="wall seconds for the processes to come up")
    r.add_argument("--no-rerun", action="store_true", help="no Rerun recording")
    r.add_argument("--rerun-connect", default=None, metavar="URL",
                   help="also stream live to a viewer you started (default: none)")
    add_can_choice(p.add_argument_group("CAN bus"))
    add_environment_arguments(p)
    return p


def client_lines(connections: list[str]) -> list[str]:
    """How each ground station reaches a vehicle on `connections` (the vehicle's own strings)."""
    lines = []
    for spec in connections:
        scheme, _, address = spec.partition(":")
        if scheme == "udpout":
            host, _, port = address.rpartition(":")
            lines += [f"  MAVProxy:        mavproxy.py --master=udpin:{address}",
                      f"  QGroundControl:  listens on UDP {port} by default (Application Settings > Comm Links): "
                      "start it and the vehicle appears",
                      f"  MAVSDK:          system.connect(\"udpin://{address}\")  /  "
                      f"Mavsdk.add_any_connection(\"udpin://{address}\")  (use --identity generic)",
                      f"  pymavlink:       mavutil.mavlink_connection(\"udpin:{address}\")"]
        elif scheme in ("udpin", "udp"):
            lines.append(f"  or send to it:   mavproxy.py --master=udpout:{address}  /  "
                         f"mavutil.mavlink_connection(\"udpout:{address}\")")
        elif scheme == "tcpin":
            lines.append(f"  TCP:             mavproxy.py --master=tcp:{address}  /  MAVSDK \"tcpout://{address}\"")
        else:
            lines.append(f"  {spec}")
    return lines


def wait_until_up(fleet: Fleet, names: tuple[str, ...], timeout: float, stop: StopFlag) -> str | None:
    """Wait until each named process has logged that its loop runs; None, or why not."""
    deadline = time.monotonic() + timeout
    pending = set(names)
    while pending and not stop():
        for child in fleet.children:
            if child.name in pending and any(f"{child.name} " in line and " on " in line and "period" in line
                                             for line in log_tail(child.log_path, 40)):
                pending.discard(child.name)
        dead = fleet.dead()
        if dead:
            return death_report(dead[0])
        if time.monotonic() > deadline:
            return f"{', '.join(sorted(pending))} not up within {timeout:g} s; see {fleet.run_dir}"
        time.sleep(0.1)
    return None


def prepare(args: argparse.Namespace) -> Path:
    """Everything checked before a process starts (the state dir is returned); ValueError
    naming the option."""
    parse_param_assignments(args.param)
    try:
        lat, lon, alt = (float(v) for v in args.home.split(","))
    except ValueError:
        raise ValueError(f"--home expects LAT,LON,ALT in degrees and metres, got {args.home!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"--home {args.home}: latitude must be within -90..90 and longitude -180..180")
    if not 1 <= args.sysid <= 255:
        raise ValueError(f"--sysid {args.sysid}: must be within 1..255")
    check_environment(args)
    check_can(args)
    try:
        probe_can(args)
    except OSError as exc:
        raise ValueError(str(exc)) from None
    if args.run_dir is None:
        args.run_dir = Path("runs") / f"vehicle-{time.strftime('%Y%m%d-%H%M%S')}"
    make_run_dir(args.run_dir)
    for out in args.out:
        host, _, port = out.removeprefix("udpout:").removeprefix("udp:").rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ValueError(f"--out {out}: expected HOST:PORT, e.g. 127.0.0.1:14560")
    state_dir = make_run_dir(args.state_dir or default_state_dir(args.identity, args.sysid), "--state-dir")
    if args.wipe:
        for name in STATE_FILES:  # only the vehicle's own files: --state-dir may be any folder
            (state_dir / name).unlink(missing_ok=True)
    return state_dir


def _start_vehicle(fleet: Fleet, args: argparse.Namespace, scenario_path: Path, state_dir: Path,
                   connections: list[str]) -> str | None:
    """The hub (unless another bus is given), the plant and the autopilot; the hub's URL."""
    url = None
    if uses_hub(args):
        url = args.can_channel or start_hub(fleet)
    fleet.start("plant", node_args("plant.process", scenario_path, args, url))
    vehicle = ["--identity", args.identity, "--sysid", str(args.sysid), "--home", args.home,
               "--state-dir", str(state_dir), *[f"--mavlink={c}" for c in connections],
               *[f"--param={text}" for text in args.param], *args.autopilot_arg]  # checked in prepare()
    fleet.start("autopilot", node_args("autopilot.process", scenario_path, args, url) + vehicle)
    return url


def _up_lines(args: argparse.Namespace, url: str | None, state_dir: Path, connections: list[str]) -> list[str]:
    clock = "lockstep (simulated time runs while armed)" if args.lockstep else f"real time x{args.speedup:g}"
    return [
        f"{PROG}: vehicle up: identity {args.identity}, sysid {args.sysid}, home {args.home}, {clock}",
        f"  CAN:             {url or args.can_interface} {'' if url else args.can_channel or ''}".rstrip(),
        f"  state dir:       {state_dir} (mission and parameters, kept across restarts)",
        f"  run folder:      {args.run_dir} (logs, CSVs, autopilot.tlog, Rerun)",
        *client_lines(connections),
        "Ctrl-C stops it."]


def _serve(fleet: Fleet, stop: StopFlag) -> int:
    """Keep the vehicle up until Ctrl-C (0) or until a process dies (1, said on stderr)."""
    while not stop():
        dead = fleet.dead()
        if dead:
            time.sleep(0.3)  # a Ctrl-C reaches the children too: let ours arrive first
            if stop():
                break
            print(f"{PROG}: {death_report(dead[0])}", file=sys.stderr, flush=True)
            return 1
        time.sleep(0.1)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        state_dir = prepare(args)
    except ValueError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    connections = (args.mavlink or list(DEFAULT_CONNECTIONS)) + [
        "udpout:" + out.removeprefix("udpout:").removeprefix("udp:") for out in args.out]
    scenario = case_to_scenario(helix_case())  # the paper's start state and water; no path is followed
    scenario["duration"] = None
    scenario_path = args.run_dir / "scenario.json"
    scenario_path.write_text(json.dumps(scenario, indent=2))
    args.duration, args.recording_id = None, None if args.no_rerun else new_recording_id()
    stop = StopFlag()
    fleet = Fleet(args.run_dir)
    try:
        url = _start_vehicle(fleet, args, scenario_path, state_dir, connections)
        problem = wait_until_up(fleet, ("plant", "autopilot"), args.start_timeout, stop)
        if problem is not None:
            print(f"{PROG}: {problem}", file=sys.stderr, flush=True)
            return 1
        if not stop():
            print("\n".join(_up_lines(args, url, state_dir, connections)), flush=True)
        result = _serve(fleet, stop)
    except RuntimeError as exc:  # the hub did not start
        print(f"{PROG}: {exc}", file=sys.stderr)
        result = 1
    finally:
        fleet.stop()
        recording = None if args.no_rerun else merge_recordings(args.run_dir)
    if stop.signal is not None:
        print(f"{PROG}: stopped ({signal.Signals(stop.signal).name}); pids "
              + ", ".join(f"{c.name} {c.pid}" for c in fleet.children), flush=True)
    for name in ("autopilot.tlog", "autopilot.csv", "plant.csv"):
        if (args.run_dir / name).exists():
            print(f"wrote {args.run_dir / name}")
    if recording is not None:
        print(f"wrote {recording} (open it with: rerun {recording})")
    return result

if __name__ == "__main__":
    raise SystemExit(main())
