"""What every process needs at its edge: clock flags, run folder, logging, clean stop."""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import sys
from pathlib import Path
from typing import Any, NoReturn


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """--help shows every option's default: "(default: X)" is appended unless the help already
    says what the default is (options whose default None means "the scenario's", "none", ...).
    Descriptions keep their line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        flag = action.nargs == 0 and isinstance(action.default, bool)  # --realtime, --no-rerun: say it in words
        if "default" in text or flag or action.default in (None, argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


class CommandParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line naming the option (exit 2), as the project's
    commands report every bad input, and whose --help shows the defaults."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")

    def _add_action(self, action: argparse.Action) -> argparse.Action:
        if action.help is None and action.option_strings and not (action.nargs == 0 or action.default is None):
            action.help = "default: %(default)s"  # argparse prints no help line for an option without help
        return super()._add_action(action)


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (a speedup, a period, a timeout)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (a duration)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def make_run_dir(path: Path, option: str = "--run-dir") -> Path:
    """Create the run folder (and its parents); ValueError naming `option` when it cannot be."""
    try:
        Path(path).mkdir(parents=True, exist_ok=True)
        probe = Path(path) / ".write-test"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"{option} {path}: cannot create or write it ({exc.strerror or exc})") from None
    return Path(path)


def add_run_arguments(parser: argparse.ArgumentParser, scenario_required: bool = True) -> None:
    group = parser.add_argument_group("run")
    group.add_argument("--scenario", type=Path, required=scenario_required,
                       help="scenario JSON file (auv-run writes one) or a paper case: helix, line"
                            + ("" if scenario_required else " (default: none)"))
    group.add_argument("--run-dir", type=Path, default=Path("runs/latest"), help="where logs and figures go")
    add_clock_arguments(group, "none: until stopped")
    group.add_argument("--control-period", type=positive_float, default=None,
                       help="[s] (default: the scenario's, else 0.02)")
    group.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"),
                       help="of the process's log (stderr)")
    add_priority_argument(group)


def add_clock_arguments(parser: Any, no_duration: str = "") -> None:
    """--lockstep (the default) or --realtime, --speedup, --duration (`no_duration`: what none means)."""
    clock = parser.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                       help="deterministic lockstep clock, as fast as the machine allows (the default)")
    clock.add_argument("--realtime", dest="lockstep", action="store_false", help="wall-clock paced")
    parser.add_argument("--speedup", type=positive_float, default=1.0, help="real time only: run N times faster")
    after = f"; {no_duration}" if no_duration else ""
    parser.add_argument("--duration", type=non_negative_float, default=None,
                        help=f"simulated seconds (default: the scenario's{after})")


def add_priority_argument(parser) -> None:
    parser.add_argument("--rt-priority", type=int, default=0, metavar="N",
                        help="real time only: run the loop under SCHED_FIFO priority N (1-99; needs root "
                             "or CAP_SYS_NICE, as chrt does; 0, the default: normal scheduling)")


def set_realtime_priority(priority: int, log: logging.Logger) -> int:
    """Put the calling thread (and the threads it starts later) under SCHED_FIFO `priority`, as
    a HIL bench runs its loops; return the priority applied, 0 when it is 0 or not permitted
    (then warn and go on at normal priority). Threads started before keep theirs: the Rerun
    sender stays below the control loop."""
    if priority <= 0:
        return 0
    import os

    try:
        top = os.sched_get_priority_max(os.SCHED_FIFO)
        if priority > top:
            raise ValueError(f"SCHED_FIFO priorities are 1..{top}")
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError, ValueError) as exc:
        log.warning("--rt-priority %d not applied (%s): running at normal priority", priority, exc)
        return 0
    log.info("running under SCHED_FIFO priority %d", priority)
    return priority


def add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("Rerun telemetry")
    group.add_argument("--rerun-rrd", type=Path, default=None, help="write this process's .rrd here "
                       "(default RUN_DIR/<role>.rrd)")
    group.add_argument("--rerun-connect", default=None, metavar="URL",
                       help="also stream live to a viewer you started, e.g. rerun+http://127.0.0.1:9876/proxy "
                            "(default: none)")
    group.add_argument("--recording-id", default=None,
                       help="shared by the processes of one run (default: the launcher's, else a new one)")
    group.add_argument("--no-rerun", action="store_true", help="no Rerun telemetry")


def open_telemetry(args: argparse.Namespace, role: str):
    """The process's Rerun sink (`link.rerun_sink.RerunSink`) from the flags, None with
    --no-rerun; the process adds what its role logs to it."""
    if args.no_rerun:
        return None
    from link.rerun_sink import RerunSink

    return RerunSink(role, recording_id=args.recording_id, rrd_path=args.rerun_rrd or args.run_dir / f"{role}.rrd",
                     connect_url=args.rerun_connect)


class TelemetryLogHandler(logging.Handler):
    """Forwards log records to the Rerun text log at the process's current simulated time."""

    def __init__(self, telemetry, sim_time) -> None:
        super().__init__(logging.INFO)
        self.telemetry = telemetry
        self.sim_time = sim_time

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = {"WARNING": "WARN"}.get(record.levelname, record.levelname)
            self.telemetry.event(self.sim_time(), record.getMessage(), level)
        except Exception:  # telemetry must never take a process down
            self.handleError(record)


