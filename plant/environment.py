"""The water the vehicle moves in, as a choice: the paper's disturbance, calm water, or a current.

- `PaperEnvironment`: the scenario's own section-4 disturbance forces tau_E = c m d(t)
  (`plant.disturbance`), exactly as the paper's cases and tables use them. The default.
- `CalmWater`: no disturbance at all.
- `OceanCurrent`: a 3D current v_c in NED [m/s], a constant mean plus first-order Gauss-Markov
  variation on each axis (Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, 2011,
  sec. 8.3: V_c' + mu V_c = w with mu = 1 / tau), deterministic from a seed.

How a current enters eqs (1)-(2) (Fossen sec. 10.3, irrotational current): the damping and Coriolis
terms of eq (2) act on the velocity relative to the water nu_r = nu - R^T v_c, so eq (2) is
integrated in nu_r, and the position moves with the ground velocity, p' = R nu = R nu_r + v_c,
i.e. eq (1) applied to the ground-relative speeds. No derivative of v_c enters: the vehicle is
neutrally buoyant (G is weight = buoyancy), and a neutrally buoyant body in uniformly accelerating
water is carried along by the Froude-Krylov and added-mass forces with its relative velocity
unchanged. The state on the wire stays the ground-relative body velocity (a DVL bottom lock).
See docs/environment.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.kernel.compiled import compiled
from autopilot.kernel.vehicle import Coefficients, attitude_trig

NED = tuple[float, float, float]

#: Grid [s] the Gauss-Markov process is sampled on (exactly, as an AR(1) sequence) and linearly
#: interpolated between: the same water whatever the RK4 step, continuous at every RK4 stage.
CURRENT_GRID = 0.1
_CHUNK = 1024  # grid points drawn from the seed at a time (fixed: the sequence depends on it)

DEFAULT_CURRENT: NED = (0.0, 0.5, 0.0)
DEFAULT_SIGMA = 0.05
DEFAULT_TAU = 60.0
DEFAULT_SEED = 1


@dataclass(frozen=True)
class PaperEnvironment:
    """The scenario's section-4 disturbance profile (eq 39's step, or the helix's sine), as today."""


@dataclass(frozen=True)
class CalmWater:
    """Still water, no disturbance forces."""


