"""The emulated vehicle and water: state, clock and fixed-step RK4 over one control period."""

from __future__ import annotations

import numpy as np

from autopilot.kernel.vehicle import TABLE7, VehicleParams, coefficients, vehicle_rows
from link.wire import VehicleState, Wrench
from plant.disturbance import Disturbance, NoProfile, Profile
from plant.dynamics import advance_batch, advance_vehicle, substep_times
from plant.environment import (
    PAPER,
    CalmWater,
    CurrentProcess,
    Environment,
    OceanCurrent,
    current_equivalent_forces,
)

_NO_CURRENT = np.zeros((0, 3, 3))  # still water: no current rows (`plant.dynamics.advance_vehicle`)


class Plant:
    """Integrates eqs (1)-(2) with RK4 at `step` [s]; `advance(wrench, period)` holds the
    wrench over one control period (an integer number of RK4 steps) in one compiled call. With
    `vehicles=N` it integrates a batch of N vehicles together (a compiled loop over them calling
    the same function): every state element is then a numpy array of shape (N,) (a column of the
    (N, 10) array `states`), given elements broadcast to it, and the disturbance scale one per
    vehicle or one for all.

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
            # a scale shared by all (a float) stays a float
            disturbance_scale = (float(disturbance_scale) if np.ndim(disturbance_scale) == 0 else
                                 np.broadcast_to(np.asarray(disturbance_scale, dtype=float), (vehicles,)).copy())
        if not all(np.all(np.isfinite(v)) for v in initial):
            raise ValueError(f"initial state must be finite: {initial}")
        self.environment = PAPER if environment is None else environment
        self.vehicle = vehicle
        self._p = coefficients(vehicle)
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
        # the disturbance as compiled code takes it: profile kind, parameters, amplitudes (5 floats, or (N, 5))
        self._kind, self._parameters = self.forces.profile.kind, self.forces.profile.parameters
        self._amplitudes = (tuple(float(a) for a in self.forces.amplitudes) if vehicles is None
                            else vehicle_rows(self.forces.amplitudes, vehicles))
        self.state = initial
        self.t0 = float(t0)
        self.t = self.t0
        self.steps = 0
        self._integrate((0.0, 0.0, 0.0), 0, _NO_CURRENT)  # loads the compiled code now, not in the first period

    @property
    def state(self) -> VehicleState:
        """The state: floats for one vehicle; for a batch, arrays of shape (N,) (columns of `states`)."""
        return self._state

    @state.setter
    def state(self, value: VehicleState) -> None:
        if self.vehicles is None:
            self._s = tuple(float(v) for v in value)
            self._state = VehicleState._make(self._s)
        else:
            self._x = vehicle_rows(value, self.vehicles)
            self._state = VehicleState(*self._x.T)

    @property
    def states(self) -> np.ndarray:
        """A batch's state as one (N, 10) array, one vehicle a row (read only: set `state`)."""
        return self._x

    def _current_forces(self, t: float) -> tuple:
        assert self.current is not None
        current = self.current(t)
        if self.vehicles is None:
            return current_equivalent_forces(self._s[3], self._s[4], current, self._p)
        rows = [current_equivalent_forces(s[3], s[4], current, self._p) for s in self._x]
        return tuple(np.array(column) for column in zip(*rows))

    def substeps(self, period: float) -> int:
        n = round(period / self.step_size)
        if n < 1 or abs(n * self.step_size - period) > 1e-9:
            raise ValueError(f"control period {period} s is not a multiple of the RK4 step "
                             f"{self.step_size} s")
        return n

    def _currents(self, n: int) -> np.ndarray:
        """v_c at the three stage times of each of the next n RK4 steps (no rows in still water)."""
        if self.current is None:
            return _NO_CURRENT
        h = self.step_size
        half = 0.5 * h
        times = substep_times(self.t, self.t0, self.steps, h, n)[:-1].tolist()
        return np.array([[self.current(t), self.current(t + half), self.current(t + h)] for t in times])

    def advance(self, wrench: Wrench, period: float) -> VehicleState:
        """Integrate over `period` [s] with `wrench` held; returns the new state."""
        n = self.substeps(period)
        self.t = self._integrate(wrench, n, self._currents(n))
        self.steps += n
        return self._state

    def _integrate(self, wrench: Wrench | tuple, n: int, currents: np.ndarray) -> float:
        """n RK4 steps from the present state and clock (`plant.dynamics`): sets the state, returns
        the time after them."""
        h = self.step_size
        if self.vehicles is None:
            tau = (float(wrench[0]), float(wrench[1]), float(wrench[2]))
            self._s, t = advance_vehicle(self._s, self.t, self.t0, self.steps, h, n, tau, self._kind,
                                         self._parameters, self._amplitudes, self._p, currents)
            self._state = VehicleState._make(self._s)
        else:
            self._x, t = advance_batch(self._x, self.t, self.t0, self.steps, h, n, vehicle_rows(wrench, self.vehicles),
                                       self._kind, self._parameters, self._amplitudes, self._p, currents)
            self._state = VehicleState(*self._x.T)
        return t
