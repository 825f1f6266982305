"""`auv-bench`: speed figures of the project, printed as a table and written to JSON.

Each benchmark is repeated; the median and the spread (min..max) over the repeats are reported
with a description of the machine. Figures, not pass/fail: targets are listed beside them.
`--only NAME` runs a subset; `--json PATH` writes the results (default runs/benchmarks.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT, Controller
from link.vehicle import Wrench
from plant.plant import Plant
from tools.cases import helix_case
from tools.simulate import simulate


@dataclass(frozen=True)
class Figure:
    name: str
    unit: str
    median: float
    low: float
    high: float
    repeats: int
    target: str = ""


def _timed_per_call(fn: Callable[[], object], calls: int, repeats: int) -> list[float]:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls)
    return samples


def _figure(name: str, unit: str, samples: list[float], scale: float, target: str = "") -> Figure:
    values = [s * scale for s in samples]
    return Figure(name, unit, statistics.median(values), min(values), max(values), len(values), target)


def bench_control_step(repeats: int) -> list[Figure]:
    """One control step: guidance + three fuzzy channels + law, on a helix-like state."""
    figures = []
    for kind, target in ((SINGLE_INPUT, "<= 10 us"), (DOUBLE_INPUT, "")):
        case = helix_case()
        ctl = Controller(case.path, controller=kind)
        state = case.initial
        ctl.step(state)
        samples = _timed_per_call(lambda ctl=ctl, state=state: ctl.step(state), 5000, repeats)
        figures.append(_figure(f"control step ({kind}-input)", "us", samples, 1e6, target))
    return figures


def bench_plant_step(repeats: int) -> list[Figure]:
    """One RK4 step of eqs (1)-(2) with disturbance, 0.01 s."""
    case = helix_case()
    plant = Plant(case.initial, profile=case.profile)
    wrench = Wrench(120.0, 10.0, -5.0)
    samples = _timed_per_call(lambda: plant.advance(wrench, 0.01), 5000, repeats)
    return [_figure("plant RK4 step", "us", samples, 1e6)]


def bench_helix_inprocess(repeats: int) -> list[Figure]:
    """The 300 s helix at 0.02 s control period, RK4 at 0.01 s, recording every step."""
    samples = []
    for _ in range(max(1, repeats // 2)):
        t0 = time.perf_counter()
        simulate(helix_case())
        samples.append(time.perf_counter() - t0)
    return [_figure("in-process 300 s helix", "s", samples, 1.0, "<= 2 s")]


BENCHMARKS: dict[str, Callable[[int], list[Figure]]] = {
    "control": bench_control_step,
    "plant": bench_plant_step,
    "helix": bench_helix_inprocess,
}


def machine() -> dict[str, object]:
    return {
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
    }


def format_table(figures: list[Figure]) -> str:
    lines = [f"{'benchmark':<40}{'median':>12}{'min..max':>24}  {'unit':<6}{'target'}"]
    for f in figures:
        spread = f"{f.low:.4g}..{f.high:.4g}"
        lines.append(f"{f.name:<40}{f.median:>12.4g}{spread:>24}  {f.unit:<6}{f.target}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="auv-bench", description=__doc__)
    p.add_argument("--only", action="append", choices=sorted(BENCHMARKS), help="run only these")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--json", type=Path, default=Path("runs/benchmarks.json"))
    args = p.parse_args(argv)
    figures: list[Figure] = []
    for name in args.only or list(BENCHMARKS):
        figures.extend(BENCHMARKS[name](args.repeats))
    info = machine()
    print(f"machine: {info}")
    print(format_table(figures))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": info, "figures": [asdict(f) for f in figures]}, indent=2))
    print(f"written: {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
