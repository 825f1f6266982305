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
import itertools
import json
import math
import os
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.kernel.runtime import CommandParser

try:
    import pandas as pd
except ImportError:  # the `sweep` extra is not installed: main() says so in one line
    pd = None  # type: ignore[assignment]

from autopilot.params import PARAM_TABLE, PARAMS_BY_NAME, Gains, gains_from_params
from plant.disturbance import StepProfile
from tools.cases import CASES
from tools.criteria import LINE_CRITERIA, STEADY_FIGURES, batch_line_criteria, batch_steady
from tools.simulate import batch_gains, simulate

DISTURBANCE = "disturbance_scale"
ALIASES: dict[str, str] = {"sigma": "FUZ_SIGMA", "lambda": "FUZ_LAMBDA", "lam": "FUZ_LAMBDA",
                           "scale": DISTURBANCE, DISTURBANCE: DISTURBANCE}
#: Largest number of vehicles per chunk when the size is chosen automatically.
MAX_AUTO_CHUNK = 200


def parameter_name(text: str) -> str:
    """The canonical name of a sweep parameter: a MAVLink name of the parameter table (any case,
    or its Gains field name such as `k_x`), `sigma`, `lambda` or `disturbance_scale`."""
    key = text.strip()
    if key.lower() in ALIASES:
        return ALIASES[key.lower()]
    if key.upper() in PARAMS_BY_NAME:
        return key.upper()
    by_field = {p.field: p.name for p in PARAM_TABLE}
    if key in by_field:
        return by_field[key]
    raise ValueError(f"unknown sweep parameter {text!r}: use a name of the parameter table "
                     f"({', '.join(p.name for p in PARAM_TABLE)}), sigma, lambda or {DISTURBANCE}")


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{what}: {text!r} is not finite")
    return value


def _split(spec: str, option: str) -> tuple[str, str]:
    name, sep, values = spec.partition("=")
    if not sep or not values.strip():
        raise ValueError(f"{option} {spec!r}: write NAME=VALUES, e.g. {option} FUZ_SIGMA=-0.15:0.15:11")
    return parameter_name(name), values.strip()


def parse_axis(spec: str) -> tuple[str, tuple[float, ...]]:
    """`NAME=START:STOP:COUNT` (COUNT values, both ends included) or `NAME=A,B,C` (or one value)."""
    name, text = _split(spec, "--grid")
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"--grid {spec!r}: a range is START:STOP:COUNT")
        start, stop = _number(parts[0], f"--grid {name} start"), _number(parts[1], f"--grid {name} stop")
        count = _number(parts[2], f"--grid {name} count")
        if count < 1 or count != int(count):
            raise ValueError(f"--grid {spec!r}: COUNT must be a whole number >= 1")
        values = np.linspace(start, stop, int(count)) if count > 1 else np.array([start])
        return name, tuple(float(round(v, 12)) for v in values)
    return name, tuple(_number(v, f"--grid {name}") for v in text.split(","))


def parse_range(spec: str) -> tuple[str, float, float]:
    """`NAME=LOW:HIGH` for a random sample (uniform on [LOW, HIGH])."""
    name, text = _split(spec, "--range")
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"--range {spec!r}: write NAME=LOW:HIGH")
    low, high = _number(parts[0], f"--range {name} low"), _number(parts[1], f"--range {name} high")
    if not low <= high:
        raise ValueError(f"--range {spec!r}: LOW must not exceed HIGH")
    return name, low, high


def parse_set(spec: str) -> tuple[str, float]:
    """`NAME=VALUE`: a fixed setting for every run of the sweep."""
    name, text = _split(spec, "--set")
    return name, _number(text, f"--set {name}")


