"""`auv-run`: start the CAN hub, the plant and the autopilot as separate processes for a
scenario, supervise them, stop them all cleanly, and report the result.

Every child gets PR_SET_PDEATHSIG (Linux), so even a launcher killed with SIGKILL leaves no
orphans; Ctrl-C or the death of any child stops the others (SIGTERM, then SIGKILL after a grace
period), and a child that died is named with the last lines of its log. The run folder receives
the scenario, each process's log and stats, and the CSVs. While it runs, auv-run prints the hub's
URL (for python-can's tools) and the simulated time reached every few seconds.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.kernel.runtime import CommandParser, add_clock_arguments, make_run_dir, positive_float
from link.can.bus import IN_PROCESS_INTERFACES
from plant.environment import environment_from_options
from plant.process import add_environment_arguments
from tools.cases import load_scenario

_PR_SET_PDEATHSIG = 1

#: the plant's water options (plant/process.py, docs/environment.md): (argparse dest, flag)
ENVIRONMENT_OPTIONS = (("environment", "--environment"), ("current", "--current"),
                       ("current_sigma", "--current-sigma"), ("current_tau", "--current-tau"),
                       ("current_seed", "--current-seed"))


def _die_with_parent() -> None:
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass


@dataclass
class Child:
    name: str
    proc: subprocess.Popen
    log_path: Path

    @property
    def pid(self) -> int:
        return self.proc.pid


@dataclass
class Fleet:
    """The processes of one run, stopped together."""

    run_dir: Path
    children: list[Child] = field(default_factory=list)

    def start(self, name: str, args: list[str], capture_stdout: bool = False) -> Child:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.run_dir / f"{name}.log"
        log = log_path.open("w")
        proc = subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE if capture_stdout else log,
                                stderr=log, stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent, text=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        child = Child(name, proc, log_path)
        self.children.append(child)
        return child

    def stop(self, grace: float = 5.0) -> None:
        """Stop the children in the reverse order of their start (autopilot, plant, then the
        hub they talk through), each after the one before has ended (SIGTERM, SIGKILL after
        `grace` s): a node whose bus or peer vanished before it stopped would log a lost hub or
        a lost plant, and a normal end must log no WARNING."""
        for child in reversed(self.children):
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGTERM)
            try:
                child.proc.wait(grace)
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait()

    def dead(self) -> list[Child]:
        return [c for c in self.children if c.proc.poll() is not None]


def log_tail(path: Path, lines: int = 6) -> list[str]:
    """The last `lines` non-empty lines of a log file (none if it cannot be read)."""
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 8192))
            text = f.read().decode("utf-8", "replace")
    except OSError:
        return []
    return [line for line in text.splitlines() if line.strip()][-lines:]


def death_report(child: Child, lines: int = 6, when: str = "") -> str:
    """Which child died, how (and `when`, e.g. " before the mission ended"), and why: the last
    lines of its log, indented."""
    code = child.proc.returncode
    if code is not None and code < 0:
        try:
            how = f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            how = f"was killed by signal {-code}"
    else:
        how = f"exited with code {code}"
    tail = log_tail(child.log_path, lines)
    why = "".join(f"\n    {line}" for line in tail) if tail else " (its log is empty)"
    return f"{child.name} {how}{when}; the end of {child.log_path}:{why}"


def last_simulated_time(csv_path: Path) -> float | None:
    """The simulated time of the last complete row of a node's CSV (first column), if any."""
    try:
        with csv_path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            rows = f.read().decode("ascii", "replace").split("\n")
    except OSError:
        return None
    for row in reversed(rows[:-1]):  # the text after the last newline may be half written
        try:
            return float(row.split(",", 1)[0])
        except ValueError:
            continue
    return None


def check_can(args: argparse.Namespace) -> None:
    """ValueError naming the option for a CAN choice that cannot carry a run of processes."""
    interface = getattr(args, "can_interface", None)
    if interface in IN_PROCESS_INTERFACES:
        raise ValueError(f"--can-interface {interface}: python-can's {interface} bus exists inside one process, "
                         "and the plant and the autopilot are two: they would never hear each other. Use remote "
                         "(the default: the embedded hub) or socketcan with a vcan channel")


