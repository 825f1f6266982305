"""`auv-run`: start the CAN hub, the plant and the autopilot as separate processes for a
scenario, supervise them, stop them all cleanly, and report the result.

Every child gets PR_SET_PDEATHSIG (Linux), so even a launcher killed with SIGKILL leaves no
orphans; Ctrl-C or the death of any child stops the others (SIGTERM, then SIGKILL after a grace
period). The run folder receives the scenario, each process's log and stats, and the CSVs.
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


def start_hub(fleet: Fleet, timeout: float = 15.0, rt_priority: int = 0) -> str:
    """Start the embedded hub on a free loopback port (its relay threads under SCHED_FIFO
    `rt_priority` if not 0); return its URL (read from its stdout)."""
    hub = fleet.start("hub", ["-m", "link.can_hub", "--port", "0", "--rt-priority", str(rt_priority)],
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
    if not args.can_fd:
        out += ["--no-can-fd"]
    if module == "plant.process":
        out += environment_args(args)
    return out


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="auv-run", description=__doc__)
    p.add_argument("scenario", nargs="?", default="helix", help="scenario file or paper case (helix, line)")
    p.add_argument("--run-dir", type=Path, default=None, help="default runs/<scenario>-<time>")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", dest="lockstep", action="store_true", default=True)
    clock.add_argument("--realtime", dest="lockstep", action="store_false")
    p.add_argument("--speedup", type=float, default=1.0)
    p.add_argument("--duration", type=float, default=None)
    p.add_argument("--can-fd", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--can-channel", default=None, help="use this hub URL instead of starting one")
    p.add_argument("--log-level", default="INFO")
    p.add_argument("--timeout", type=float, default=None, help="wall seconds before giving up")
    p.add_argument("--autopilot-arg", action="append", default=[], help="extra autopilot argument")
    p.add_argument("--no-rerun", action="store_true", help="no Rerun recording")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="real time only: run hub, plant and autopilot under SCHED_FIFO priority N "
                        "(needs root or CAP_SYS_NICE; 0: normal scheduling)")
    p.add_argument("--rerun-connect", default=None, metavar="URL", help="also stream live to this viewer")
    add_environment_arguments(p)
    return p


def run(args: argparse.Namespace) -> dict:
    check_environment(args)
    scenario = load_scenario(Path(args.scenario))
    if args.run_dir is None:
        args.run_dir = Path("runs") / f"{scenario.get('name', 'run')}-{time.strftime('%Y%m%d-%H%M%S')}"
    args.run_dir.mkdir(parents=True, exist_ok=True)
    scenario_path = args.run_dir / "scenario.json"
    scenario_path.write_text(json.dumps(scenario, indent=2))
    if not getattr(args, "no_rerun", False):
        from link.rerun_telemetry import new_recording_id

        args.recording_id = new_recording_id()
    fleet = Fleet(args.run_dir)
    started = time.monotonic()
    outcome = "completed"
    try:
        url = args.can_channel or start_hub(fleet, rt_priority=0 if args.lockstep else getattr(args, "rt_priority", 0))
        plant = fleet.start("plant", node_args("plant.process", scenario_path, args, url))
        autopilot = fleet.start("autopilot", node_args("autopilot.process", scenario_path, args, url)
                                + ["--follow-scenario"] + args.autopilot_arg)
        while autopilot.proc.poll() is None:
            if args.timeout is not None and time.monotonic() - started > args.timeout:
                outcome = "timed out"
                break
            others = [c for c in fleet.dead() if c is not autopilot and (c.proc.returncode != 0 or c.name == "hub")]
            if others:
                outcome = f"{others[0].name} died (exit {others[0].proc.returncode}); see {others[0].log_path}"
                break
            time.sleep(0.05)
        if autopilot.proc.returncode not in (None, 0):
            outcome = f"autopilot exited with {autopilot.proc.returncode}; see {autopilot.log_path}"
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


def report(run_dir: Path) -> list[str]:
    """Human-readable figures of a finished run from its stats and CSV files."""
    import numpy as np

    from tools.metrics import format_steady, steady_figures
    from tools.simulate import Run

    lines = []
    for role in ("autopilot", "plant"):
        path = run_dir / f"{role}_stats.json"
        if not path.exists():
            lines.append(f"{role}: no stats (did it stop cleanly?)")
            continue
        s = json.loads(path.read_text())
        wall = max(s["wall_time_s"], 1e-9)
        lines.append(
            f"{role} ({s['mode']}): {s['steps']} steps, {s['sim_time_s']:.1f} s simulated in {wall:.1f} s wall "
            f"({s['sim_time_s'] / wall:.1f}x real time), overruns {s['overruns']}, "
            f"missed deadlines {s.get('missed_deadlines', 0)}, "
            f"frames sent {s['frames_sent']} ({s['frames_sent'] / wall:.0f}/s), received {s['frames_received']}, "
            f"rejected {s['frames_rejected']}")
        lines += speedup_lines(s)
        if _finite(s.get("period_p50_ms")):  # a real-time run (null or NaN in lockstep)
            scheduling = f"SCHED_FIFO {s['rt_priority']}" if s.get("rt_priority") else "normal scheduling"
            lines.append(f"  loop period p50 {s['period_p50_ms']:.3f} ms, p99 {s['period_p99_ms']:.3f} ms, "
                         f"max {s['period_max_ms']:.3f} ms, |jitter| p99 {s['jitter_p99_ms']:.3f} ms ({scheduling})")
            if "work_p50_ms" in s:
                lines.append(f"  work per step p50 {s['work_p50_ms']:.3f} ms, p99 {s['work_p99_ms']:.3f} ms")
            if s.get("overrun_log"):
                lines.append("  first overruns (s since start, work ms): "
                             + ", ".join(f"{at:.2f}:{ms:.1f}" for at, ms in s["overrun_log"][:8]))
        if s["sim_time_s"] > 0:
            lines.append(f"  per simulated second: {s['frames_sent'] / s['sim_time_s']:.1f} frames sent, bus load "
                         f"{100 * s['bus_time_1mbit_s'] / s['sim_time_s']:.2f} % of a 1 Mbit/s bus")
        extra = s.get("extra") or {}
        if "round_trip_p50_ms" in extra:
            lines.append(f"  state->command round trip p50 {extra['round_trip_p50_ms']:.3f} ms, "
                         f"p99 {extra['round_trip_p99_ms']:.3f} ms")
        if "compute_p50_ms" in extra:
            lines.append(f"  control computation p50 {extra['compute_p50_ms']:.3f} ms, "
                         f"p99 {extra['compute_p99_ms']:.3f} ms")
        if _finite(extra.get("sample_wait_p50_ms")):
            lines.append(f"  wait for the plant's sample after wake-up p50 {extra['sample_wait_p50_ms']:.3f} ms, "
                         f"p99 {extra['sample_wait_p99_ms']:.3f} ms, max {extra['sample_wait_max_ms']:.3f} ms")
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
    except (ValueError, RuntimeError) as exc:
        print(f"auv-run: {exc}", file=sys.stderr)
        return 2
    print(f"run {result['outcome']} in {result['wall_s']:.1f} s wall: {result['run_dir']}")
    print("\n".join(report(Path(result["run_dir"]))))
    if result["recording"] is not None:
        print(f"Rerun recording: {result['recording']} (open it with: rerun {result['recording']})")
    return 0 if result["outcome"] == "completed" else 1


if __name__ == "__main__":
    raise SystemExit(main())
