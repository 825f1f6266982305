"""Dynamics-layer law, eqs (20)-(26), compiled: desired rates, speed errors, feedback-linearising
terms and the integrated fuzzy output per channel (surge, pitch, yaw), for one control period of
one vehicle (`control_law`) or of each vehicle of a batch (`control_law_batch`, a compiled loop
calling the very same function). The controller around it, with the path and the output the
autopilot reads, is `autopilot.control`.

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

Compiled (`autopilot.kernel.compiled`), the step takes floats and one array, a row per vehicle
(`TABLE_SIZE` columns): the vehicle's memory (filters, integrals, the law's last values; MEMORY_SIZE
columns, updated in place), then its constants, rebuilt once per set of gains (`vehicle_constants`):
the gains (GAIN_ORDER), the fuzzy surface (`autopilot.fuzzy.surface_row`) and the nominal model
(MODEL_ORDER). One array rather than one per kind: numba counts the references of the arrays a
merged function takes with atomic instructions, and it can drop those counts when there is one
array but not when there are several (`autopilot.kernel.compiled`).
"""

from __future__ import annotations

import math
from dataclasses import fields
from enum import IntEnum

import numpy as np

from autopilot.fuzzy import SURFACE_SIZE, double_input_output, signed_distance, surface_value
from autopilot.guidance import Guidance, guidance_values
from autopilot.kernel.compiled import compiled, compiled_inline
from autopilot.kernel.geometry import wrap_angle
from autopilot.kernel.limits import saturate_float
from autopilot.kernel.vehicle import VehicleParams, coefficients
from autopilot.params import Gains

#: The law's signals, in the order `control_law` returns them (fields of `autopilot.control.ControlOutput`).
LAW_SIGNALS = ("e_theta", "e_psi", "q_d", "r_d", "e_u", "e_q", "e_r", "d_u", "d_q", "d_r", "f_u", "f_q", "f_r")

#: The order of the gains vector `control_law` unpacks: every field of `Gains`.
GAIN_ORDER = tuple(f.name for f in fields(Gains))
#: The order of the model vector: every field of `VehicleParams` (Table 7).
MODEL_ORDER = VehicleParams._fields
#: Where each model coefficient sits in a model vector (`model[MODEL.m11]` in compiled code).
MODEL = IntEnum("MODEL", {name: i for i, name in enumerate(MODEL_ORDER)})


def model_vector(model: VehicleParams) -> np.ndarray:
    """The Table 7 coefficients of `model` as a float vector in MODEL_ORDER."""
    return np.array(coefficients(model))


@compiled_inline
def feedforward_terms(model: np.ndarray, theta: float, u: float, v: float, w: float,
                      q: float, r: float) -> tuple[float, float, float]:
    """Feedback-linearising terms under eq (23) [N, N m, N m] of the nominal model (a
    `model_vector`): tau_u0 = -m22 v r + m33 w q + d11 u; tau_q0 = (m11 - m33) u w + d55 q + G h sin(theta);
    tau_r0 = (m22 - m11) u v + d66 r."""
    m11, m22, m33 = model[MODEL.m11], model[MODEL.m22], model[MODEL.m33]
    d11, d55, d66 = model[MODEL.d11], model[MODEL.d55], model[MODEL.d66]
    G, h = model[MODEL.G], model[MODEL.h]
    return (
        -m22 * v * r + m33 * w * q + d11 * u,
        (m11 - m33) * u * w + d55 * q + G * h * math.sin(theta),
        (m22 - m11) * u * v + d66 * r,
    )


@compiled
def desired_rates(theta_d_dot: float, psi_d_dot: float, e_theta: float, e_psi: float,
                  theta: float, r: float, k_theta: float, k_psi: float) -> tuple[float, float]:
    """Eq (21): q_d = theta_d_dot + k_theta e_theta;
    r_d = psi_d_dot + k_psi e_psi + (1 - 1/cos(theta)) r, with the measured r [rad/s]."""
    return (theta_d_dot + k_theta * e_theta,
            psi_d_dot + k_psi * e_psi + (1.0 - 1.0 / math.cos(theta)) * r)




