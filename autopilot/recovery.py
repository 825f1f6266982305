"""Attitude recovery: the flight envelope around the paper's law (not in the paper).

The paper's law (eqs 20-26) is derived for forward flight near level: eq (21) divides by
cos(theta), and eq (18) assumes the body's nose points roughly along the flow. A vehicle left
without control in the section-4 water (0.1 m55 d = 406 N m of pitch moment against G h = 69 N m
of restoring moment) pitches over within seconds; from there the law alone cannot bring it back
(it turns the wrong way in yaw once |theta| > 90 deg, where psi' = r / cos(theta) changes sign).

So every controlled mode runs behind an `AttitudeGuard`: when |theta| exceeds RCV_PITCH the
vehicle recovers its attitude with `recovery_wrench` (level the pitch, stop the yaw, drive forward
only once nearly level), and hands back to the mode's law once it is level, calm and at speed
again. The recovery law uses the same feedback-linearising terms as the paper's law (`feedforward_terms`, under
eq 23), with a rate loop on pitch and yaw and a speed loop on surge:

    q_ref = sat(K_PITCH * wrap(-theta), Q_MAX);  tau_q = tau_q0 + m55 K_RATE (q_ref - q)
    tau_r = tau_r0 + m66 K_RATE (0 - r);         tau_u = tau_u0 + m11 K_SURGE (u_ref - u)
    u_ref = U_d max(0, 1 - |wrap(theta)| / SURGE_PITCH)

each saturated to LIM_TAU_*. The unknown disturbance leaves a small steady error
(406 N m / (m55 K_RATE) = 0.05 rad/s of pitch rate), which the exit thresholds allow for.
Surge waits for the pitch: the Munk moment (m33 - m11) u w of eq (2) grows with speed and heave
(3 m/s of surge against 4 m/s of heave is 12 kN m, more than LIM_TAU_Q), so a vehicle that
drives forward while pitched cannot level itself. The hand-back waits for the surge speed too
(EXIT_SPEED_FRACTION of U_d): slow, the flow
angles that the section-4 water drives (1.5 m/s of heave) are large, and eq (18) would ask for
the steep pitch the guard has just left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.kernel.geometry import wrap_angle
from autopilot.kernel.limits import saturate_float
from autopilot.kernel.vehicle import VehicleParams
from autopilot.law import feedforward_terms, model_vector
from autopilot.params import Gains
from link.wire import VehicleState, Wrench

K_PITCH = 1.0  # [1/s] pitch angle error -> pitch rate reference
Q_MAX = 0.5  # [rad/s] pitch rate reference limit while recovering
K_RATE = 2.0  # [1/s] pitch and yaw rate loops
K_SURGE = 1.0  # [1/s] surge speed loop
SURGE_PITCH = math.radians(30.0)  # [rad] no forward speed asked for beyond this pitch

#: leave recovery when the vehicle is this level and calm (hysteresis against RCV_PITCH)
EXIT_PITCH = math.radians(10.0)
EXIT_PITCH_RATE = 0.1  # [rad/s]
EXIT_YAW_RATE = 0.2  # [rad/s]
EXIT_SPEED_FRACTION = 0.8  # of the desired speed U_d


def recovery_wrench(state: VehicleState, model: VehicleParams, gains: Gains, speed_d: float) -> Wrench:
    """The recovery law of the module docstring: level pitch, zero yaw rate, surge at `speed_d`
    (U_d) [m/s]. Works from any attitude (theta on the whole circle); returns the saturated wrench."""
    tau_u0, tau_q0, tau_r0 = feedforward_terms(model_vector(model), state.theta, state.u, state.v, state.w,
                                               state.q, state.r)
    pitch = wrap_angle(state.theta)
    q_ref = saturate_float(-K_PITCH * pitch, Q_MAX)
    u_ref = speed_d * max(0.0, 1.0 - abs(pitch) / SURGE_PITCH)
    return Wrench(saturate_float(tau_u0 + model.m11 * K_SURGE * (u_ref - state.u), gains.tau_u_max),
                  saturate_float(tau_q0 + model.m55 * K_RATE * (q_ref - state.q), gains.tau_q_max),
                  saturate_float(tau_r0 + model.m66 * K_RATE * (0.0 - state.r), gains.tau_r_max))


def is_level(state: VehicleState, speed_d: float) -> bool:
    """Level, calm and fast enough to hand back to the paper's law (exit thresholds above)."""
    return (abs(wrap_angle(state.theta)) < EXIT_PITCH and abs(state.q) < EXIT_PITCH_RATE
            and abs(state.r) < EXIT_YAW_RATE and state.u > EXIT_SPEED_FRACTION * speed_d)


@dataclass
class AttitudeGuard:
    """Hysteresis between the mode's law and the recovery law.

    `update(state, limit, speed_d)` says whether this step is a recovery step: it enters when
    |theta| > `limit` (RCV_PITCH) and leaves once `is_level` at the desired speed `speed_d`.
    `entered` / `left` are True on the step the guard changed, for the announcements."""

    recovering: bool = False
    entered: bool = False
    left: bool = False

    def update(self, state: VehicleState, limit: float, speed_d: float) -> bool:
        was = self.recovering
        if not was and abs(wrap_angle(state.theta)) > limit:
            self.recovering = True
        elif was and is_level(state, speed_d):
            self.recovering = False
        self.entered = self.recovering and not was
        self.left = was and not self.recovering
        return self.recovering

    def reset(self) -> None:
        self.recovering = self.entered = self.left = False
