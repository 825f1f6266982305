"""Rotations and angles shared by guidance and control (docs/paper-notes.md "Frames and signs").

R_z(a) = [[c,-s,0],[s,c,0],[0,0,1]], R_y(a) = [[c,0,s],[0,1,0],[-s,0,c]] in NED.
`wrap_angle`, `azimuth_elevation`, `direction_angles`, `rotation_trig` and `rotate_zy_transposed` are
compiled (`autopilot.kernel.compiled`): the control step calls them, and a rotation takes the cosines and
sines of its angles (`rotation_trig`) rather than the angles, so that one step takes each of them once.
`rotate_zy` draws paths and vehicles for telemetry: floats, or numpy arrays with `xp=numpy`.
"""

from __future__ import annotations

import math
from types import ModuleType

from autopilot.kernel.compiled import compiled

TWO_PI = 2.0 * math.pi


@compiled
def wrap_angle(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi] (an angle already inside is returned as it is, without
    the floating-point modulo; NaN stays NaN)."""
    if -math.pi < angle <= math.pi:
        return angle
    return math.pi - (math.pi - angle) % TWO_PI


@compiled
def azimuth_elevation(dx: float, dy: float, dz: float) -> tuple[float, float]:
    """Eqs (4) and (19): azimuth chi = atan2(dy, dx), elevation ups = atan(-dz / sqrt(dx^2+dy^2)).

    (dx, dy, dz) is a NED velocity or path tangent; ups > 0 climbs (depth decreasing).
    Returns radians.
    """
    return math.atan2(dy, dx), math.atan2(-dz, math.sqrt(dx * dx + dy * dy))


@compiled
def rotation_trig(chi: float, ups: float) -> tuple[float, float, float, float]:
    """(cos chi, sin chi, cos ups, sin ups): what R_z(chi) R_y(ups) is built from, taken once and
    passed to every rotation and equation that needs it."""
    return math.cos(chi), math.sin(chi), math.cos(ups), math.sin(ups)


@compiled
def direction_angles(dx: float, dy: float, dz: float) -> tuple[float, float, tuple[float, float, float, float]]:
    """`azimuth_elevation` of (dx, dy, dz) and its `rotation_trig`, the latter from the vector
    itself (cos chi = dx / |(dx, dy)|, cos ups = |(dx, dy)| / |(dx, dy, dz)|, ...): the same
    values to rounding, without four more libm calls. A vertical or zero vector, whose azimuth
    is atan2's convention, and one too long for its squares (about 1e154), take the trigonometric
    functions of the angles."""
    chi, ups = azimuth_elevation(dx, dy, dz)
    horizontal = math.sqrt(dx * dx + dy * dy)
    length = math.sqrt(horizontal * horizontal + dz * dz)
    if horizontal > 0.0 and 0.0 < length < math.inf:
        return chi, ups, (dx / horizontal, dy / horizontal, horizontal / length, -dz / length)
    return chi, ups, rotation_trig(chi, ups)


def rotate_zy(chi: float, ups: float, vec: tuple[float, float, float], xp: ModuleType = math
              ) -> tuple[float, float, float]:
    """R_z(chi) R_y(ups) vec, the rotation of eqs (5), (12): path or flow frame to {I}."""
    cc, sc, cu, su = xp.cos(chi), xp.sin(chi), xp.cos(ups), xp.sin(ups)
    x, y, z = vec
    xr = cu * x + su * z
    zr = -su * x + cu * z
    return cc * xr - sc * y, sc * xr + cc * y, zr


@compiled
def rotate_zy_transposed(trig: tuple[float, float, float, float], x: float, y: float,
                         z: float) -> tuple[float, float, float]:
    """(R_z(chi) R_y(ups))^T (x, y, z): {I} to path frame, as in eq (6); `trig` is
    `rotation_trig(chi, ups)`."""
    cc, sc, cu, su = trig
    xh = cc * x + sc * y
    yh = -sc * x + cc * y
    return cu * xh - su * z, yh, su * xh + cu * z
