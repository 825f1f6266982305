"""Benchmarks of pure computation (`tools.bench`): the control step, the plant step, the helix
in-process, the batch of 1,000 vehicles and the Dask sweep."""

from __future__ import annotations

import importlib
import math
import os
import statistics
import time
from typing import Any

import numpy as np

from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT, Controller
from link.wire import Wrench
from plant.plant import Plant
from tools.bench.figures import Figure, make_figure, require, timed_per_call
from tools.cases import helix_case
from tools.simulate import simulate


def bench_control_step(repeats: int) -> list[Figure]:
    """One control step: guidance + three fuzzy channels + law, on a helix-like state."""
    figures = []
    for kind, target in ((SINGLE_INPUT, "<= 0.5 cal (issue 15: half of 1.0 cal)"), (DOUBLE_INPUT, "")):
        case = helix_case()
        ctl = Controller(case.path, controller=kind)
        state = case.initial
        ctl.step(state)
        samples = timed_per_call(lambda ctl=ctl, state=state: ctl.step(state), 5000, repeats)
        figures.append(make_figure(f"control step ({kind}-input)", "us", samples, 1e6, target))
    return figures


def bench_plant_step(repeats: int) -> list[Figure]:
    """One RK4 step of eqs (1)-(2) with disturbance, 0.01 s."""
    case = helix_case()
    plant = Plant(case.initial, profile=case.profile)
    wrench = Wrench(120.0, 10.0, -5.0)
    samples = timed_per_call(lambda: plant.advance(wrench, 0.01), 5000, repeats)
    return [make_figure("plant RK4 step", "us", samples, 1e6)]


def bench_helix_inprocess(repeats: int) -> list[Figure]:
    """The 300 s helix at 0.02 s control period, RK4 at 0.01 s, recording every step."""
    samples = []
    for _ in range(max(1, repeats // 2)):
        t0 = time.perf_counter()
        simulate(helix_case())
        samples.append(time.perf_counter() - t0)
    return [make_figure("in-process 300 s helix", "s", samples, 1.0, "<= 2 s")]


#: Issue 15's batch goal per core, in calibration units: 50 x the single-vehicle in-process throughput
#: it measured, 416.8 vehicle-seconds a second at 1 cal = 10.42 us (the interpreted control step and
#: plant; docs/benchmarks.md, "The compiled maths").
BATCH_GOAL_CAL = 50 * 416.8 * 10.42e-6


def bench_batch_helix(repeats: int, vehicles: int = 1000, duration: float = 60.0) -> list[Figure]:
    """The paper helix flown by `vehicles` vehicles at once for `duration` simulated seconds, each
    vehicle with its own sigma and lambda (as in a sweep): vehicle-seconds per wall-second. The
    batch is one compiled loop in one thread, so this is also the figure per core. Each
    round also flies one vehicle in-process (`tools.simulate`, recording every step, as
    `in-process 300 s helix`) for as long, and the ratio of the two throughputs is reported:
    both are measured in the same round, so the machine's load cancels out of it."""
    from tools.simulate import batch_gains

    gains = batch_gains(vehicles, sigma=np.linspace(-0.15, 0.15, vehicles), lam=np.linspace(0.5, 1.5, vehicles))
    samples, single, ratio = [], [], []
    simulate(helix_case(), gains, duration=1.0, vehicles=vehicles)  # machine code loaded (or compiled) untimed
    simulate(helix_case(), duration=1.0)
    for _ in range(max(1, repeats // 3)):
        t0 = time.perf_counter()
        simulate(helix_case(), gains, duration=duration, vehicles=vehicles)
        samples.append(vehicles * duration / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        simulate(helix_case(), duration=duration)
        single.append(duration / (time.perf_counter() - t0))
        ratio.append(samples[-1] / single[-1])
    note = f"{duration:g} s of the helix per vehicle, 1 process (1 core)"
    return [make_figure(f"batch helix, {vehicles} vehicles", "veh-s/s", samples, 1.0,
                        f">= {BATCH_GOAL_CAL:.3g} veh-s/cal per core (issue 15)", note),
            make_figure("in-process helix, 1 vehicle", "veh-s/s", single, 1.0, "", note),
            make_figure(f"batch helix, {vehicles} vehicles vs 1 in-process", "x", ratio, 1.0,
                        "50 in issue 15: see \"The compiled maths\"", "throughput ratio, same round")]


def _sweep_plan(runs: int, duration: float) -> tuple[Any, Any]:
    from tools.sweep_plan import SweepSettings, plan_grid

    lambdas = max(1, round(math.sqrt(runs / 1.6)))
    sigmas = math.ceil(runs / lambdas)
    settings = SweepSettings("line", duration=duration)
    plan = plan_grid([("FUZ_SIGMA", tuple(np.linspace(-0.15, 0.15, sigmas))),
                      ("FUZ_LAMBDA", tuple(np.linspace(0.3, 2.0, lambdas)))], settings)
    return plan, settings


def bench_sweep_scaling(repeats: int, runs: int = 1000, duration: float = 62.0, chunk: int = 125,
                        workers: tuple[int, ...] = (1, 2)) -> list[Figure]:
    """A sweep of >= `runs` line runs of `duration` s (criteria after the disturbance ends at
    60 s) over sigma x lambda, in chunks of `chunk` vehicles, on local Dask clusters (127.0.0.1)
    of each worker count: runs per wall-second (cluster start-up and worker imports excluded),
    and the scaling of the largest worker count over the smallest. The clusters are started
    together and the sweeps alternate between them (repeats // 7 rounds: one at the default 7
    repeats, the sweeps being the longest part of `auv-bench`), so a change of the machine's other
    load while the benchmark runs biases no worker count."""
    require("distributed", "the Dask cluster")
    from contextlib import ExitStack

    from tools.sweep import dask_client, run_sweep

    plan, settings = _sweep_plan(runs, duration)
    samples: dict[int, list[float]] = {n: [] for n in workers}
    walls: dict[int, list[float]] = {n: [] for n in workers}
    chunks = 0
    with ExitStack() as stack:
        clients = {n: stack.enter_context(dask_client(workers=n)) for n in workers}
        for client in clients.values():
            client.run(importlib.import_module, "tools.sweep")  # imports done before the clock starts
        for _ in range(max(1, repeats // 7)):
            for n, client in clients.items():
                result = run_sweep(client, plan, settings, chunk_size=chunk, progress=False)
                if result.missing or result.errors:
                    raise RuntimeError(f"sweep lost runs {result.missing[:5]}: {result.errors[:1]}")
                samples[n].append(len(result.table) / result.wall_s)
                walls[n].append(result.wall_s)
                chunks = result.chunks
    figures = [make_figure(f"sweep {len(plan.runs)} line runs, {n} worker{'s' * (n > 1)}", "runs/s", samples[n], 1.0,
                       "", f"{duration:g} s runs, {chunks} chunks of {chunk}, wall {statistics.median(walls[n]):.1f} s")
               for n in workers]
    if len(workers) > 1:
        lo, hi = min(workers), max(workers)
        ratio = [b / a for a, b in zip(samples[lo], samples[hi])]
        figures.append(make_figure(f"sweep scaling {hi} vs {lo} workers", "x", ratio, 1.0, f"{hi / lo:g} (ideal)",
                               f"{os.cpu_count()} cores; other load on the machine lowers it"))
    return figures