def probe_can(args: argparse.Namespace) -> None:
    """Open and close the CAN bus the processes will open (not a hub the launcher starts), so a
    bus that cannot work is one line before anything starts: OSError naming it (socketcan
    without that channel, pcan without its driver or adapter, no hub at --can-channel)."""
    if uses_hub(args) and not getattr(args, "can_channel", None):
        return
    import logging

    from link.can.bus import open_checked_bus

    # python-can's pcan module warns at import that its timestamps are not UNIX time: not a
    # problem of this bus, and it would come before the line that says what is
    logging.getLogger("can.pcan").setLevel(logging.ERROR)
    options = argparse.Namespace(
        can_interface=getattr(args, "can_interface", None) or "remote", can_channel=args.can_channel,
        can_bitrate=None, can_data_bitrate=None, can_fd=getattr(args, "can_fd", True), can_config=None,
        can_config_context=None, can_bus_kwargs=[])
    open_checked_bus(options, getattr(args, "can_connect_timeout", 5.0)).shutdown()


def uses_hub(args: argparse.Namespace) -> bool:
    """True when the processes talk through a python-can-remote hub (started, or --can-channel's)."""
    return getattr(args, "can_interface", None) in (None, "remote")


def start_hub(fleet: Fleet, timeout: float = 15.0, rt_priority: int = 0) -> str:
    """Start the embedded hub on a free loopback port (its relay threads under SCHED_FIFO
    `rt_priority` if not 0); return its URL (read from its stdout)."""
    hub = fleet.start("hub", ["-m", "tools.hub", "--port", "0", "--rt-priority", str(rt_priority)],
                      capture_stdout=True)
    deadline = time.monotonic() + timeout
    assert hub.proc.stdout is not None
    while time.monotonic() < deadline:
        ready, _, _ = select.select([hub.proc.stdout], [], [], 0.2)
        if ready:
            line = hub.proc.stdout.readline()
            if "listening on" in line:
                return line.rsplit(" ", 1)[-1].strip()
        if hub.proc.poll() is not None:
            break
    raise RuntimeError(f"CAN hub did not start; see {hub.log_path}")


def rerun_args(args: argparse.Namespace) -> list[str]:
    """The Rerun flags every process of a run gets: one recording id, or --no-rerun."""
    if getattr(args, "no_rerun", False):
        return ["--no-rerun"]
    out = ["--recording-id", args.recording_id]
    if getattr(args, "rerun_connect", None):
        out += ["--rerun-connect", args.rerun_connect]
    return out


def merge_recordings(run_dir: Path) -> Path | None:
    """Merge the processes' .rrd files into RUN_DIR/run.rrd (verified); None if there are none."""
    parts = [p for p in (run_dir / "autopilot.rrd", run_dir / "plant.rrd") if p.exists()]
    if not parts:
        return None
    from tools.rerun_tools import RerunToolError, merge_rrd

    try:
        return merge_rrd(parts, run_dir / "run.rrd")
    except RerunToolError as exc:
        print(f"auv-run: could not merge the Rerun recordings: {exc}", file=sys.stderr)
        return None


def environment_args(args: argparse.Namespace) -> list[str]:
    """The water options given to a launcher, for auv-plant: only those given, as --flag=value
    (a current of -0.5,0,0 is not taken for an option)."""
    return [f"{flag}={getattr(args, dest)}" for dest, flag in ENVIRONMENT_OPTIONS
            if getattr(args, dest, None) is not None]


def check_environment(args: argparse.Namespace) -> None:
    """ValueError naming the option when the water options given cannot make an environment
    (checked before any process starts, with the plant's own parser of them)."""
    values = [getattr(args, dest, None) for dest, _ in ENVIRONMENT_OPTIONS]
    if any(v is not None for v in values):
        environment_from_options(*values)


def node_args(module: str, scenario: Path, args: argparse.Namespace, url: str | None) -> list[str]:
    out = ["-m", module, "--scenario", str(scenario), "--run-dir", str(args.run_dir),
           "--log-level", args.log_level, *rerun_args(args)]
    out += ["--lockstep"] if args.lockstep else ["--realtime", "--speedup", str(args.speedup)]
    if not args.lockstep and getattr(args, "rt_priority", 0):
        out += ["--rt-priority", str(args.rt_priority)]
    if args.duration is not None:
        out += ["--duration", str(args.duration)]
    if url is not None:
        out += ["--can-interface", "remote", "--can-channel", url]
    elif getattr(args, "can_interface", None):
        out += ["--can-interface", args.can_interface]
        if getattr(args, "can_channel", None):
            out += ["--can-channel", str(args.can_channel)]
    if not args.can_fd:
        out += ["--no-can-fd"]
    if module == "plant.process":
        out += environment_args(args)
    return out


