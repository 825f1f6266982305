"""In-process closed loop: the autopilot's controller and the plant, no buses, no processes.

This is the reference every other way of running (lockstep over CAN, real time, batch) is
compared with. The controller samples the plant state every control period, the wrench is held
while the plant integrates with RK4 in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control import SINGLE_INPUT, Controller, ControlOutput
from autopilot.geometry import azimuth_elevation, wrap_angle
from autopilot.params import Gains
from link.vehicle import TABLE7, VehicleParams, VehicleState
from plant.dynamics import state_derivative
from plant.plant import Plant
from tools.cases import Case

#: Column names of a recorded run, in order.
COLUMNS = (
    "t", "x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
    "path_index", "path_w", "x_p", "y_p", "z_p", "x_e", "y_e", "z_e", "off_track",
    "chi_p", "ups_p", "chi", "ups", "chi_d", "ups_d", "azimuth_error", "elevation_error",
    "speed", "speed_d", "alpha", "beta", "u_d", "theta_d", "psi_d", "q_d", "r_d",
    "e_u", "e_q", "e_r", "d_u", "d_q", "d_r", "f_u", "f_q", "f_r", "tau_u", "tau_q", "tau_r",
)


def record_row(t: float, s: VehicleState, out: ControlOutput, controller: Controller,
               speed_d: float, vehicle: VehicleParams = TABLE7) -> tuple[float, ...]:
    """One row of COLUMNS from a state and the control output computed on it."""
    g = out.guidance
    segment = controller.path.segments[out.path_index]
    xp_, yp_, zp_ = segment.position(out.w)
    ned = state_derivative(s, out.wrench, (0.0, 0.0, 0.0, 0.0, 0.0), vehicle)[:3]
    chi, ups = azimuth_elevation(*ned)                                                # eq (19)
    off_track = math.sqrt(g.x_e * g.x_e + g.y_e * g.y_e + g.z_e * g.z_e)
    return (t, *s, out.path_index, out.w, xp_, yp_, zp_, g.x_e, g.y_e, g.z_e, off_track,
            g.chi_p, g.ups_p, chi, ups, g.chi_d, g.ups_d, wrap_angle(g.chi_p - chi),
            g.ups_p - ups, g.speed, speed_d, g.alpha, g.beta, g.u_d, g.theta_d, g.psi_d,
            out.q_d, out.r_d, out.e_u, out.e_q, out.e_r, out.d_u, out.d_q, out.d_r,
            out.f_u, out.f_q, out.f_r, *out.wrench)


@dataclass(frozen=True)
class Run:
    """A recorded run: one numpy array per column of COLUMNS, sampled every control period."""

    case: str
    data: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def at(self, t: float) -> int:
        """Index of the sample nearest to time t [s]."""
        return int(np.argmin(np.abs(self.data["t"] - t)))


def simulate(case: Case, gains: Gains | None = None, controller: str = SINGLE_INPUT,
             control_period: float = 0.02, plant_step: float = 0.01,
             duration: float | None = None, vehicle: VehicleParams = TABLE7,
             disturbance_scale: float = 1.0, record: bool = True) -> Run:
    """Fly `case` in-process for `duration` [s] (default: the case's) and record every step."""
    gains = gains or Gains()
    ctl = Controller(case.path, gains, control_period, vehicle, controller)
    plant = Plant(case.initial, vehicle, case.profile, plant_step,
                  disturbance_scale=disturbance_scale)
    steps = round((case.duration if duration is None else duration) / control_period)
    rows = []
    for k in range(steps + 1):
        t = k * control_period
        out = ctl.step(plant.state)
        if record:
            rows.append(record_row(t, plant.state, out, ctl, gains.speed, vehicle))
        if k < steps:
            plant.advance(out.wrench, control_period)
    array = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    return Run(case.name, {name: array[:, i] for i, name in enumerate(COLUMNS)})