@compiled
def filtered_rate(rate: float, change: float, keep: float, gain: float) -> float:
    """The filtered derivative of a sampled signal (see module docstring):
    D_k = keep D_k-1 + gain (x_k - x_k-1), with `change` = x_k - x_k-1 (wrapped for an angle)
    and keep, gain = filter_coefficients(T, dt)."""
    return keep * rate + gain * change


def filter_coefficients(tau: float | np.ndarray, span: float) -> tuple:
    """(keep, gain) of the filtered derivative D_k = keep D_k-1 + gain (x_k - x_k-1) over a
    sampling interval `span` [s]: the exact solution of T D' + D = x' for x linear between the
    samples, keep = e^(-span/T), gain = (1 - keep) / span (T = 0: keep 0, the pure difference).
    `tau` may be an array (one per vehicle of a batch)."""
    keep = np.exp(-span / np.maximum(tau, 1e-300))  # T = 0: e^-inf = 0
    if np.ndim(keep) == 0:
        keep = float(keep)
    return keep, (1.0 - keep) / span


@compiled
def law_mean_over_hold(law: tuple[float, float, float], previous: tuple[float, float, float],
                       before: tuple[float, float, float], count: int, periods: int = 1) -> tuple[float, float, float]:
    """The law's mean over the control period its value is held for, predicted from `law`
    (now) and the first `count` of `previous`, `before` (its values one and two periods before;
    fewer are known after a restart): the Adams-Bashforth weights (23, -16, 5) / 12 with two,
    (3, -1) / 2 with one (a previous value `periods` periods old: a slope over that span), none: `law`."""
    u, q, r = law
    if count == 0:
        return law
    u1, q1, r1 = previous
    if count == 1 or periods != 1:
        lead = 0.5 / periods
        return (u + lead * (u - u1), q + lead * (q - q1), r + lead * (r - r1))
    u2, q2, r2 = before
    return ((23.0 * u - 16.0 * u1 + 5.0 * u2) / 12.0, (23.0 * q - 16.0 * q1 + 5.0 * q2) / 12.0,
            (23.0 * r - 16.0 * r1 + 5.0 * r2) / 12.0)


#: Filtered signals, in the order the controller differentiates them.
FILTERED = ("theta_d", "psi_d", "e_u", "e_q", "e_r", "u_d", "q_d", "r_d")

# The memory vector of one vehicle's controller (`control_law` updates it in place): a flag, the
# last samples and filtered derivatives of the FILTERED signals, the integrals of eq (26) and
# the fuzzy outputs they last added, the unsaturated law of up to the last two steps one period
# apart (newest first) and how many of those are known.
STARTED = 0
SAMPLES = 1
RATES = SAMPLES + len(FILTERED)
INTEGRALS = RATES + len(FILTERED)
FUZZY_PREVIOUS = INTEGRALS + 3
LAW_PREVIOUS = FUZZY_PREVIOUS + 3
LAW_COUNT = LAW_PREVIOUS + 6
MEMORY_SIZE = LAW_COUNT + 1


#: Where a vehicle's constants sit in its row of the table, after its memory: gains, surface, model.
GAINS_AT = MEMORY_SIZE
SURFACE_AT = GAINS_AT + len(GAIN_ORDER)
MODEL_AT = SURFACE_AT + SURFACE_SIZE
TABLE_SIZE = MODEL_AT + len(MODEL_ORDER)
#: The column of each gain in the table (`table[row, GAIN.k_theta]` in compiled code).
GAIN = IntEnum("GAIN", {name: GAINS_AT + i for i, name in enumerate(GAIN_ORDER)})


def vehicle_constants(gains: list, surface: list, model: VehicleParams) -> list:
    """The constants of a vehicle's row (columns GAINS_AT on): `gains` in GAIN_ORDER, the
    `surface_row` and the model's coefficients, each value a float or, for a batch, an array
    with a value per vehicle."""
    return [*gains, *surface, *coefficients(model)]


