"""Environmental disturbances of section 4: tau_E = coefficients * m * d(t).

tau_Eu = -0.2 m11 d(t), tau_Ev = 0.1 m22 d(t), tau_Ew = -0.1 m33 d(t), tau_Eq = 0.1 m55 d(t),
tau_Er = -0.2 m66 d(t) [N, N m], with the profile d(t) of eq (39) (a step on [t_s, t_e], the
line case) or d(t) = 1 + 0.1 sin(0.2 t) (the helix case). `scale` multiplies everything.

Compiled code sees a profile as its `kind` and three `parameters` (`profile_value`) and the
disturbance as its 5 `amplitudes`, so a whole control period is integrated without leaving
compiled code (the profile's values at the stage times are shared by every vehicle of a batch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from autopilot.kernel.compiled import compiled
from autopilot.kernel.vehicle import VehicleParams

PAPER_COEFFICIENTS = (-0.2, 0.1, -0.1, 0.1, -0.2)

#: the `kind` of each profile in compiled code
STEP, SINE, NONE = 0, 1, 2

Amplitudes = tuple[float, float, float, float, float]


@compiled
def profile_value(kind: int, parameters: tuple[float, float, float], t: float) -> float:
    """d(t) of section 4 [-]. STEP, parameters (t_start, t_end, -): eq (39), 1 on [t_start, t_end],
    0 elsewhere; SINE, parameters (mean, amplitude, omega): mean + amplitude sin(omega t); NONE: 0."""
    if kind == STEP:
        return 1.0 if parameters[0] <= t <= parameters[1] else 0.0
    if kind == SINE:
        return parameters[0] + parameters[1] * math.sin(parameters[2] * t)
    return 0.0


@compiled
def profile_stages(kind: int, parameters: tuple[float, float, float], times: np.ndarray, h: float) -> np.ndarray:
    """d at the three stage times t, t + h/2, t + h of the RK4 steps of h [s] starting at
    times[:-1] (`plant.dynamics.substep_times`): an (n, 3) array, one step a row."""
    n = times.shape[0] - 1
    d = np.empty((n, 3))
    for i in range(n):
        t = times[i]
        d[i, 0] = profile_value(kind, parameters, t)
        d[i, 1] = profile_value(kind, parameters, t + 0.5 * h)
        d[i, 2] = profile_value(kind, parameters, t + h)
    return d


@compiled
def disturbance_forces(amplitudes: Amplitudes, d: float) -> tuple:
    """tau_E = amplitudes * d [N, N m] for the profile's value d (amplitudes: 5 floats, or 5 arrays
    of a batch's vehicles, then 5 arrays)."""
    a = amplitudes
    return (a[0] * d, a[1] * d, a[2] * d, a[3] * d, a[4] * d)


@dataclass(frozen=True)
class StepProfile:
    """Eq (39): d(t) = 1 on [t_start, t_end] [s], 0 elsewhere."""

    kind: ClassVar[int] = STEP
    t_start: float = 0.0
    t_end: float = 60.0

    @property
    def parameters(self) -> tuple[float, float, float]:
        return (float(self.t_start), float(self.t_end), 0.0)

    def __call__(self, t: float) -> float:
        return profile_value(self.kind, self.parameters, float(t))


@dataclass(frozen=True)
class SineProfile:
    """d(t) = mean + amplitude sin(omega t) (section 4.2: 1 + 0.1 sin(0.2 t)); omega [rad/s]."""

    kind: ClassVar[int] = SINE
    mean: float = 1.0
    amplitude: float = 0.1
    omega: float = 0.2

    @property
    def parameters(self) -> tuple[float, float, float]:
        return (float(self.mean), float(self.amplitude), float(self.omega))

    def __call__(self, t: float) -> float:
        return profile_value(self.kind, self.parameters, float(t))


@dataclass(frozen=True)
class NoProfile:
    """Calm water: d(t) = 0."""

    kind: ClassVar[int] = NONE

    @property
    def parameters(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    def __call__(self, t: float) -> float:
        return 0.0


Profile = StepProfile | SineProfile | NoProfile


@dataclass(frozen=True)
class Disturbance:
    """tau_E(t) of section 4 for a vehicle; call it with t [s] to get the 5 components. `scale`:
    one float, or one per vehicle of a batch (then each component is an array of them)."""

    vehicle: VehicleParams
    profile: Profile
    coefficients: tuple[float, float, float, float, float] = PAPER_COEFFICIENTS
    scale: float | np.ndarray = 1.0

    def __post_init__(self) -> None:
        v = self.vehicle
        masses = (v.m11, v.m22, v.m33, v.m55, v.m66)
        object.__setattr__(self, "_amplitudes",
                           tuple(self.scale * c * m for c, m in zip(self.coefficients, masses)))

    @property
    def amplitudes(self) -> tuple:
        """scale * coefficient * mass of each component [N, N m] (floats, or arrays of the scales)."""
        return self._amplitudes  # type: ignore[attr-defined]

    def __call__(self, t: float) -> tuple:
        return disturbance_forces(self.amplitudes, self.profile(t))
