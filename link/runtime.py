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