@compiled_inline
def _fuzzy_channels(e_u: float, e_q: float, e_r: float, e_u_dot: float, e_q_dot: float, e_r_dot: float,
                    double_input: bool, table: np.ndarray, row: int) -> tuple:
    """The three channels' fuzzy inputs and outputs (d_u, d_q, d_r, f_u, f_q, f_r): the signed
    distances of eq (25) and the surface of eq (32), or for the double-input controller the
    scaled errors and Fig. 3's output (gains and surface of vehicle `row` of the table)."""
    k_e_u, k_e_q, k_e_r = table[row, GAIN.k_e_u], table[row, GAIN.k_e_q], table[row, GAIN.k_e_r]
    k_edot_u, k_edot_q, k_edot_r = table[row, GAIN.k_edot_u], table[row, GAIN.k_edot_q], table[row, GAIN.k_edot_r]
    a, lam = table[row, GAIN.a], table[row, GAIN.lam]
    if double_input:                                                                # Fig. 3
        return (k_e_u * e_u, k_e_q * e_q, k_e_r * e_r,
                double_input_output(k_e_u * e_u, k_edot_u * e_u_dot, a, lam),
                double_input_output(k_e_q * e_q, k_edot_q * e_q_dot, a, lam),
                double_input_output(k_e_r * e_r, k_edot_r * e_r_dot, a, lam))
    d_u = signed_distance(k_e_u * e_u, k_edot_u * e_u_dot, lam)                      # eq (25)
    d_q = signed_distance(k_e_q * e_q, k_edot_q * e_q_dot, lam)
    d_r = signed_distance(k_e_r * e_r, k_edot_r * e_r_dot, lam)
    return (d_u, d_q, d_r, surface_value(table, row, SURFACE_AT, d_u),               # eq (32)
            surface_value(table, row, SURFACE_AT, d_q), surface_value(table, row, SURFACE_AT, d_r))


@compiled_inline
def _law(body: tuple, fuzzy: tuple, u_d_dot: float, q_d_dot: float, r_d_dot: float, dt: float, periods: int,
         table: np.ndarray, row: int) -> tuple[float, float, float]:
    """Eq (26) for vehicle `row` at pitch and body speeds `body` = (theta, u, v, w, q, r):
    integrate the fuzzy outputs (trapezoidal rule), add the feedforward terms and the desired
    rates' derivatives, and hold the law's predicted mean over the next period, saturated."""
    k_f_u, k_f_q, k_f_r = table[row, GAIN.k_f_u], table[row, GAIN.k_f_q], table[row, GAIN.k_f_r]
    started = table[row, STARTED] != 0.0
    f_u, f_q, f_r = fuzzy
    f_u0, f_q0, f_r0 = (table[row, FUZZY_PREVIOUS], table[row, FUZZY_PREVIOUS + 1],
                        table[row, FUZZY_PREVIOUS + 2]) if started else fuzzy
    table[row, FUZZY_PREVIOUS], table[row, FUZZY_PREVIOUS + 1], table[row, FUZZY_PREVIOUS + 2] = fuzzy
    integral_u = table[row, INTEGRALS] + k_f_u * (f_u + f_u0) * (0.5 * dt)            # eq (26)
    integral_q = table[row, INTEGRALS + 1] + k_f_q * (f_q + f_q0) * (0.5 * dt)
    integral_r = table[row, INTEGRALS + 2] + k_f_r * (f_r + f_r0) * (0.5 * dt)
    table[row, INTEGRALS], table[row, INTEGRALS + 1], table[row, INTEGRALS + 2] = integral_u, integral_q, integral_r
    theta, u, v, w, q, r = body
    model = table[row, MODEL_AT:TABLE_SIZE]
    tau_u0, tau_q0, tau_r0 = feedforward_terms(model, theta, u, v, w, q, r)
    law = (tau_u0 + model[MODEL.m11] * (u_d_dot + integral_u),                       # eq (26)
           tau_q0 + model[MODEL.m55] * (q_d_dot + integral_q),
           tau_r0 + model[MODEL.m66] * (r_d_dot + integral_r))
    count = int(table[row, LAW_COUNT]) if started else 0
    previous = (table[row, LAW_PREVIOUS], table[row, LAW_PREVIOUS + 1], table[row, LAW_PREVIOUS + 2])
    before = (table[row, LAW_PREVIOUS + 3], table[row, LAW_PREVIOUS + 4], table[row, LAW_PREVIOUS + 5])
    held = law_mean_over_hold(law, previous, before, count, periods)
    keep_previous = count > 0 and periods == 1
    if keep_previous:
        table[row, LAW_PREVIOUS + 3], table[row, LAW_PREVIOUS + 4], table[row, LAW_PREVIOUS + 5] = previous
    table[row, LAW_COUNT] = 2.0 if keep_previous else 1.0
    table[row, LAW_PREVIOUS], table[row, LAW_PREVIOUS + 1], table[row, LAW_PREVIOUS + 2] = law
    return (saturate_float(held[0], table[row, GAIN.tau_u_max]), saturate_float(held[1], table[row, GAIN.tau_q_max]),
            saturate_float(held[2], table[row, GAIN.tau_r_max]))


