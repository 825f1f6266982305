"""`auv-case`: fly one of the paper's cases in-process, print its figures, write the time
series (CSV) and PNG figures like the paper's Figs. 6-12."""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT
from autopilot.kernel.runtime import CommandParser
from autopilot.param_store import parse_param_assignments
from autopilot.params import Gains
from autopilot.record import COLUMNS
from tools.cases import CASES
from tools.metrics import format_steady, line_criteria, steady_figures
from tools.simulate import Run, simulate


def write_csv(run: Run, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        writer.writerows(zip(*(run[c].tolist() for c in COLUMNS)))
    return path


def case_parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="auv-case", description=__doc__)
    p.add_argument("case", choices=sorted(CASES), help="section 4 case")
    p.add_argument("--sigma", type=float, default=None,
                   help="asymmetry sigma (Table 2; default: the case's, FUZ_SIGMA)")
    p.add_argument("--lambda", dest="lam", type=float, default=None,
                   help="slope lambda (eq 24; default: the case's, FUZ_LAMBDA)")
    p.add_argument("--controller", choices=(SINGLE_INPUT, DOUBLE_INPUT), default=SINGLE_INPUT)
    p.add_argument("--control-period", type=float, default=0.02, help="[s]")
    p.add_argument("--plant-step", type=float, default=0.01, help="RK4 step [s]")
    p.add_argument("--duration", type=float, default=None, help="[s], default: the case's")
    p.add_argument("--disturbance-scale", type=float, default=1.0)
    p.add_argument("--out", type=Path, default=Path("runs"), help="output folder")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--rerun-rrd", type=Path, default=None, metavar="PATH",
                   help="write the Rerun recording here (default: OUT/CASE.rrd, unless "
                        "--rerun-connect is given)")
    p.add_argument("--rerun-connect", default=None, metavar="URL",
                   help="stream live to a Rerun viewer you started, e.g. "
                        "rerun+http://127.0.0.1:9876/proxy (default: none)")
    p.add_argument("--no-rerun", action="store_true", help="no Rerun recording")
    return p


def open_telemetry(args: argparse.Namespace, case_name: str):
    """The in-process RerunTelemetry the options ask for (None with --no-rerun). Without any
    --rerun option a missing rerun-sdk only skips the recording, with a note."""
    if args.no_rerun:
        return None
    explicit = args.rerun_rrd is not None or args.rerun_connect is not None
    rrd = args.rerun_rrd
    if rrd is None and args.rerun_connect is None:
        rrd = args.out / f"{case_name}.rrd"
    try:
        import rerun  # noqa: F401
    except ImportError:
        if explicit:
            raise ValueError("--rerun-rrd / --rerun-connect need rerun-sdk "
                             "(pip install rerun-sdk==0.41.0)") from None
        print("auv-case: rerun-sdk is not installed, no .rrd written (--no-rerun silences this)",
              file=sys.stderr)
        return None
    from tools.recording import RerunTelemetry

    telemetry = RerunTelemetry(role="inprocess", rrd_path=rrd, connect_url=args.rerun_connect,
                               recording_name=f"{case_name} ({args.controller}-input)",
                               flush_every=500)
    telemetry.log_blueprint()
    return telemetry


def check_options(args: argparse.Namespace) -> None:
    """ValueError in one line naming the option when the options cannot make a run (checked
    before the simulation starts); creates the output folder."""
    for flag, value in (("--control-period", args.control_period), ("--plant-step", args.plant_step)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{flag} must be a positive number of seconds, got {value:g}")
    if args.plant_step > args.control_period:
        raise ValueError(f"--plant-step {args.plant_step:g} s must not be longer than "
                         f"--control-period {args.control_period:g} s")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= args.control_period):
        raise ValueError(f"--duration must be at least one control period ({args.control_period:g} s), "
                         f"got {args.duration:g}")
    if not math.isfinite(args.disturbance_scale):
        raise ValueError(f"--disturbance-scale must be a finite number, got {args.disturbance_scale:g}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {args.out}: cannot create it ({exc.strerror or exc})") from None


def main(argv: list[str] | None = None) -> int:
    args = case_parser().parse_args(argv)
    try:
        check_options(args)
    except ValueError as exc:
        print(f"auv-case: {exc}", file=sys.stderr)
        return 2
    try:
        changes = {}
        for flag, name, value in (("--sigma", "FUZ_SIGMA", args.sigma), ("--lambda", "FUZ_LAMBDA", args.lam)):
            if value is not None:
                changes.update(parse_param_assignments([f"{name}={value!r}"], flag))
        try:
            gains = Gains().with_params(**changes)
        except ValueError as exc:
            raise ValueError(f"--sigma / --lambda: {exc}") from None
        case = CASES[args.case]()
        telemetry = open_telemetry(args, case.name)
        t0 = time.perf_counter()
        try:
            run = simulate(case, gains, args.controller, args.control_period, args.plant_step,
                           args.duration, disturbance_scale=args.disturbance_scale, telemetry=telemetry)
        finally:
            if telemetry is not None:
                telemetry.close()
        wall = time.perf_counter() - t0
    except ValueError as exc:
        print(f"auv-case: {exc}", file=sys.stderr)
        return 2
    duration = float(run["t"][-1])
    print(f"{case.name}: {duration:.0f} s simulated in {wall:.2f} s wall "
          f"({args.controller}-input, sigma {gains.sigma:g}, lambda {gains.lam:g})")
    print(format_steady(steady_figures(run, min(100.0, 0.5 * duration))))
    if case.name == "line" and duration > 60.0:
        c = line_criteria(run)
        print(f"after the disturbance vanishes at 60 s: off-track drop {c.off_track_drop:.4f} m, "
              f"elevation drop {c.elevation_drop:.3f} deg (recovery {c.elevation_recovery:.1f} s), "
              f"azimuth drop {c.azimuth_drop:.3f} deg (recovery {c.azimuth_recovery:.1f} s)")
    stem = f"{case.name}_{args.controller}"
    print(f"time series: {write_csv(run, args.out / f'{stem}.csv')}")
    if telemetry is not None:
        where = [str(p) for p in (telemetry.rrd_path, telemetry.connect_url) if p is not None]
        print(f"rerun recording: {', '.join(where)}")
    if not args.no_figures:
        from tools.figures import write_figures

        for path in write_figures(run, args.out):
            print(f"figure: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
