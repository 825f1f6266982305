"""The 5-DOF underactuated AUV of eqs (1)-(2) and a fixed-step RK4 integrator, compiled
(`autopilot.kernel.compiled`).

State order: (x, y, z, theta, psi, u, v, w, q, r) as `link.wire.VehicleState`; inside compiled
code a state is a plain tuple of 10 floats, the vehicle its 12 `coefficients` (a `VehicleParams`
is accepted too, slower to pass). `advance_vehicle` integrates one vehicle over a control period
in one call; `advance_batch` is a compiled loop over N vehicles calling the very same function
(`_integrate`), so each vehicle of a batch is bit-identical to that vehicle alone.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from autopilot.kernel.compiled import compiled, compiled_inline
from autopilot.kernel.vehicle import Coefficients, VehicleParams, attitude_trig, ned_rates
from plant.disturbance import Amplitudes, disturbance_forces, profile_stages
from plant.environment import body_current

State = tuple[float, float, float, float, float, float, float, float, float, float]
Disturbance = tuple[float, float, float, float, float]
NED = tuple[float, float, float]
#: what the compiled functions accept as a state: a VehicleState, a tuple or an array row of 10 floats
StateLike = Sequence[float] | np.ndarray
Control = tuple[float, float, float]   # (tau_u, tau_q, tau_r), a Wrench or a plain tuple
Model = Coefficients | VehicleParams
STILL_WATER: NED = (0.0, 0.0, 0.0)


@compiled
def state_derivative(s: StateLike, tau: Control, tau_e: Disturbance, p: Model,
                     current: NED = STILL_WATER) -> State:
    """Eqs (1)-(2): d/dt of the state `s` under control `tau` = (tau_u, tau_q, tau_r) [N, N m]
    and environmental disturbance `tau_e` = (tau_Eu, tau_Ev, tau_Ew, tau_Eq, tau_Er); `p` the
    vehicle's coefficients (`autopilot.kernel.vehicle.coefficients`).

    With a `current` v_c [m/s, NED], the speeds of `s` are relative to the water (nu_r) and the
    position moves with the ground velocity R nu_r + v_c (`plant.environment`); still water is 0.

    Kinematics eq (1) is `autopilot.kernel.vehicle.ned_rates`; dynamics eq (2):
    m11 u' = m22 v r - m33 w q - d11 u + tau_u + tau_Eu; m22 v' = -m11 u r - d22 v + tau_Ev;
    m33 w' = m11 u q - d33 w + tau_Ew; m55 q' = (m33 - m11) u w - d55 q - G h s(th) + tau_q + tau_Eq;
    m66 r' = (m11 - m22) u v - d66 r + tau_r + tau_Er.

    Valid for every pitch on the circle (the zero-roll orientations R_z(psi) R_y(theta) form a
    torus; beyond 90 deg the vehicle is belly-up): the gravity direction in body axes is
    (-sin(theta), 0, cos(theta)), so weight G at h below the centre of buoyancy gives exactly the
    pitch moment -G h sin(theta) and no roll or yaw moment, whatever theta. The only singularity of
    eq (1), psi' = r / cos(theta) at the vertical, is bounded by `autopilot.kernel.vehicle.heading_rate`.
    """
    G, h, m11, m22, m33, m55, m66, d11, d22, d33, d55, d66 = p
    u, v, w, q, r = s[5], s[6], s[7], s[8], s[9]
    trig = attitude_trig(s[3], s[4])
    st = trig[1]
    tau_u, tau_q, tau_r = tau
    e_u, e_v, e_w, e_q, e_r = tau_e
    x_dot, y_dot, z_dot, theta_dot, psi_dot = ned_rates(trig, u, v, w, q, r)
    return (
        x_dot + current[0], y_dot + current[1], z_dot + current[2], theta_dot, psi_dot,
        (m22 * v * r - m33 * w * q - d11 * u + tau_u + e_u) / m11,
        (-m11 * u * r - d22 * v + e_v) / m22,
        (m11 * u * q - d33 * w + e_w) / m33,
        ((m33 - m11) * u * w - d55 * q - G * h * st + tau_q + e_q) / m55,
        ((m11 - m22) * u * v - d66 * r + tau_r + e_r) / m66,
    )


@compiled_inline
def as_state(s: StateLike) -> State:
    """The 10 values of `s` (a VehicleState, a tuple or an array row) as a plain tuple of floats."""
    return (float(s[0]), float(s[1]), float(s[2]), float(s[3]), float(s[4]),
            float(s[5]), float(s[6]), float(s[7]), float(s[8]), float(s[9]))


@compiled
def _along(x: State, a: float, k: State) -> State:
    """x + a k: the state an RK4 stage evaluates."""
    return (x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2], x[3] + a * k[3], x[4] + a * k[4],
            x[5] + a * k[5], x[6] + a * k[6], x[7] + a * k[7], x[8] + a * k[8], x[9] + a * k[9])


@compiled
def _rk4_sum(x: State, sixth: float, k1: State, k2: State, k3: State, k4: State) -> State:
    """x + h/6 (k1 + 2 k2 + 2 k3 + k4), element by element."""
    return (x[0] + sixth * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x[1] + sixth * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x[2] + sixth * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x[3] + sixth * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
            x[4] + sixth * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
            x[5] + sixth * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
            x[6] + sixth * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
            x[7] + sixth * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
            x[8] + sixth * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
            x[9] + sixth * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]))


@compiled
def shift_body_speeds(s: State, current: NED, sign: float) -> State:
    """`s` with sign * R^T v_c added to its body speeds: ground -> water-relative (sign -1) and back."""
    u_c, v_c, w_c = body_current(s[3], s[4], current)
    return (s[0], s[1], s[2], s[3], s[4], s[5] + sign * u_c, s[6] + sign * v_c, s[7] + sign * w_c, s[8], s[9])


@compiled
def rk4_step(s: StateLike, h: float, tau: Control, forces: tuple[Disturbance, Disturbance, Disturbance], p: Model,
             currents: tuple[NED, NED, NED], moving: bool) -> State:
    """One classical Runge-Kutta step of length h [s] from time t, with the control held
    constant (zero-order hold); `forces` are the disturbance tau_E (`plant.disturbance`) at the
    stage times t, t + h/2 and t + h.

    `s` and the result hold ground-relative speeds. In `moving` water, `currents` are v_c [m/s, NED]
    at the same three stage times, and the step integrates eq (2) in the water-relative speeds
    nu_r = nu - R^T v_c (converted at t and back at t + h); in still water they are zero."""
    half = 0.5 * h
    d0, dm, d1 = forces
    c0, cm, c1 = currents
    x = as_state(s)
    if moving:
        x = shift_body_speeds(x, c0, -1.0)
    k1 = state_derivative(x, tau, d0, p, c0)
    k2 = state_derivative(_along(x, half, k1), tau, dm, p, cm)
    k3 = state_derivative(_along(x, half, k2), tau, dm, p, cm)
    k4 = state_derivative(_along(x, h, k3), tau, d1, p, c1)
    new = _rk4_sum(x, h / 6.0, k1, k2, k3, k4)
    return shift_body_speeds(new, c1, 1.0) if moving else new


@compiled
def substep_times(t: float, t0: float, steps: int, h: float, n: int) -> np.ndarray:
    """The start times [s] of the next n RK4 steps and the time after them: t now, then
    t0 + k h for the k-th step since t0 (a clock that does not accumulate rounding)."""
    times = np.empty(n + 1)
    times[0] = t
    for i in range(1, n + 1):
        times[i] = t0 + (steps + i) * h
    return times


@compiled_inline
def _stage_currents(currents: np.ndarray, i: int) -> tuple[NED, NED, NED]:
    """Row i of `currents` (n, 3, 3): v_c at the three stage times of the i-th RK4 step."""
    c = currents[i]
    return ((c[0, 0], c[0, 1], c[0, 2]), (c[1, 0], c[1, 1], c[1, 2]), (c[2, 0], c[2, 1], c[2, 2]))


@compiled_inline
def _integrate(s: StateLike, h: float, tau: Control, amplitudes: Amplitudes, profile: np.ndarray, p: Coefficients,
               currents: np.ndarray) -> State:
    """One `rk4_step` of h [s] per row of `profile` (n, 3), the disturbance profile d at each step's
    stage times (`plant.disturbance.profile_stages`), the control `tau` held. `currents` (n, 3, 3):
    v_c at the same stage times, or no rows in still water."""
    moving = currents.shape[0] > 0
    still = (STILL_WATER, STILL_WATER, STILL_WATER)
    x = as_state(s)
    for i in range(profile.shape[0]):
        d = profile[i]
        forces = (disturbance_forces(amplitudes, d[0]), disturbance_forces(amplitudes, d[1]),
                  disturbance_forces(amplitudes, d[2]))
        x = rk4_step(x, h, tau, forces, p, _stage_currents(currents, i) if moving else still, moving)
    return x


@compiled
def advance_vehicle(s: StateLike, t: float, t0: float, steps: int, h: float, n: int, tau: Control, kind: int,
                    parameters: tuple[float, float, float], amplitudes: Amplitudes, p: Coefficients,
                    currents: np.ndarray) -> tuple[State, float]:
    """n RK4 steps of h [s] from time t, the k-th step since t0 (`substep_times`), the control
    `tau` held, the disturbance profile (kind, parameters) and its amplitudes (`plant.disturbance`);
    returns the state and the time after them. `currents`: as `_integrate` takes them."""
    times = substep_times(t, t0, steps, h, n)
    profile = profile_stages(kind, parameters, times, h)
    return _integrate(s, h, tau, amplitudes, profile, p, currents), times[n]


@compiled
def advance_batch(states: np.ndarray, t: float, t0: float, steps: int, h: float, n: int,
                  wrenches: np.ndarray, kind: int, parameters: tuple[float, float, float],
                  amplitudes: np.ndarray, p: Coefficients, currents: np.ndarray) -> tuple[np.ndarray, float]:
    """`advance_vehicle` for each row of `states` (N, 10) with its own row of `wrenches` (N, 3)
    and of disturbance `amplitudes` (N, 5), the clock and the profile's values computed once for
    all: a new (N, 10) array and the time after the n steps."""
    times = substep_times(t, t0, steps, h, n)
    profile = profile_stages(kind, parameters, times, h)
    out = np.empty_like(states)
    for i in range(states.shape[0]):
        a = amplitudes[i]
        tau = (wrenches[i, 0], wrenches[i, 1], wrenches[i, 2])
        new = _integrate(states[i], h, tau, (a[0], a[1], a[2], a[3], a[4]), profile, p, currents)
        for j in range(10):
            out[i, j] = new[j]
    return out, times[n]
