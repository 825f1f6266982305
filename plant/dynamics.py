"""The 5-DOF underactuated AUV of eqs (1)-(2) and a fixed-step RK4 integrator.

State order: (x, y, z, theta, psi, u, v, w, q, r) as `autopilot.kernel.vehicle.VehicleState`. Every
function works on floats or, element-wise with `xp=ARRAY` (`autopilot.kernel.elementwise`), on numpy
arrays (a batch of vehicles).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from autopilot.kernel.elementwise import SCALAR, Elementary
from autopilot.kernel.vehicle import VehicleParams, attitude_trig, kinematics
from link.wire import VehicleState, Wrench
from plant.environment import body_current

State = Sequence[float]
Disturbance = tuple[float, float, float, float, float]


def state_derivative(s: State, tau: Wrench, tau_e: Disturbance, p: VehicleParams,
                     current: Sequence[float] | None = None, xp: type[Elementary] = SCALAR) -> tuple:
    """Eqs (1)-(2): d/dt of the state under control `tau` = (tau_u, tau_q, tau_r) [N, N m]
    and environmental disturbance `tau_e` = (tau_Eu, tau_Ev, tau_Ew, tau_Eq, tau_Er).

    With a `current` v_c [m/s, NED], the speeds of `s` are relative to the water (nu_r) and the
    position moves with the ground velocity R nu_r + v_c (`plant.environment`).

    Kinematics eq (1) is `autopilot.kernel.vehicle.kinematics`; dynamics eq (2):
    m11 u' = m22 v r - m33 w q - d11 u + tau_u + tau_Eu; m22 v' = -m11 u r - d22 v + tau_Ev;
    m33 w' = m11 u q - d33 w + tau_Ew; m55 q' = (m33 - m11) u w - d55 q - G h s(th) + tau_q + tau_Eq;
    m66 r' = (m11 - m22) u v - d66 r + tau_r + tau_Er.

    Valid for every pitch on the circle (the zero-roll orientations R_z(psi) R_y(theta) form a
    torus; beyond 90 deg the vehicle is belly-up): the gravity direction in body axes is
    (-sin(theta), 0, cos(theta)), so weight G at h below the centre of buoyancy gives exactly the
    pitch moment -G h sin(theta) and no roll or yaw moment, whatever theta. The only singularity of
    eq (1), psi' = r / cos(theta) at the vertical, is bounded by `autopilot.kernel.vehicle.heading_rate`.
    """
    u, v, w, q, r = s[5], s[6], s[7], s[8], s[9]
    trig = attitude_trig(s[3], s[4], xp)
    st = trig[1]
    tau_u, tau_q, tau_r = tau
    e_u, e_v, e_w, e_q, e_r = tau_e
    kin = kinematics(s, xp, trig)
    if current is not None:
        kin = (kin[0] + current[0], kin[1] + current[1], kin[2] + current[2], kin[3], kin[4])
    return (
        *kin,
        (p.m22 * v * r - p.m33 * w * q - p.d11 * u + tau_u + e_u) / p.m11,
        (-p.m11 * u * r - p.d22 * v + e_v) / p.m22,
        (p.m11 * u * q - p.d33 * w + e_w) / p.m33,
        ((p.m33 - p.m11) * u * w - p.d55 * q - p.G * p.h * st + tau_q + e_q) / p.m55,
        ((p.m11 - p.m22) * u * v - p.d66 * r + tau_r + e_r) / p.m66,
    )


def rk4_step(s: State, t: float, h: float, tau: Wrench,
             disturbance: Callable[[float], Disturbance], p: VehicleParams,
             current: Callable[[float], Sequence[float]] | None = None,
             xp: type[Elementary] = SCALAR) -> VehicleState:
    """One classical Runge-Kutta step of length h [s] from time t, with the control held
    constant (zero-order hold) and the disturbance evaluated at t, t + h/2 and t + h.

    `s` and the result hold ground-relative speeds. With a `current` v_c(t) [m/s, NED], the step
    integrates eq (2) in the water-relative speeds nu_r = nu - R^T v_c (converted at t and back
    at t + h), the current evaluated at the same three stage times."""
    half = 0.5 * h
    d0 = disturbance(t)
    dm = disturbance(t + half)
    d1 = disturbance(t + h)
    c0, cm, c1 = (None, None, None) if current is None else (current(t), current(t + half), current(t + h))
    x = s if c0 is None else _shift_body_speeds(s, c0, -1.0, xp)
    k1 = state_derivative(x, tau, d0, p, c0, xp)
    k2 = state_derivative([a + half * b for a, b in zip(x, k1)], tau, dm, p, cm, xp)
    k3 = state_derivative([a + half * b for a, b in zip(x, k2)], tau, dm, p, cm, xp)
    k4 = state_derivative([a + h * b for a, b in zip(x, k3)], tau, d1, p, c1, xp)
    sixth = h / 6.0
    new = [a + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return VehicleState(*(new if c1 is None else _shift_body_speeds(new, c1, 1.0, xp)))


def _shift_body_speeds(s: State, current: Sequence[float], sign: float, xp: type[Elementary]) -> list:
    """`s` with sign * R^T v_c added to its body speeds: ground -> water-relative (sign -1) and back."""
    u_c, v_c, w_c = body_current(s[3], s[4], current, xp)
    return [*s[:5], s[5] + sign * u_c, s[6] + sign * v_c, s[7] + sign * w_c, *s[8:]]
