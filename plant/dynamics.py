"""The 5-DOF underactuated AUV of eqs (1)-(2) and a fixed-step RK4 integrator.

State order: (x, y, z, theta, psi, u, v, w, q, r) as `link.vehicle.VehicleState`. Every
function works on floats or, element-wise, on numpy arrays (a batch of vehicles).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from link.vehicle import VehicleParams, VehicleState, Wrench, kinematics

State = Sequence[float]
Disturbance = tuple[float, float, float, float, float]


def state_derivative(s: State, tau: Wrench, tau_e: Disturbance, p: VehicleParams) -> tuple:
    """Eqs (1)-(2): d/dt of the state under control `tau` = (tau_u, tau_q, tau_r) [N, N m]
    and environmental disturbance `tau_e` = (tau_Eu, tau_Ev, tau_Ew, tau_Eq, tau_Er).

    Kinematics eq (1) is `link.vehicle.kinematics`; dynamics eq (2):
    m11 u' = m22 v r - m33 w q - d11 u + tau_u + tau_Eu; m22 v' = -m11 u r - d22 v + tau_Ev;
    m33 w' = m11 u q - d33 w + tau_Ew; m55 q' = (m33 - m11) u w - d55 q - G h s(th) + tau_q + tau_Eq;
    m66 r' = (m11 - m22) u v - d66 r + tau_r + tau_Er.

    Valid for every pitch on the circle (the zero-roll orientations R_z(psi) R_y(theta) form a
    torus; beyond 90 deg the vehicle is belly-up): the gravity direction in body axes is
    (-sin(theta), 0, cos(theta)), so weight G at h below the centre of buoyancy gives exactly the
    pitch moment -G h sin(theta) and no roll or yaw moment, whatever theta. The only singularity of
    eq (1), psi' = r / cos(theta) at the vertical, is bounded by `link.vehicle.heading_rate`.
    """
    theta, u, v, w, q, r = s[3], s[5], s[6], s[7], s[8], s[9]
    st = np.sin(theta) if isinstance(theta, np.ndarray) else math.sin(theta)
    tau_u, tau_q, tau_r = tau
    e_u, e_v, e_w, e_q, e_r = tau_e
    return (
        *kinematics(s),
        (p.m22 * v * r - p.m33 * w * q - p.d11 * u + tau_u + e_u) / p.m11,
        (-p.m11 * u * r - p.d22 * v + e_v) / p.m22,
        (p.m11 * u * q - p.d33 * w + e_w) / p.m33,
        ((p.m33 - p.m11) * u * w - p.d55 * q - p.G * p.h * st + tau_q + e_q) / p.m55,
        ((p.m11 - p.m22) * u * v - p.d66 * r + tau_r + e_r) / p.m66,
    )


def rk4_step(s: State, t: float, h: float, tau: Wrench,
             disturbance: Callable[[float], Disturbance], p: VehicleParams) -> VehicleState:
    """One classical Runge-Kutta step of length h [s] from time t, with the control held
    constant (zero-order hold) and the disturbance evaluated at t, t + h/2 and t + h."""
    d0 = disturbance(t)
    dm = disturbance(t + 0.5 * h)
    d1 = disturbance(t + h)
    half = 0.5 * h
    k1 = state_derivative(s, tau, d0, p)
    k2 = state_derivative([a + half * b for a, b in zip(s, k1)], tau, dm, p)
    k3 = state_derivative([a + half * b for a, b in zip(s, k2)], tau, dm, p)
    k4 = state_derivative([a + h * b for a, b in zip(s, k3)], tau, d1, p)
    sixth = h / 6.0
    return VehicleState(*[a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
                          for a, b1, b2, b3, b4 in zip(s, k1, k2, k3, k4)])
