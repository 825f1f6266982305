"""In-process closed loop: the autopilot's controller and the plant, no buses, no processes.

This is the reference every other way of running (lockstep over CAN, real time, batch) is
compared with. The controller samples the plant state every control period, the wrench is held
while the plant integrates with RK4 in between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control import SINGLE_INPUT, Controller
from autopilot.kernel.vehicle import TABLE7, VehicleParams
from autopilot.params import Gains
from autopilot.record import COLUMNS, record_row
from link.wire import VehicleState, Wrench, float32_round
from plant.node import published_values
from plant.plant import Plant
from tools.cases import Case


@dataclass(frozen=True)
class Run:
    """A recorded run: one numpy array per column of COLUMNS, sampled every control period."""

    case: str
    data: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def at(self, t: float) -> int:
        """Index of the sample nearest to time t [s]."""
        return int(np.argmin(np.abs(self.data["t"] - t)))


def simulate(case: Case, gains: Gains | None = None, controller: str = SINGLE_INPUT,
             control_period: float = 0.02, plant_step: float = 0.01,
             duration: float | None = None, vehicle: VehicleParams = TABLE7,
             disturbance_scale: float = 1.0, record: bool = True, wire_float32: bool = False,
             telemetry=None) -> Run:
    """Fly `case` in-process for `duration` [s] (default: the case's) and record every step.

    `wire_float32` passes the state and the wrench through exactly what the CAN frames do to
    them (psi wrapped, float32 rounding): the reference a lockstep run over CAN must match.
    `telemetry` is a `tools.recording.RerunTelemetry` ("inprocess" role), or the pair
    (autopilot, plant) the two processes would hold: every step is logged to it.
    """
    gains = gains or Gains()
    ctl = Controller(case.path, gains, control_period, vehicle, controller)
    plant = Plant(case.initial, vehicle, case.profile, plant_step,
                  disturbance_scale=disturbance_scale)
    steps = round((case.duration if duration is None else duration) / control_period)
    pilot, truth = (telemetry, telemetry) if telemetry is None or not isinstance(telemetry, tuple) else telemetry
    if pilot is not None:
        pilot.log_path(case.path, extent=gains.speed * steps * control_period * 1.05 + 50.0)
        pilot.mode(0.0, "AUTO")
        pilot.event(0.0, f"{case.name}: path following starts on segment 0")
    rows = []
    for k in range(steps + 1):
        t = k * control_period
        sample = VehicleState(*float32_round(published_values(plant.state))) if wire_float32 else plant.state
        out = ctl.step(sample)
        if record:
            rows.append(record_row(t, sample, out, ctl.path, gains.speed))
        if pilot is not None:
            pilot.autopilot_step(t, out, gains.speed, sample)
            truth.plant_step(t, plant.state, out.wrench, plant.disturbance(t))
            if out.path_index != ctl.state.path_index:
                pilot.event(t, f"segment {out.path_index} complete")
        if k < steps:
            plant.advance(Wrench(*float32_round(out.wrench)) if wire_float32 else out.wrench, control_period)
    if pilot is not None:
        pilot.flush()
        truth.flush()
    array = np.array(rows, dtype=float).reshape(-1, len(COLUMNS))
    return Run(case.name, {name: array[:, i] for i, name in enumerate(COLUMNS)})
