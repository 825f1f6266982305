"""What the autopilot knows at each control step, as one flat row (CSV, tests, telemetry).

The node builds the row once per step from the step's `ControlOutput` (which carries the path,
U_d and mission item the step used) and the CSV and the Rerun telemetry both take that row."""

from __future__ import annotations

import math

from autopilot.control import ControlOutput
from autopilot.kernel.geometry import azimuth_elevation, wrap_angle
from autopilot.kernel.vehicle import kinematics
from autopilot.path import PathSequence
from link.wire import VehicleState

#: Column names of a recorded run, in order.
COLUMNS = (
    "t", "x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
    "path_index", "path_w", "x_p", "y_p", "z_p", "x_e", "y_e", "z_e", "off_track",
    "chi_p", "ups_p", "chi", "ups", "chi_d", "ups_d", "azimuth_error", "elevation_error",
    "speed", "speed_d", "alpha", "beta", "u_d", "theta_d", "psi_d", "q_d", "r_d",
    "e_u", "e_q", "e_r", "d_u", "d_q", "d_r", "f_u", "f_q", "f_r", "tau_u", "tau_q", "tau_r", "item",
)


NO_TARGET = (math.nan, math.nan, math.nan)


def step_row(t: float, s: VehicleState, out: ControlOutput) -> tuple[float, ...]:
    """The row of one control step from what the step decided: the path, U_d and item its
    output carries."""
    return record_row(t, s, out, out.path, out.speed_d, out.item)


def record_row(t: float, s: VehicleState, out: ControlOutput, path: PathSequence | None,
               speed_d: float, item: int = -1) -> tuple[float, ...]:
    """One row of COLUMNS from a state sample and the control output computed on it, the path
    it followed (None: no target, NaN), its desired speed U_d [m/s] and the mission item being
    flown (-1 outside a mission)."""
    g = out.guidance
    xp_, yp_, zp_ = path.segments[out.path_index].position(out.w) if path is not None else NO_TARGET
    chi, ups = azimuth_elevation(*kinematics(s)[:3])                                  # eq (19)
    off_track = math.sqrt(g.x_e * g.x_e + g.y_e * g.y_e + g.z_e * g.z_e)
    return (t, *s, out.path_index, out.w, xp_, yp_, zp_, g.x_e, g.y_e, g.z_e, off_track,
            g.chi_p, g.ups_p, chi, ups, g.chi_d, g.ups_d, wrap_angle(g.chi_p - chi),
            g.ups_p - ups, g.speed, speed_d, g.alpha, g.beta, g.u_d, g.theta_d, g.psi_d,
            out.q_d, out.r_d, out.e_u, out.e_q, out.e_r, out.d_u, out.d_q, out.d_r,
            out.f_u, out.f_q, out.f_r, *out.wrench, item)
