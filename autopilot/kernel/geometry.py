"""Rotations and angles shared by guidance and control (docs/paper-notes.md "Frames and signs").

R_z(a) = [[c,-s,0],[s,c,0],[0,0,1]], R_y(a) = [[c,0,s],[0,1,0],[-s,0,c]] in NED.
Functions take floats, or numpy arrays with `xp=ARRAY` (`autopilot.kernel.elementwise`) or `xp=numpy`.
"""

from __future__ import annotations

import math
from types import ModuleType

from autopilot.kernel.elementwise import SCALAR, Elementary

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi]; works element-wise on numpy arrays."""
    return math.pi - (math.pi - angle) % TWO_PI


def azimuth_elevation(dx: float, dy: float, dz: float,
                      xp: type[Elementary] | ModuleType = SCALAR) -> tuple[float, float]:
    """Eqs (4) and (19): azimuth chi = atan2(dy, dx), elevation ups = atan(-dz / sqrt(dx^2+dy^2)).

    (dx, dy, dz) is a NED velocity or path tangent; ups > 0 climbs (depth decreasing).
    Returns radians.
    """
    return xp.atan2(dy, dx), xp.atan2(-dz, xp.sqrt(dx * dx + dy * dy))


def rotate_zy(chi: float, ups: float, vec: tuple[float, float, float], xp: type[Elementary] | ModuleType = SCALAR
              ) -> tuple[float, float, float]:
    """R_z(chi) R_y(ups) vec, the rotation of eqs (5), (12): path or flow frame to {I}."""
    cc, sc, cu, su = xp.cos(chi), xp.sin(chi), xp.cos(ups), xp.sin(ups)
    x, y, z = vec
    xr = cu * x + su * z
    zr = -su * x + cu * z
    return cc * xr - sc * y, sc * xr + cc * y, zr


def rotate_zy_transposed(chi: float, ups: float, vec: tuple[float, float, float],
                         xp: type[Elementary] | ModuleType = SCALAR) -> tuple[float, float, float]:
    """(R_z(chi) R_y(ups))^T vec: {I} to path frame, as in eq (6)."""
    cc, sc, cu, su = xp.cos(chi), xp.sin(chi), xp.cos(ups), xp.sin(ups)
    x, y, z = vec
    xh = cc * x + sc * y
    yh = -sc * x + cc * y
    return cu * xh - su * z, yh, su * xh + cu * z
