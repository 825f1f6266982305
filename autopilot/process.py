"""`auv-autopilot`: the autopilot as a process: a MAVLink vehicle with a fixed-rate loop, CAN to
the plant. Ground stations fly it (missions, modes, parameters); `--follow-scenario` instead
flies a scenario file's path from the start with no MAVLink."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from functools import partial
from pathlib import Path

from autopilot.brain import MissionBrain
from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT, Controller
from autopilot.kernel import runtime
from autopilot.kernel.vehicle import TABLE7, kinematics
from autopilot.mavlink.vehicle import DEFAULT_CONNECTIONS, MavlinkVehicle
from autopilot.modes import Identity
from autopilot.node import AutopilotNode
from autopilot.param_store import parse_param_assignments
from autopilot.params import Gains
from autopilot.path import Line, PathSequence
from autopilot.path_follower import PathFollower
from autopilot.record import step_row
from autopilot.recovery import recovery_wrench
from autopilot.scenario import path_from_dicts
from autopilot.telemetry import AutopilotTelemetry
from link.can.bus import open_checked_bus
from link.mavlink.signing import key_from_file, key_from_text
from link.mavlink.tlog import TelemetryLog
from link.wire import VehicleState

log = logging.getLogger("autopilot")


def parser() -> argparse.ArgumentParser:
    p = runtime.CommandParser(prog="auv-autopilot", description=__doc__)
    runtime.add_process_arguments(p, scenario_required=False)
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


def open_mission_brain(args: argparse.Namespace, overrides: dict[str, float], period: float) -> MissionBrain:
    """The MAVLink vehicle, writing its telemetry log, and the brain that flies it (the vehicle is
    closed again when the log cannot be written)."""
    vehicle = open_vehicle(args, overrides)
    tlog_path = args.tlog or args.run_dir / "autopilot.tlog"
    try:
        vehicle.tlog = TelemetryLog(tlog_path)
    except OSError as exc:
        vehicle.close()
        raise ValueError(f"--tlog {tlog_path}: cannot write it ({exc.strerror or exc})") from None
    return MissionBrain(vehicle, Controller(None, vehicle.params.gains(), period, controller=args.controller))


def follow_scenario(args: argparse.Namespace, scenario: dict, overrides: dict[str, float], period: float,
                    duration: float | None) -> PathFollower:
    """--follow-scenario: the scenario's path flown from the start, no MAVLink."""
    if "path" not in scenario:
        raise ValueError("--follow-scenario needs a --scenario with a path")
    gains = Gains().with_params(**overrides)
    return PathFollower(Controller(path_from_dicts(scenario["path"]), gains, period, controller=args.controller),
                        duration)


def warm_up(controller: str) -> None:
    """Load the compiled maths (`autopilot.kernel.compiled`) before the loop's first period needs
    it: the first call of each compiled function loads its machine code, 0.1-0.5 s, or compiles it
    on a machine's first run, seconds; inside the loop that stall would starve the plant of commands.
    Runs what the loop runs, with the types it uses: two control steps of a throw-away controller of
    the same kind, the step's record (`step_row`: the path signals, the target's position), the
    attitude recovery law and the NED velocity the MAVLink telemetry sends (`kinematics`)."""
    t0 = time.perf_counter()
    state = VehicleState(0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    ctl = Controller(PathSequence((Line((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), extend=True),)), controller=controller)
    ctl.step(state)
    step_row(0.0, state, ctl.step(state))
    recovery_wrench(state, TABLE7, Gains(), 1.0)
    kinematics(state)
    log.info("compiled maths ready in %.2f s", time.perf_counter() - t0)


def close_vehicle(vehicle: MavlinkVehicle) -> None:
    vehicle.close()
    vehicle.tlog.close()


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    runtime.setup_logging("autopilot", args.log_level)
    stop = runtime.StopFlag()
    brain: MissionBrain | PathFollower | None = None
    try:
        from tools.scenarios import built_in_scenarios  # the paper's cases by name: the commands' edge

        scenario, period, duration = runtime.open_run(args, built_in_scenarios())
        overrides = parse_param_assignments(args.param)
        if args.follow_scenario:
            brain = follow_scenario(args, scenario, overrides, period, duration)
        else:
            brain = open_mission_brain(args, overrides, period)
        bus = open_checked_bus(args)
        sink = runtime.open_telemetry(args, "autopilot")
        telemetry = AutopilotTelemetry(sink) if sink is not None else None
    except (ValueError, KeyError, TypeError, OSError) as exc:
        print(f"auv-autopilot: {exc}", file=sys.stderr)
        if isinstance(brain, MissionBrain):
            close_vehicle(brain.vehicle)
        return 2
    warm_up(args.controller)  # after every option is checked: a bad one is still a one-line error
    vehicle = brain.vehicle  # None when following a scenario
    node = AutopilotNode(bus, brain, period, bus.profile, args.lockstep, args.speedup, args.stale_periods,
                         log_path=args.run_dir / "autopilot.csv", telemetry=telemetry)
    if telemetry is not None:
        telemetry.log_blueprint()
        telemetry.mode(0.0, vehicle.mode if vehicle is not None else "AUTO")
        if vehicle is not None:
            brain.telemetry = telemetry  # mode changes become Rerun events
            vehicle.telemetry = telemetry  # and so do health conditions
        logging.getLogger().addHandler(runtime.TelemetryLogHandler(telemetry, lambda: node.last_t))
    closers = [partial(close_vehicle, vehicle)] if vehicle is not None else []
    return runtime.run_node("autopilot", node, bus, stop, args.run_dir, telemetry, closers=closers,
                            rt_priority=args.rt_priority)


if __name__ == "__main__":
    raise SystemExit(main())
