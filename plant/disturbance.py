"""Environmental disturbances of section 4: tau_E = coefficients * m * d(t).

tau_Eu = -0.2 m11 d(t), tau_Ev = 0.1 m22 d(t), tau_Ew = -0.1 m33 d(t), tau_Eq = 0.1 m55 d(t),
tau_Er = -0.2 m66 d(t) [N, N m], with the profile d(t) of eq (39) (a step on [t_s, t_e], the
line case) or d(t) = 1 + 0.1 sin(0.2 t) (the helix case). `scale` multiplies everything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.kernel.vehicle import VehicleParams

PAPER_COEFFICIENTS = (-0.2, 0.1, -0.1, 0.1, -0.2)


@dataclass(frozen=True)
class StepProfile:
    """Eq (39): d(t) = 1 on [t_start, t_end] [s], 0 elsewhere."""

    t_start: float = 0.0
    t_end: float = 60.0

    def __call__(self, t: float) -> float:
        return 1.0 if self.t_start <= t <= self.t_end else 0.0


@dataclass(frozen=True)
class SineProfile:
    """d(t) = mean + amplitude sin(omega t) (section 4.2: 1 + 0.1 sin(0.2 t)); omega [rad/s]."""

    mean: float = 1.0
    amplitude: float = 0.1
    omega: float = 0.2

    def __call__(self, t: float) -> float:
        return self.mean + self.amplitude * math.sin(self.omega * t)


@dataclass(frozen=True)
class NoProfile:
    """Calm water: d(t) = 0."""

    def __call__(self, t: float) -> float:
        return 0.0


Profile = StepProfile | SineProfile | NoProfile


@dataclass(frozen=True)
class Disturbance:
    """tau_E(t) of section 4 for a vehicle; call it with t [s] to get the 5 components."""

    vehicle: VehicleParams
    profile: Profile
    coefficients: tuple[float, float, float, float, float] = PAPER_COEFFICIENTS
    scale: float = 1.0

    def __post_init__(self) -> None:
        v = self.vehicle
        masses = (v.m11, v.m22, v.m33, v.m55, v.m66)
        object.__setattr__(self, "_amplitudes",
                           tuple(self.scale * c * m for c, m in zip(self.coefficients, masses)))

    def __call__(self, t: float) -> tuple[float, float, float, float, float]:
        d = self.profile(t)
        a = self._amplitudes  # type: ignore[attr-defined]
        return (a[0] * d, a[1] * d, a[2] * d, a[3] * d, a[4] * d)
