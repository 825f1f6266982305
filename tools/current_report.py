"""The paper's helix flown in-process in a chosen water: off-track error after the approach.

`python -m tools.current_report` flies the helix case (section 4.2, single-input controller,
default gains) in the paper's disturbance, in calm water and in a 0.5 m/s current to the east
(constant, and with the Gauss-Markov variation of `plant.environment`), and prints the off-track
error's maximum and RMS from t = 60 s to the end: the figures of docs/environment.md.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from autopilot.control import SINGLE_INPUT, Controller
from autopilot.kernel.vehicle import TABLE7
from autopilot.params import Gains
from plant.environment import CALM, PAPER, Environment, OceanCurrent
from plant.plant import Plant
from tools.cases import Case, helix_case

#: The waters of the report: name -> environment.
WATERS: dict[str, Environment] = {
    "paper disturbance": PAPER,
    "calm water": CALM,
    "0.5 m/s east, steady": OceanCurrent((0.0, 0.5, 0.0), 0.0),
    "0.5 m/s east, Gauss-Markov 0.05 m/s, 60 s": OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 1),
    "1.0 m/s east, steady": OceanCurrent((0.0, 1.0, 0.0), 0.0),
    "1.5 m/s east, steady": OceanCurrent((0.0, 1.5, 0.0), 0.0),
}


@dataclass(frozen=True)
class OffTrack:
    """Off-track error sqrt(x_e^2 + y_e^2 + z_e^2) [m] from `t_from` [s] to the end."""

    t_from: float
    max: float
    rms: float
    final: float


def fly(case: Case, environment: Environment, duration: float | None = None, control_period: float = 0.02,
        plant_step: float = 0.01, gains: Gains | None = None, t_from: float = 60.0) -> OffTrack:
    """Fly `case` as `tools.simulate.simulate` does (same controller, same plant) in `environment`."""
    gains = gains or Gains()
    ctl = Controller(case.path, gains, control_period, TABLE7, SINGLE_INPUT)
    plant = Plant(case.initial, TABLE7, case.profile, plant_step, environment=environment)
    steps = round((case.duration if duration is None else duration) / control_period)
    errors = []
    for k in range(steps + 1):
        out = ctl.step(plant.state)
        g = out.guidance
        if k * control_period >= t_from - 1e-9:
            errors.append(math.sqrt(g.x_e * g.x_e + g.y_e * g.y_e + g.z_e * g.z_e))
        if k < steps:
            plant.advance(out.wrench, control_period)
    e = np.array(errors)
    return OffTrack(t_from, float(e.max()), float(np.sqrt(np.mean(e * e))), float(e[-1]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="current_report", description=__doc__)
    p.add_argument("--duration", type=float, default=None, help="[s] (default: the helix case's 300 s)")
    args = p.parse_args(argv)
    case = helix_case()
    print("| water | off-track max [m] | off-track RMS [m] | final [m] |")
    print("|---|---|---|---|")
    for name, env in WATERS.items():
        r = fly(case, env, args.duration)
        print(f"| {name} | {r.max:.3f} | {r.rms:.3f} | {r.final:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
