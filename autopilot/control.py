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
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from autopilot.fuzzy import (
    FuzzySurface,
    SurfaceTable,
    double_input_output,
    fuzzy_surface,
    signed_distance,
    surface_output,
    surface_output_array,
)
from autopilot.geometry import wrap_angle
from autopilot.guidance import Guidance, guidance
from autopilot.params import Gains
from autopilot.path import PathSequence, clamp_to_domain_start
from link.vehicle import TABLE7, ZERO_WRENCH, VehicleParams, VehicleState, Wrench

SINGLE_INPUT = "single"
DOUBLE_INPUT = "double"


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


def saturate(value: float, limit: float) -> float:
    """value clamped to [-limit, limit]; a non-finite value becomes 0 (never reaches a wire).
    Element-wise for numpy arrays."""
    if isinstance(value, np.ndarray):
        return np.where(np.isfinite(value), np.clip(value, -limit, limit), 0.0)
    if not math.isfinite(value):
        return 0.0
    return -limit if value < -limit else (limit if value > limit else value)


NAN_GUIDANCE = Guidance(*(math.nan,) * len(Guidance._fields))


class ControlOutput(NamedTuple):
    """Everything one control step computed: guidance, law signals and the wrench."""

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


class FilteredRate:
    """Filtered derivative of one sampled signal (see module docstring), with its memory."""

    __slots__ = ("previous", "rate", "angle")

    def __init__(self, angle: bool = False) -> None:
        self.previous = 0.0
        self.rate = 0.0
        self.angle = angle

    def start(self, value: float) -> float:
        """First sample: remember it, rate 0."""
        self.previous, self.rate = value, 0.0
        return 0.0

    def update(self, value: float, keep: float, gain: float) -> float:
        """D_k = keep D_k-1 + gain (x_k - x_k-1) with keep, gain = filter_coefficients(T, dt)."""
        change = value - self.previous
        if self.angle:
            change = wrap_angle(change)
        self.previous = value
        self.rate = keep * self.rate + gain * change
        return self.rate


def filter_coefficients(tau: float, span: float, xp=math) -> tuple[float, float]:
    """(keep, gain) of the filtered derivative D_k = keep D_k-1 + gain (x_k - x_k-1) over a
    sampling interval `span` [s]: the exact solution of T D' + D = x' for x linear between the
    samples, keep = e^(-span/T), gain = (1 - keep) / span (T = 0: keep 0, the pure difference).
    `tau` may be an array (a batch)."""
    if xp is math:
        keep = math.exp(-span / tau) if tau > 0.0 else 0.0
    else:
        with np.errstate(divide="ignore"):
            keep = np.exp(-span / np.asarray(tau, dtype=float))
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


def _new_filters() -> tuple[FilteredRate, ...]:
    return tuple(FilteredRate(angle=name in ("theta_d", "psi_d")) for name in FILTERED)


@dataclass
class ControllerState:
    """Mutable state of the discrete controller: path position and the per-channel memories
    (integrals of eq 26 with the fuzzy outputs they last added, the filtered derivatives in
    FILTERED order, and the unsaturated law of up to the last two steps one period apart,
    newest first, from which the held wrench is predicted)."""

    path_index: int = 0
    w: float = 0.0
    integral_u: float = 0.0
    integral_q: float = 0.0
    integral_r: float = 0.0
    started: bool = False
    filters: tuple[FilteredRate, ...] = field(default_factory=_new_filters)
    fuzzy_previous: tuple[float, float, float] = (0.0, 0.0, 0.0)
    law_previous: tuple[tuple[float, float, float], ...] = ()


