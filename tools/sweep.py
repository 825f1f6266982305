"""`auv-sweep`: many runs of a paper case over a grid or a seeded random sample of parameters,
simulated in chunks of vehicles (`tools.simulate.simulate`, `vehicles=N`) on a Dask cluster.

Parameters are named as in the parameter table (`FUZ_SIGMA`, `CTL_KE_Q`, ...; README), with the
aliases `sigma`, `lambda` and `disturbance_scale` (the factor on the section 4 disturbances):

    auv-sweep --grid FUZ_SIGMA=-0.15:0.15:11 --grid FUZ_LAMBDA=0.3:2:11 --grid disturbance_scale=0.5,1,1.5
    auv-sweep --random 1000 --seed 1 --range sigma=-0.2:0.2 --range lambda=0.2:3 --set CTL_KF_Q=1

`START:STOP:COUNT` is COUNT evenly spaced values including both ends, `A,B,C` a list. A grid is
the product of its axes (the last one varies fastest); a random sample draws each `--range`
uniformly. Run ids are the positions in that plan. A combination the parameter table refuses
(out of range, or sigma outside Table 2's (-c/6, c/6) for its lambda) is skipped and reported.

Criteria: the line case (default) gives the response criteria of Tables 8-9 after the
disturbance vanishes at 60 s (definitions in `tools.metrics`); the helix case gives steady
path-following figures from `--steady-from` seconds (`tools.metrics.SteadyFigures`).

Execution: a LocalCluster on 127.0.0.1 (`--workers N` processes of one thread, default one per
core) or an existing cluster (`--scheduler tcp://host:8786`; its workers need this project
installed). Each chunk is one task submitted with retries, so a chunk lost with its worker is
computed again; results are deduplicated by run id and checked against the plan, so a retried
chunk neither duplicates nor loses a run.

Outputs in `--out DIR`: results.parquet (one row per valid run: run id, swept parameters,
criteria, `finite`), results.csv with `--csv`, sweep.json (settings, counts, skipped runs, wall
time), one PNG per criterion over the first two swept parameters (heatmaps for a grid over two
or more) and criteria.png with all (plus criteria-curves.png for a grid whose second parameter has
few values). The results table is also printed (its first 30 runs).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.kernel.runtime import CommandParser

try:
    import pandas as pd
except ImportError:  # the `sweep` extra is not installed: main() says so in one line
    pd = None  # type: ignore[assignment]

from autopilot.params import GAIN_PARAMS, Gains
from tools.cases import CASES
from tools.criteria import batch_line_criteria, batch_steady
from tools.simulate import batch_gains, simulate
from tools.sweep_plan import (
    Plan,
    PlannedRun,
    SweepSettings,
    parse_axis,
    parse_range,
    parse_set,
    plan_grid,
    plan_random,
    run_values,
)
from tools.sweep_plot import plot_criteria

#: Largest number of vehicles per chunk when the size is chosen automatically.
MAX_AUTO_CHUNK = 200


def chunked(runs: Sequence[PlannedRun], size: int) -> list[tuple[PlannedRun, ...]]:
    """Consecutive groups of at most `size` runs."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1, got {size}")
    return [tuple(runs[i:i + size]) for i in range(0, len(runs), size)]


def auto_chunk_size(runs: int, workers: int) -> int:
    """About four chunks per worker (balance, cheap retries), at most MAX_AUTO_CHUNK vehicles."""
    return max(1, min(MAX_AUTO_CHUNK, math.ceil(runs / (4 * max(1, workers)))))