def add_can_choice(p: argparse.ArgumentParser) -> None:
    """--can-interface, --can-channel and --can-fd of a launcher (README, "CAN interfaces")."""
    p.add_argument("--can-interface", default=None, metavar="NAME",
                   help="python-can interface both processes open: remote (a python-can-remote hub), socketcan, "
                        "pcan, kvaser, ... (virtual is refused: it does not cross processes; default: remote, "
                        "on a hub started for the run)")
    p.add_argument("--can-channel", default=None, metavar="CHANNEL",
                   help="remote: the URL of a running hub (ws://127.0.0.1:PORT/) instead of starting one; "
                        "otherwise the interface's channel, e.g. vcan0 (default: a new hub's URL)")
    p.add_argument("--can-fd", action=argparse.BooleanOptionalAction, default=True,
                   help="CAN FD profile (the default), or with --no-can-fd classic 8-byte frames")
    p.add_argument("--can-connect-timeout", type=positive_float, default=5.0, metavar="S",
                   help="wall seconds a hub given with --can-channel has to answer")


def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="auv-run", description=__doc__)
    p.add_argument("scenario", nargs="?", default="helix", help="scenario file or paper case (helix, line)")
    p.add_argument("--run-dir", type=Path, default=None, help="default runs/<scenario>-<time>")
    add_clock_arguments(p)
    add_can_choice(p)
    p.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                   help="of the processes' logs (RUN_DIR/<process>.log)")
    p.add_argument("--timeout", type=positive_float, default=None,
                   help="wall seconds before giving up (default: none)")
    p.add_argument("--progress-interval", type=positive_float, default=2.0,
                   help="wall seconds between progress lines")
    p.add_argument("--autopilot-arg", action="append", default=[],
                   help="extra autopilot argument (repeatable; default: none)")
    p.add_argument("--no-rerun", action="store_true", help="no Rerun recording")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="real time only: run hub, plant and autopilot under SCHED_FIFO priority N "
                        "(needs root or CAP_SYS_NICE; 0: normal scheduling)")
    p.add_argument("--rerun-connect", default=None, metavar="URL",
                   help="also stream live to this viewer (default: none)")
    add_environment_arguments(p)
    return p


def say(text: str) -> None:
    print(f"auv-run: {text}", flush=True)


def _prepare(args: argparse.Namespace) -> tuple[dict, Path]:
    """Check the options and the scenario, make the run folder; the scenario and its copy there."""
    check_environment(args)
    check_can(args)
    scenario = load_scenario(Path(args.scenario))
    for entry in ("plant", "path"):  # load_scenario checked them where present; auv-run needs both
        if entry not in scenario:
            raise ValueError(f"scenario file {args.scenario}: no \"{entry}\" (auv-run flies a plant along a path)")
    probe_can(args)
    if args.run_dir is None:
        args.run_dir = Path("runs") / f"{scenario.get('name', 'run')}-{time.strftime('%Y%m%d-%H%M%S')}"
    make_run_dir(args.run_dir)
    scenario_path = args.run_dir / "scenario.json"
    scenario_path.write_text(json.dumps(scenario, indent=2))
    if not getattr(args, "no_rerun", False):
        from link.rerun_sink import new_recording_id

        args.recording_id = new_recording_id()
    return scenario, scenario_path


