"""Many vehicles advanced together with numpy arrays, through the very same equations.

`simulate_batch` runs `Controller(batch=N)` and the array-capable `Plant`: each state element,
each gain that varies and the disturbance scale are arrays of shape (N,). Nothing here is a
second implementation of an equation: the guidance, fuzzy surface, law and dynamics functions
are the single-vehicle ones, applied element-wise. Only what is recorded differs: per step, the
three signals the response criteria need (off-track error, elevation and azimuth errors).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autopilot.control import Controller
from autopilot.kernel.elementwise import ARRAY
from autopilot.kernel.geometry import azimuth_elevation, wrap_angle
from autopilot.kernel.vehicle import TABLE7, VehicleParams, kinematics
from autopilot.params import Gains
from link.wire import VehicleState
from plant.plant import Plant
from tools.cases import Case


@dataclass(frozen=True)
class BatchRun:
    """Per-step signals of N vehicles: arrays of shape (steps + 1, N); t of shape (steps + 1,)."""

    t: np.ndarray
    off_track: np.ndarray
    elevation_error: np.ndarray
    azimuth_error: np.ndarray
    speed: np.ndarray
    final_state: VehicleState


def batch_gains(n: int, base: Gains | None = None, **varying: np.ndarray) -> Gains:
    """Gains whose named fields (Gains field names, e.g. sigma=..., lam=...) are arrays of N."""
    arrays = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy() for k, v in varying.items()}
    return replace(base or Gains(), **arrays)


def simulate_batch(case: Case, n: int, gains: Gains | None = None, control_period: float = 0.02,
                   plant_step: float = 0.01, duration: float | None = None,
                   disturbance_scale: float | np.ndarray = 1.0, initial: VehicleState | None = None,
                   vehicle: VehicleParams = TABLE7) -> BatchRun:
    """Fly `case` with N vehicles at once; `initial` elements may be arrays (default: the case's)."""
    ctl = Controller(case.path, gains or Gains(), control_period, vehicle, batch=n)
    plant = Plant(initial or case.initial, vehicle, case.profile, plant_step, disturbance_scale=disturbance_scale,
                  vehicles=n)
    steps = round((case.duration if duration is None else duration) / control_period)
    off = np.empty((steps + 1, n))
    ele = np.empty((steps + 1, n))
    azi = np.empty((steps + 1, n))
    spd = np.empty((steps + 1, n))
    for k in range(steps + 1):
        out = ctl.step(plant.state)
        g = out.guidance
        off[k] = np.sqrt(g.x_e * g.x_e + g.y_e * g.y_e + g.z_e * g.z_e)
        chi, ups = azimuth_elevation(*kinematics(plant.state, ARRAY)[:3], xp=ARRAY)                 # eq (19)
        ele[k] = g.ups_p - ups
        azi[k] = wrap_angle(g.chi_p - chi)
        spd[k] = g.speed
        if k < steps:
            plant.advance(out.wrench, control_period)
    return BatchRun(np.arange(steps + 1) * control_period, off, ele, azi, spd, plant.state)
