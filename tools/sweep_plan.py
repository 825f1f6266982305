"""The plan of an `auv-sweep` (`tools.sweep`): parameter names and aliases, the `--grid`/`--range`/
`--set` specs, the settings of the runs, and the grid or random plan with the runs the parameter
table refuses set apart (skipped, with the reason)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from autopilot.params import GAIN_PARAMS, GAINS_BY_NAME, gains_from_params
from plant.disturbance import StepProfile
from tools.cases import CASES
from tools.criteria import LINE_CRITERIA, STEADY_FIGURES

DISTURBANCE = "disturbance_scale"


ALIASES: dict[str, str] = {"sigma": "FUZ_SIGMA", "lambda": "FUZ_LAMBDA", "lam": "FUZ_LAMBDA",
                           "scale": DISTURBANCE, DISTURBANCE: DISTURBANCE}


def parameter_name(text: str) -> str:
    """The canonical name of a sweep parameter: a MAVLink name of the parameter table (any case,
    or its Gains field name such as `k_x`), `sigma`, `lambda` or `disturbance_scale`."""
    key = text.strip()
    if key.lower() in ALIASES:
        return ALIASES[key.lower()]
    if key.upper() in GAINS_BY_NAME:
        return key.upper()
    by_field = {p.field: p.name for p in GAIN_PARAMS}
    if key in by_field:
        return by_field[key]
    raise ValueError(f"unknown sweep parameter {text!r}: use a name of the parameter table "
                     f"({', '.join(p.name for p in GAIN_PARAMS)}), sigma, lambda or {DISTURBANCE}")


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
                    GAINS_BY_NAME[name].check(value)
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