@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep: its id (position in the plan) and its swept parameter values."""

    run_id: int
    params: dict[str, float]


@dataclass(frozen=True)
class SkippedRun:
    run_id: int
    params: dict[str, float]
    reason: str


@dataclass(frozen=True)
class Plan:
    """What a sweep will run: parameter names in order, valid runs and refused combinations."""

    names: tuple[str, ...]
    runs: tuple[PlannedRun, ...]
    skipped: tuple[SkippedRun, ...]
    kind: str = "grid"

    @property
    def size(self) -> int:
        return len(self.runs) + len(self.skipped)


@dataclass(frozen=True)
class SweepSettings:
    """What every run shares: the case, timing, the fixed settings (`base`: MAVLink names and
    `disturbance_scale`) and where the criteria are taken."""

    case: str = "line"
    duration: float | None = None
    control_period: float = 0.02
    plant_step: float = 0.01
    steady_from: float = 100.0
    base: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.case not in CASES:
            raise ValueError(f"unknown case {self.case!r}: choose one of {sorted(CASES)}")
        object.__setattr__(self, "base", {parameter_name(k): float(v) for k, v in self.base.items()})
        for name, value in self.base.items():  # each fixed setting in its range (combinations: per run)
            try:
                if name == DISTURBANCE:
                    _check_scale(value)
                else:
                    PARAMS_BY_NAME[name].check(value)
            except ValueError as exc:
                raise ValueError(f"--set: {exc}") from None

    @property
    def t_event(self) -> float:
        """When the line case's disturbance vanishes [s] (end of its step profile)."""
        profile = CASES[self.case]().profile
        return profile.t_end if isinstance(profile, StepProfile) else math.nan

    @property
    def criteria(self) -> dict[str, str]:
        """{criterion: unit} this case produces."""
        return LINE_CRITERIA if self.case == "line" else STEADY_FIGURES


def _check_scale(scale: float) -> None:
    if not (math.isfinite(scale) and scale >= 0.0):
        raise ValueError(f"{DISTURBANCE}: {scale:g} must be finite and >= 0")


def run_values(params: dict[str, float], settings: SweepSettings) -> tuple[dict[str, float], float]:
    """A run's MAVLink-named gain settings (fixed ones overridden by swept ones) and its
    disturbance scale."""
    merged = {**settings.base, **params}
    return {k: v for k, v in merged.items() if k != DISTURBANCE}, merged.get(DISTURBANCE, 1.0)


def check_run(params: dict[str, float], settings: SweepSettings) -> str | None:
    """Why the parameter table refuses this run (a value out of range, or sigma outside Table 2's
    interval for its lambda), or None if it is valid."""
    gains, scale = run_values(params, settings)
    try:
        gains_from_params(gains)
        _check_scale(scale)
    except ValueError as exc:
        return str(exc)
    return None


def _plan(names: tuple[str, ...], points: Sequence[Sequence[float]], settings: SweepSettings, kind: str) -> Plan:
    runs, skipped = [], []
    for run_id, point in enumerate(points):
        params = {n: float(v) for n, v in zip(names, point)}
        reason = check_run(params, settings)
        if reason is None:
            runs.append(PlannedRun(run_id, params))
        else:
            skipped.append(SkippedRun(run_id, params, reason))
    return Plan(names, tuple(runs), tuple(skipped), kind)


def plan_grid(axes: Sequence[tuple[str, Sequence[float]]], settings: SweepSettings) -> Plan:
    """The product of the axes (last varies fastest), run ids in that order."""
    names = tuple(n for n, _ in axes)
    if len(set(names)) != len(names):
        raise ValueError(f"a parameter is swept twice: {', '.join(names)}")
    return _plan(names, list(itertools.product(*(v for _, v in axes))), settings, "grid")


def plan_random(ranges: Sequence[tuple[str, float, float]], n: int, seed: int, settings: SweepSettings) -> Plan:
    """`n` points drawn uniformly in the ranges with numpy's default generator seeded `seed`."""
    names = tuple(r[0] for r in ranges)
    if len(set(names)) != len(names):
        raise ValueError(f"a parameter has two ranges: {', '.join(names)}")
    if n < 1:
        raise ValueError(f"--random {n}: ask for at least one run")
    rng = np.random.default_rng(seed)
    columns = [rng.uniform(low, high, n) for _, low, high in ranges]
    return _plan(names, list(zip(*columns)), settings, "random")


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
    by_name = {p.name: p.field for p in PARAM_TABLE}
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


#: A second swept parameter with at most this many values is drawn as one curve per value.
MAX_CURVES = 5


def _groups(table: pd.DataFrame, others: list[str]) -> tuple[list[tuple[str, pd.DataFrame]], str]:
    """Panels: one per combination of the `others` parameters if there are few (<= 6), else the
    whole table with a note that values are medians over them."""
    if not others:
        return [("", table)], ""
    groups = list(table.groupby(others, sort=True))
    if len(groups) <= 6:
        panels = []
        for key, part in groups:
            key = key if isinstance(key, tuple) else (key,)
            panels.append((", ".join(f"{n} = {v:g}" for n, v in zip(others, key)), part))
        return panels, ""
    return [("", table)], f" (median over {', '.join(others)})"


