"""Dynamics-layer law, eqs (20)-(26): desired rates, speed errors, feedback-linearising terms
and the integrated fuzzy output per channel (surge, pitch, yaw), plus the discrete controller
that runs guidance and the law at a fixed control period on sampled state.

The law per channel is tau = tau_0 + m (x_d_dot + integral k_f f(d) dt) (eq 26, docs/paper-notes.md), with
the time derivatives of the desired signals and of the speed errors taken through the filter
s / (T s + 1). The controller only sees samples every control period dt, and the wrench it
computes is held for the next period; it is discretised so as to follow that continuous law to
second order in dt (docs/sensitivity.md, "Fidelity to the continuous law"):

- between two samples each input is taken as the straight line joining them (first-order
  hold), and each filter and integral is solved exactly over it: the filtered derivative
  D_k = e^(-dt/T) D_k-1 + (1 - e^(-dt/T)) (x_k - x_k-1) / dt (a pure difference for T = 0), the
  integral by the trapezoidal rule I_k = I_k-1 + k_f (f_k + f_k-1) dt / 2;
- the wrench is held over [t_k, t_k + dt] while the law it stands for changes, so the value
  held is the law's mean over that period, predicted from its last three values by the
  Adams-Bashforth weights (the mean of the parabola through them over the next period):
  (23 tau_k - 16 tau_k-1 + 5 tau_k-2) / 12, or tau_k + (tau_k - tau_k-1) / 2 while only two
  are known (after a restart, or when samples were missed), then saturated.

The backward-Euler filter, forward-Euler integral and plain held value this replaces lagged
the law by about a control period, which at 50 Hz made the line case's elevation drop 10-17 %
larger than the continuous law's; now every drop of Tables 8 and 9 is within 3.5 % of it.

Angle differences are wrapped so psi_d crossing +-pi does not kick the derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from autopilot.fuzzy import (
    FuzzySurface,
    SurfaceTable,
    double_input_output,
    fuzzy_surface,
    signed_distance,
    surface_output,
)
from autopilot.guidance import Guidance, guidance
from autopilot.kernel.elementwise import ARRAY, SCALAR, Elementary
from autopilot.kernel.geometry import wrap_angle
from autopilot.kernel.vehicle import TABLE7, VehicleParams
from autopilot.params import Gains
from autopilot.path import PathSequence, clamp_to_domain_start
from link.wire import ZERO_WRENCH, VehicleState, Wrench

SINGLE_INPUT = "single"
DOUBLE_INPUT = "double"

_new_tuple = tuple.__new__  # _new_tuple(ControlOutput, fields) is ControlOutput(*fields) without a Python call


def feedforward_terms(model: VehicleParams, theta: float, u: float, v: float, w: float,
                      q: float, r: float, sin=math.sin) -> tuple[float, float, float]:
    """Feedback-linearising terms under eq (23) [N, N m, N m]:
    tau_u0 = -m22 v r + m33 w q + d11 u; tau_q0 = (m11 - m33) u w + d55 q + G h sin(theta);
    tau_r0 = (m22 - m11) u v + d66 r."""
    m = model
    return (
        -m.m22 * v * r + m.m33 * w * q + m.d11 * u,
        (m.m11 - m.m33) * u * w + m.d55 * q + m.G * m.h * sin(theta),
        (m.m22 - m.m11) * u * v + m.d66 * r,
    )


def desired_rates(theta_d_dot: float, psi_d_dot: float, e_theta: float, e_psi: float,
                  theta: float, r: float, k_theta: float, k_psi: float,
                  cos=math.cos) -> tuple[float, float]:
    """Eq (21): q_d = theta_d_dot + k_theta e_theta;
    r_d = psi_d_dot + k_psi e_psi + (1 - 1/cos(theta)) r, with the measured r [rad/s]."""
    return (theta_d_dot + k_theta * e_theta,
            psi_d_dot + k_psi * e_psi + (1.0 - 1.0 / cos(theta)) * r)


NAN_GUIDANCE = Guidance(*(math.nan,) * len(Guidance._fields))


class ControlOutput(NamedTuple):
    """Everything one control step decided: guidance, law signals and the wrench, with the
    desired resultant speed U_d it used, the path it followed (the virtual target was at
    `path_index`, `w` of it) and the mission item it flew (-1: none). The record of a step
    (`autopilot.record.record_row`) and the MAVLink telemetry read these, never a value
    worked out again elsewhere."""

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


def filtered_rate(rate: float, change: float, keep: float, gain: float) -> float:
    """The filtered derivative of a sampled signal (see module docstring):
    D_k = keep D_k-1 + gain (x_k - x_k-1), with `change` = x_k - x_k-1 (wrapped for an angle)
    and keep, gain = filter_coefficients(T, dt)."""
    return keep * rate + gain * change


def filter_coefficients(tau: float, span: float, xp: type[Elementary] = SCALAR) -> tuple[float, float]:
    """(keep, gain) of the filtered derivative D_k = keep D_k-1 + gain (x_k - x_k-1) over a
    sampling interval `span` [s]: the exact solution of T D' + D = x' for x linear between the
    samples, keep = e^(-span/T), gain = (1 - keep) / span (T = 0: keep 0, the pure difference).
    `tau` may be an array (a batch, `xp=ARRAY`)."""
    keep = xp.exp(-span / xp.maximum(tau, 1e-300))  # T = 0: e^-inf = 0
    return keep, (1.0 - keep) / span


def law_mean_over_hold(law: tuple, previous: tuple[tuple, ...], periods: int = 1) -> tuple:
    """The law's mean over the control period its value is held for, predicted from `law`
    (now) and `previous` (the values one and two periods before, newest first; fewer after a
    restart): the Adams-Bashforth weights (23, -16, 5) / 12 with two previous values, (3, -1) / 2
    with one (a previous value `periods` periods old: a slope over that span), none: `law`."""
    if not previous:
        return law
    u, q, r = law
    u1, q1, r1 = previous[0]
    if len(previous) == 1 or periods != 1:
        lead = 0.5 / periods
        return (u + lead * (u - u1), q + lead * (q - q1), r + lead * (r - r1))
    u2, q2, r2 = previous[1]
    return ((23.0 * u - 16.0 * u1 + 5.0 * u2) / 12.0, (23.0 * q - 16.0 * q1 + 5.0 * q2) / 12.0,
            (23.0 * r - 16.0 * r1 + 5.0 * r2) / 12.0)


#: Filtered signals, in the order the controller differentiates them.
FILTERED = ("theta_d", "psi_d", "e_u", "e_q", "e_r", "u_d", "q_d", "r_d")
NO_RATES = (0.0,) * len(FILTERED)


@dataclass(slots=True)
class ControllerState:
    """Mutable state of the discrete controller: path position and the per-channel memories
    (integrals of eq 26 with the fuzzy outputs they last added, the last samples and filtered
    derivatives of the FILTERED signals in that order, and the unsaturated law of up to the last
    two steps one period apart, newest first, from which the held wrench is predicted)."""

    path_index: int = 0
    w: float = 0.0
    integral_u: float = 0.0
    integral_q: float = 0.0
    integral_r: float = 0.0
    started: bool = False
    samples: tuple[float, ...] = (0.0,) * len(FILTERED)
    rates: tuple[float, ...] = (0.0,) * len(FILTERED)
    fuzzy_previous: tuple[float, float, float] = (0.0, 0.0, 0.0)
    law_previous: tuple[tuple[float, float, float], ...] = ()


class Controller:
    """Guidance + three fuzzy channels + law, stepped once per control period `dt` [s].

    `controller` selects the single-input fuzzy surface (eq 32) or the 7x7 double-input one
    (Fig. 3); both use the switching-line slope lambda of the gains (sigma is single-input only).
    The gains may be swapped between steps (`set_gains`); the memories are kept.

    With `batch=N` the same step runs on numpy arrays of N vehicles at once (state elements and
    any gain may be arrays of shape (N,)): single-input controller and one-segment paths only.
    Every equation is the same function either way, given `autopilot.kernel.elementwise.SCALAR` or `ARRAY`.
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
        self.dt = dt
        self.model = model
        self.kind = controller
        self.batch = batch
        self._xp = SCALAR if batch is None else ARRAY
        self.state = ControllerState()
        self.set_gains(gains or Gains())

    def set_gains(self, gains: Gains) -> None:
        self.gains = gains
        self.surface: FuzzySurface = fuzzy_surface(gains.sigma, gains.lam, gains.a)
        self._table = self.surface if self.batch is None else SurfaceTable.of(self.surface, self.batch)
        self._keep, self._gain = filter_coefficients(gains.deriv_tau, self.dt, self._xp)

    def set_path(self, path: PathSequence, index: int = 0, w: float = 0.0) -> None:
        """Follow a new path from segment `index` at parameter `w`. The integrals (what the law
        has learnt of the disturbance) are kept; the derivative filters restart, since a jump
        of the desired angles at a path change is a change of reference, not a motion to damp."""
        self.path = path
        self.state.path_index = index
        self.state.w = w
        self.state.started = False

    def reset(self) -> None:
        """Forget integrators and filters (after a period without control)."""
        self.state = ControllerState(path_index=self.state.path_index, w=self.state.w)

    def resume(self) -> None:
        """Take over again after another law flew the vehicle (attitude recovery): the
        derivative filters restart on the next sample; the integrals (what the law has learnt
        of the disturbance) and the path position are kept."""
        self.state.started = False

    def step(self, state: VehicleState, speed_d: float | None = None, periods: int = 1,
             item: int = -1) -> ControlOutput:
        """One control period on the sampled `state`: the saturated wrench and every signal of
        the step (ControlOutput). `speed_d` overrides the desired resultant speed U_d [m/s];
        `item` is the mission item flown, carried into the output. `periods` > 1: samples were
        missed (a real-time loop fell behind), filters, integrals and the path parameter advance
        by that many control periods. The first sample after a (re)start has no previous one:
        derivatives 0, integrals advance by k_f f dt, the wrench is not extrapolated."""
        g, cs, xp = self.gains, self.state, self._xp
        speed_d = g.speed if speed_d is None else speed_d
        if self.batch is None and not math.isfinite(sum(state)):
            return self.held_output(ZERO_WRENCH, speed_d, item)  # command nothing, keep every memory
        if self.path is None:
            raise RuntimeError("Controller.step: no path to follow (set_path first)")
        segment = self.path.segments[cs.path_index]
        gd = guidance((state.x, state.y, state.z), state.u, state.v, state.w, segment.position(cs.w, xp),
                      segment.derivative(cs.w, xp), g, speed_d, xp)
        theta_d, psi_d, u_d = gd.theta_d, gd.psi_d, gd.u_d
        e_theta = wrap_angle(theta_d - state.theta)                                 # eq (20)
        e_psi = wrap_angle(psi_d - state.psi)
        keep, gain = self._filter(periods)
        x0, d0 = cs.samples, cs.rates
        if cs.started:
            theta_d_dot = filtered_rate(d0[0], wrap_angle(theta_d - x0[0]), keep, gain)
            psi_d_dot = filtered_rate(d0[1], wrap_angle(psi_d - x0[1]), keep, gain)
        else:
            theta_d_dot = psi_d_dot = 0.0
        q_d, r_d = desired_rates(theta_d_dot, psi_d_dot, e_theta, e_psi, state.theta,
                                 state.r, g.k_theta, g.k_psi, xp.cos)               # eq (21)
        # not in the paper: a turn-back (e_psi near pi) asks for a yaw rate the vehicle cannot
        # follow without sliding sideways into the flow limits; the paper's cases stay inside
        q_d, r_d = xp.saturate(q_d, g.rate_max), xp.saturate(r_d, g.rate_max)
        e_u, e_q, e_r = u_d - state.u, q_d - state.q, r_d - state.r                 # eq (22)
        samples = (theta_d, psi_d, e_u, e_q, e_r, u_d, q_d, r_d)
        rates = (theta_d_dot, psi_d_dot, *self._signal_rates(samples, keep, gain)) if cs.started else NO_RATES
        cs.samples, cs.rates = samples, rates
        dt = self.dt * periods
        d_u, d_q, d_r, f_u, f_q, f_r = self._fuzzy(e_u, e_q, e_r, rates[2], rates[3], rates[4])
        wrench = self._law(state, (f_u, f_q, f_r), rates[5], rates[6], rates[7], dt, periods)
        index, w = cs.path_index, cs.w
        cs.path_index, cs.w = self._advance(index, w + gd.w_dot * dt)               # eq (10)
        cs.started = True
        return _new_tuple(ControlOutput, (gd, index, w, e_theta, e_psi, q_d, r_d, e_u, e_q, e_r,  # = ControlOutput(...)
                                          d_u, d_q, d_r, f_u, f_q, f_r, wrench, speed_d, self.path, item))

    def held_output(self, wrench: Wrench, speed_d: float, item: int = -1) -> ControlOutput:
        """The output of a step this controller did not compute (a non-finite sample, another
        law such as the attitude recovery flying the vehicle): no guidance or law signals (NaN),
        `wrench` as commanded, the path position where it is."""
        cs = self.state
        return ControlOutput(NAN_GUIDANCE, cs.path_index, cs.w, *(math.nan,) * 13, wrench, speed_d, self.path, item)

    def _filter(self, periods: int) -> tuple[float, float]:
        """(keep, gain) of the filtered derivatives over `periods` control periods."""
        if periods == 1:
            return self._keep, self._gain
        return filter_coefficients(self.gains.deriv_tau, periods * self.dt, self._xp)

    def _signal_rates(self, samples: tuple, keep: float, gain: float) -> tuple[float, ...]:
        """The filtered derivatives of e_u, e_q, e_r, u_d, q_d, r_d (FILTERED[2:]) from their
        new `samples` and the last ones."""
        x0, d0 = self.state.samples, self.state.rates
        return (filtered_rate(d0[2], samples[2] - x0[2], keep, gain),
                filtered_rate(d0[3], samples[3] - x0[3], keep, gain),
                filtered_rate(d0[4], samples[4] - x0[4], keep, gain),
                filtered_rate(d0[5], samples[5] - x0[5], keep, gain),
                filtered_rate(d0[6], samples[6] - x0[6], keep, gain),
                filtered_rate(d0[7], samples[7] - x0[7], keep, gain))

    def _fuzzy(self, e_u: float, e_q: float, e_r: float, e_u_dot: float, e_q_dot: float,
               e_r_dot: float) -> tuple[float, ...]:
        """The three channels' fuzzy inputs and outputs (d_u, d_q, d_r, f_u, f_q, f_r): the signed
        distances of eq (25) and the surface of eq (32), or for the double-input controller the
        scaled errors and Fig. 3's output."""
        g = self.gains
        lam = g.lam
        if self.kind == SINGLE_INPUT:                                               # eq (25), (32)
            table, xp = self._table, self._xp
            d_u = signed_distance(g.k_e_u * e_u, g.k_edot_u * e_u_dot, lam)
            d_q = signed_distance(g.k_e_q * e_q, g.k_edot_q * e_q_dot, lam)
            d_r = signed_distance(g.k_e_r * e_r, g.k_edot_r * e_r_dot, lam)
            return (d_u, d_q, d_r, surface_output(table, d_u, xp), surface_output(table, d_q, xp),
                    surface_output(table, d_r, xp))
        scaled = ((g.k_e_u * e_u, g.k_edot_u * e_u_dot), (g.k_e_q * e_q, g.k_edot_q * e_q_dot),
                  (g.k_e_r * e_r, g.k_edot_r * e_r_dot))
        return (scaled[0][0], scaled[1][0], scaled[2][0],                           # Fig. 3
                *(double_input_output(e, e_dot, g.a, lam) for e, e_dot in scaled))

    def _law(self, state: VehicleState, fuzzy: tuple[float, float, float], u_d_dot: float,
             q_d_dot: float, r_d_dot: float, dt: float, periods: int) -> Wrench:
        """Eq (26): integrate the fuzzy outputs, add the feedforward terms and the desired
        rates' derivatives, and hold the law's predicted mean over the next period, saturated."""
        g, cs, m, xp = self.gains, self.state, self.model, self._xp
        f_u, f_q, f_r = fuzzy
        f_u0, f_q0, f_r0 = cs.fuzzy_previous if cs.started else fuzzy
        cs.fuzzy_previous = fuzzy
        cs.integral_u = cs.integral_u + g.k_f_u * (f_u + f_u0) * (0.5 * dt)       # eq (26)
        cs.integral_q = cs.integral_q + g.k_f_q * (f_q + f_q0) * (0.5 * dt)
        cs.integral_r = cs.integral_r + g.k_f_r * (f_r + f_r0) * (0.5 * dt)
        tau_u0, tau_q0, tau_r0 = feedforward_terms(m, state.theta, state.u, state.v,
                                                   state.w, state.q, state.r, xp.sin)
        law = (tau_u0 + m.m11 * (u_d_dot + cs.integral_u),                         # eq (26)
               tau_q0 + m.m55 * (q_d_dot + cs.integral_q),
               tau_r0 + m.m66 * (r_d_dot + cs.integral_r))
        previous = cs.law_previous if cs.started else ()
        held = law_mean_over_hold(law, previous, periods)
        cs.law_previous = (law, previous[0]) if previous and periods == 1 else (law,)
        saturate_ = xp.saturate
        return _new_tuple(Wrench, (saturate_(held[0], g.tau_u_max), saturate_(held[1], g.tau_q_max),
                                   saturate_(held[2], g.tau_r_max)))

    def _advance(self, index: int, w: float) -> tuple[int, float]:
        """The path position after the virtual target moved to parameter `w` (eq 10): along the
        path's segments, or for a batch (one segment) clamped to its domain start."""
        if self.batch is None:
            return self.path.advance(index, w)
        return index, clamp_to_domain_start(w, np)

    @property
    def finished(self) -> bool:
        return self.path is not None and self.path.finished(self.state.path_index, self.state.w)