@dataclass(frozen=True)
class OceanCurrent:
    """v_c(t) = mean + delta(t) [m/s, NED]; each axis of delta is first-order Gauss-Markov with
    stationary standard deviation `sigma` [m/s] and correlation time `tau` [s] (Fossen sec. 8.3)."""

    mean: NED = DEFAULT_CURRENT
    sigma: float = DEFAULT_SIGMA
    tau: float = DEFAULT_TAU
    seed: int = DEFAULT_SEED
    grid: float = CURRENT_GRID

    def __post_init__(self) -> None:
        mean = tuple(float(v) for v in self.mean)
        if len(mean) != 3 or not all(math.isfinite(v) for v in mean):
            raise ValueError(f"current mean must be 3 finite NED speeds [m/s], got {self.mean!r}")
        object.__setattr__(self, "mean", mean)
        if not (math.isfinite(self.sigma) and self.sigma >= 0.0):
            raise ValueError(f"current sigma must be >= 0 m/s, got {self.sigma}")
        if not (math.isfinite(self.tau) and self.tau > 0.0):
            raise ValueError(f"current tau must be > 0 s, got {self.tau}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ValueError(f"current seed must be an integer >= 0, got {self.seed}")
        object.__setattr__(self, "seed", int(self.seed))
        if not (math.isfinite(self.grid) and self.grid > 0.0):
            raise ValueError(f"current grid must be > 0 s, got {self.grid}")


Environment = PaperEnvironment | CalmWater | OceanCurrent
PAPER = PaperEnvironment()
CALM = CalmWater()
KINDS: dict[str, type] = {"paper": PaperEnvironment, "calm": CalmWater, "current": OceanCurrent}


class CurrentProcess:
    """v_c(t) [m/s, NED] of an `OceanCurrent`: a pure function of t for a given spec.

    The Gauss-Markov deviation is the exact discretisation of V_c' + V_c / tau = w on the grid,
    delta_{k+1} = a delta_k + sigma sqrt(1 - a^2) n_k, a = exp(-grid / tau), n_k ~ N(0, 1) from
    the seed, started stationary (delta_0 = sigma n_0); between grid points it is interpolated
    linearly. Samples are drawn lazily in fixed chunks and kept, so any t can be asked in any order.
    """

    def __init__(self, spec: OceanCurrent) -> None:
        self.spec = spec
        self._mean = np.array(spec.mean)
        self._rng = np.random.default_rng(spec.seed)
        self._a = math.exp(-spec.grid / spec.tau)
        self._b = spec.sigma * math.sqrt(1.0 - self._a * self._a)
        self._chunks: list[np.ndarray] = []
        self._last: np.ndarray | None = None

    def _extend(self) -> None:
        noise = self._rng.standard_normal((_CHUNK, 3))
        out = np.empty((_CHUNK, 3))
        prev = self._last
        for k in range(_CHUNK):
            prev = self.spec.sigma * noise[k] if prev is None else self._a * prev + self._b * noise[k]
            out[k] = prev
        self._last = prev
        self._chunks.append(out)

    def _deviation(self, k: int) -> np.ndarray:
        while k >= len(self._chunks) * _CHUNK:
            self._extend()
        return self._chunks[k // _CHUNK][k % _CHUNK]

    def __call__(self, t: float) -> NED:
        if self.spec.sigma == 0.0:
            return self.spec.mean
        x = max(t, 0.0) / self.spec.grid
        k = math.floor(x)
        frac = x - k
        d0 = self._deviation(k)
        d = d0 if frac == 0.0 else d0 + frac * (self._deviation(k + 1) - d0)
        n, e, down = self._mean + d
        return (float(n), float(e), float(down))


@compiled
def body_current(theta: float, psi: float, current: tuple[float, float, float]) -> tuple[float, float, float]:
    """nu_c = R^T v_c: the NED current `current` [m/s] in body axes (u_c, v_c, w_c) for the zero-roll
    orientation R = R_z(psi) R_y(theta) of eq (1)."""
    ct, st, cp, sp = attitude_trig(theta, psi)
    n, e, d = current
    horizontal = cp * n + sp * e
    return (ct * horizontal - st * d, -sp * n + cp * e, st * horizontal + ct * d)


@compiled
def current_equivalent_forces(theta: float, psi: float, current: tuple[float, float, float],
                              p: Coefficients) -> tuple[float, float, float, float, float]:
    """What a current is logged as, in place of tau_E: the damping force of eq (2) that the water's
    motion adds to the one in still water, D nu_c = (d11 u_c, d22 v_c, d33 w_c, 0, 0) [N, N m].
    `p`: the vehicle's `coefficients` (or the `VehicleParams` itself)."""
    _, _, _, _, _, _, _, d11, d22, d33, _, _ = p
    u_c, v_c, w_c = body_current(theta, psi, current)
    return (d11 * u_c, d22 * v_c, d33 * w_c, 0.0, 0.0)


def _option_float(value: Any, option: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{option} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{option} must be finite, got {value!r}")
    return x


def environment_from_options(kind: str | None, current: str | Sequence[float] | None = None,
                             sigma: float | None = None, tau: float | None = None,
                             seed: int | None = None) -> Environment:
    """The environment `auv-plant --environment KIND --current N,E,D --current-sigma S
    --current-tau T --current-seed N` selects (None: not given); ValueError naming the option.

    kind None or "paper": the scenario's own disturbance; the --current* options only go with
    "current", whose defaults are 0,0.5,0 m/s, 0.05 m/s, 60 s and seed 1."""
    if kind not in (None, *KINDS):
        raise ValueError(f"--environment must be one of {', '.join(KINDS)}, got {kind!r}")
    given = {"--current": current, "--current-sigma": sigma, "--current-tau": tau, "--current-seed": seed}
    if kind != "current":
        stray = [name for name, value in given.items() if value is not None]
        if stray:
            raise ValueError(f"{stray[0]} needs --environment current (got --environment {kind or 'paper'})")
        return CALM if kind == "calm" else PAPER
    if current is None:
        mean = DEFAULT_CURRENT
    else:
        parts = current.split(",") if isinstance(current, str) else list(current)
        if len(parts) != 3:
            raise ValueError(f"--current must be N,E,D (three speeds in m/s), got {current!r}")
        n, e, d = (_option_float(v, "--current") for v in parts)
        mean = (n, e, d)
    s = DEFAULT_SIGMA if sigma is None else _option_float(sigma, "--current-sigma")
    if s < 0.0:
        raise ValueError(f"--current-sigma must be >= 0 m/s, got {sigma}")
    t = DEFAULT_TAU if tau is None else _option_float(tau, "--current-tau")
    if t <= 0.0:
        raise ValueError(f"--current-tau must be > 0 s, got {tau}")
    n_seed = DEFAULT_SEED if seed is None else seed
    if isinstance(n_seed, bool) or not isinstance(n_seed, int) or n_seed < 0:
        raise ValueError(f"--current-seed must be an integer >= 0, got {seed!r}")
    return OceanCurrent(mean, s, t, n_seed)


def environment_to_dict(env: Environment) -> dict[str, Any]:
    """JSON form: {"kind": "paper"} | {"kind": "calm"} | {"kind": "current", "mean": [N, E, D],
    "sigma": .., "tau": .., "seed": .., "grid": ..}."""
    kind = next(k for k, cls in KINDS.items() if isinstance(env, cls))
    if isinstance(env, OceanCurrent):
        return {"kind": kind, "mean": list(env.mean), "sigma": env.sigma, "tau": env.tau, "seed": env.seed,
                "grid": env.grid}
    return {"kind": kind}


def environment_from_dict(data: dict[str, Any] | None) -> Environment:
    """The scenario's "environment" entry (None: absent, the paper's disturbance); ValueError
    naming what is wrong."""
    if data is None:
        return PAPER
    if not isinstance(data, dict):
        raise ValueError(f"environment must be an object like {{\"kind\": \"calm\"}}, got {data!r}")
    entries = dict(data)
    kind = entries.pop("kind", None)
    if kind not in KINDS:
        raise ValueError(f"environment kind must be one of {sorted(KINDS)}, got {kind!r}")
    allowed = {"mean", "sigma", "tau", "seed", "grid"} if kind == "current" else set()
    unknown = set(entries) - allowed
    if unknown:
        raise ValueError(f"environment {kind!r} has unknown entries {sorted(unknown)}")
    if kind != "current":
        return KINDS[kind]()
    try:
        if "mean" in entries:
            entries["mean"] = tuple(float(v) for v in entries["mean"])
        for name in ("sigma", "tau", "grid"):
            if name in entries:
                entries[name] = float(entries[name])
        return OceanCurrent(**entries)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"environment: {exc}") from None
