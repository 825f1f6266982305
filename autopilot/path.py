"""Path segments: position p_P(w) and its derivative p_P'(w) along the path parameter w.

Guidance (eqs 4-10) needs only these two functions of w; the parameterisation is free because
eq (10) divides by |p_P'(w)|. Lines are parameterised by arc length, helices by the angle
travelled around the centre (rad). All positions are NED metres, z = depth (positive down).
Functions accept floats, or numpy arrays of w (pass `xp=numpy`).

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
from types import ModuleType
from typing import Protocol

from autopilot.kernel.geometry import azimuth_elevation

Vec3 = tuple[float, float, float]


#: The module a segment is evaluated with: `math` for floats, `numpy` for arrays of w.
Xp = ModuleType


def clamp_to_domain_start(w: float, maximum: Callable = max) -> float:
    """w clamped to >= 0, the start of every segment's domain (guard not in the paper, see
    the module docstring); element-wise for numpy arrays with `maximum=numpy.maximum`."""
    return maximum(w, 0.0)


class Segment(Protocol):
    """A path primitive with parameter domain [0, w_end] (w_end may be math.inf)."""

    @property
    def w_end(self) -> float: ...

    def position(self, w: float, xp: Xp = math) -> Vec3: ...

    def derivative(self, w: float, xp: Xp = math) -> Vec3: ...


@dataclass(frozen=True)
class Line:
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

    def position(self, w: float, xp: Xp = math) -> Vec3:
        dx, dy, dz = self.direction
        return (self.start[0] + w * dx, self.start[1] + w * dy, self.start[2] + w * dz)

    def distance_left(self, w: float) -> float:
        """Length of the line from parameter `w` to its end [m] (inf if it extends)."""
        return max(0.0, self.w_end - w)

    def derivative(self, w: float, xp: Xp = math) -> Vec3:
        dx, dy, dz = self.direction
        one = w * 0.0 + 1.0  # same shape as w
        return (dx * one, dy * one, dz * one)


@dataclass(frozen=True)
class Helix:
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

    def _angle(self, w: float) -> float:
        return self.start_angle + (w if self.clockwise else -w)

    def position(self, w: float, xp: Xp = math) -> Vec3:
        phi = self._angle(w)
        return (
            self.centre_x + self.radius * xp.cos(phi),
            self.centre_y + self.radius * xp.sin(phi),
            self.start_z + self.dz_per_rad * w,
        )

    def derivative(self, w: float, xp: Xp = math) -> Vec3:
        phi = self._angle(w)
        s = self.radius if self.clockwise else -self.radius
        return (-s * xp.sin(phi), s * xp.cos(phi), self.dz_per_rad + w * 0.0)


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
