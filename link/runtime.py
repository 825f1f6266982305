"""What every process needs at its edge: clock flags, run folder, logging, clean stop."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
from pathlib import Path
from typing import Any


def add_run_arguments(parser: argparse.ArgumentParser, scenario_required: bool = True) -> None:
    group = parser.add_argument_group("run")
    group.add_argument("--scenario", type=Path, required=scenario_required,
                       help="scenario JSON file (auv-run writes one)")
    group.add_argument("--run-dir", type=Path, default=Path("runs/latest"), help="where logs and figures go")
    clock = group.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                       help="deterministic lockstep clock (default)")
    clock.add_argument("--realtime", dest="lockstep", action="store_false", help="wall-clock paced")
    group.add_argument("--speedup", type=float, default=1.0, help="real time only: run N times faster")
    group.add_argument("--duration", type=float, default=None, help="simulated seconds (default: scenario's)")
    group.add_argument("--control-period", type=float, default=None, help="[s] (default: scenario's, 0.02)")
    group.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))


def add_rerun_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("Rerun telemetry")
    group.add_argument("--rerun-rrd", type=Path, default=None, help="write this process's .rrd here "
                       "(default RUN_DIR/<role>.rrd)")
    group.add_argument("--rerun-connect", default=None, metavar="URL",
                       help="also stream live to a viewer you started, e.g. rerun+http://127.0.0.1:9876/proxy")
    group.add_argument("--recording-id", default=None, help="shared by the processes of one run (the launcher's)")
    group.add_argument("--no-rerun", action="store_true", help="no Rerun telemetry")


def open_telemetry(args: argparse.Namespace, role: str):
    """The process's RerunTelemetry from the flags (None with --no-rerun); its log records of
    INFO and above also go to the recording's text log."""
    if args.no_rerun:
        return None
    from link.rerun_telemetry import RerunTelemetry

    telemetry = RerunTelemetry(recording_id=args.recording_id, role=role,
                               rrd_path=args.rerun_rrd or args.run_dir / f"{role}.rrd",
                               connect_url=args.rerun_connect)
    return telemetry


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
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        self.stopped = True

    def __call__(self) -> bool:
        return self.stopped


def read_scenario(path: Path) -> dict[str, Any]:
    """A scenario JSON file (the launcher writes one per run); ValueError saying what is wrong."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"scenario file {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario file {path} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"scenario file {path}: expected a JSON object")
    return data


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


def run_node(role: str, node, bus, stop: StopFlag, run_dir: Path, telemetry=None, closers=()) -> int:
    """Run a node's loop until it ends or is stopped, then close the bus, `closers` and the
    telemetry whatever happened, and write RUN_DIR/<role>_stats.json."""
    log = logging.getLogger(role)
    log.info("%s %s on %s (%s), period %.3f s", role, node.stats.mode, bus.channel_info, bus.profile, node.period)
    try:
        stats = node.run(stop)
    finally:
        bus.shutdown()
        for close in closers:
            close()
        if telemetry is not None:
            telemetry.close()
    write_json(run_dir / f"{role}_stats.json", stats.__dict__)
    log.info("%s stopped at t=%.2f s after %d steps", role, stats.sim_time_s, stats.steps)
    return 0
