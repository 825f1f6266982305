"""`auv-plant`: the emulated vehicle and water as a process on a CAN bus."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
import time

from autopilot.kernel import runtime
from link.can.bus import open_checked_bus
from link.wire import ZERO_WRENCH
from plant.actuators import VEHICLE_ACTUATORS
from plant.environment import KINDS, Environment, PaperEnvironment, environment_from_options
from plant.node import PlantNode
from plant.scenario import PlantSetup
from plant.telemetry import PlantTelemetry

log = logging.getLogger("plant")


def parser() -> argparse.ArgumentParser:
    p = runtime.CommandParser(prog="auv-plant", description=__doc__)
    runtime.add_process_arguments(p)
    p.add_argument("--command-timeout", type=runtime.positive_float, default=0.1,
                   help="real time: zero forces after this many simulated seconds without a command")
    p.add_argument("--announce-interval", type=runtime.positive_float, default=0.25,
                   help="lockstep: re-publish the waiting state every N wall seconds")
    add_environment_arguments(p)
    return p


def add_environment_arguments(parser: argparse.ArgumentParser) -> None:
    """--environment, --current, --current-sigma, --current-tau, --current-seed (docs/environment.md)."""
    group = parser.add_argument_group("water")
    group.add_argument("--environment", choices=tuple(KINDS), default=None,
                       help="paper: the scenario's own section-4 disturbance (the default); calm: none; "
                            "current: an ocean current (NED), mean plus Gauss-Markov variation")
    group.add_argument("--current", metavar="N,E,D", default=None,
                       help="--environment current: mean current [m/s] north, east, down (default 0,0.5,0)")
    group.add_argument("--current-sigma", metavar="S", type=float, default=None,
                       help="--environment current: standard deviation of its variation [m/s] (default 0.05)")
    group.add_argument("--current-tau", metavar="T", type=float, default=None,
                       help="--environment current: correlation time of its variation [s] (default 60)")
    group.add_argument("--current-seed", metavar="N", type=int, default=None,
                       help="--environment current: seed of its variation (default 1)")


def environment_from_args(args: argparse.Namespace) -> Environment | None:
    """The environment the options select, None when none was given (the scenario's own);
    ValueError naming the option."""
    values = (args.environment, args.current, args.current_sigma, args.current_tau, args.current_seed)
    if all(v is None for v in values):
        return None
    return environment_from_options(*values)


def warm_up() -> None:
    """Load the compiled maths (`autopilot.kernel.compiled`) before the loop's first period needs
    it (0.1-0.5 s, seconds on a machine's first run, a stall the autopilot would see as lost
    navigation). The plant's integration is loaded by its constructor (`plant.plant.Plant`); what
    is left is the actuators' saturation."""
    t0 = time.perf_counter()
    VEHICLE_ACTUATORS.apply(ZERO_WRENCH)
    log.info("compiled maths ready in %.2f s", time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    try:
        environment = environment_from_args(args)
    except ValueError as exc:
        p.error(str(exc))  # exits 2
    runtime.setup_logging("plant", args.log_level)
    stop = runtime.StopFlag()
    try:
        from tools.scenarios import built_in_scenarios  # the paper's cases by name: the commands' edge

        scenario, period, duration = runtime.open_run(args, built_in_scenarios())
        try:
            setup = PlantSetup.from_dict(scenario.get("plant"))
        except ValueError as exc:
            raise ValueError(f"scenario file {args.scenario}: \"plant\": {exc}") from None
        if environment is not None:
            setup = dataclasses.replace(setup, environment=environment)
        plant = setup.build()
        water = setup.profile if isinstance(setup.environment, PaperEnvironment) else setup.environment
        log.info("water: %s", water)
        bus = open_checked_bus(args)
        sink = runtime.open_telemetry(args, "plant")
        telemetry = PlantTelemetry(sink) if sink is not None else None
    except (ValueError, KeyError, TypeError, OSError) as exc:
        print(f"auv-plant: {exc}", file=sys.stderr)
        return 2
    warm_up()
    node = PlantNode(bus, plant, period, bus.profile, args.lockstep, args.speedup, args.command_timeout,
                     args.announce_interval, duration,
                     args.run_dir / "plant.csv", telemetry=telemetry)
    if telemetry is not None:
        telemetry.plant_step(0.0, plant.state, (0.0, 0.0, 0.0), plant.disturbance(0.0))
        logging.getLogger().addHandler(runtime.TelemetryLogHandler(telemetry, lambda: node.plant.t))
    return runtime.run_node("plant", node, bus, stop, args.run_dir, telemetry, rt_priority=args.rt_priority)


if __name__ == "__main__":
    raise SystemExit(main())
