"""`auv-bench`: runs the benchmarks (`BENCHMARKS`) and writes the report; see `tools.bench`."""

from __future__ import annotations

import json
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import tools.bench
from autopilot.kernel.runtime import CommandParser
from tools.bench.can_path import bench_can_path, bench_lockstep_can
from tools.bench.compute import (
    bench_batch_helix,
    bench_control_step,
    bench_helix_inprocess,
    bench_plant_step,
    bench_sweep_scaling,
)
from tools.bench.figures import CALIBRATION_WORKLOAD, BenchmarkSkipped, Figure, calibrated, calibration_seconds, machine
from tools.bench.realtime import bench_can_round_trip, bench_realtime_jitter
from tools.bench.report import format_table, markdown
from tools.bench.telemetry import bench_mission_upload, bench_telemetry_step

BENCHMARKS: dict[str, Callable[[int], list[Figure]]] = {
    "control": bench_control_step,
    "plant": bench_plant_step,
    "helix": bench_helix_inprocess,
    "batch": bench_batch_helix,
    "sweep": bench_sweep_scaling,
    "lockstep": bench_lockstep_can,
    "canpath": bench_can_path,
    "jitter": bench_realtime_jitter,
    "roundtrip": bench_can_round_trip,
    "mission": bench_mission_upload,
    "telemetry": bench_telemetry_step,
}


def run_benchmarks(names: list[str], repeats: int) -> dict[str, Any]:
    """Run the named benchmarks; the report JSON holds the machine, the figures, and the
    benchmarks skipped (with the reason) or failed (with the error)."""
    figures: list[Figure] = []
    skipped: list[dict[str, str]] = []
    failed: list[dict[str, str]] = []
    load_start = machine().get("load_average")
    started = time.monotonic()
    calibrations = [calibration_seconds()]
    seconds: dict[str, float] = {}
    units: dict[str, float] = {}  # figure name -> the calibration of its benchmark
    for name in names:
        t0 = time.monotonic()
        group: list[Figure] = []
        try:
            group = BENCHMARKS[name](repeats)
        except BenchmarkSkipped as exc:
            skipped.append({"benchmark": name, "reason": str(exc)})
        except Exception as exc:  # report it and carry on with the others
            failed.append({"benchmark": name, "error": f"{type(exc).__name__}: {exc}"})
        seconds[name] = round(time.monotonic() - t0, 2)
        calibrations.append(calibration_seconds())
        figures.extend(group)
        # the load of a shared machine changes during a run: each benchmark's figures are in the
        # mean of the timings just before and just after it
        units.update({f.name: 0.5 * (calibrations[-2] + calibrations[-1]) for f in group})
    unit = statistics.median(calibrations)
    figures = [calibrated(f, units.get(f.name, unit)) for f in figures]
    info = machine()
    info["load_average_at_start"] = load_start  # other work on the machine skews the figures
    info["load_average_at_end"] = info.pop("load_average", None)
    calibration = {"workload": CALIBRATION_WORKLOAD, "unit_us": unit * 1e6,
                   "samples_us": [round(c * 1e6, 3) for c in calibrations]}
    return {"machine": info, "repeats": repeats, "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
            "calibration": calibration, "wall_s": round(time.monotonic() - started, 1), "benchmark_s": seconds,
            "figures": [asdict(f) for f in figures], "skipped": skipped, "failed": failed}


def parser() -> CommandParser:
    p = CommandParser(prog="auv-bench", description=tools.bench.__doc__)
    p.add_argument("--only", action="append", choices=list(BENCHMARKS), help="run only these (default: all)")
    p.add_argument("--repeats", type=int, default=7, help="repetitions of each timed benchmark")
    p.add_argument("--json", type=Path, default=Path("runs/benchmarks.json"), help="where the report is written")
    p.add_argument("--markdown", type=Path, default=None, help="also write the report as Markdown here (default: no)")
    p.add_argument("--from-json", type=Path, default=None,
                   help="render this earlier report; run nothing (default: run the benchmarks)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.from_json is not None:
        report = json.loads(args.from_json.read_text())
    else:
        if args.repeats < 1:
            p.error("--repeats must be >= 1")
        report = run_benchmarks(args.only or list(BENCHMARKS), args.repeats)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    print(f"machine: {report['machine']}")
    print(format_table([Figure(**f) for f in report["figures"]]))
    for s in report["skipped"]:
        print(f"skipped {s['benchmark']}: {s['reason']}")
    for s in report["failed"]:
        print(f"FAILED {s['benchmark']}: {s['error']}", file=sys.stderr)
    if args.from_json is None:
        print(f"written: {args.json}")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(report))
        print(f"written: {args.markdown}")
    return 1 if report["failed"] else 0
