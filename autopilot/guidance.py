"""Improved 3D line-of-sight guidance, eqs (4)-(18) of Yu et al. (2017).

Everything is a pure function of the sampled state and the path parameter. Sign conventions
follow the checked algebra of the paper (its text is garbled there): NED, elevation > 0
climbs, beta = asin(v/U) is the sideslip, alpha = atan2(w, u) the angle of attack (the paper
names them the wrong way round once).
"""

from __future__ import annotations

from typing import NamedTuple

from autopilot.kernel.elementwise import SCALAR, Elementary
from autopilot.kernel.geometry import azimuth_elevation, rotate_zy_transposed
from autopilot.params import Gains


def path_errors(p: tuple[float, float, float], p_path: tuple[float, float, float],
                chi_p: float, ups_p: float, xp: type[Elementary] = SCALAR) -> tuple[float, float, float]:
    """Eq (6): [x_e, y_e, z_e] = R_F^T (p - p_P), along-, cross- and vertical-track errors [m]."""
    return rotate_zy_transposed(
        chi_p, ups_p, (p[0] - p_path[0], p[1] - p_path[1], p[2] - p_path[2]), xp
    )


def los_angles(y_e: float, z_e: float, gains: Gains, xp: type[Elementary] = SCALAR) -> tuple[float, float]:
    """Eq (11): chi_r = k_chi tanh(-k_y y_e / Delta_y), ups_r = k_ups tanh(k_z z_e / Delta_z) [rad]."""
    chi_r = gains.k_chi * xp.tanh(-gains.k_y * y_e / gains.delta_y)
    ups_r = gains.k_ups * xp.tanh(gains.k_z * z_e / gains.delta_z)
    return chi_r, ups_r


def path_parameter_rate(x_e: float, chi_r: float, ups_r: float, tangent_norm: float,
                        speed: float, k_x: float, xp: type[Elementary] = SCALAR) -> float:
    """Eq (10): w_dot = (U_d cos(chi_r) cos(ups_r) + k_x x_e) / |p_P'(w)| [1/s per unit of w].

    Uses the desired speed U_d (docs/paper-notes.md), so the virtual target moves at U_d on the path
    when the vehicle is on it.
    """
    return (speed * xp.cos(chi_r) * xp.cos(ups_r) + k_x * x_e) / tangent_norm


def desired_azimuth_elevation(chi_p: float, ups_p: float, chi_r: float, ups_r: float,
                              xp: type[Elementary] = SCALAR) -> tuple[float, float]:
    """Eq (14), as corrected in docs/paper-notes.md: desired azimuth chi_d and elevation ups_d [rad].

    sin(ups_d) = sin(ups_P) cos(ups_r) cos(chi_r) + cos(ups_P) sin(ups_r);
    chi_d = atan2(chi_dy, chi_dx) with the expansion of R_z(chi_P) R_y(ups_P) R_z(chi_r) R_y(ups_r) e_x.
    """
    sc_p, cc_p = xp.sin(chi_p), xp.cos(chi_p)
    su_p, cu_p = xp.sin(ups_p), xp.cos(ups_p)
    sc_r, cc_r = xp.sin(chi_r), xp.cos(chi_r)
    su_r, cu_r = xp.sin(ups_r), xp.cos(ups_r)
    ups_d = xp.asin(xp.clip(su_p * cu_r * cc_r + cu_p * su_r, -1.0, 1.0))
    chi_dy = sc_p * cc_r * cu_p * cu_r + cc_p * sc_r * cu_r - su_p * su_r * sc_p
    chi_dx = cc_p * cc_r * cu_p * cu_r - sc_p * sc_r * cu_r - cc_p * su_p * su_r
    return xp.atan2(chi_dy, chi_dx), ups_d


def attack_sideslip(u: float, v: float, w: float, xp: type[Elementary] = SCALAR) -> tuple[float, float, float]:
    """Remark 2: resultant speed U [m/s], angle of attack alpha = atan2(w, u) and sideslip
    beta = asin(v / U) [rad]; alpha = beta = 0 at rest (U = 0)."""
    speed = xp.sqrt(u * u + v * v + w * w)
    beta = xp.asin(xp.clip(v / xp.maximum(speed, 1e-9), -1.0, 1.0))  # |v| <= U: 0 at rest
    return speed, xp.atan2(w, u), beta


