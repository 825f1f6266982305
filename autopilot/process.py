"""`auv-autopilot`: the autopilot as a process: a MAVLink vehicle with a fixed-rate loop, CAN to
the plant. Ground stations fly it (missions, modes, parameters); `--follow-scenario` instead
flies a scenario file's path from the start with no MAVLink."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from autopilot.brain import MissionBrain
from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT, Controller
from autopilot.kernel.runtime import (
    CommandParser,
    StopFlag,
    TelemetryLogHandler,
    add_rerun_arguments,
    add_run_arguments,
    built_in_scenarios,
    make_run_dir,
    open_telemetry,
    read_scenario,
    run_node,
    setup_logging,
)
from autopilot.mavlink_vehicle import DEFAULT_CONNECTIONS, MavlinkVehicle
from autopilot.modes import Identity
from autopilot.node import AutopilotNode, PathFollower
from autopilot.param_store import parse_param_assignments
from autopilot.params import Gains
from autopilot.scenario import path_from_dicts
from link.can.bus import add_can_arguments, open_checked_bus
from link.mavlink.signing import key_from_file, key_from_text
from link.mavlink.tlog import TelemetryLog

log = logging.getLogger("autopilot")


def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="auv-autopilot", description=__doc__)
    add_run_arguments(p, scenario_required=False)
    add_can_arguments(p)
    add_rerun_arguments(p)
    m = p.add_argument_group("MAVLink vehicle")
    m.add_argument("--mavlink", action="append", default=None, metavar="CONNECTION",
                   help=f"pymavlink connection string, repeatable (default: {' and '.join(DEFAULT_CONNECTIONS)})")
    m.add_argument("--identity", choices=[i.value for i in Identity], default=Identity.ARDUSUB.value,
                   help="ardusub: ArduSub mode numbers (MAVProxy, QGroundControl); generic: PX4 layout (MAVSDK)")
    m.add_argument("--sysid", type=int, default=1, help="MAVLink system id (1..255)")
    m.add_argument("--state-dir", type=Path, default=None, help="missions and parameters (default RUN_DIR/state)")
    m.add_argument("--home", default="43.0,5.0,0.0", metavar="LAT,LON,ALT",
                   help="home position [deg, deg, m AMSL] for global mission frames (default 43,5,0)")
    m.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits or a passphrase (key = sha256, as MAVProxy's; "
                        "default: no signing)")
    m.add_argument("--signing-key-file", type=Path, default=None,
                   help="a file holding the signing key (default: none)")
    m.add_argument("--trusted-link", type=int, action="append", default=[], metavar="INDEX",
                   help="index of a --mavlink connection on which an unsigned SETUP_SIGNING is honoured "
                        "(repeatable; default: none)")
    m.add_argument("--tlog", type=Path, default=None, metavar="PATH",
                   help="MAVLink telemetry log of every packet sent and received, as MAVProxy writes it "
                        "(default RUN_DIR/autopilot.tlog)")
    m.add_argument("--follow-scenario", action="store_true",
                   help="no MAVLink: fly the scenario's path from the start (batch and wire tests)")
    p.add_argument("--controller", choices=(SINGLE_INPUT, DOUBLE_INPUT), default=SINGLE_INPUT,
                   help="the paper's single-input fuzzy law or the double-input one it is compared with")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set a parameter of the table, e.g. FUZ_SIGMA=0.1 (repeatable; default: the stored "
                        "values, else the table's)")
    p.add_argument("--stale-periods", type=float, default=2.5,
                   help="declare the plant silent after this many control periods without state")
    return p


def open_vehicle(args: argparse.Namespace, overrides: dict[str, float]) -> MavlinkVehicle:
    """The MAVLink side from the flags; `--param` values are set (and persisted) first."""
    try:
        lat, lon, alt = (float(v) for v in args.home.split(","))
    except ValueError:
        raise ValueError(f"--home expects LAT,LON,ALT, got {args.home!r}") from None
    state_dir = args.state_dir or args.run_dir / "state"
    state_dir.mkdir(parents=True, exist_ok=True)
    key = None
    if args.signing_key is not None:
        key = key_from_text(args.signing_key)
    elif args.signing_key_file is not None:
        key = key_from_file(args.signing_key_file)
    vehicle = MavlinkVehicle(args.mavlink or DEFAULT_CONNECTIONS, identity=args.identity, sysid=args.sysid,
                             state_dir=state_dir, home=(lat, lon, alt), signing_key=key,
                             trusted_links=args.trusted_link)
    for name, value in overrides.items():
        vehicle.params.set(name, value)
    return vehicle


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    setup_logging("autopilot", args.log_level)
    stop = StopFlag()
    vehicle = None
    tlog = None
    try:
        make_run_dir(args.run_dir)
        scenario = read_scenario(args.scenario, built_in_scenarios()) if args.scenario is not None else {}
        period = args.control_period or float(scenario.get("control_period", 0.02))
        duration = args.duration if args.duration is not None else scenario.get("duration")
        overrides = parse_param_assignments(args.param)
        if args.follow_scenario:
            if "path" not in scenario:
                raise ValueError("--follow-scenario needs a --scenario with a path")
            gains = Gains().with_params(**overrides)
            controller = Controller(path_from_dicts(scenario["path"]), gains, period, controller=args.controller)
            brain = PathFollower(controller, None if duration is None else float(duration))
        else:
            vehicle = open_vehicle(args, overrides)
            tlog_path = args.tlog or args.run_dir / "autopilot.tlog"
            try:
                vehicle.tlog = tlog = TelemetryLog(tlog_path)
            except OSError as exc:
                raise ValueError(f"--tlog {tlog_path}: cannot write it ({exc.strerror or exc})") from None
            controller = Controller(None, vehicle.params.gains(), period, controller=args.controller)
            brain = MissionBrain(vehicle, controller)
        bus = open_checked_bus(args)
        telemetry = open_telemetry(args, "autopilot")
    except (ValueError, KeyError, TypeError, OSError) as exc:
        print(f"auv-autopilot: {exc}", file=sys.stderr)
        if vehicle is not None:
            vehicle.close()
        if tlog is not None:
            tlog.close()
        return 2
    node = AutopilotNode(bus, brain, period, bus.profile, args.lockstep, args.speedup, args.stale_periods,
                         log_path=args.run_dir / "autopilot.csv", telemetry=telemetry)
    if telemetry is not None:
        telemetry.log_blueprint()
        telemetry.mode(0.0, getattr(brain, "mode", "AUTO"))
        brain.telemetry = telemetry
        if vehicle is not None:
            vehicle.telemetry = telemetry  # health conditions become Rerun events
        logging.getLogger().addHandler(TelemetryLogHandler(telemetry, lambda: node.last_t))
    return run_node("autopilot", node, bus, stop, args.run_dir, telemetry,
                    closers=[vehicle.close, tlog.close] if vehicle is not None else [], rt_priority=args.rt_priority)


if __name__ == "__main__":
    raise SystemExit(main())