def run_chunk(settings: SweepSettings, runs: Sequence[PlannedRun]) -> pd.DataFrame:
    """Simulate `runs` as one batch of vehicles and return one row per run: run_id, the swept
    parameters, the criteria and `finite` (False if a vehicle's signals diverged)."""
    n = len(runs)
    values = [run_values(r.params, settings) for r in runs]
    by_name = {p.name: p.field for p in GAIN_PARAMS}
    gains = batch_gains(n, Gains(), **{by_name[k]: np.array([v[0][k] for v in values]) for k in values[0][0]})
    scale = np.array([v[1] for v in values])
    column = {k: np.array([r.params[k] for r in runs]) for k in runs[0].params}
    case = CASES[settings.case]()
    with np.errstate(all="ignore"):
        batch = simulate(case, gains, control_period=settings.control_period, plant_step=settings.plant_step,
                         duration=settings.duration, disturbance_scale=scale, vehicles=n)
        figures = (batch_line_criteria(batch, settings.t_event) if settings.case == "line"
                   else batch_steady(batch, settings.steady_from))
    table = pd.DataFrame({"run_id": [r.run_id for r in runs], **column})
    criteria = pd.DataFrame([asdict(f) for f in figures], columns=list(settings.criteria))
    table = pd.concat([table, criteria], axis=1)
    table["finite"] = np.isfinite(criteria.to_numpy()).all(axis=1)
    return table


@dataclass
class SweepResult:
    """The deduplicated table (sorted by run id), what failed, and how long it took."""

    table: pd.DataFrame
    missing: list[int]
    errors: list[str]
    duplicates_dropped: int
    chunks: int
    chunk_size: int
    wall_s: float

    @property
    def runs_per_s(self) -> float:
        return len(self.table) / self.wall_s if self.wall_s > 0 else math.nan


def run_sweep(client: Any, plan: Plan, settings: SweepSettings, chunk_size: int | None = None,
              progress: bool = True, on_chunk: Callable[[int, int], None] | None = None,
              retries: int = 3) -> SweepResult:
    """Submit the plan's valid runs in chunks to a `distributed.Client`, gather the rows as the
    chunks complete (tqdm bar), deduplicate by run id and report the runs still missing.

    `on_chunk(done, total)` is called after each completed chunk (a hook for progress displays
    and for tests that disturb the cluster mid-sweep)."""
    from distributed import as_completed
    from tqdm import tqdm

    workers = max(1, len(client.scheduler_info().get("workers", {})))
    size = chunk_size or auto_chunk_size(len(plan.runs), workers)
    chunks = chunked(plan.runs, size)
    token = uuid.uuid4().hex[:8]
    started = time.perf_counter()
    futures = [client.submit(run_chunk, settings, chunk, key=f"auv-sweep-{token}-{i:05d}", retries=retries,
                             pure=False) for i, chunk in enumerate(chunks)]
    parts: list[pd.DataFrame] = []
    errors: list[str] = []
    with tqdm(total=len(plan.runs), unit="run", disable=not progress, file=sys.stderr,
              desc=f"sweep ({len(chunks)} chunks of <= {size})") as bar:
        for done, future in enumerate(as_completed(futures), start=1):
            try:
                part = future.result()
            except Exception as exc:  # a chunk that failed after its retries: report, keep going
                errors.append(f"{future.key}: {type(exc).__name__}: {exc}")
            else:
                parts.append(part)
                bar.update(len(part))
            future.release()
            if on_chunk is not None:
                on_chunk(done, len(chunks))
    wall = time.perf_counter() - started
    names = list(plan.names)
    columns = ["run_id", *names, *settings.criteria, "finite"]
    table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=columns)
    rows = len(table)
    table = table.drop_duplicates("run_id").sort_values("run_id", ignore_index=True)[columns]
    got = set(table["run_id"].tolist())
    missing = sorted(r.run_id for r in plan.runs if r.run_id not in got)
    return SweepResult(table, missing, errors, rows - len(table), len(chunks), size, wall)


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None,
                dashboard: str = "127.0.0.1:0") -> Iterator[Any]:
    """A client of the cluster at `scheduler`, or of a LocalCluster on 127.0.0.1 with `workers`
    single-threaded worker processes (default: one per core) and its HTTP server (dashboard) at
    `dashboard` (default a free loopback port), stopped on exit."""
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=dashboard) as cluster, Client(cluster) as client:
        yield client


#: At most this many rows of the results table are printed (all of them are in results.parquet).
PRINTED_ROWS = 30


