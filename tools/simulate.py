"""In-process closed loop: the autopilot's controller and the plant, no buses, no processes.

This is the reference every other way of running (lockstep over CAN, real time) is compared
with. The controller samples the plant state every control period, the wrench is held while the
plant integrates with RK4 in between.

One vehicle (`vehicles=None`) runs on floats and records every column of `COLUMNS`. With
`vehicles=N` the same loop flies N vehicles at once through the very same compiled equations
(`Controller(batch=N)`, `Plant(vehicles=N)`: compiled loops over the vehicles,
`autopilot.kernel.compiled`): each state element, each gain that varies (`batch_gains`) and
the disturbance scale are then arrays of shape (N,), and per step it records, for each vehicle,
the signals the figures of `tools.metrics` need (`PATH_SIGNALS`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from autopilot.control import SINGLE_INPUT, Controller, ControlOutput
from autopilot.kernel.vehicle import TABLE7, VehicleParams
from autopilot.params import Gains
from autopilot.record import COLUMNS, DERIVED_SIGNALS, path_signals_batch, step_row
from link.wire import VehicleState, Wrench, float32_round
from plant.node import published_values
from plant.plant import Plant
from tools.cases import Case

#: The columns a batch records per step and vehicle: the response criteria's and the steady figures'.
PATH_SIGNALS = ("off_track", "ups", "ups_p", "elevation_error", "azimuth_error", "speed")


@dataclass(frozen=True)
class Run:
    """A recorded run: one numpy array per column, sampled every control period. One vehicle:
    every column of COLUMNS, of shape (steps + 1,). A batch of N: t of shape (steps + 1,) and
    PATH_SIGNALS of shape (steps + 1, N), one column per vehicle (`vehicle(i)`)."""

    case: str
    data: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[name]

    def at(self, t: float) -> int:
        """Index of the sample nearest to time t [s]."""
        return int(np.argmin(np.abs(self.data["t"] - t)))

    @property
    def vehicles(self) -> int | None:
        """N for a batch of N vehicles, None for one vehicle."""
        signal = self.data["off_track"]
        return signal.shape[1] if signal.ndim == 2 else None

    def vehicle(self, i: int) -> Run:
        """Vehicle `i` of a batch as a one-vehicle Run of the columns the batch records."""
        return Run(self.case, {name: v if v.ndim == 1 else v[:, i] for name, v in self.data.items()})


def batch_gains(n: int, base: Gains | None = None, **varying: np.ndarray) -> Gains:
    """Gains whose named fields (Gains field names, e.g. sigma=..., lam=...) are arrays of N."""
    arrays = {k: np.broadcast_to(np.asarray(v, dtype=float), (n,)).copy() for k, v in varying.items()}
    return replace(base or Gains(), **arrays)


class _Columns:
    """Every column of COLUMNS of one vehicle, one `step_row` per step (the record the nodes build)."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, ...]] = []

    def add(self, k: int, t: float, sample: VehicleState, out: ControlOutput) -> tuple[float, ...]:
        row = step_row(t, sample, out)
        self.rows.append(row)
        return row

    def data(self, t: np.ndarray) -> dict[str, np.ndarray]:
        array = np.array(self.rows, dtype=float).reshape(-1, len(COLUMNS))
        return {name: array[:, i] for i, name in enumerate(COLUMNS)}


class _PathSignals:
    """PATH_SIGNALS of N vehicles, one row of N per step (`rows` of them)."""

    def __init__(self, rows: int, vehicles: int) -> None:
        self.signals = {name: np.empty((rows, vehicles)) for name in PATH_SIGNALS}

    def add(self, k: int, t: float, sample: VehicleState, out: ControlOutput) -> None:
        g, s = out.guidance, self.signals
        derived = np.empty((len(DERIVED_SIGNALS), len(g.x_e)))
        path_signals_batch(sample.theta, sample.psi, sample.u, sample.v, sample.w, g.x_e, g.y_e, g.z_e, g.chi_p,
                           g.ups_p, derived)                                          # as one vehicle's record
        for name, values in zip(DERIVED_SIGNALS, derived):
            if name in s:
                s[name][k] = values
        s["ups_p"][k] = g.ups_p
        s["speed"][k] = g.speed

    def data(self, t: np.ndarray) -> dict[str, np.ndarray]:
        return {"t": t[:len(self.signals["speed"])], **self.signals}


def _log_start(pilot, case: Case, gains: Gains, length: float) -> None:
    pilot.log_path(case.path, extent=gains.speed * length * 1.05 + 50.0)
    pilot.mode(0.0, "AUTO")
    pilot.event(0.0, f"{case.name}: path following starts on segment 0")


def simulate(case: Case, gains: Gains | None = None, controller: str = SINGLE_INPUT,
             control_period: float = 0.02, plant_step: float = 0.01,
             duration: float | None = None, vehicle: VehicleParams = TABLE7,
             disturbance_scale: float | np.ndarray = 1.0, record: bool = True, wire_float32: bool = False,
             telemetry=None, vehicles: int | None = None, initial: VehicleState | None = None) -> Run:
    """Fly `case` in-process for `duration` [s] (default: the case's) from `initial` (default: the
    case's) and record every step; `vehicles=N` flies N at once (module docstring), `initial`
    elements, gains and `disturbance_scale` may then be arrays of N.

    `wire_float32` passes the state and the wrench through exactly what the CAN frames do to
    them (psi wrapped, float32 rounding): the reference a lockstep run over CAN must match.
    `telemetry` is a `tools.recording.RerunTelemetry` ("inprocess" role), or the pair
    (autopilot, plant) the two processes would hold: every step is logged to it (one vehicle).
    """
    if vehicles is not None and (wire_float32 or telemetry is not None):
        raise ValueError("a batch of vehicles runs without wire_float32 and telemetry")
    gains = gains or Gains()
    ctl = Controller(case.path, gains, control_period, vehicle, controller, batch=vehicles)
    plant = Plant(initial or case.initial, vehicle, case.profile, plant_step,
                  disturbance_scale=disturbance_scale, vehicles=vehicles)
    steps = round((case.duration if duration is None else duration) / control_period)
    pilot, truth = (telemetry, telemetry) if telemetry is None or not isinstance(telemetry, tuple) else telemetry
    if pilot is not None:
        _log_start(pilot, case, gains, steps * control_period)
    recorder = (_Columns() if vehicles is None
                else _PathSignals(steps + 1 if record else 0, vehicles))
    for k in range(steps + 1):
        t = k * control_period
        sample = VehicleState(*float32_round(published_values(plant.state))) if wire_float32 else plant.state
        out = ctl.step(sample)
        row = recorder.add(k, t, sample, out) if record else None
        if pilot is not None:
            if row is not None:  # the step's record, built once, for the run and for Rerun
                pilot.record(row)
            else:
                pilot.autopilot_step(t, out, gains.speed, sample)
            truth.plant_step(t, plant.state, out.wrench, plant.disturbance(t))
            if out.path_index != ctl.state.path_index:
                pilot.event(t, f"segment {out.path_index} complete")
        if k < steps:
            plant.advance(Wrench(*float32_round(out.wrench)) if wire_float32 else out.wrench, control_period)
    if pilot is not None:
        pilot.flush()
        truth.flush()
    return Run(case.name, recorder.data(np.arange(steps + 1) * control_period))
