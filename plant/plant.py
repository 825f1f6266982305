"""The emulated vehicle and water: state, clock and fixed-step RK4 over one control period."""

from __future__ import annotations

import numpy as np

from autopilot.kernel.elementwise import ARRAY, SCALAR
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
    wrench over one control period (an integer number of RK4 steps). With `vehicles=N` it
    integrates a batch of N vehicles together: every state element is then a numpy array of
    shape (N,), given elements broadcast to it, and the disturbance scale one per vehicle or one for all.

    `environment` (`plant.environment`): the paper's disturbance `profile` (default), calm water
    or an ocean current; `disturbance_scale` scales the paper's disturbance only. `state` always
    holds ground-relative speeds. `disturbance(t)` is what telemetry logs: the 5 generalized forces
    tau_E applied, or for a current its equivalent, the damping force D R^T v_c it adds."""

    def __init__(self, initial: VehicleState, vehicle: VehicleParams = TABLE7,
                 profile: Profile | None = None, step: float = 0.01, t0: float = 0.0,
                 disturbance_scale: float | np.ndarray = 1.0, environment: Environment | None = None,
                 vehicles: int | None = None) -> None:
        if not step > 0.0:
            raise ValueError(f"RK4 step must be > 0 s, got {step}")
        if vehicles is not None:
            initial = VehicleState(*(np.broadcast_to(np.asarray(v, dtype=float), (vehicles,)).copy()
                                     for v in initial))
            # a scale shared by all (a float) stays a float: the disturbance is then 5 floats per stage
            disturbance_scale = (float(disturbance_scale) if np.ndim(disturbance_scale) == 0 else
                                 np.broadcast_to(np.asarray(disturbance_scale, dtype=float), (vehicles,)).copy())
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
        self.vehicles = vehicles
        self.xp = SCALAR if vehicles is None else ARRAY
        self.state = initial if vehicles is not None else VehicleState(*(float(v) for v in initial))
        self.t0 = t0
        self.t = t0
        self.steps = 0

    def _current_forces(self, t: float) -> tuple:
        assert self.current is not None
        return current_equivalent_forces(self.state.theta, self.state.psi, self.current(t), self.vehicle, self.xp)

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
            s = rk4_step(s, self.t, h, wrench, self.forces, self.vehicle, self.current, self.xp)
            self.t = self.t0 + self.steps * h
        self.state = s
        return s
