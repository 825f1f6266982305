"""What each mode does, and its rules: one class per behaviour, as ArduPilot's modes are.

`MODE_CLASSES` maps each `Mode` to its class; the brain (autopilot/brain.py) makes one instance
when the vehicle enters a mode and steps it, armed and not recovering attitude, every control
period: `step(t, state, pilot, periods) -> (wrench, ControlOutput | None)`. A mode that follows a
path enters it (`enter`) at its first step, from where the vehicle is then, and flies it with the
paper's guidance (eqs 4-18) and fuzzy control (eqs 20-32) through `pilot.controller`.

- AUTO (`Auto`): fly the mission's legs (the pilot's mission progress); without a mission plan,
  keep position (a `hold_circle`) until one is started.
- ALT_HOLD, STABILIZE (`DepthHold`): keep depth and heading: a straight line from where the mode
  was entered, along the heading, at that depth (an underactuated AUV cannot hover).
- POSHOLD, GUIDED (`PositionHold`): keep position as an AUV can: a circle of `hold_radius` through
  the vehicle, turning towards its heading, at the current depth (or, once a mission ended with
  MIS_END_ACTION 0, its last helix, level at its final depth).
- SURFACE (`Surface`): climb along the heading at no more than `surface_climb` to depth 0, then
  stay there.
- MANUAL (`Manual`, pilot input only, as ArduSub): zero forces unless MANUAL_CONTROL is fresh:
  x -> tau_u, z (500 neutral) -> tau_q, r -> tau_r, each scaled to its saturation limit and
  saturated there (`manual_wrench`).

The rules are class attributes: `allows_arming` (every mode, as in ArduSub), `requires_mission`
(AUTO: `arming_refusal`), `holds_depth` / `surfaces` (where a failsafe may leave the vehicle) and
`controlled` (the mode flies a law, behind the attitude guard of autopilot/recovery.py; MANUAL
does not).
"""

from __future__ import annotations

from typing import ClassVar, Protocol

from autopilot.control import Controller, ControlOutput
from autopilot.kernel.limits import saturate_float
from autopilot.mission_plan import MissionPlan
from autopilot.modes import Mode
from autopilot.modes.paths import heading_line, hold_circle, surface_path
from autopilot.params import Gains
from autopilot.path import Helix, PathSequence
from link.wire import ZERO_WRENCH, VehicleState, Wrench

MANUAL_TIMEOUT = 1.0  # s of wall clock after which MANUAL_CONTROL input is stale

Stick = tuple[int, int, int]  # MANUAL_CONTROL x, z, r as sent (+-1000; z 0..1000, 500 neutral)
StepResult = tuple[Wrench, ControlOutput | None]  # a mode's forces this period, and the law's output


class Pilot(Protocol):
    """What a mode flies with: the controller, the hold geometry, the desired speed and, for AUTO,
    the mission progress (`autopilot.brain.MissionBrain` is the autopilot's pilot)."""

    controller: Controller
    hold_radius: float  # [m] radius of a position-holding circle
    surface_climb: float  # [rad] steepest climb to the surface
    plan: MissionPlan | None  # the mission being flown in AUTO, if any

    def speed_d(self) -> float:
        """The desired resultant speed U_d now [m/s]."""
        ...

    def stick(self) -> Stick | None:
        """The pilot's MANUAL_CONTROL input while it is fresh (MANUAL_TIMEOUT), else None."""
        ...

    def take_end_loiter(self) -> Helix | None:
        """The loiter left by a finished mission (MIS_END_ACTION 0), once; else None."""
        ...

    def fly_mission(self, t: float, state: VehicleState, periods: int) -> ControlOutput | None:
        """One step along the mission plan (its legs, holds and items reached)."""
        ...


def manual_wrench(stick: Stick | None, gains: Gains) -> Wrench:
    """MANUAL: the pilot's sticks scaled to LIM_TAU_* and saturated there; zero without input."""
    if stick is None:
        return ZERO_WRENCH
    x, z, r = stick
    # MANUAL_CONTROL axes are +-1000 (z 0..1000, 500 neutral) but int16 on the wire: scale,
    # then saturate, so no input can ask for more than LIM_TAU_*
    return Wrench(saturate_float(x / 1000.0, 1.0) * gains.tau_u_max,
                  saturate_float((z - 500) / 500.0, 1.0) * gains.tau_q_max,
                  saturate_float(r / 1000.0, 1.0) * gains.tau_r_max)