def setup_logging(role: str, level: str) -> None:
    logging.basicConfig(level=level, stream=sys.stderr,
                        format=f"%(asctime)s {role} %(levelname)s %(message)s", datefmt="%H:%M:%S")


class StopFlag:
    """Set by SIGINT/SIGTERM; the loops poll it and finish cleanly (logs flushed, stats written)."""

    def __init__(self) -> None:
        self.stopped = False
        self.signal: int | None = None  # the signal that stopped it
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.stopped = True
        self.signal = signum

    def __call__(self) -> bool:
        return self.stopped


def read_scenario(path: Path, named: dict[str, Any] | None = None) -> dict[str, Any]:
    """A scenario JSON file (the launcher writes one per run), or one of `named` (name ->
    function returning a scenario: the paper's cases) when no such file exists; ValueError
    saying what is wrong."""
    named = named or {}
    if str(path) in named and not Path(path).exists():
        return named[str(path)]()
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        also = f" (or name a built-in scenario: {', '.join(sorted(named))})" if named else ""
        raise ValueError(f"scenario file {path} does not exist{also}") from None
    except IsADirectoryError:
        raise ValueError(f"scenario file {path} is a folder") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario file {path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"scenario file {path}: expected a JSON object")
    return data


def scenario_timing(args: argparse.Namespace, scenario: dict[str, Any]) -> tuple[float, float | None]:
    """The control period [s] and duration [s of simulated time, None: until stopped] of a run:
    the flags' (--control-period, --duration), else the scenario's (else 0.02 s, none)."""
    period = args.control_period or float(scenario.get("control_period", 0.02))
    duration = args.duration if args.duration is not None else scenario.get("duration")
    return period, None if duration is None else float(duration)


def open_run(args: argparse.Namespace, named: dict[str, Any]) -> tuple[dict[str, Any], float, float | None]:
    """Create the run folder, read --scenario (a file or one of `named`; none given: {}) and take
    the run's control period and duration from the flags or it (`scenario_timing`)."""
    make_run_dir(args.run_dir)
    scenario = read_scenario(args.scenario, named) if args.scenario is not None else {}
    return (scenario, *scenario_timing(args, scenario))


def add_process_arguments(parser: argparse.ArgumentParser, scenario_required: bool = True) -> None:
    """What every process takes: the run (clock, folder, scenario), the CAN bus and Rerun."""
    from link.can.bus import add_can_arguments

    add_run_arguments(parser, scenario_required=scenario_required)
    add_can_arguments(parser)
    add_rerun_arguments(parser)


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    from autopilot.kernel.loop import json_safe

    tmp.write_text(json.dumps(json_safe(data), indent=2, allow_nan=False))  # NaN -> null: strict JSON
    tmp.replace(path)


def favour_the_control_thread(interval: float) -> None:
    """Let a thread that wants the GIL get it within a twentieth of the loop interval (the
    default switch interval is 5 ms): the Rerun sender thread builds its columns in Python,
    and at 500 Hz the control loop would otherwise wait for it past its deadline."""
    sys.setswitchinterval(min(sys.getswitchinterval(), max(interval / 20.0, 5e-5)))


def run_node(role: str, node, bus, stop: StopFlag, run_dir: Path, telemetry=None, closers=(),
             rt_priority: int = 0) -> int:
    """Run a node's loop until it ends or is stopped, then close the bus, `closers` and the
    telemetry whatever happened, and write RUN_DIR/<role>_stats.json (with `achieved_speedup`:
    the node's own figure, or simulated over wall seconds of the whole run when it has none)."""
    log = logging.getLogger(role)
    log.info("%s %s on %s (%s), period %.3f s", role, node.stats.mode, bus.channel_info, bus.profile, node.period)
    if not node.lockstep:
        favour_the_control_thread(node.period / node.speedup)
        node.stats.rt_priority = set_realtime_priority(rt_priority, log)
    try:
        stats = node.run(stop)
    finally:
        bus.shutdown()
        for close in closers:
            close()
        if telemetry is not None:
            telemetry.close()
    if math.isnan(stats.achieved_speedup) and stats.wall_time_s > 0:
        stats.achieved_speedup = stats.sim_time_s / stats.wall_time_s
    if stats.requested_speedup is None and not node.lockstep:
        stats.requested_speedup = node.speedup
    write_json(run_dir / f"{role}_stats.json", stats.__dict__)
    log.info("%s stopped at t=%.2f s after %d steps (achieved speedup %.2fx)", role, stats.sim_time_s,
             stats.steps, stats.achieved_speedup)
    return 0