def desired_surge(speed: float, alpha: float, beta: float, xp: type[Elementary] = SCALAR) -> float:
    """Eq (16): u_d = U_d cos(alpha) cos(beta) [m/s]."""
    return speed * xp.cos(alpha) * xp.cos(beta)


def desired_pitch_yaw(chi_d: float, ups_d: float, alpha: float, beta: float,
                      xp: type[Elementary] = SCALAR) -> tuple[float, float]:
    """Eq (18): theta_d = asin(sin(ups_d) / cos(beta)) + alpha; psi_d = atan2(psi_dy, psi_dx)
    with A = cos(beta) cos(theta_d - alpha), B = sin(beta), psi_dy = cos(ups_d)(A sin(chi_d)
    - B cos(chi_d)), psi_dx = cos(ups_d)(A cos(chi_d) + B sin(chi_d)). Radians in and out."""
    cb, sb = xp.cos(beta), xp.sin(beta)
    theta_d = xp.asin(xp.clip(xp.sin(ups_d) / cb, -1.0, 1.0)) + alpha
    big_a = cb * xp.cos(theta_d - alpha)
    cu_d, sc_d, cc_d = xp.cos(ups_d), xp.sin(chi_d), xp.cos(chi_d)
    psi_d = xp.atan2(cu_d * (big_a * sc_d - sb * cc_d), cu_d * (big_a * cc_d + sb * sc_d))
    return theta_d, psi_d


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


def guidance(position: tuple[float, float, float], u: float, v: float, w: float,
             path_point: tuple[float, float, float], path_tangent: tuple[float, float, float],
             gains: Gains, speed_d: float, xp: type[Elementary] = SCALAR) -> Guidance:
    """Eqs (4)-(18) for one sample: vehicle position (NED m) and body speeds u, v, w [m/s],
    the virtual target p_P(w) and tangent p_P'(w), the gains and desired speed U_d [m/s].
    theta_d is limited to +-gains.pitch_max (a safety limit, not in the paper)."""
    tx, ty, tz = path_tangent
    chi_p, ups_p = azimuth_elevation(tx, ty, tz, xp)                                # eq (4)
    x_e, y_e, z_e = path_errors(position, path_point, chi_p, ups_p, xp)             # eq (6)
    chi_r, ups_r = los_angles(y_e, z_e, gains, xp)                                  # eq (11)
    tangent_norm = xp.sqrt(tx * tx + ty * ty + tz * tz)
    w_dot = path_parameter_rate(x_e, chi_r, ups_r, tangent_norm, speed_d, gains.k_x, xp)  # (10)
    chi_d, ups_d = desired_azimuth_elevation(chi_p, ups_p, chi_r, ups_r, xp)        # eq (14)
    speed, alpha, beta = attack_sideslip(u, v, w, xp)
    # Not in the paper: the flow angles used by eqs (16) and (18) are limited to +-LIM_FLOW. The
    # equations assume forward flight; a slow vehicle with |alpha| or |beta| near 90 deg would
    # get cos(alpha) <= 0 (reverse surge) and an asin argument beyond 1, a trap it cannot leave.
    lim = gains.flow_max
    alpha_c, beta_c = xp.clip(alpha, -lim, lim), xp.clip(beta, -lim, lim)
    u_d = desired_surge(speed_d, alpha_c, beta_c, xp)                               # eq (16)
    theta_d, psi_d = desired_pitch_yaw(chi_d, ups_d, alpha_c, beta_c, xp)           # eq (18)
    # not in the paper: a safety limit on the desired pitch (psi_d is that of the unlimited one)
    theta_d = xp.clip(theta_d, -gains.pitch_max, gains.pitch_max)
    # tuple.__new__ with the fields in order is Guidance(...) without its Python-level __new__
    return _new_tuple(Guidance, (x_e, y_e, z_e, chi_p, ups_p, chi_r, ups_r, chi_d, ups_d, w_dot, speed,
                                 alpha, beta, u_d, theta_d, psi_d))
