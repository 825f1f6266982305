"""What the autopilot knows at each control step, as one flat row (CSV, tests, telemetry).

The node builds the row once per step from the step's `ControlOutput` (which carries the path,
U_d and mission item the step used) and the CSV and the Rerun telemetry both take that row."""

from __future__ import annotations

import math

import numpy as np

from autopilot.control import ControlOutput
from autopilot.kernel.compiled import compiled
from autopilot.kernel.geometry import azimuth_elevation, wrap_angle
from autopilot.kernel.vehicle import attitude_trig, ned_rates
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

#: What `path_signals` derives from a step (columns of COLUMNS).
DERIVED_SIGNALS = ("off_track", "chi", "ups", "azimuth_error", "elevation_error")


@compiled
def path_signals(theta: float, psi: float, u: float, v: float, w: float, x_e: float, y_e: float, z_e: float,
                 chi_p: float, ups_p: float) -> tuple[float, float, float, float, float]:
    """DERIVED_SIGNALS of a step: the distance to the virtual target |(x_e, y_e, z_e)| [m], the
    azimuth chi and elevation ups of the vehicle's velocity (eq 19, from eq 1 at pitch theta and
    heading psi with body speeds u, v, w [m/s]) and how far they are from the path's chi_p, ups_p
    (chi_p - chi wrapped, ups_p - ups) [rad]."""
    x_dot, y_dot, z_dot, _, _ = ned_rates(attitude_trig(theta, psi), u, v, w, 0.0, 0.0)
    chi, ups = azimuth_elevation(x_dot, y_dot, z_dot)                                # eq (19)
    return (math.sqrt(x_e * x_e + y_e * y_e + z_e * z_e), chi, ups, wrap_angle(chi_p - chi), ups_p - ups)


@compiled
def path_signals_batch(theta: np.ndarray, psi: np.ndarray, u: np.ndarray, v: np.ndarray, w: np.ndarray,
                       x_e: np.ndarray, y_e: np.ndarray, z_e: np.ndarray, chi_p: np.ndarray, ups_p: np.ndarray,
                       out: np.ndarray) -> None:
    """`path_signals` of each vehicle i of a batch (arrays of N), into out[:, i] (DERIVED_SIGNALS rows)."""
    for i in range(theta.shape[0]):
        values = path_signals(theta[i], psi[i], u[i], v[i], w[i], x_e[i], y_e[i], z_e[i], chi_p[i], ups_p[i])
        for k in range(5):
            out[k, i] = values[k]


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
    off_track, chi, ups, azimuth_error, elevation_error = path_signals(s.theta, s.psi, s.u, s.v, s.w, g.x_e, g.y_e,
                                                                      g.z_e, g.chi_p, g.ups_p)
    return (t, *s, out.path_index, out.w, xp_, yp_, zp_, g.x_e, g.y_e, g.z_e, off_track,
            g.chi_p, g.ups_p, chi, ups, g.chi_d, g.ups_d, azimuth_error, elevation_error, g.speed, speed_d,
            g.alpha, g.beta, g.u_d, g.theta_d, g.psi_d,
            out.q_d, out.r_d, out.e_u, out.e_q, out.e_r, out.d_u, out.d_q, out.d_r,
            out.f_u, out.f_q, out.f_r, *out.wrench, item)
