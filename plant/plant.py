"""The emulated vehicle and water: state, clock and fixed-step RK4 over one control period."""

from __future__ import annotations

import numpy as np

from autopilot.kernel.vehicle import TABLE7, VehicleParams
from link.wire import VehicleState, Wrench
from plant.disturbance import Disturbance, NoProfile, Profile
from plant.dynamics import rk4_step
from plant.environment import (
    PAPER,
    CalmWater,
    CurrentProcess,
    Environment,
    OceanCurrent,
    current_equivalent_forces,
)


class Plant:
    """Integrates eqs (1)-(2) with RK4 at `step` [s]; `advance(wrench, period)` holds the
    wrench over one control period (an integer number of RK4 steps). Initial state elements (and
    the disturbance scale) may be numpy arrays: a batch of vehicles integrated together.

    `environment` (`plant.environment`): the paper's disturbance `profile` (default), calm water
    or an ocean current; `disturbance_scale` scales the paper's disturbance only. `state` always
    holds ground-relative speeds. `disturbance(t)` is what telemetry logs: the 5 generalized forces
    tau_E applied, or for a current its equivalent, the damping force D R^T v_c it adds."""

    def __init__(self, initial: VehicleState, vehicle: VehicleParams = TABLE7,
                 profile: Profile | None = None, step: float = 0.01, t0: float = 0.0,
                 disturbance_scale: float = 1.0, environment: Environment | None = None) -> None:
        if not step > 0.0:
            raise ValueError(f"RK4 step must be > 0 s, got {step}")
        batch = any(isinstance(v, np.ndarray) for v in (*initial, disturbance_scale))
        if not all(np.all(np.isfinite(v)) for v in initial):
            raise ValueError(f"initial state must be finite: {initial}")
        self.environment = PAPER if environment is None else environment
        self.vehicle = vehicle
        self.current: CurrentProcess | None = None
        if isinstance(self.environment, OceanCurrent | CalmWater):
            if not np.all(np.asarray(disturbance_scale) == 1.0):
                raise ValueError("disturbance_scale scales the paper's disturbance only, not "
                                 f"{type(self.environment).__name__}")
            self.forces = Disturbance(vehicle, NoProfile())
        else:
            self.forces = Disturbance(vehicle, profile or NoProfile(), scale=disturbance_scale)
        if isinstance(self.environment, OceanCurrent):
            self.current = CurrentProcess(self.environment)
            self.disturbance = self._current_forces
        else:
            self.disturbance = self.forces
        self.step_size = step
        # a batch of vehicles: every state element an array of the same shape
        self.state = VehicleState(*(np.array(v, dtype=float) if batch else float(v) for v in initial))
        self.t0 = t0
        self.t = t0
        self.steps = 0

    def _current_forces(self, t: float) -> tuple:
        assert self.current is not None
        return current_equivalent_forces(self.state.theta, self.state.psi, self.current(t), self.vehicle)

    def substeps(self, period: float) -> int:
        n = round(period / self.step_size)
        if n < 1 or abs(n * self.step_size - period) > 1e-9:
            raise ValueError(f"control period {period} s is not a multiple of the RK4 step "
                             f"{self.step_size} s")
        return n

    def advance(self, wrench: Wrench, period: float) -> VehicleState:
        """Integrate over `period` [s] with `wrench` held; returns the new state."""
        h = self.step_size
        s = self.state
        for _ in range(self.substeps(period)):
            self.steps += 1
            s = rk4_step(s, self.t, h, wrench, self.forces, self.vehicle, self.current)
            self.t = self.t0 + self.steps * h
        self.state = s
        return s