def results_lines(table: pd.DataFrame, rows: int = PRINTED_ROWS) -> list[str]:
    """The results table as text, a row per run (the first `rows` runs, then how many more)."""
    if table.empty:
        return ["no results"]
    shown = table.head(rows).to_string(index=False, float_format=lambda v: f"{v:.4g}")
    lines = shown.splitlines()
    if len(table) > rows:
        lines.append(f"... {len(table) - rows} more runs (all {len(table)} in results.parquet)")
    return lines


def summary(plan: Plan, settings: SweepSettings, result: SweepResult, cluster: dict[str, Any]) -> dict[str, Any]:
    """What sweep.json records: settings, counts, every skipped run with its reason, timing."""
    return {
        "settings": asdict(settings), "kind": plan.kind, "parameters": list(plan.names),
        "criteria": settings.criteria, "planned": plan.size, "valid": len(plan.runs),
        "skipped": [asdict(s) for s in plan.skipped], "completed": len(result.table),
        "missing": result.missing, "errors": result.errors, "duplicates_dropped": result.duplicates_dropped,
        "chunks": result.chunks, "chunk_size": result.chunk_size, "wall_s": result.wall_s,
        "runs_per_s": result.runs_per_s, "cluster": cluster,
    }


def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="auv-sweep", description=__doc__)
    p.add_argument("case", nargs="?", default="line", choices=sorted(CASES), help="paper case (default line)")
    p.add_argument("--grid", action="append", default=[], metavar="NAME=VALUES",
                   help="swept axis: START:STOP:COUNT or A,B,C")
    p.add_argument("--random", type=int, default=None, metavar="N",
                   help="N runs drawn uniformly in the --range (default: the --grid)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random sample (default 0)")
    p.add_argument("--range", action="append", default=[], metavar="NAME=LOW:HIGH", help="range of --random")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="fixed setting for all runs")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the case's)")
    p.add_argument("--control-period", type=float, default=0.02)
    p.add_argument("--plant-step", type=float, default=0.01)
    p.add_argument("--steady-from", type=float, default=100.0, help="helix: figures from this time [s]")
    p.add_argument("--chunk", type=int, default=None, help=f"vehicles per task (default ~4 tasks per worker, "
                                                           f"<= {MAX_AUTO_CHUNK})")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="use this Dask scheduler (default: a local cluster)")
    p.add_argument("--dashboard", default="127.0.0.1:0", metavar="HOST:PORT",
                   help="local cluster dashboard address (default a free loopback port)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/sweep-<case>-<time>)")
    p.add_argument("--csv", action="store_true", help="also write results.csv")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--no-progress", action="store_true")
    return p


def plan_from_args(args: argparse.Namespace) -> tuple[Plan, SweepSettings]:
    """Settings and plan from parsed options; ValueError says which option is wrong."""
    base = dict(parse_set(s) for s in args.set)
    settings = SweepSettings(args.case, args.duration, args.control_period, args.plant_step,
                             args.steady_from, base)
    if args.random is not None:
        if args.grid:
            raise ValueError("choose --grid or --random with --range, not both")
        if not args.range:
            raise ValueError("--random needs at least one --range NAME=LOW:HIGH")
        return plan_random([parse_range(r) for r in args.range], args.random, args.seed, settings), settings
    if args.range:
        raise ValueError("--range belongs to --random N")
    if not args.grid:
        raise ValueError("nothing to sweep: give --grid NAME=VALUES or --random N with --range")
    return plan_grid([parse_axis(g) for g in args.grid], settings), settings


def missing_extra() -> list[str]:
    """The packages of the `sweep` extra (pyproject.toml) that are not installed."""
    import importlib.util

    return [name for name in ("pandas", "distributed", "tqdm")
            if (name == "pandas" and pd is None) or importlib.util.find_spec(name) is None]