class FlightMode:
    """A mode's behaviour (`enter`, `step`) and its rules (class attributes, module docstring).

    One instance per entry into the mode: `path` is what it entered (None until its first step)."""

    allows_arming: ClassVar[bool] = True
    requires_mission: ClassVar[bool] = False
    holds_depth: ClassVar[bool] = False
    surfaces: ClassVar[bool] = False
    controlled: ClassVar[bool] = True

    def __init__(self, mode: Mode) -> None:
        self.mode = mode
        self.path: PathSequence | None = None

    def path_from(self, state: VehicleState, pilot: Pilot) -> PathSequence:
        """The path this mode flies, entered at `state`."""
        raise NotImplementedError(f"{type(self).__name__} flies no path")

    def enter(self, state: VehicleState, pilot: Pilot) -> None:
        """Start flying this mode's path from where the vehicle is."""
        self.path = self.path_from(state, pilot)
        pilot.controller.set_path(self.path)

    def step(self, t: float, state: VehicleState, pilot: Pilot, periods: int = 1) -> StepResult:
        """One control period: follow the path (entered now if it was not yet) at U_d."""
        if self.path is None:
            self.enter(state, pilot)
        out = pilot.controller.step(state, pilot.speed_d(), periods)
        return out.wrench, out


class Manual(FlightMode):
    """MANUAL: the pilot's sticks, nothing else (no law, no attitude recovery)."""

    controlled = False

    def step(self, t: float, state: VehicleState, pilot: Pilot, periods: int = 1) -> StepResult:
        return manual_wrench(pilot.stick(), pilot.controller.gains), None


class DepthHold(FlightMode):
    """ALT_HOLD, STABILIZE: a line along the heading at the depth the mode was entered at."""

    holds_depth = True

    def path_from(self, state: VehicleState, pilot: Pilot) -> PathSequence:
        return PathSequence((heading_line(state),))


class PositionHold(FlightMode):
    """POSHOLD, GUIDED: a level circle through the vehicle (or a finished mission's loiter)."""

    holds_depth = True

    def path_from(self, state: VehicleState, pilot: Pilot) -> PathSequence:
        return PathSequence((pilot.take_end_loiter() or hold_circle(state, pilot.hold_radius),))


class Surface(FlightMode):
    """SURFACE: climb along the heading, no steeper than `surface_climb`, then stay at depth 0."""

    surfaces = True

    def path_from(self, state: VehicleState, pilot: Pilot) -> PathSequence:
        return surface_path(state, pilot.surface_climb)


class Auto(FlightMode):
    """AUTO: the mission plan when there is one; until then, keep position on a circle."""

    requires_mission = True

    def path_from(self, state: VehicleState, pilot: Pilot) -> PathSequence:
        return PathSequence((hold_circle(state, pilot.hold_radius),))

    def step(self, t: float, state: VehicleState, pilot: Pilot, periods: int = 1) -> StepResult:
        if pilot.plan is None:
            return super().step(t, state, pilot, periods)
        out = pilot.fly_mission(t, state, periods)
        return (out.wrench if out is not None else ZERO_WRENCH), out


MODE_CLASSES: dict[Mode, type[FlightMode]] = {
    Mode.MANUAL: Manual,
    Mode.STABILIZE: DepthHold,
    Mode.ALT_HOLD: DepthHold,
    Mode.AUTO: Auto,
    Mode.GUIDED: PositionHold,
    Mode.SURFACE: Surface,
    Mode.POSHOLD: PositionHold,
}


def flight_mode(mode: Mode) -> FlightMode:
    """A fresh instance of `mode`'s class, not yet entered."""
    return MODE_CLASSES[mode](mode)


def arming_refusal(mode: Mode, has_mission: bool) -> str | None:
    """Why the vehicle may not arm in `mode` (`has_mission`: a mission with items to fly), or None.

    The mode's rules: `allows_arming`, and `requires_mission` (AUTO cannot arm without a mission)."""
    rules = MODE_CLASSES[mode]
    if not rules.allows_arming:
        return f"arming refused: {mode.value} does not allow arming"
    if rules.requires_mission and not has_mission:
        return f"arming refused: {mode.value} has no mission to fly; upload one first"
    return None
