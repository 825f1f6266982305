"""Path segments: position p_P(w) and its derivative p_P'(w) along the path parameter w.

Guidance (eqs 4-10) needs only these two functions of w; the parameterisation is free because
eq (10) divides by |p_P'(w)|. Lines are parameterised by arc length, helices by the angle
travelled around the centre (rad). All positions are NED metres, z = depth (positive down).

Both are one compiled function of the segment's kind, its coefficients and w (`segment_point`,
`autopilot.kernel.compiled`): a segment's `position`, `derivative` and `point_and_tangent` call it
for one w, `segment_points` in a compiled loop for an array of w (a batch of vehicles, the
telemetry's drawing), so each value is the same bits either way.

Guard not in the paper: the path parameter never goes below its segment's domain start
(`clamp_to_domain_start`, applied by `PathSequence.advance`). Eq (10)'s rate
w_dot = (U_d cos chi_r cos ups_r + k_x x_e) / |p_P'| is negative once k_x x_e < -U_d cos chi_r
cos ups_r, i.e. when the vehicle is far behind the virtual target; w would then run back
along the segment's extension before its start (above the surface on a steep dive, behind
the vehicle for a waypoint behind it). Clamped, the target waits at the segment's start
until the vehicle catches up. The paper's two cases never reach the clamp (w increases
throughout), so they are unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from autopilot.kernel.compiled import compiled
from autopilot.kernel.geometry import azimuth_elevation

Vec3 = tuple[float, float, float]
#: A segment's coefficients: a line's (start, direction, 0), a helix's (centre_x, centre_y,
#: radius, +1 clockwise / -1, start_angle, start_z, dz_per_rad).
Coefficients = tuple[float, float, float, float, float, float, float]
LINE, HELIX = 0, 1


@compiled
def segment_point(kind: int, c: Coefficients, w: float) -> tuple[float, float, float, float, float, float]:
    """p_P(w) and p_P'(w) of a line (kind LINE: p = start + w direction) or a helix (kind HELIX:
    phi = start_angle + s w, p = (cx + R cos phi, cy + R sin phi, start_z + dz_per_rad w),
    p' = (-s R sin phi, s R cos phi, dz_per_rad)), as (x, y, z, x', y', z')."""
    if kind == LINE:
        one = w * 0.0 + 1.0
        return (c[0] + w * c[3], c[1] + w * c[4], c[2] + w * c[5], c[3] * one, c[4] * one, c[5] * one)
    cx, cy, radius, sign, start_angle, start_z, dz_per_rad = c
    phi = start_angle + sign * w
    s = sign * radius
    return (cx + radius * math.cos(phi), cy + radius * math.sin(phi), start_z + dz_per_rad * w,
            -s * math.sin(phi), s * math.cos(phi), dz_per_rad + w * 0.0)


@compiled
def segment_points(kind: int, c: Coefficients, w: np.ndarray, out: np.ndarray) -> None:
    """`segment_point` at each w[i], into out[:, i] (six rows: the position, then the tangent)."""
    for i in range(w.shape[0]):
        values = segment_point(kind, c, w[i])
        for k in range(6):
            out[k, i] = values[k]


def clamp_to_domain_start(w: float, maximum: Callable = max) -> float:
    """w clamped to >= 0, the start of every segment's domain (guard not in the paper, see
    the module docstring); element-wise for numpy arrays with `maximum=numpy.maximum`."""
    return maximum(w, 0.0)


class Segment(Protocol):
    """A path primitive with parameter domain [0, w_end] (w_end may be math.inf)."""

    kind: int
    coefficients: Coefficients

    @property
    def w_end(self) -> float: ...

    def position(self, w: float) -> Vec3: ...

    def derivative(self, w: float) -> Vec3: ...

    def point_and_tangent(self, w: float) -> tuple[float, float, float, float, float, float]: ...


class _Evaluated:
    """The evaluation every segment shares: its `kind` and `coefficients` through `segment_point`."""

    kind: int
    coefficients: Coefficients

    def point_and_tangent(self, w: float) -> tuple[float, float, float, float, float, float]:
        """(x, y, z) of p_P(w) and (x', y', z') of p_P'(w)."""
        return segment_point(self.kind, self.coefficients, float(w))

    def position(self, w: float) -> Vec3:
        return self.point_and_tangent(w)[:3]

    def derivative(self, w: float) -> Vec3:
        return self.point_and_tangent(w)[3:]

    def points(self, w: np.ndarray) -> np.ndarray:
        """p_P and p_P' at each element of the array `w`: rows x, y, z, x', y', z'."""
        w = np.ascontiguousarray(w, dtype=float)
        out = np.empty((6, w.shape[0]))
        segment_points(self.kind, self.coefficients, w, out)
        return out


@dataclass(frozen=True)
class Line(_Evaluated):
    """Straight segment from `start` to `end` (NED m); w is arc length from `start` [m].

    With `extend=True` the line continues past `end` (w_end = inf), as the paper's line case.
    """

    start: Vec3
    end: Vec3
    extend: bool = False

    def __post_init__(self) -> None:
        if not all(math.isfinite(c) for c in (*self.start, *self.end)):
            raise ValueError(f"line endpoints must be finite: {self.start} -> {self.end}")
        if self.length < 1e-9:
            raise ValueError(f"line from {self.start} to {self.end} has zero length")
        object.__setattr__(self, "coefficients", (*map(float, self.start), *self.direction, 0.0))

    kind = LINE

    @property
    def length(self) -> float:
        return math.dist(self.start, self.end)

    @property
    def w_end(self) -> float:
        return math.inf if self.extend else self.length

    @property
    def direction(self) -> Vec3:
        n = self.length
        return (
            (self.end[0] - self.start[0]) / n,
            (self.end[1] - self.start[1]) / n,
            (self.end[2] - self.start[2]) / n,
        )

    def distance_left(self, w: float) -> float:
        """Length of the line from parameter `w` to its end [m] (inf if it extends)."""
        return max(0.0, self.w_end - w)



@dataclass(frozen=True)
class Helix(_Evaluated):
    """Constant-pitch helix around a vertical axis through (centre_x, centre_y).

    Angle phi(w) = start_angle + s w, with s = +1 clockwise seen from above (north towards
    east in NED) and s = -1 counter-clockwise; w >= 0 is the angle travelled [rad].
    p_P(w) = (cx + R cos(phi), cy + R sin(phi), start_z + dz_per_rad w). A climbing helix has
    dz_per_rad < 0 (depth decreases). `turns` bounds w to 2 pi turns (math.inf: endless).
    The paper's case (section 4.2) is Helix(0, 0, 80, True, 0, 50, -0.5 / 0.2618).
    """

    centre_x: float
    centre_y: float
    radius: float
    clockwise: bool
    start_angle: float
    start_z: float
    dz_per_rad: float
    turns: float = math.inf

    def __post_init__(self) -> None:
        values = (self.centre_x, self.centre_y, self.radius, self.start_angle, self.start_z,
                  self.dz_per_rad)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"helix parameters must be finite: {values}")
        if self.radius <= 0.0:
            raise ValueError(f"helix radius must be > 0 m, got {self.radius}")
        if not self.turns > 0.0:
            raise ValueError(f"helix turns must be > 0, got {self.turns}")
        object.__setattr__(self, "coefficients", (
            float(self.centre_x), float(self.centre_y), float(self.radius), 1.0 if self.clockwise else -1.0,
            float(self.start_angle), float(self.start_z), float(self.dz_per_rad)))

    kind = HELIX

    @property
    def w_end(self) -> float:
        return 2.0 * math.pi * self.turns

    @property
    def end_z(self) -> float:
        return self.start_z + self.dz_per_rad * self.w_end

    def distance_left(self, w: float) -> float:
        """Length of the helix from parameter `w` [rad] to its end [m]: |p_P'| is constant,
        sqrt(R^2 + dz_per_rad^2) per radian (inf if endless)."""
        return max(0.0, self.w_end - w) * math.hypot(self.radius, self.dz_per_rad)


@dataclass(frozen=True)
class PathSequence:
    """Segments flown one after the other; the hand-over happens when w reaches w_end.

    The parameter restarts at 0 on the next segment (mission paths are built so that each
    segment starts where the previous one ends, so the virtual target does not jump).
    """

    segments: tuple[Segment, ...]

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a path needs at least one segment")

    def advance(self, index: int, w: float) -> tuple[int, float]:
        """(segment index, w) after hand-overs for a parameter that may have passed w_end.

        A parameter below 0 (eq (10)'s rate was negative) is clamped to 0, the segment's
        domain start: the virtual target never runs back off the path (module docstring).
        """
        w = clamp_to_domain_start(w)
        while index < len(self.segments) - 1 and w >= self.segments[index].w_end:
            w -= self.segments[index].w_end
            index += 1
        return index, w

    def finished(self, index: int, w: float) -> bool:
        """True once the last segment's parameter has reached its end."""
        return index == len(self.segments) - 1 and w >= self.segments[index].w_end


def path_elevation(segment: Line | Helix) -> float:
    """|ups_P| [rad], eq (4), of a line or helix: its steepness, constant along either
    (atan(|dz| / horizontal length) for a line, atan(|dz_per_rad| / R) for a helix)."""
    return abs(azimuth_elevation(*segment.derivative(0.0))[1])
