"""`auv-autopilot`: the autopilot as a process: fixed-rate loop, CAN to the plant."""

from __future__ import annotations

import argparse
import logging
import sys

from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT, Controller
from autopilot.node import AutopilotNode, PathFollower
from autopilot.params import Gains
from autopilot.scenario import path_from_dicts
from link.can_bus import add_can_arguments, bus_from_args
from link.runtime import StopFlag, add_run_arguments, read_scenario, setup_logging, write_json

log = logging.getLogger("autopilot")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="auv-autopilot", description=__doc__)
    add_run_arguments(p)
    add_can_arguments(p)
    p.add_argument("--controller", choices=(SINGLE_INPUT, DOUBLE_INPUT), default=SINGLE_INPUT)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter of the table, e.g. FUZ_SIGMA=0.1 (repeatable)")
    p.add_argument("--stale-periods", type=float, default=2.5,
                   help="declare the plant silent after this many control periods without state")
    return p


def parse_params(items: list[str]) -> dict[str, float]:
    values = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
        values[name.strip().upper()] = float(value)
    return values


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    setup_logging("autopilot", args.log_level)
    stop = StopFlag()
    try:
        scenario = read_scenario(args.scenario)
        period = args.control_period or float(scenario.get("control_period", 0.02))
        duration = args.duration if args.duration is not None else scenario.get("duration")
        gains = Gains().with_params(**parse_params(args.param))
        controller = Controller(path_from_dicts(scenario["path"]), gains, period, controller=args.controller)
        bus = bus_from_args(args)
    except (ValueError, KeyError) as exc:
        print(f"auv-autopilot: {exc}", file=sys.stderr)
        return 2
    brain = PathFollower(controller, None if duration is None else float(duration))
    node = AutopilotNode(bus, brain, period, bus.profile, args.lockstep, args.speedup, args.stale_periods,
                         log_path=args.run_dir / "autopilot.csv", path_of=lambda: controller.path)
    log.info("autopilot %s on %s (%s), period %.3f s", node.stats.mode, bus.channel_info, bus.profile, period)
    try:
        stats = node.run(stop)
    finally:
        bus.shutdown()
    write_json(args.run_dir / "autopilot_stats.json", stats.__dict__)
    log.info("autopilot stopped at t=%.2f s after %d steps", stats.sim_time_s, stats.steps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