@compiled_inline
def _filtered_signals(new: tuple, theta_d_dot: float, psi_d_dot: float, started: bool, keep: float, gain: float,
                      table: np.ndarray, row: int) -> tuple[float, float, float, float, float, float]:
    """Store the new samples of the FILTERED signals of vehicle `row` and their filtered
    derivatives (the first two, angles, given wrapped; 0 on a first sample); returns the
    derivatives of e_u, e_q, e_r, u_d, q_d, r_d."""
    for k in range(len(FILTERED)):
        rate = 0.0
        if started:
            rate = theta_d_dot if k == 0 else (psi_d_dot if k == 1 else
                                               filtered_rate(table[row, RATES + k], new[k] - table[row, SAMPLES + k],
                                                             keep, gain))
        table[row, RATES + k] = rate
        table[row, SAMPLES + k] = new[k]
    return (table[row, RATES + 2], table[row, RATES + 3], table[row, RATES + 4], table[row, RATES + 5],
            table[row, RATES + 6], table[row, RATES + 7])


@compiled_inline
def control_law(x: float, y: float, z: float, theta: float, psi: float, u: float, v: float, w: float, q: float,
                r: float, x_p: float, y_p: float, z_p: float, tx: float, ty: float, tz: float, speed_d: float,
                keep: float, gain: float, dt: float, periods: int, double_input: bool, table: np.ndarray,
                row: int) -> tuple:
    """One control period of vehicle `row`: guidance (eqs 4-18) on the sampled state (x, y, z,
    theta, psi, u, v, w, q, r, as `VehicleState`) and the virtual target p_P(w) = (x_p, y_p, z_p)
    with tangent p_P'(w) = (tx, ty, tz), the attitude errors (20), desired rates (21), speed
    errors (22), the fuzzy channels (25, 32 or Fig. 3) and the law (26), over `dt` = `periods`
    control periods with the filter coefficients `keep`, `gain` of that span.

    Row `row` of `table` (TABLE_SIZE columns: memory, updated, then gains, surface and model, see
    the module docstring) is the vehicle's. Returns (the 16 values of `Guidance`, the 13
    LAW_SIGNALS, the saturated wrench). The first sample after a (re)start (memory STARTED = 0)
    has no previous one: derivatives 0, integrals advance by k_f f dt, the wrench is not
    extrapolated. The state and target come as separate floats: a call from Python unpacks them
    faster than tuples."""
    g = guidance_values(x, y, z, u, v, w, x_p, y_p, z_p, tx, ty, tz, speed_d,
                        table[row, GAIN.k_chi], table[row, GAIN.k_y], table[row, GAIN.delta_y],
                        table[row, GAIN.k_ups], table[row, GAIN.k_z], table[row, GAIN.delta_z],
                        table[row, GAIN.k_x], table[row, GAIN.flow_max], table[row, GAIN.pitch_max])
    u_d, theta_d, psi_d = g[13], g[14], g[15]
    e_theta = wrap_angle(theta_d - theta)                                            # eq (20)
    e_psi = wrap_angle(psi_d - psi)
    started = table[row, STARTED] != 0.0
    theta_d_dot = psi_d_dot = 0.0
    if started:
        theta_d_dot = filtered_rate(table[row, RATES], wrap_angle(theta_d - table[row, SAMPLES]), keep, gain)
        psi_d_dot = filtered_rate(table[row, RATES + 1], wrap_angle(psi_d - table[row, SAMPLES + 1]), keep, gain)
    q_d, r_d = desired_rates(theta_d_dot, psi_d_dot, e_theta, e_psi, theta, r,       # eq (21)
                             table[row, GAIN.k_theta], table[row, GAIN.k_psi])
    # not in the paper: a turn-back (e_psi near pi) asks for a yaw rate the vehicle cannot
    # follow without sliding sideways into the flow limits; the paper's cases stay inside
    rate_max = table[row, GAIN.rate_max]
    q_d, r_d = saturate_float(q_d, rate_max), saturate_float(r_d, rate_max)
    e_u, e_q, e_r = u_d - u, q_d - q, r_d - r                                        # eq (22)
    e_u_dot, e_q_dot, e_r_dot, u_d_dot, q_d_dot, r_d_dot = _filtered_signals(
        (theta_d, psi_d, e_u, e_q, e_r, u_d, q_d, r_d), theta_d_dot, psi_d_dot, started, keep, gain, table, row)
    d_u, d_q, d_r, f_u, f_q, f_r = _fuzzy_channels(e_u, e_q, e_r, e_u_dot, e_q_dot, e_r_dot, double_input, table,
                                                   row)
    wrench = _law((theta, u, v, w, q, r), (f_u, f_q, f_r), u_d_dot, q_d_dot, r_d_dot, dt, periods, table, row)
    table[row, STARTED] = 1.0
    return g, (e_theta, e_psi, q_d, r_d, e_u, e_q, e_r, d_u, d_q, d_r, f_u, f_q, f_r), wrench


