"""Dynamics-layer law, eqs (20)-(26): desired rates, speed errors, feedback-linearising terms
and the integrated fuzzy output per channel (surge, pitch, yaw), plus the discrete controller
that runs guidance and the law at a fixed control period on sampled state.

The law per channel is tau = tau_0 + m (x_d_dot + integral k_f f(d) dt) (eq 26, NOTES.md): the
integral is one state per channel, advanced by forward Euler at the control period. Time
derivatives of desired signals and of the speed errors are first-order filtered differences,
D_k = (T D_k-1 + (x_k - x_k-1)) / (T + dt) (the backward-Euler discretisation of s / (T s + 1));
angle differences are wrapped so psi_d crossing +-pi does not kick the derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from autopilot.fuzzy import (FuzzySurface, double_input_output, fuzzy_surface, signed_distance,
                             surface_output)
from autopilot.geometry import wrap_angle
from autopilot.guidance import Guidance, guidance
from autopilot.params import Gains
from autopilot.path import PathSequence
from link.vehicle import TABLE7, VehicleParams, VehicleState, Wrench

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
    """value clamped to [-limit, limit]; a non-finite value becomes 0 (never reaches a wire)."""
    if not math.isfinite(value):
        return 0.0
    return -limit if value < -limit else (limit if value > limit else value)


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


@dataclass
class _Derivative:
    """Filtered derivative state of one signal (see module docstring)."""

    previous: float = 0.0
    rate: float = 0.0


@dataclass
class ControllerState:
    """Mutable state of the discrete controller: path position and the per-channel memories."""

    path_index: int = 0
    w: float = 0.0
    integral_u: float = 0.0
    integral_q: float = 0.0
    integral_r: float = 0.0
    started: bool = False
    filters: dict[str, _Derivative] = field(default_factory=dict)


_FILTERED = ("theta_d", "psi_d", "u_d", "q_d", "r_d", "e_u", "e_q", "e_r")


class Controller:
    """Guidance + three fuzzy channels + law, stepped once per control period `dt` [s].

    `controller` selects the single-input fuzzy surface (eq 32) or the 7x7 double-input one.
    The gains may be swapped between steps (`set_gains`); the memories are kept.
    """

    def __init__(self, path: PathSequence, gains: Gains | None = None, dt: float = 0.02,
                 model: VehicleParams = TABLE7, controller: str = SINGLE_INPUT) -> None:
        if not dt > 0.0:
            raise ValueError(f"control period must be > 0 s, got {dt}")
        if controller not in (SINGLE_INPUT, DOUBLE_INPUT):
            raise ValueError(f"controller must be {SINGLE_INPUT!r} or {DOUBLE_INPUT!r}")
        self.path = path
        self.dt = dt
        self.model = model
        self.kind = controller
        self.state = ControllerState(filters={name: _Derivative() for name in _FILTERED})
        self.set_gains(gains or Gains())

    def set_gains(self, gains: Gains) -> None:
        self.gains = gains
        self.surface: FuzzySurface = fuzzy_surface(gains.sigma, gains.lam, gains.a)

    def set_path(self, path: PathSequence, index: int = 0, w: float = 0.0) -> None:
        """Follow a new path from segment `index` at parameter `w`; the memories are kept."""
        self.path = path
        self.state.path_index = index
        self.state.w = w

    def reset(self) -> None:
        """Forget integrators and filters (after a period without control)."""
        self.state = ControllerState(path_index=self.state.path_index, w=self.state.w,
                                     filters={name: _Derivative() for name in _FILTERED})

    def _fuzzy(self, e_bar: float, e_bar_dot: float) -> tuple[float, float]:
        if self.kind == SINGLE_INPUT:
            d = signed_distance(e_bar, e_bar_dot, self.gains.lam)
            return d, surface_output(self.surface, d)
        return e_bar, double_input_output(e_bar, e_bar_dot, self.gains.a)

    def step(self, state: VehicleState, speed_d: float | None = None) -> ControlOutput:
        """One control period on the sampled `state`; returns the saturated wrench and all
        intermediate signals. `speed_d` overrides the desired resultant speed U_d [m/s]."""
        g = self.gains
        cs = self.state
        dt = self.dt
        filters = cs.filters
        speed = g.speed if speed_d is None else speed_d
        segment = self.path.segments[cs.path_index]
        gd = guidance((state.x, state.y, state.z), state.u, state.v, state.w,
                      segment.position(cs.w), segment.derivative(cs.w), g, speed)
        e_theta = wrap_angle(gd.theta_d - state.theta)                              # eq (20)
        e_psi = wrap_angle(gd.psi_d - state.psi)
        first = not cs.started
        theta_d_dot = self._rate(filters["theta_d"], gd.theta_d, first, True)
        psi_d_dot = self._rate(filters["psi_d"], gd.psi_d, first, True)
        q_d, r_d = desired_rates(theta_d_dot, psi_d_dot, e_theta, e_psi, state.theta,
                                 state.r, g.k_theta, g.k_psi)                       # eq (21)
        e_u = gd.u_d - state.u                                                      # eq (22)
        e_q = q_d - state.q
        e_r = r_d - state.r
        d_u, f_u = self._fuzzy(g.k_e_u * e_u, g.k_edot_u * self._rate(filters["e_u"], e_u, first))
        d_q, f_q = self._fuzzy(g.k_e_q * e_q, g.k_edot_q * self._rate(filters["e_q"], e_q, first))
        d_r, f_r = self._fuzzy(g.k_e_r * e_r, g.k_edot_r * self._rate(filters["e_r"], e_r, first))
        cs.integral_u += g.k_f_u * f_u * dt                                        # eq (26)
        cs.integral_q += g.k_f_q * f_q * dt
        cs.integral_r += g.k_f_r * f_r * dt
        tau_u0, tau_q0, tau_r0 = feedforward_terms(self.model, state.theta, state.u, state.v,
                                                   state.w, state.q, state.r)
        m = self.model
        wrench = Wrench(
            saturate(tau_u0 + m.m11 * (self._rate(filters["u_d"], gd.u_d, first)
                                       + cs.integral_u), g.tau_u_max),
            saturate(tau_q0 + m.m55 * (self._rate(filters["q_d"], q_d, first)
                                       + cs.integral_q), g.tau_q_max),
            saturate(tau_r0 + m.m66 * (self._rate(filters["r_d"], r_d, first)
                                       + cs.integral_r), g.tau_r_max),
        )
        index, w = cs.path_index, cs.w
        cs.path_index, cs.w = self.path.advance(index, w + gd.w_dot * dt)          # eq (10)
        cs.started = True
        return ControlOutput(gd, index, w, e_theta, e_psi, q_d, r_d, e_u, e_q, e_r,
                             d_u, d_q, d_r, f_u, f_q, f_r, wrench)

    def _rate(self, memory: _Derivative, value: float, first: bool, angle: bool = False) -> float:
        if first:
            memory.previous, memory.rate = value, 0.0
            return 0.0
        change = value - memory.previous
        if angle:
            change = wrap_angle(change)
        tau = self.gains.deriv_tau
        memory.rate = (tau * memory.rate + change) / (tau + self.dt)
        memory.previous = value
        return memory.rate

    @property
    def finished(self) -> bool:
        return self.path.finished(self.state.path_index, self.state.w)
