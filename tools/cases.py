"""The paper's two cases of section 4 (initial state, path, disturbance), as data."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from autopilot.path import Helix, Line, PathSequence
from autopilot.scenario import path_from_dicts, path_to_dicts
from link.wire import VehicleState
from plant.disturbance import Profile, SineProfile, StepProfile
from plant.environment import PAPER, Environment
from plant.scenario import PlantSetup

#: Angular rate 0.2618 rad per unit of w and climb 0.5 m per unit of w (section 4.2).
PAPER_HELIX_RATE = 0.2618
PAPER_HELIX_CLIMB = 0.5


@dataclass(frozen=True)
class Case:
    name: str
    path: PathSequence
    initial: VehicleState
    profile: Profile
    duration: float


def line_case() -> Case:
    """Section 4.1: x_P = w, y_P = 10, z_P = 50; start [5, 15, 55, 0, 0], [3, 0, 0, 0, 0];
    d(t) = 1 on [0, 60] s."""
    path = PathSequence((Line((0.0, 10.0, 50.0), (1.0, 10.0, 50.0), extend=True),))
    initial = VehicleState(5.0, 15.0, 55.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 0.0)
    return Case("line", path, initial, StepProfile(0.0, 60.0), 150.0)


def paper_helix() -> Helix:
    """Section 4.2: x_P = 80 cos(0.2618 w), y_P = 80 sin(0.2618 w), z_P = 50 - 0.5 w, as a
    helix parameterised by angle: 80 m radius, clockwise, climbing 0.5 / 0.2618 m per rad."""
    return Helix(0.0, 0.0, 80.0, True, 0.0, 50.0, -PAPER_HELIX_CLIMB / PAPER_HELIX_RATE)


def helix_case() -> Case:
    """Section 4.2: start [90, -5, 55, 0, 3 pi / 4], [3, 0, 0, 0, 0]; d(t) = 1 + 0.1 sin(0.2 t)."""
    initial = VehicleState(90.0, -5.0, 55.0, 0.0, 3.0 * math.pi / 4.0, 3.0, 0.0, 0.0, 0.0, 0.0)
    return Case("helix", PathSequence((paper_helix(),)), initial, SineProfile(1.0, 0.1, 0.2), 300.0)


CASES = {"line": line_case, "helix": helix_case}


def case_to_scenario(case: Case, control_period: float = 0.02, rk4_step: float = 0.01,
                     disturbance_scale: float = 1.0, environment: Environment = PAPER) -> dict[str, Any]:
    """The JSON scenario both processes read: the plant's part and the autopilot's path.
    `environment` (`plant.environment`) replaces the case's disturbance unless it is PAPER."""
    plant = PlantSetup(case.initial, case.profile, disturbance_scale, rk4_step, environment=environment)
    return {"name": case.name, "duration": case.duration, "control_period": control_period,
            "plant": plant.to_dict(), "path": path_to_dicts(case.path)}


def load_scenario(path: Path) -> dict[str, Any]:
    """A scenario file, or the name of a paper case ("helix", "line")."""
    if str(path) in CASES:
        return case_to_scenario(CASES[str(path)]())
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"scenario file {path} does not exist (or name a case: {sorted(CASES)})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"scenario file {path} is not valid JSON: {exc}") from None
    check_scenario(data, f"scenario file {path}")
    return data


def check_scenario(data: Any, source: str) -> None:
    """ValueError in one line naming the entry when the processes could not read `data` (checked
    before any of them starts): an object whose "plant" and "path", where present, are what
    `PlantSetup.from_dict` and `path_from_dicts` read."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: must hold a JSON object, got {type(data).__name__}")
    if "plant" in data:
        try:
            PlantSetup.from_dict(data["plant"])
        except (ValueError, TypeError) as exc:
            raise ValueError(f"{source}: \"plant\": {exc}") from None
    if "path" in data:
        try:
            path_from_dicts(data["path"])
        except (ValueError, TypeError, KeyError) as exc:
            raise ValueError(f"{source}: \"path\": {exc}") from None
