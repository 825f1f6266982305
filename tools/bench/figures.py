"""What a benchmark reports (`Figure`), the calibration unit (1 cal) figures are also given in, and
the machine they were measured on (`tools.bench`)."""

from __future__ import annotations

import importlib
import math
import os
import platform
import statistics
import sys
import time
import timeit
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType

import numpy as np


@dataclass(frozen=True)
class Figure:
    name: str
    unit: str
    median: float
    low: float
    high: float
    repeats: int
    target: str = ""
    note: str = ""
    cal_median: float | None = None  # the figure in calibration units (`calibrated`), if it has a time in it
    cal_low: float | None = None
    cal_high: float | None = None
    cal_unit: str = ""
    cal_us: float | None = None  # the calibration unit these cal figures are in [us]


CALIBRATION_WORKLOAD = "sum(range(1000))"

"""The fixed pure-Python workload whose time is the calibration unit (1 cal) of a run."""


#: how each unit converts to calibration units: (factor to seconds, exponent of time, unit in cal).
#: A time (exponent 1) is divided by the unit, a rate (exponent -1) multiplied by it.
CALIBRATED_UNITS: dict[str, tuple[float, int, str]] = {
    "us": (1e-6, 1, "cal"),
    "ms": (1e-3, 1, "cal"),
    "s": (1.0, 1, "cal"),
    "veh-s/s": (1.0, -1, "veh-s/cal"),
    "runs/s": (1.0, -1, "runs/cal"),
    "x real": (1.0, -1, "sim-s/cal"),
}


_CALIBRATION_LOOPS: list[int] = []  # the loop count auto-ranged by the first calibration of the process


def calibration_seconds(repeats: int = 5) -> float:
    """Seconds of one CALIBRATION_WORKLOAD, timed as `python3 -m timeit` does: a loop count
    auto-ranged to >= 0.2 s (once per process; later calibrations reuse it), the best of
    `repeats` loops."""
    timer = timeit.Timer(CALIBRATION_WORKLOAD)
    if not _CALIBRATION_LOOPS:
        _CALIBRATION_LOOPS.append(timer.autorange()[0])
    number = _CALIBRATION_LOOPS[0]
    return min(timer.repeat(repeats, number)) / number


def calibrated(figure: Figure, unit_s: float) -> Figure:
    """`figure` with its value in calibration units of `unit_s` seconds (unchanged for a count
    or a ratio, whose units have no time in them)."""
    if figure.unit not in CALIBRATED_UNITS or not unit_s > 0:
        return figure
    to_seconds, exponent, unit = CALIBRATED_UNITS[figure.unit]
    scale = (to_seconds / unit_s) ** exponent
    return replace(figure, cal_median=figure.median * scale, cal_low=figure.low * scale,
                   cal_high=figure.high * scale, cal_unit=unit, cal_us=unit_s * 1e6)


class BenchmarkSkipped(Exception):
    """A benchmark cannot run on this installation; the message says why and what to do."""


def require(module: str, purpose: str) -> ModuleType:
    """Import `module` for a benchmark, or skip it naming the module and what it is for."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise BenchmarkSkipped(f"needs {module} ({purpose}), which does not import here: {exc}") from None


def timed_per_call(fn: Callable[[], object], calls: int, repeats: int) -> list[float]:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls)
    return samples


def make_figure(name: str, unit: str, samples: list[float], scale: float, target: str = "", note: str = "") -> Figure:
    values = [math.nan if s is None else s * scale for s in samples]  # stats files write null for NaN
    return Figure(name, unit, statistics.median(values), min(values), max(values), len(values), target, note)


def machine() -> dict[str, object]:
    info: dict[str, object] = {
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
        "numpy": np.__version__,
    }
    try:
        models = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")]
        if models:
            info["cpu_model"] = models[0]
    except OSError:
        pass
    try:
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info
