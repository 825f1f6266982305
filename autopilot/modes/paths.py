"""The paths the hold modes fly with the paper's guidance (eqs 4-18) and control (eqs 20-32).

An underactuated AUV cannot hover: it keeps depth and heading by following a straight line from
where it is (`heading_line`), keeps position by circling through where it is (`hold_circle`),
climbs to the surface along its heading (`surface_path`), and at the end of a mission loiters on
the last helix, level at its final depth (`end_loiter`). Pure functions of the vehicle's state.
"""

from __future__ import annotations

import math

from autopilot.path import Helix, Line, PathSequence, Segment
from link.wire import VehicleState

SURFACE_DEPTH = 0.5  # m: at or above this depth the vehicle is at the surface (surface_path)


def hold_circle(state: VehicleState, radius: float) -> Helix:
    """A level circle through the vehicle, tangent to its heading, turning clockwise."""
    # centre to the right of the heading; the vehicle sits at angle psi - pi/2 seen from it
    cx = state.x + radius * math.cos(state.psi + math.pi / 2)
    cy = state.y + radius * math.sin(state.psi + math.pi / 2)
    return Helix(cx, cy, radius, True, state.psi - math.pi / 2, state.z, 0.0)


def heading_line(state: VehicleState, depth: float | None = None, length: float = 1000.0) -> Line:
    """A line from the vehicle along its heading at `depth` (default: its own), extended."""
    z = state.z if depth is None else depth
    start = (state.x, state.y, z)
    end = (state.x + length * math.cos(state.psi), state.y + length * math.sin(state.psi), z)
    return Line(start, end, extend=True)


def surface_path(state: VehicleState, max_climb: float) -> PathSequence:
    """Climb along the heading at most `max_climb` [rad] to depth 0, then stay at the surface."""
    if state.z <= SURFACE_DEPTH:
        return PathSequence((heading_line(state, 0.0),))
    run = state.z / math.tan(max_climb)
    top = (state.x + run * math.cos(state.psi), state.y + run * math.sin(state.psi), 0.0)
    climb = Line((state.x, state.y, state.z), top)
    level = Line(top, (top[0] + 1000.0 * math.cos(state.psi), top[1] + 1000.0 * math.sin(state.psi), 0.0),
                 extend=True)
    return PathSequence((climb, level))


def end_loiter(last: Segment | None) -> Helix | None:
    """The level circle of the last helix of a mission, at its final depth, entered where the
    helix ends (MIS_END_ACTION 0); None when the mission did not end on a helix."""
    if not isinstance(last, Helix):
        return None
    phi_end = last.start_angle + (last.w_end if last.clockwise else -last.w_end)
    return Helix(last.centre_x, last.centre_y, last.radius, last.clockwise, phi_end, last.end_z, 0.0)
