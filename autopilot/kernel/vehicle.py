"""The vehicle model both sides agree on: Table 7 and the kinematics of eq (1).

The plant integrates the *true* vehicle with one `VehicleParams` instance; the autopilot's
feedback-linearising law (terms under eq 23) uses a *nominal* instance. Both default to
Table 7 of the paper (Do and Pan 2009), and they can differ to study model mismatch.
The snapshots that cross the CAN bus, `VehicleState` and `Wrench`, are wire types (`link.wire`).

The equations are compiled (`autopilot.kernel.compiled`): functions of floats and tuples of
floats; a batch is a compiled loop over the vehicles calling the very same functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from autopilot.kernel.compiled import compiled


class VehicleParams(NamedTuple):
    """Table 7: 5-DOF model coefficients of eq (2).

    G [N] weight (= buoyancy), h [m] = z_g - z_b metacentric height, m11..m66 [kg, kg m^2]
    inertia including added mass, d11..d66 [kg/s, kg m^2/s] linear damping.

    A NamedTuple, so compiled code takes it as it is; `coefficients` gives the plain tuple of
    floats a hot call should pass instead (it unboxes in a third of the NamedTuple's time).
    """

    G: float = 10681.0
    h: float = 0.0065
    m11: float = 1116.0
    m22: float = 2133.0
    m33: float = 2133.0
    m55: float = 4061.0
    m66: float = 4061.0
    d11: float = 25.5
    d22: float = 138.0
    d33: float = 138.0
    d55: float = 490.0
    d66: float = 490.0


TABLE7 = VehicleParams()

Coefficients = tuple[float, float, float, float, float, float, float, float, float, float, float, float]


def coefficients(p: VehicleParams) -> Coefficients:
    """The 12 coefficients of `p` in field order as a plain tuple of floats, what the compiled
    equations unpack (build it once: passing it costs ~0.3 us, the NamedTuple ~1.1 us)."""
    return tuple(float(v) for v in p)  # type: ignore[return-value]


#: cos(85 deg): inside the cone |cos(theta)| < VERTICAL_CONE_COS around the vertical, psi' = r / cos(theta)
#: of eq (1) gives way to the bounded r cos(theta) / VERTICAL_CONE_COS^2 (see `heading_rate`).
VERTICAL_CONE_COS = math.cos(math.radians(85.0))
_CONE_COS2 = VERTICAL_CONE_COS * VERTICAL_CONE_COS


@compiled
def heading_rate(theta_cos: float, r: float) -> float:
    """psi' of eq (1), psi' = r / cos(theta), outside a 5 deg cone around the vertical; inside it
    (|cos(theta)| < c = cos 85 deg) psi' = r cos(theta) / c^2, equal to eq (1) at the cone's edge.

    Why: with roll held at zero the orientation is R_z(psi) R_y(theta), a torus on which every pitch,
    belly-up beyond 90 deg included, is a valid state (theta' = q has no singularity). The body rates
    of that orientation are p = -psi' sin(theta), q = theta', r = psi' cos(theta): holding zero roll
    while yawing needs a roll rate p = -r tan(theta), without bound at the vertical. No roll stiffness
    supplies that, so inside the cone the constraint gives way: the implied roll rate falls back to
    |p| <= |r| / c and the part of r it cannot turn into heading is lost, instead of psi' going to
    infinity. Outside the cone the floating-point path is exactly eq (1).
    """
    if abs(theta_cos) >= VERTICAL_CONE_COS:
        return r / theta_cos
    return r * theta_cos / _CONE_COS2


@compiled
def attitude_trig(theta: float, psi: float) -> tuple[float, float, float, float]:
    """(cos(theta), sin(theta), cos(psi), sin(psi)): the terms of eq (1)'s rotation R_z(psi) R_y(theta)."""
    return math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)


@compiled
def ned_rates(trig: tuple[float, float, float, float], u: float, v: float, w: float, q: float,
              r: float) -> tuple[float, float, float, float, float]:
    """Eq (1) given `trig` = `attitude_trig(theta, psi)`: (x', y', z', theta', psi') [m/s, rad/s].

    x' = c(th)c(psi)u - s(psi)v + s(th)c(psi)w; y' = c(th)s(psi)u + c(psi)v + s(th)s(psi)w;
    z' = -s(th)u + c(th)w; th' = q; psi' = r / c(th) (bounded within 5 deg of the vertical:
    `heading_rate`). Valid for any theta on the circle.
    """
    ct, st, cp, sp = trig
    return (ct * cp * u - sp * v + st * cp * w, ct * sp * u + cp * v + st * sp * w, -st * u + ct * w, q,
            heading_rate(ct, r))


@compiled
def kinematics(s: Sequence[float] | np.ndarray) -> tuple[float, float, float, float, float]:
    """Eq (1) (`ned_rates`) of the state `s` = (x, y, z, theta, psi, u, v, w, q, r): a
    `VehicleState`, a tuple or an array row of 10 floats."""
    return ned_rates(attitude_trig(s[3], s[4]), s[5], s[6], s[7], s[8], s[9])


def vehicle_rows(values: Sequence, vehicles: int | None) -> np.ndarray:
    """K values (a state, a wrench, amplitudes, constants: each a float for every vehicle or, for a
    batch, an array of one per vehicle) as a new float array of a row per vehicle: (1, K) for one
    vehicle (`vehicles` None), (N, K) for a batch of N."""
    if vehicles is None:
        return np.array([[float(v) for v in values]])
    return np.stack([np.broadcast_to(np.asarray(v, dtype=float), (vehicles,)) for v in values], axis=1)