def _checked_plan(args: argparse.Namespace) -> tuple[Plan, SweepSettings]:
    """The plan and settings of the options; ValueError naming the option that is wrong."""
    plan, settings = plan_from_args(args)
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers {args.workers}: need at least one worker")
    if args.chunk is not None and args.chunk < 1:
        raise ValueError(f"--chunk {args.chunk}: need at least one vehicle per chunk")
    return plan, settings


def _print_plan(plan: Plan, settings: SweepSettings, out: Path) -> None:
    if settings.case == "line" and settings.duration is not None and settings.duration < 120.0:
        print(f"note: {settings.duration:g} s runs end {settings.duration - settings.t_event:g} s after the "
              f"disturbance; recovery times longer than that are cut short (the case's 150 s is not)")
    print(f"plan: {plan.size} runs ({plan.kind} over {', '.join(plan.names)}), {len(plan.runs)} valid, "
          f"{len(plan.skipped)} skipped")
    for s in plan.skipped[:5]:
        print(f"  skipped run {s.run_id}: {s.reason}")
    if len(plan.skipped) > 5:
        print(f"  ... {len(plan.skipped) - 5} more skipped (all in {out / 'sweep.json'})")


def _sweep_on_cluster(args: argparse.Namespace, plan: Plan, settings: SweepSettings) -> tuple[SweepResult, dict]:
    """Run the sweep on the cluster of the options; the result and the cluster's description."""
    with dask_client(args.scheduler, args.workers, args.dashboard) as client:
        info = client.scheduler_info()
        cluster = {"scheduler": info.get("address", args.scheduler), "workers": len(info.get("workers", {})),
                   "threads": sum(w.get("nthreads", 0) for w in info.get("workers", {}).values())}
        print(f"cluster: {cluster['scheduler']} with {cluster['workers']} workers, dashboard {client.dashboard_link}")
        return run_sweep(client, plan, settings, args.chunk, progress=not args.no_progress), cluster


def _write_outputs(args: argparse.Namespace, out: Path, plan: Plan, settings: SweepSettings, result: SweepResult,
                   cluster: dict) -> list[Path]:
    """results.parquet (and .csv), the figures and sweep.json in `out`; the files written."""
    result.table.to_parquet(out / "results.parquet", index=False)
    written = [out / "results.parquet"]
    if args.csv:
        result.table.to_csv(out / "results.csv", index=False)
        written.append(out / "results.csv")
    if not args.no_plots:
        written += plot_criteria(result.table, plan, settings.criteria, out)
    (out / "sweep.json").write_text(json.dumps(summary(plan, settings, result, cluster), indent=2))
    return [*written, out / "sweep.json"]


def _print_result(result: SweepResult, written: list[Path]) -> None:
    print("\n".join(results_lines(result.table)))
    diverged = int((~result.table["finite"]).sum()) if len(result.table) else 0
    print(f"{len(result.table)} runs in {result.wall_s:.1f} s ({result.runs_per_s:.1f} runs/s, "
          f"{result.chunks} chunks of <= {result.chunk_size}), {diverged} diverged")
    for line in result.errors:
        print(f"  failed chunk {line}", file=sys.stderr)
    if result.missing:
        print(f"auv-sweep: {len(result.missing)} runs have no result (first: {result.missing[:10]})", file=sys.stderr)
    print("written: " + ", ".join(str(p) for p in written))


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    missing = missing_extra()
    if missing:
        print(f"auv-sweep: needs the sweep extra ({', '.join(missing)} missing): pip install -e '.[sweep]' "
              "(python3 dev.py setup installs it)", file=sys.stderr)
        return 2
    try:
        plan, settings = _checked_plan(args)
    except ValueError as exc:
        print(f"auv-sweep: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"sweep-{settings.case}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    _print_plan(plan, settings, out)
    if not plan.runs:
        print("auv-sweep: no valid run to simulate", file=sys.stderr)
        return 2
    result, cluster = _sweep_on_cluster(args, plan, settings)
    written = _write_outputs(args, out, plan, settings, result, cluster)
    _print_result(result, written)
    return 1 if result.missing else 0

if __name__ == "__main__":
    raise SystemExit(main())