def _edges(values: np.ndarray) -> np.ndarray:
    if values.size == 1:
        return np.array([values[0] - 0.5, values[0] + 0.5])
    mid = (values[1:] + values[:-1]) / 2.0
    return np.concatenate([[2 * values[0] - mid[0]], mid, [2 * values[-1] - mid[-1]]])


def _layout(table: pd.DataFrame, plan: Plan) -> tuple[str, list[str]]:
    """How to draw: "curve" (one swept parameter), "heatmap" (a grid over two or more) or
    "scatter" (a random sample); and the swept parameters."""
    swept = [n for n in plan.names if table[n].nunique() > 1] if len(table) else []
    if len(swept) == 1:
        return "curve", swept
    return ("scatter" if plan.kind == "random" else "heatmap"), swept


def _few_curves(table: pd.DataFrame, kind: str, swept: list[str]) -> bool:
    """A heatmap whose second parameter has <= MAX_CURVES values is also drawn as curves."""
    return kind == "heatmap" and table[swept[1]].nunique() <= MAX_CURVES


def _draw(ax: Any, fig: Any, part: pd.DataFrame, kind: str, swept: list[str], criterion: str, label: str,
          limits: tuple[float, float], whole: pd.DataFrame) -> None:
    x = swept[0]
    if kind == "curve":
        if len(swept) > 1:
            y = swept[1]
            for value, curve in part.groupby(y, sort=True):
                curve = curve.groupby(x, as_index=False)[criterion].median()
                ax.plot(curve[x], curve[criterion], "o-", ms=3, label=f"{y} = {value:g}")
            ax.legend(fontsize=7)
        else:
            curve = part.groupby(x, as_index=False)[criterion].median()
            ax.plot(curve[x], curve[criterion], "o-", ms=3)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    elif kind == "scatter":
        points = ax.scatter(part[x], part[swept[1]], c=part[criterion], s=10, cmap="viridis",
                            vmin=limits[0], vmax=limits[1])
        fig.colorbar(points, ax=ax, label=label)
        ax.set_ylabel(swept[1])
    else:
        y = swept[1]
        xs, ys = np.array(sorted(whole[x].unique())), np.array(sorted(whole[y].unique()))
        grid = part.pivot_table(index=y, columns=x, values=criterion, aggfunc="median").reindex(index=ys, columns=xs)
        mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(grid.to_numpy(dtype=float)),
                             cmap="viridis", vmin=limits[0], vmax=limits[1], shading="flat")
        fig.colorbar(mesh, ax=ax, label=label)
        ax.set_ylabel(y)
    ax.set_xlabel(x)


def _limits(values: pd.Series) -> tuple[float, float]:
    finite = values.to_numpy(dtype=float)
    finite = finite[np.isfinite(finite)]
    return (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)