class Controller:
    """Guidance + three fuzzy channels + law, stepped once per control period `dt` [s].

    `controller` selects the single-input fuzzy surface (eq 32) or the 7x7 double-input one
    (Fig. 3); both use the switching-line slope lambda of the gains (sigma is single-input only).
    The gains may be swapped between steps (`set_gains`); the memories are kept.

    With `batch=N` the same step runs on numpy arrays of N vehicles at once (state elements and
    any gain may be arrays of shape (N,)): single-input controller and one-segment paths only.
    """

    def __init__(self, path: PathSequence, gains: Gains | None = None, dt: float = 0.02,
                 model: VehicleParams = TABLE7, controller: str = SINGLE_INPUT, batch: int | None = None) -> None:
        if not dt > 0.0:
            raise ValueError(f"control period must be > 0 s, got {dt}")
        if controller not in (SINGLE_INPUT, DOUBLE_INPUT):
            raise ValueError(f"controller must be {SINGLE_INPUT!r} or {DOUBLE_INPUT!r}")
        if batch is not None and (controller != SINGLE_INPUT or len(path.segments) != 1):
            raise ValueError("a batch runs the single-input controller on a one-segment path")
        self.path = path
        self.dt = dt
        self.model = model
        self.kind = controller
        self.batch = batch
        self._xp = math if batch is None else np
        self.state = ControllerState()
        self.set_gains(gains or Gains())

    def set_gains(self, gains: Gains) -> None:
        self.gains = gains
        self.surface: FuzzySurface = fuzzy_surface(gains.sigma, gains.lam, gains.a)
        if self.batch is not None:
            self._table = SurfaceTable.of(self.surface, self.batch)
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

    def step(self, state: VehicleState, speed_d: float | None = None, periods: int = 1) -> ControlOutput:
        """One control period on the sampled `state`; returns the saturated wrench and all
        intermediate signals. `speed_d` overrides the desired resultant speed U_d [m/s].
        `periods` > 1 says samples were missed (a real-time loop that fell behind): filters,
        integrals and the path parameter then advance by that many control periods.

        On the first sample after a (re)start there is no previous sample: the derivatives are
        0, the integrals advance by k_f f dt and the wrench is not extrapolated."""
        g = self.gains
        cs = self.state
        xp = self._xp
        if xp is math and not math.isfinite(sum(state)):
            # a non-finite sample: command nothing and keep every memory as it was
            return ControlOutput(NAN_GUIDANCE, cs.path_index, cs.w, *(math.nan,) * 13, ZERO_WRENCH)
        speed = g.speed if speed_d is None else speed_d
        segment = self.path.segments[cs.path_index]
        gd = guidance((state.x, state.y, state.z), state.u, state.v, state.w,
                      segment.position(cs.w, xp), segment.derivative(cs.w, xp), g, speed, xp)
        if xp is math:
            if not -g.pitch_max <= gd.theta_d <= g.pitch_max:  # safety limit, not in the paper
                gd = gd._replace(theta_d=g.pitch_max if gd.theta_d > 0 else -g.pitch_max)
        else:
            gd = gd._replace(theta_d=np.clip(gd.theta_d, -g.pitch_max, g.pitch_max))
        e_theta = wrap_angle(gd.theta_d - state.theta)                              # eq (20)
        e_psi = wrap_angle(gd.psi_d - state.psi)
        f_theta, f_psi, f_eu, f_eq, f_er, f_ud, f_qd, f_rd = cs.filters
        if cs.started:
            keep, gain = self._keep, self._gain
            if periods != 1:
                keep, gain = filter_coefficients(g.deriv_tau, periods * self.dt, xp)
            theta_d_dot = f_theta.update(gd.theta_d, keep, gain)
            psi_d_dot = f_psi.update(gd.psi_d, keep, gain)
        else:
            theta_d_dot = f_theta.start(gd.theta_d)
            psi_d_dot = f_psi.start(gd.psi_d)
        q_d, r_d = desired_rates(theta_d_dot, psi_d_dot, e_theta, e_psi, state.theta,
                                 state.r, g.k_theta, g.k_psi, xp.cos)               # eq (21)
        # not in the paper: a turn-back (e_psi near pi) asks for a yaw rate the vehicle cannot
        # follow without sliding sideways into the flow limits; the paper's cases stay inside
        q_d, r_d = saturate(q_d, g.rate_max), saturate(r_d, g.rate_max)
        e_u = gd.u_d - state.u                                                      # eq (22)
        e_q = q_d - state.q
        e_r = r_d - state.r
        if cs.started:
            rates = (f_eu.update(e_u, keep, gain), f_eq.update(e_q, keep, gain),
                     f_er.update(e_r, keep, gain), f_ud.update(gd.u_d, keep, gain),
                     f_qd.update(q_d, keep, gain), f_rd.update(r_d, keep, gain))
        else:
            rates = (f_eu.start(e_u), f_eq.start(e_q), f_er.start(e_r), f_ud.start(gd.u_d),
                     f_qd.start(q_d), f_rd.start(r_d))
        e_u_dot, e_q_dot, e_r_dot, u_d_dot, q_d_dot, r_d_dot = rates
        if self.kind == SINGLE_INPUT:                                               # eq (25), (32)
            surface, lam = self.surface, g.lam
            d_u = signed_distance(g.k_e_u * e_u, g.k_edot_u * e_u_dot, lam)
            d_q = signed_distance(g.k_e_q * e_q, g.k_edot_q * e_q_dot, lam)
            d_r = signed_distance(g.k_e_r * e_r, g.k_edot_r * e_r_dot, lam)
            if xp is math:
                f_u = surface_output(surface, d_u)
                f_q = surface_output(surface, d_q)
                f_r = surface_output(surface, d_r)
            else:
                f_u, f_q, f_r = (surface_output_array(self._table, d) for d in (d_u, d_q, d_r))
        else:                                                                       # Fig. 3
            lam = g.lam
            inputs = ((g.k_e_u * e_u, g.k_edot_u * e_u_dot), (g.k_e_q * e_q, g.k_edot_q * e_q_dot),
                      (g.k_e_r * e_r, g.k_edot_r * e_r_dot))
            d_u, d_q, d_r = (e for e, _ in inputs)          # recorded: the scaled errors
            f_u, f_q, f_r = (double_input_output(e, e_dot, g.a, lam) for e, e_dot in inputs)
        dt = self.dt * periods
        f_u0, f_q0, f_r0 = cs.fuzzy_previous if cs.started else (f_u, f_q, f_r)
        cs.fuzzy_previous = (f_u, f_q, f_r)
        cs.integral_u = cs.integral_u + g.k_f_u * (f_u + f_u0) * (0.5 * dt)       # eq (26)
        cs.integral_q = cs.integral_q + g.k_f_q * (f_q + f_q0) * (0.5 * dt)
        cs.integral_r = cs.integral_r + g.k_f_r * (f_r + f_r0) * (0.5 * dt)
        tau_u0, tau_q0, tau_r0 = feedforward_terms(self.model, state.theta, state.u, state.v,
                                                   state.w, state.q, state.r, xp.sin)
        m = self.model
        law = (tau_u0 + m.m11 * (u_d_dot + cs.integral_u),                         # eq (26)
               tau_q0 + m.m55 * (q_d_dot + cs.integral_q),
               tau_r0 + m.m66 * (r_d_dot + cs.integral_r))
        held = law_mean_over_hold(law, cs.law_previous if cs.started else (), periods)
        cs.law_previous = (law, cs.law_previous[0]) if cs.started and cs.law_previous and periods == 1 else (law,)
        wrench = Wrench(saturate(held[0], g.tau_u_max), saturate(held[1], g.tau_q_max),
                        saturate(held[2], g.tau_r_max))
        index, w = cs.path_index, cs.w
        if xp is math:
            cs.path_index, cs.w = self.path.advance(index, w + gd.w_dot * dt)      # eq (10)
        else:
            cs.w = clamp_to_domain_start(w + gd.w_dot * dt, xp)
        cs.started = True
        return ControlOutput(gd, index, w, e_theta, e_psi, q_d, r_d, e_u, e_q, e_r,
                             d_u, d_q, d_r, f_u, f_q, f_r, wrench)

    @property
    def finished(self) -> bool:
        return self.path.finished(self.state.path_index, self.state.w)