def _start_nodes(fleet: Fleet, args: argparse.Namespace, scenario: dict, scenario_path: Path) -> tuple[Child, Child]:
    """The hub (unless another bus is given), the plant and the autopilot; (plant, autopilot)."""
    url = None
    if uses_hub(args):
        url = args.can_channel or start_hub(fleet, rt_priority=0 if args.lockstep else
                                            getattr(args, "rt_priority", 0))
        say(f"CAN hub {url} (record it: python -m can.logger -i remote -c {url} -f run.log)")
    else:
        say(f"CAN {args.can_interface} {args.can_channel or '(python-can configuration)'}")
    plant = fleet.start("plant", node_args("plant.process", scenario_path, args, url))
    autopilot = fleet.start("autopilot", node_args("autopilot.process", scenario_path, args, url)
                            + ["--follow-scenario"] + args.autopilot_arg)
    duration = args.duration if args.duration is not None else scenario.get("duration")
    clock = "lockstep" if args.lockstep else f"real time x{args.speedup:g}"
    say(f"flying {scenario.get('name', args.scenario)} for {duration} s simulated ({clock}); "
        f"run folder {args.run_dir}")
    return plant, autopilot


def _watch(args: argparse.Namespace, fleet: Fleet, autopilot: Child, started: float) -> str:
    """Wait for the autopilot to end (saying the simulated time every `--progress-interval` s); the
    outcome: "completed", "timed out" or how a process died."""
    interval = getattr(args, "progress_interval", None)
    said = time.monotonic()
    while autopilot.proc.poll() is None:
        if args.timeout is not None and time.monotonic() - started > args.timeout:
            return "timed out"
        others = [c for c in fleet.dead() if c is not autopilot and (c.proc.returncode != 0 or c.name == "hub")]
        if others:
            return death_report(others[0])
        if interval is not None and time.monotonic() - said >= interval:
            said = time.monotonic()
            t = last_simulated_time(args.run_dir / "plant.csv")
            if t is not None:
                say(f"t = {t:.1f} s simulated after {said - started:.1f} s wall")
        time.sleep(0.05)
    return "completed" if autopilot.proc.returncode in (None, 0) else death_report(autopilot)


def run(args: argparse.Namespace) -> dict:
    scenario, scenario_path = _prepare(args)
    fleet = Fleet(args.run_dir)
    started = time.monotonic()
    try:
        plant, autopilot = _start_nodes(fleet, args, scenario, scenario_path)
        outcome = _watch(args, fleet, autopilot, started)
        if outcome == "completed":
            try:
                plant.proc.wait(10.0)
            except subprocess.TimeoutExpired:
                pass
    except KeyboardInterrupt:
        outcome = "interrupted"
    finally:
        fleet.stop()
    recording = None if getattr(args, "no_rerun", False) else merge_recordings(args.run_dir)
    return {"outcome": outcome, "run_dir": str(args.run_dir), "wall_s": time.monotonic() - started,
            "pids": {c.name: c.pid for c in fleet.children}, "recording": recording}


def speedup_lines(stats: dict) -> list[str]:
    """What a process's stats say about the speedup it achieved (docs/realtime.md)."""
    achieved = stats.get("achieved_speedup")
    if not _finite(achieved):
        return []
    requested = stats.get("requested_speedup")
    if requested is None:
        return [f"  achieved speedup {achieved:.1f}x real time (lockstep: as fast as the machine allows)"]
    recent = stats.get("achieved_speedup_recent", math.nan)
    line = f"  achieved speedup {achieved:.2f}x of x{requested:g} requested"
    if _finite(recent):
        line += f" (last seconds: {recent:.2f}x)"
    lines = [line]
    if achieved < 0.9 * requested:
        lines.append("  below 90 % of the request: " + ("the simulated clock slowed down to what the machine "
                     "could keep (a ceiling), control was not starved" if requested > 1 else
                     "at x1 the wall clock rules: steps were missed"))
    extra = stats.get("extra") or {}
    if extra.get("command_waits"):
        lines.append(f"  waited for {extra['command_waits']} late commands ({extra['command_wait_s']:.2f} s wall), "
                     f"{extra['command_stalls']} stalls (held command after the wait bound)")
    return lines


def _finite(value: object) -> bool:
    """A figure of a stats file that was measured (null, or NaN in older files, when it was not)."""
    return isinstance(value, (int, float)) and math.isfinite(value)