def plot_criteria(table: pd.DataFrame, plan: Plan, criteria: dict[str, str], out_dir: Path) -> list[Path]:
    """Figures of the criteria over the first two swept parameters: `<criterion>.png` per
    criterion (panels per value of a third parameter, or medians over the rest) and
    `criteria.png` with every criterion in one figure. A grid over two parameters is drawn as
    heatmaps (blank cells: skipped or diverged runs), and also as curves in `criteria-curves.png`
    when the second parameter has <= MAX_CURVES values; one parameter as curves; a random
    sample as a scatter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kind, swept = _layout(table, plan)
    if not swept:
        return []
    written = []
    for criterion, unit in criteria.items():
        label = f"{criterion} [{unit}]"
        panels, note = _groups(table, swept[2:])
        fig, axes = plt.subplots(1, len(panels), figsize=(5.6 * len(panels), 4.4), squeeze=False)
        for ax, (title, part) in zip(axes[0], panels):
            _draw(ax, fig, part, kind, swept, criterion, label, _limits(table[criterion]), table)
            ax.set_title(title or f"{criterion}{note}", fontsize=9)
        fig.suptitle(f"{criterion}{note}, {len(table)} runs of {plan.size} planned", fontsize=10)
        fig.tight_layout()
        written.append(out_dir / f"{criterion}.png")
        fig.savefig(written[-1], dpi=110)
        plt.close(fig)
    written.append(_overview(plt, table, criteria, kind, swept, out_dir / "criteria.png"))
    if _few_curves(table, kind, swept):
        written.append(_overview(plt, table, criteria, "curve", swept, out_dir / "criteria-curves.png"))
    return written


def _overview(plt: Any, table: pd.DataFrame, criteria: dict[str, str], kind: str, swept: list[str],
              path: Path) -> Path:
    """Every criterion in one figure, drawn as `kind`."""
    cols = min(3, len(criteria))
    rows = math.ceil(len(criteria) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.0 * rows), squeeze=False)
    note = f" (median over {', '.join(swept[2:])})" if swept[2:] else ""
    for ax, (criterion, unit) in zip(axes.ravel(), criteria.items()):
        _draw(ax, fig, table, kind, swept, criterion, f"[{unit}]", _limits(table[criterion]), table)
        ax.set_title(criterion, fontsize=10)
    for ax in axes.ravel()[len(criteria):]:
        ax.set_visible(False)
    fig.suptitle(f"{', '.join(criteria)}{note}; {len(table)} runs", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    missing = missing_extra()
    if missing:
        print(f"auv-sweep: needs the sweep extra ({', '.join(missing)} missing): pip install -e '.[sweep]' "
              "(python3 dev.py setup installs it)", file=sys.stderr)
        return 2
    try:
        plan, settings = plan_from_args(args)
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers {args.workers}: need at least one worker")
        if args.chunk is not None and args.chunk < 1:
            raise ValueError(f"--chunk {args.chunk}: need at least one vehicle per chunk")
    except ValueError as exc:
        print(f"auv-sweep: {exc}", file=sys.stderr)
        return 2
    if settings.case == "line" and settings.duration is not None and settings.duration < 120.0:
        print(f"note: {settings.duration:g} s runs end {settings.duration - settings.t_event:g} s after the "
              f"disturbance; recovery times longer than that are cut short (the case's 150 s is not)")
    out = args.out or Path("runs") / f"sweep-{settings.case}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    print(f"plan: {plan.size} runs ({plan.kind} over {', '.join(plan.names)}), {len(plan.runs)} valid, "
          f"{len(plan.skipped)} skipped")
    for s in plan.skipped[:5]:
        print(f"  skipped run {s.run_id}: {s.reason}")
    if len(plan.skipped) > 5:
        print(f"  ... {len(plan.skipped) - 5} more skipped (all in {out / 'sweep.json'})")
    if not plan.runs:
        print("auv-sweep: no valid run to simulate", file=sys.stderr)
        return 2
    with dask_client(args.scheduler, args.workers, args.dashboard) as client:
        info = client.scheduler_info()
        cluster = {"scheduler": info.get("address", args.scheduler), "workers": len(info.get("workers", {})),
                   "threads": sum(w.get("nthreads", 0) for w in info.get("workers", {}).values())}
        print(f"cluster: {cluster['scheduler']} with {cluster['workers']} workers, dashboard {client.dashboard_link}")
        result = run_sweep(client, plan, settings, args.chunk, progress=not args.no_progress)
    result.table.to_parquet(out / "results.parquet", index=False)
    written = [out / "results.parquet"]
    if args.csv:
        result.table.to_csv(out / "results.csv", index=False)
        written.append(out / "results.csv")
    if not args.no_plots:
        written += plot_criteria(result.table, plan, settings.criteria, out)
    (out / "sweep.json").write_text(json.dumps(summary(plan, settings, result, cluster), indent=2))
    written.append(out / "sweep.json")
    print("\n".join(results_lines(result.table)))
    diverged = int((~result.table["finite"]).sum()) if len(result.table) else 0
    print(f"{len(result.table)} runs in {result.wall_s:.1f} s ({result.runs_per_s:.1f} runs/s, "
          f"{result.chunks} chunks of <= {result.chunk_size}), {diverged} diverged")
    for line in result.errors:
        print(f"  failed chunk {line}", file=sys.stderr)
    if result.missing:
        print(f"auv-sweep: {len(result.missing)} runs have no result (first: {result.missing[:10]})", file=sys.stderr)
    print("written: " + ", ".join(str(p) for p in written))
    return 1 if result.missing else 0


if __name__ == "__main__":
    raise SystemExit(main())
