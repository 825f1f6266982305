"""Rotations and angles shared by guidance and control (docs/paper-notes.md "Frames and signs").

R_z(a) = [[c,-s,0],[s,c,0],[0,0,1]], R_y(a) = [[c,0,s],[0,1,0],[-s,0,c]] in NED.
`wrap_angle`, `azimuth_elevation` and `rotate_zy_transposed` are compiled (`autopilot.kernel.compiled`):
the control step calls them; `wrap_angle` also takes a numpy array (element-wise). `rotate_zy` draws paths and
vehicles for telemetry: floats, or numpy arrays with `xp=numpy`.
"""

from __future__ import annotations

import math
from types import ModuleType

from autopilot.kernel.compiled import compiled

TWO_PI = 2.0 * math.pi


@compiled
def wrap_angle(angle: float) -> float:
    """Angle [rad] wrapped to (-pi, pi]; works element-wise on numpy arrays."""
    return math.pi - (math.pi - angle) % TWO_PI


@compiled
def azimuth_elevation(dx: float, dy: float, dz: float) -> tuple[float, float]:
    """Eqs (4) and (19): azimuth chi = atan2(dy, dx), elevation ups = atan(-dz / sqrt(dx^2+dy^2)).

    (dx, dy, dz) is a NED velocity or path tangent; ups > 0 climbs (depth decreasing).
    Returns radians.
    """
    return math.atan2(dy, dx), math.atan2(-dz, math.sqrt(dx * dx + dy * dy))


def rotate_zy(chi: float, ups: float, vec: tuple[float, float, float], xp: ModuleType = math
              ) -> tuple[float, float, float]:
    """R_z(chi) R_y(ups) vec, the rotation of eqs (5), (12): path or flow frame to {I}."""
    cc, sc, cu, su = xp.cos(chi), xp.sin(chi), xp.cos(ups), xp.sin(ups)
    x, y, z = vec
    xr = cu * x + su * z
    zr = -su * x + cu * z
    return cc * xr - sc * y, sc * xr + cc * y, zr


@compiled
def rotate_zy_transposed(chi: float, ups: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(R_z(chi) R_y(ups))^T (x, y, z): {I} to path frame, as in eq (6)."""
    cc, sc, cu, su = math.cos(chi), math.sin(chi), math.cos(ups), math.sin(ups)
    xh = cc * x + sc * y
    yh = -sc * x + cc * y
    return cu * xh - su * z, yh, su * xh + cu * z