def _role_lines(role: str, s: dict) -> list[str]:
    """The figures of one role's stats (`RUN_DIR/<role>_stats.json`)."""
    wall = max(s["wall_time_s"], 1e-9)
    lines = [
        f"{role} ({s['mode']}): {s['steps']} steps, {s['sim_time_s']:.1f} s simulated in {wall:.1f} s wall "
        f"({s['sim_time_s'] / wall:.1f}x real time), overruns {s['overruns']}, "
        f"missed deadlines {s.get('missed_deadlines', 0)}, "
        f"frames sent {s['frames_sent']} ({s['frames_sent'] / wall:.0f}/s), received {s['frames_received']}, "
        f"rejected {s['frames_rejected']}"]
    lines += speedup_lines(s)
    if _finite(s.get("period_p50_ms")):  # a real-time run (null or NaN in lockstep)
        scheduling = f"SCHED_FIFO {s['rt_priority']}" if s.get("rt_priority") else "normal scheduling"
        lines.append(f"  loop period p50 {s['period_p50_ms']:.3f} ms, p99 {s['period_p99_ms']:.3f} ms, "
                     f"max {s['period_max_ms']:.3f} ms, |jitter| p99 {s['jitter_p99_ms']:.3f} ms ({scheduling})")
        if _finite(s.get("work_p50_ms")):
            lines.append(f"  work per step p50 {s['work_p50_ms']:.3f} ms, p99 {s['work_p99_ms']:.3f} ms")
        if s.get("overrun_log"):
            lines.append("  first overruns (s since start, work ms): "
                         + ", ".join(f"{at:.2f}:{ms:.1f}" for at, ms in s["overrun_log"][:8]))
    if s["sim_time_s"] > 0:
        lines.append(f"  per simulated second: {s['frames_sent'] / s['sim_time_s']:.1f} frames sent, bus load "
                     f"{100 * s['bus_time_1mbit_s'] / s['sim_time_s']:.2f} % of a 1 Mbit/s bus")
    return lines + _timing_lines(s.get("extra") or {})


def _timing_lines(extra: dict) -> list[str]:
    """The autopilot's round trip, computation and sample-wait figures, where the stats have them."""
    lines = []
    if _finite(extra.get("round_trip_p50_ms")):
        lines.append(f"  state->command round trip p50 {extra['round_trip_p50_ms']:.3f} ms, "
                     f"p99 {extra['round_trip_p99_ms']:.3f} ms")
    if _finite(extra.get("compute_p50_ms")):
        lines.append(f"  control computation p50 {extra['compute_p50_ms']:.3f} ms, "
                     f"p99 {extra['compute_p99_ms']:.3f} ms")
    if _finite(extra.get("sample_wait_p50_ms")):
        lines.append(f"  wait for the plant's sample after wake-up p50 {extra['sample_wait_p50_ms']:.3f} ms, "
                     f"p99 {extra['sample_wait_p99_ms']:.3f} ms, max {extra['sample_wait_max_ms']:.3f} ms")
    return lines


def report(run_dir: Path) -> list[str]:
    """Human-readable figures of a finished run from its stats and CSV files."""
    import numpy as np

    from tools.metrics import format_steady, steady_figures
    from tools.simulate import Run

    lines = []
    for role in ("autopilot", "plant"):
        path = run_dir / f"{role}_stats.json"
        if path.exists():
            lines += _role_lines(role, json.loads(path.read_text()))
        else:
            lines.append(f"{role}: no stats (did it stop cleanly?)")
    csv_path = run_dir / "autopilot.csv"
    if csv_path.exists():
        data = np.genfromtxt(csv_path, delimiter=",", names=True)
        if data.size > 1:
            run = Run("run", {name: np.asarray(data[name]) for name in data.dtype.names})
            t_end = float(run["t"][-1])
            lines.append(format_steady(steady_figures(run, min(100.0, 0.5 * t_end))))
        lines.append(f"autopilot log: {csv_path}")
    lines.append(f"plant log: {run_dir / 'plant.csv'}")
    return lines


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        result = run(args)
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"auv-run: {exc}", file=sys.stderr)
        return 2
    outcome = result["outcome"]
    if outcome in ("completed", "timed out", "interrupted"):
        print(f"run {outcome} in {result['wall_s']:.1f} s wall: {result['run_dir']}")
    else:  # a process died: say which and why first
        print(f"auv-run: {outcome}", file=sys.stderr, flush=True)
        print(f"run failed in {result['wall_s']:.1f} s wall: {result['run_dir']}")
    print("\n".join(report(Path(result["run_dir"]))))
    if result["recording"] is not None:
        print(f"Rerun recording: {result['recording']} (open it with: rerun {result['recording']})")
    return 0 if result["outcome"] == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())
