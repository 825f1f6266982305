"""Improved 3D line-of-sight guidance, eqs (4)-(18) of Yu et al. (2017).

Everything is a pure function of floats: the sampled state, the virtual target and the gains,
compiled (`autopilot.kernel.compiled`); `guidance` is the entry for Python callers. The cosines
and sines of each angle are taken once (`rotation_trig`), or read off the vector the angle is
the direction of (`direction_angles`), and passed as such (`Trig`) to the equations that use them. Sign conventions
follow the checked algebra of the paper (its text is garbled there): NED, elevation > 0
climbs, beta = asin(v/U) is the sideslip, alpha = atan2(w, u) the angle of attack (the paper
names them the wrong way round once).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from autopilot.kernel.compiled import compiled
from autopilot.kernel.geometry import direction_angles, rotate_zy_transposed, rotation_trig
from autopilot.params import Gains


@compiled
def clip(x: float, lo: float, hi: float) -> float:
    """x clamped to [lo, hi] (a NaN passes through)."""
    return lo if x < lo else (hi if x > hi else x)


Trig = tuple[float, float, float, float]


@compiled
def path_errors(x: float, y: float, z: float, x_p: float, y_p: float, z_p: float,
                path_trig: Trig) -> tuple[float, float, float]:
    """Eq (6): [x_e, y_e, z_e] = R_F^T (p - p_P), along-, cross- and vertical-track errors [m];
    `path_trig` = (cos chi_P, sin chi_P, cos ups_P, sin ups_P) (`rotation_trig`)."""
    return rotate_zy_transposed(path_trig, x - x_p, y - y_p, z - z_p)


@compiled
def los_angles(y_e: float, z_e: float, k_chi: float, k_y: float, delta_y: float, k_ups: float,
               k_z: float, delta_z: float) -> tuple[float, float]:
    """Eq (11): chi_r = k_chi tanh(-k_y y_e / Delta_y), ups_r = k_ups tanh(k_z z_e / Delta_z) [rad]."""
    return k_chi * math.tanh(-k_y * y_e / delta_y), k_ups * math.tanh(k_z * z_e / delta_z)


@compiled
def path_parameter_rate(x_e: float, cos_chi_r: float, cos_ups_r: float, tangent_norm: float,
                        speed: float, k_x: float) -> float:
    """Eq (10): w_dot = (U_d cos(chi_r) cos(ups_r) + k_x x_e) / |p_P'(w)| [1/s per unit of w].

    Uses the desired speed U_d (docs/paper-notes.md), so the virtual target moves at U_d on the path
    when the vehicle is on it.
    """
    return (speed * cos_chi_r * cos_ups_r + k_x * x_e) / tangent_norm


@compiled
def desired_azimuth_elevation(path_trig: Trig, los_trig: Trig) -> tuple[float, float, Trig]:
    """Eq (14), as corrected in docs/paper-notes.md: desired azimuth chi_d and elevation ups_d [rad]
    from the `rotation_trig` of the path (chi_P, ups_P) and of the LOS angles (chi_r, ups_r).

    sin(ups_d) = sin(ups_P) cos(ups_r) cos(chi_r) + cos(ups_P) sin(ups_r);
    chi_d = atan2(chi_dy, chi_dx) with the expansion of R_z(chi_P) R_y(ups_P) R_z(chi_r) R_y(ups_r) e_x.
    Also returns (cos chi_d, sin chi_d, cos ups_d, sin ups_d), from that direction itself (as
    `direction_angles` does): cos ups_d = sqrt(1 - sin^2 ups_d) >= 0, as ups_d = asin(.)."""
    cc_p, sc_p, cu_p, su_p = path_trig
    cc_r, sc_r, cu_r, su_r = los_trig
    su_d = clip(su_p * cu_r * cc_r + cu_p * su_r, -1.0, 1.0)
    chi_dy = sc_p * cc_r * cu_p * cu_r + cc_p * sc_r * cu_r - su_p * su_r * sc_p
    chi_dx = cc_p * cc_r * cu_p * cu_r - sc_p * sc_r * cu_r - cc_p * su_p * su_r
    chi_d, ups_d = math.atan2(chi_dy, chi_dx), math.asin(su_d)
    horizontal = math.sqrt(chi_dx * chi_dx + chi_dy * chi_dy)
    cc_d, sc_d = (chi_dx / horizontal, chi_dy / horizontal) if horizontal > 0.0 else (math.cos(chi_d), math.sin(chi_d))
    return chi_d, ups_d, (cc_d, sc_d, math.sqrt(1.0 - su_d * su_d), su_d)


@compiled
def attack_sideslip(u: float, v: float, w: float) -> tuple[float, float, float]:
    """Remark 2: resultant speed U [m/s], angle of attack alpha = atan2(w, u) and sideslip
    beta = asin(v / U) [rad]; alpha = beta = 0 at rest (U = 0)."""
    speed = math.sqrt(u * u + v * v + w * w)
    beta = math.asin(clip(v / max(speed, 1e-9), -1.0, 1.0))  # |v| <= U: 0 at rest
    return speed, math.atan2(w, u), beta


@compiled
def desired_surge(speed: float, cos_alpha: float, cos_beta: float) -> float:
    """Eq (16): u_d = U_d cos(alpha) cos(beta) [m/s]."""
    return speed * cos_alpha * cos_beta


@compiled
def desired_pitch_yaw(desired_trig: Trig, alpha: float, cos_beta: float, sin_beta: float) -> tuple[float, float]:
    """Eq (18): theta_d = asin(sin(ups_d) / cos(beta)) + alpha; psi_d = atan2(psi_dy, psi_dx)
    with A = cos(beta) cos(theta_d - alpha), B = sin(beta), psi_dy = cos(ups_d)(A sin(chi_d)
    - B cos(chi_d)), psi_dx = cos(ups_d)(A cos(chi_d) + B sin(chi_d)); `desired_trig` is
    (cos chi_d, sin chi_d, cos ups_d, sin ups_d) (`desired_azimuth_elevation`). Radians.
    cos(theta_d - alpha) = sqrt(1 - s^2) for theta_d - alpha = asin(s).

    cos(ups_d) >= 0 is a factor of both atan2 arguments and is left out: at a vertical desired
    direction it is 0 and would leave psi_d to atan2(0, 0). Where A and B are both 0 as well (no
    sideslip, theta_d - alpha at +-90 deg), psi_d is the limit as A -> 0+: chi_d."""
    cc_d, sc_d, _, su_d = desired_trig
    pitch_sine = clip(su_d / cos_beta, -1.0, 1.0)
    theta_d = math.asin(pitch_sine) + alpha
    big_a = cos_beta * math.sqrt(1.0 - pitch_sine * pitch_sine)
    psi_dy, psi_dx = big_a * sc_d - sin_beta * cc_d, big_a * cc_d + sin_beta * sc_d
    if psi_dy == 0.0 and psi_dx == 0.0:
        return theta_d, math.atan2(sc_d, cc_d)
    return theta_d, math.atan2(psi_dy, psi_dx)


_new_tuple = tuple.__new__


class Guidance(NamedTuple):
    """Output of one guidance evaluation (angles rad, distances m, speeds m/s)."""

    x_e: float
    y_e: float
    z_e: float
    chi_p: float
    ups_p: float
    chi_r: float
    ups_r: float
    chi_d: float
    ups_d: float
    w_dot: float
    speed: float
    alpha: float
    beta: float
    u_d: float
    theta_d: float
    psi_d: float


#: The gains guidance takes, in the order `guidance_values` takes them (fields of `Gains`).
GUIDANCE_GAINS = ("k_chi", "k_y", "delta_y", "k_ups", "k_z", "delta_z", "k_x", "flow_max", "pitch_max")


@compiled
def guidance_values(x: float, y: float, z: float, u: float, v: float, w: float,
                    x_p: float, y_p: float, z_p: float, tx: float, ty: float, tz: float, speed_d: float,
                    k_chi: float, k_y: float, delta_y: float, k_ups: float, k_z: float, delta_z: float,
                    k_x: float, flow_max: float, pitch_max: float) -> tuple:
    """Eqs (4)-(18) for one sample: vehicle position (x, y, z) (NED m) and body speeds u, v, w
    [m/s], the virtual target p_P(w) = (x_p, y_p, z_p) and tangent p_P'(w) = (tx, ty, tz), the
    desired speed U_d [m/s] and the GUIDANCE_GAINS; the 16 values of `Guidance`, in its order.
    theta_d is limited to +-pitch_max (a safety limit, not in the paper)."""
    chi_p, ups_p, path_trig = direction_angles(tx, ty, tz)                          # eq (4)
    x_e, y_e, z_e = path_errors(x, y, z, x_p, y_p, z_p, path_trig)                  # eq (6)
    chi_r, ups_r = los_angles(y_e, z_e, k_chi, k_y, delta_y, k_ups, k_z, delta_z)   # eq (11)
    los_trig = rotation_trig(chi_r, ups_r)
    tangent_norm = math.sqrt(tx * tx + ty * ty + tz * tz)
    w_dot = path_parameter_rate(x_e, los_trig[0], los_trig[2], tangent_norm, speed_d, k_x)  # eq (10)
    chi_d, ups_d, desired_trig = desired_azimuth_elevation(path_trig, los_trig)     # eq (14)
    speed, alpha, beta = attack_sideslip(u, v, w)
    # Not in the paper: the flow angles used by eqs (16) and (18) are limited to +-LIM_FLOW. The
    # equations assume forward flight; a slow vehicle with |alpha| or |beta| near 90 deg would
    # get cos(alpha) <= 0 (reverse surge) and an asin argument beyond 1, a trap it cannot leave.
    alpha_c, beta_c = clip(alpha, -flow_max, flow_max), clip(beta, -flow_max, flow_max)
    cos_beta, sin_beta = math.cos(beta_c), math.sin(beta_c)
    u_d = desired_surge(speed_d, math.cos(alpha_c), cos_beta)                       # eq (16)
    theta_d, psi_d = desired_pitch_yaw(desired_trig, alpha_c, cos_beta, sin_beta)   # eq (18)
    # not in the paper: a safety limit on the desired pitch (psi_d is that of the unlimited one)
    theta_d = clip(theta_d, -pitch_max, pitch_max)
    return (x_e, y_e, z_e, chi_p, ups_p, chi_r, ups_r, chi_d, ups_d, w_dot, speed, alpha, beta, u_d,
            theta_d, psi_d)


def guidance(position: tuple[float, float, float], u: float, v: float, w: float,
             path_point: tuple[float, float, float], path_tangent: tuple[float, float, float],
             gains: Gains, speed_d: float) -> Guidance:
    """`guidance_values` for Python callers: a position, target and tangent as triples, the gains
    as `Gains` (floats), the result as a `Guidance`."""
    values = guidance_values(*(float(c) for c in (*position, u, v, w, *path_point, *path_tangent, speed_d)),
                             *(float(getattr(gains, name)) for name in GUIDANCE_GAINS))
    # tuple.__new__ with the fields in order is Guidance(...) without its Python-level __new__
    return _new_tuple(Guidance, values)
