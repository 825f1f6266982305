"""The discrete controller: guidance, the three fuzzy channels and the law of eqs (20)-(26) at a
fixed control period on sampled state, for one vehicle or a batch.

The maths of a step is one compiled function (`autopilot.law.control_law`; a batch is a compiled
loop calling it per vehicle, `control_law_batch`). `Controller` is the Python side around it: the
table of a row per vehicle the compiled step reads and updates (memory, then the constants that
`set_gains` rebuilds), the path (the virtual target's position and hand-overs), missed samples,
and the `ControlOutput` the rest of the autopilot reads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from autopilot.fuzzy import FuzzySurface, fuzzy_surface, surface_row
from autopilot.guidance import Guidance
from autopilot.kernel.vehicle import TABLE7, VehicleParams, vehicle_rows
from autopilot.law import (
    BATCH_ROWS,
    GAIN_ORDER,
    GAINS_AT,
    GUIDANCE_ROWS,
    INTEGRALS,
    MEMORY_SIZE,
    RATES,
    STARTED,
    TABLE_SIZE,
    WRENCH_ROW,
    control_law,
    control_law_batch,
    filter_coefficients,
    vehicle_constants,
)
from autopilot.params import Gains
from autopilot.path import PathSequence, clamp_to_domain_start
from link.wire import ZERO_WRENCH, VehicleState, Wrench

SINGLE_INPUT = "single"
DOUBLE_INPUT = "double"

_new_tuple = tuple.__new__  # _new_tuple(ControlOutput, fields) is ControlOutput(*fields) without a Python call

NAN_GUIDANCE = Guidance(*(math.nan,) * len(Guidance._fields))


class ControlOutput(NamedTuple):
    """Everything one control step decided: guidance, law signals and the wrench, with the
    desired resultant speed U_d it used, the path it followed (the virtual target was at
    `path_index`, `w` of it) and the mission item it flew (-1: none). The record of a step
    (`autopilot.record.record_row`) and the MAVLink telemetry read these, never a value
    worked out again elsewhere. For a batch every float field is an array of its vehicles."""

    guidance: Guidance
    path_index: int
    w: float
    e_theta: float
    e_psi: float
    q_d: float
    r_d: float
    e_u: float
    e_q: float
    e_r: float
    d_u: float
    d_q: float
    d_r: float
    f_u: float
    f_q: float
    f_r: float
    wrench: Wrench
    speed_d: float = math.nan
    path: PathSequence | None = None
    item: int = -1


@dataclass(slots=True)
class ControllerState:
    """Mutable state of the discrete controller: the path position, kept here, and the table
    `control_law` reads and updates, a row of TABLE_SIZE per vehicle whose first MEMORY_SIZE
    columns are the memory (`memory`, see STARTED .. LAW_COUNT; the rest are the vehicle's gains,
    surface and model, `autopilot.law`); `vehicles` is None for one vehicle (one row, read as
    floats) or N for a batch (arrays of N)."""

    path_index: int = 0
    w: float | np.ndarray = 0.0
    vehicles: int | None = None
    table: np.ndarray = field(default_factory=lambda: np.zeros((1, TABLE_SIZE)))

    @property
    def memory(self) -> np.ndarray:
        """The memory columns of the table (a view: writing it writes the table)."""
        return self.table[:, :MEMORY_SIZE]

    def _column(self, index: int) -> float | np.ndarray:
        column = self.memory[:, index]
        return float(column[0]) if self.vehicles is None else column

    def restart_filters(self) -> None:
        """The next sample starts the derivative filters and the held-law prediction afresh."""
        self.memory[:, STARTED] = 0.0

    @property
    def rates(self) -> np.ndarray:
        """The filtered derivatives of the FILTERED signals (one row per vehicle of a batch)."""
        rates = self.memory[:, RATES:INTEGRALS]
        return rates[0] if self.vehicles is None else rates

    @property
    def integral_u(self) -> float | np.ndarray:
        return self._column(INTEGRALS)

    @property
    def integral_q(self) -> float | np.ndarray:
        return self._column(INTEGRALS + 1)

    @property
    def integral_r(self) -> float | np.ndarray:
        return self._column(INTEGRALS + 2)


def _batch_columns(values: tuple, n: int) -> list[np.ndarray]:
    """Each of `values` as an array of n floats: an array of n as it is (a column of the plant's
    (N, 10) states is read where it is, strided), a float repeated."""
    columns = []
    for value in values:
        if np.ndim(value) == 0:
            columns.append(np.full(n, float(value)))
        elif np.shape(value) == (n,):
            columns.append(np.asarray(value, dtype=float))
        else:
            raise ValueError(f"a batch of {n} takes a float or an array of {n} per state element, "
                             f"not one of shape {np.shape(value)}")
    return columns


class Controller:
    """Guidance + three fuzzy channels + law, stepped once per control period `dt` [s].

    `controller` selects the single-input fuzzy surface (eq 32) or the 7x7 double-input one
    (Fig. 3); both use the switching-line slope lambda of the gains (sigma is single-input only).
    The gains may be swapped between steps (`set_gains`); the memories are kept.

    With `batch=N` the same step runs for N vehicles at once (state elements and any gain may be
    arrays of shape (N,)): single-input controller and one-segment paths only. Every vehicle of
    a batch is stepped by the very same compiled `control_law` as one vehicle alone.
    """

    def __init__(self, path: PathSequence | None = None, gains: Gains | None = None, dt: float = 0.02,
                 model: VehicleParams = TABLE7, controller: str = SINGLE_INPUT, batch: int | None = None) -> None:
        """`path`: the path to follow; None until a brain gives one (`set_path`) before the
        first `step`."""
        if not dt > 0.0:
            raise ValueError(f"control period must be > 0 s, got {dt}")
        if controller not in (SINGLE_INPUT, DOUBLE_INPUT):
            raise ValueError(f"controller must be {SINGLE_INPUT!r} or {DOUBLE_INPUT!r}")
        if batch is not None and (controller != SINGLE_INPUT or path is None or len(path.segments) != 1):
            raise ValueError("a batch runs the single-input controller on a one-segment path")
        self.path = path
        self.dt = float(dt)
        self.model = model
        self.kind = controller
        self._double_input = controller == DOUBLE_INPUT
        self.batch = batch
        self._constants: np.ndarray | None = None  # the table's constant columns (`set_gains`)
        self.state = self._fresh_state(0, 0.0)
        self.set_gains(gains or Gains())

    def _fresh_state(self, path_index: int, w: float | np.ndarray) -> ControllerState:
        """Path position `w` on segment `path_index`, memory zero, the constants of the gains in use."""
        if self.batch is not None:
            w = np.broadcast_to(np.asarray(w, dtype=float), (self.batch,)).copy()
        table = np.zeros((self.batch or 1, TABLE_SIZE))
        if self._constants is not None:
            table[:, GAINS_AT:] = self._constants
        return ControllerState(path_index, w, self.batch, table)

    def set_gains(self, gains: Gains) -> None:
        self.gains = gains
        self.surface: FuzzySurface = fuzzy_surface(gains.sigma, gains.lam, gains.a)
        self._constants = vehicle_rows(vehicle_constants([getattr(gains, name) for name in GAIN_ORDER],
                                                         list(surface_row(self.surface)), self.model), self.batch)
        self.state.table[:, GAINS_AT:] = self._constants  # the memory is kept
        self._keep, self._gain = self._filter_vectors(1)

    def _filter_vectors(self, periods: int) -> tuple:
        """(keep, gain) of the filtered derivatives over `periods` control periods (one per vehicle
        for a batch)."""
        keep, gain = filter_coefficients(self.gains.deriv_tau, periods * self.dt)
        if self.batch is None:
            return keep, gain
        return (np.broadcast_to(keep, (self.batch,)).astype(float),
                np.broadcast_to(gain, (self.batch,)).astype(float))

    def set_path(self, path: PathSequence, index: int = 0, w: float = 0.0) -> None:
        """Follow a new path from segment `index` at parameter `w`. The integrals (what the law
        has learnt of the disturbance) are kept; the derivative filters restart, since a jump
        of the desired angles at a path change is a change of reference, not a motion to damp."""
        self.path = path
        self.state.path_index = index
        self.state.w = w
        self.state.restart_filters()

    def reset(self) -> None:
        """Forget integrators and filters (after a period without control)."""
        self.state = self._fresh_state(self.state.path_index, self.state.w)

    def resume(self) -> None:
        """Take over again after another law flew the vehicle (attitude recovery): the
        derivative filters restart on the next sample; the integrals (what the law has learnt
        of the disturbance) and the path position are kept."""
        self.state.restart_filters()

    def step(self, state: VehicleState, speed_d: float | None = None, periods: int = 1,
             item: int = -1) -> ControlOutput:
        """One control period on the sampled `state`: the saturated wrench and every signal of
        the step (ControlOutput). `speed_d` overrides the desired resultant speed U_d [m/s];
        `item` is the mission item flown, carried into the output. `periods` > 1: samples were
        missed (a real-time loop fell behind), filters, integrals and the path parameter advance
        by that many control periods."""
        speed_d = self.gains.speed if speed_d is None else speed_d
        if self.batch is not None:
            return self._step_batch(state, speed_d, periods, item)
        if not math.isfinite(sum(state)):
            return self.held_output(ZERO_WRENCH, speed_d, item)  # command nothing, keep every memory
        if self.path is None:
            raise RuntimeError("Controller.step: no path to follow (set_path first)")
        cs = self.state
        index, w = cs.path_index, cs.w
        segment = self.path.segments[index]
        keep, gain = (self._keep, self._gain) if periods == 1 else self._filter_vectors(periods)
        dt = self.dt * periods
        g, signals, wrench = control_law(*state, *segment.point_and_tangent(w), float(speed_d), keep, gain, dt,
                                         periods, self._double_input, cs.table, 0)
        cs.path_index, cs.w = self.path.advance(index, w + g[9] * dt)                # eq (10): w_dot
        return _new_tuple(ControlOutput, (_new_tuple(Guidance, g), index, w, *signals,  # = ControlOutput(...)
                                          _new_tuple(Wrench, wrench), speed_d, self.path, item))

    def _step_batch(self, state: VehicleState, speed_d: float | np.ndarray, periods: int,
                    item: int) -> ControlOutput:
        """`step` for a batch: one compiled loop over the vehicles (`control_law_batch`)."""
        cs, n = self.state, self.batch
        assert self.path is not None and n is not None
        segment = self.path.segments[0]
        keep, gain = (self._keep, self._gain) if periods == 1 else self._filter_vectors(periods)
        dt = self.dt * periods
        w = cs.w
        out = np.empty((BATCH_ROWS, n))
        targets = segment.points(w)  # p_P(w) and p_P'(w) of each vehicle
        control_law_batch(*_batch_columns(state, n), targets[:3], targets[3:],
                          np.broadcast_to(np.asarray(speed_d, dtype=float), (n,)), keep, gain, dt, periods,
                          cs.table, out)
        guidance = Guidance(*out[:GUIDANCE_ROWS])
        cs.w = clamp_to_domain_start(w + guidance.w_dot * dt, np.maximum)                   # eq (10)
        return ControlOutput(guidance, 0, w, *out[GUIDANCE_ROWS:WRENCH_ROW], Wrench(*out[WRENCH_ROW:]), speed_d,
                             self.path, item)

    def held_output(self, wrench: Wrench, speed_d: float, item: int = -1) -> ControlOutput:
        """The output of a step this controller did not compute (a non-finite sample, another
        law such as the attitude recovery flying the vehicle): no guidance or law signals (NaN),
        `wrench` as commanded, the path position where it is."""
        cs = self.state
        return ControlOutput(NAN_GUIDANCE, cs.path_index, cs.w, *(math.nan,) * 13, wrench, speed_d, self.path, item)

    @property
    def finished(self) -> bool:
        return self.path is not None and self.path.finished(self.state.path_index, self.state.w)