#: Rows of a batch step's output, one column per vehicle: Guidance, LAW_SIGNALS, the wrench.
GUIDANCE_ROWS = len(Guidance._fields)
WRENCH_ROW = GUIDANCE_ROWS + len(LAW_SIGNALS)
BATCH_ROWS = WRENCH_ROW + 3


@compiled
def control_law_batch(x: np.ndarray, y: np.ndarray, z: np.ndarray, theta: np.ndarray, psi: np.ndarray,
                      u: np.ndarray, v: np.ndarray, w: np.ndarray, q: np.ndarray, r: np.ndarray,
                      targets: np.ndarray, tangents: np.ndarray, speeds: np.ndarray,
                      keeps: np.ndarray, filter_gains: np.ndarray, dt: float, periods: int,
                      table: np.ndarray, out: np.ndarray) -> None:
    """`control_law` (single-input) for each vehicle i of a batch: its state x[i] .. r[i] (arrays
    of N, strided or not: the columns of the plant's (N, 10) states are read where they are),
    target targets[:, i], tangent tangents[:, i], speed, filter coefficients and row i of the
    table; its output (BATCH_ROWS) goes to out[:, i]."""
    for i in range(x.shape[0]):
        g, signals, wrench = control_law(x[i], y[i], z[i], theta[i], psi[i], u[i], v[i], w[i], q[i], r[i],
                                         targets[0, i], targets[1, i], targets[2, i], tangents[0, i], tangents[1, i],
                                         tangents[2, i], speeds[i], keeps[i], filter_gains[i], dt, periods, False,
                                         table, i)
        for k in range(GUIDANCE_ROWS):
            out[k, i] = g[k]
        for k in range(WRENCH_ROW - GUIDANCE_ROWS):
            out[GUIDANCE_ROWS + k, i] = signals[k]
        for k in range(3):
            out[WRENCH_ROW + k, i] = wrench[k]
