import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control import Controller, ControlOutput
from autopilot.kernel.limits import saturate_float
from autopilot.kernel.vehicle import TABLE7
from autopilot.law import (
    INTEGRALS,
    LAW_SIGNALS,
    desired_rates,
    feedforward_terms,
    filter_coefficients,
    filtered_rate,
    law_mean_over_hold,
    model_vector,
)
from autopilot.params import Gains
from autopilot.path import Line, PathSequence
from link.wire import VehicleState, Wrench
from plant.dynamics import state_derivative

CALM = (0.0, 0.0, 0.0, 0.0, 0.0)


def test_the_law_returns_its_signals_in_the_order_of_the_control_output():
    assert ControlOutput._fields[3:3 + len(LAW_SIGNALS)] == LAW_SIGNALS
    assert ControlOutput._fields[3 + len(LAW_SIGNALS)] == "wrench"


def test_feedforward_terms_cancel_the_model_so_each_channel_follows_its_input():
    s = VehicleState(0, 0, 0, 0.2, 0.1, 3.0, 0.4, -0.3, 0.05, -0.07)
    tau_u0, tau_q0, tau_r0 = feedforward_terms(model_vector(TABLE7), s.theta, s.u, s.v, s.w, s.q, s.r)
    a_u, a_q, a_r = 0.1, -0.02, 0.03
    wrench = Wrench(tau_u0 + TABLE7.m11 * a_u, tau_q0 + TABLE7.m55 * a_q, tau_r0 + TABLE7.m66 * a_r)
    d = state_derivative(s, wrench, CALM, TABLE7)
    assert (d[5], d[8], d[9]) == pytest.approx((a_u, a_q, a_r))


def test_desired_yaw_rate_eq21_gives_psi_dot_equal_to_the_reference_when_tracked():
    theta, psi_d_dot, e_psi, k_psi = 0.3, 0.02, 0.1, 1.0
    r = math.cos(theta) * (psi_d_dot + k_psi * e_psi)
    q_d, r_d = desired_rates(0.0, psi_d_dot, 0.0, e_psi, theta, r, 1.0, k_psi)
    assert r_d == pytest.approx(r)          # eq (21) is consistent at r = r_d
    assert r_d / math.cos(theta) == pytest.approx(psi_d_dot + k_psi * e_psi)  # psi' of eq (1)


def test_saturate_clamps_and_never_passes_a_non_finite_value():
    assert saturate_float(5.0, 2.0) == 2.0 and saturate_float(-5.0, 2.0) == -2.0 and saturate_float(1.0, 2.0) == 1.0
    assert saturate_float(math.nan, 2.0) == 0.0 and saturate_float(math.inf, 2.0) == 0.0


def test_filtered_rate_follows_a_ramp_and_ignores_angle_wrap():
    dt, tau = 0.02, 0.05
    keep, gain = filter_coefficients(tau, dt)
    rate = 0.0
    for _ in range(1, 200):
        rate = filtered_rate(rate, 0.5 * dt, keep, gain)
    assert rate == pytest.approx(0.5)
    # psi_d crossing +-pi: the controller differentiates the wrapped change
    path = PathSequence((Line((0, 0, 10), (-100, 0.001, 10)),))   # heading near pi
    ctl = Controller(path, Gains(deriv_tau=tau), dt)
    state = VehicleState(0, 0, 10, 0, math.pi, 3, 0, 0, 0, 0)
    first, second = ctl.step(state), ctl.step(state._replace(y=0.02))
    assert abs(first.guidance.psi_d - second.guidance.psi_d) > math.pi       # it crossed
    assert abs(ctl.state.rates[1]) < 1.0                                      # a small rate, not 2 pi / dt


def test_filtered_derivative_of_a_sampled_ramp_equals_the_continuous_filter_at_every_sample():
    # s / (T s + 1) driven by x = a t from rest: D(t) = a (1 - exp(-t / T)); a backward-Euler
    # filter lags it (at t = dt by 11 %), the exact one matches it sample by sample
    dt, tau, slope = 0.02, 0.05, 0.7
    keep, gain = filter_coefficients(tau, dt)
    rate = 0.0
    for k in range(1, 40):
        rate = filtered_rate(rate, slope * dt, keep, gain)
        assert rate == pytest.approx(slope * (1 - math.exp(-k * dt / tau)), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(tau=st.floats(0.001, 2.0), dt=st.floats(0.001, 0.2), slope=st.floats(-10.0, 10.0),
       coefficients=st.tuples(*(st.floats(-100.0, 100.0),) * 3), t=st.floats(0.0, 100.0))
def test_discretisation_is_exact_for_ramps_and_parabolas(tau, dt, slope, coefficients, t):
    # the filter from rest on a ramp equals s / (T s + 1) at every sample; the held value of a
    # law that is a parabola in time is its mean over the next period
    keep, gain = filter_coefficients(tau, dt)
    rate = 0.0
    for k in range(1, 6):
        rate = filtered_rate(rate, slope * dt, keep, gain)
        assert rate == pytest.approx(slope * -math.expm1(-k * dt / tau), rel=1e-9, abs=1e-9)
    c0, c1, c2 = coefficients

    def law(time):
        return (c0 + c1 * time + c2 * time * time,) * 3

    b = t + dt
    mean = c0 + c1 * (t + b) / 2 + c2 * (t * t + t * b + b * b) / 3
    held = law_mean_over_hold(law(t), law(t - dt), law(t - 2 * dt), 2)
    assert held[0] == pytest.approx(mean, rel=1e-9, abs=1e-6 * (1 + abs(c2) * (1 + t) ** 2))


def test_filtered_derivative_without_a_time_constant_is_the_plain_difference():
    keep, gain = filter_coefficients(0.0, 0.02)
    assert (keep, gain) == (0.0, 50.0)


def test_held_law_is_its_mean_over_the_next_period_for_a_parabola_or_a_line():
    def law(t):
        return (3.0 + 2.0 * t - 5.0 * t * t, -1.0 + 0.5 * t, 7.0)

    def mean_next(t, dt):  # exact mean of law over [t, t + dt]
        a, b = t, t + dt
        return (3.0 + (b * b - a * a) / (b - a) - 5.0 * (b ** 3 - a ** 3) / (3 * (b - a)),
                -1.0 + 0.25 * (a + b), 7.0)

    t, dt = 1.3, 0.02
    unknown = (math.nan,) * 3  # a value the count says is not known is never read
    three = law_mean_over_hold(law(t), law(t - dt), law(t - 2 * dt), 2)
    assert three == pytest.approx(mean_next(t, dt), rel=1e-12)
    two = law_mean_over_hold(law(t), law(t - dt), unknown, 1)
    assert two[1] == pytest.approx(mean_next(t, dt)[1], rel=1e-12)   # linear: exact from two
    late = law_mean_over_hold(law(t), law(t - 3 * dt), law(t - 4 * dt), 2, 3)
    assert late[1] == pytest.approx(mean_next(t, dt)[1], rel=1e-12)  # a slope over the missed span
    assert law_mean_over_hold(law(t), unknown, unknown, 0) == law(t)  # nothing known: the law itself


def test_integral_follows_the_trapezoidal_rule_of_the_fuzzy_output():
    # level flight on the path, accelerating towards U_d = 4.5 m/s: the surge fuzzy output
    # changes every step; k_f f is integrated by the trapezoidal rule, the first step by f dt
    ctl = Controller(PathSequence((Line((0, 0, 10), (1000, 0, 10)),)), dt=0.02)
    f_previous, integral, outputs = None, 0.0, set()
    for k in range(5):
        out = ctl.step(VehicleState(4.3 * k * 0.02, 0, 10, 0, 0, 4.3 + 0.03 * k, 0, 0, 0, 0))
        outputs.add(out.f_u)
        increment = out.f_u if f_previous is None else (out.f_u + f_previous) / 2
        integral += ctl.gains.k_f_u * increment * 0.02
        f_previous = out.f_u
        assert ctl.state.integral_u == pytest.approx(integral, rel=1e-12)
    assert len(outputs) == 5


def test_controller_turns_a_non_finite_state_into_zero_forces():
    ctl = Controller(PathSequence((Line((0, 0, 10), (100, 0, 10)),)))
    ctl.step(VehicleState(0, 0, 10, 0, 0, 2, 0, 0, 0, 0))
    memory = (ctl.state.w, ctl.state.integral_u, ctl.state.integral_r)
    for bad in (math.nan, math.inf):
        out = ctl.step(VehicleState(bad, 0, 10, 0, 0, 2, 0, 0, 0, 0))
        assert out.wrench == Wrench(0.0, 0.0, 0.0)
    assert (ctl.state.w, ctl.state.integral_u, ctl.state.integral_r) == memory  # memories untouched


def test_controller_saturates_to_the_parameter_limits():
    gains = Gains(tau_u_max=5.0)
    ctl = Controller(PathSequence((Line((0, 0, 10), (100, 0, 10)),)), gains)
    out = ctl.step(VehicleState(0, 0, 10, 0, 0, 0.0, 0, 0, 0, 0))
    assert out.wrench.tau_u == 5.0


def test_new_gains_act_on_the_next_step_and_keep_the_memory_and_a_reset_keeps_the_gains():
    path = PathSequence((Line((0, 0, 10), (1000, 0, 10)),))
    state = VehicleState(0, 3, 12, 0.1, 0.2, 3.0, 0.1, 0.05, 0.02, -0.03)
    ctl = Controller(path)
    for _ in range(3):
        ctl.step(state)
    memory = ctl.state.memory.copy()
    ctl.set_gains(Gains(tau_r_max=1.0, k_f_u=0.0))
    assert (ctl.state.memory == memory).all()                                 # what the law has learnt stays
    out = ctl.step(state)
    assert abs(out.wrench.tau_r) <= 1.0 and ctl.state.integral_u == memory[0, INTEGRALS]  # k_f_u = 0: no change
    ctl.reset()
    assert not ctl.state.memory.any()
    assert abs(ctl.step(state).wrench.tau_r) <= 1.0                            # the gains in use survive a reset


def test_controller_rejects_bad_configuration():
    path = PathSequence((Line((0, 0, 10), (100, 0, 10)),))
    with pytest.raises(ValueError, match="period"):
        Controller(path, dt=0.0)
    with pytest.raises(ValueError, match="controller"):
        Controller(path, controller="triple")


def test_double_input_controller_uses_the_switching_line_slope_lambda():
    path = PathSequence((Line((0, 0, 10), (1000, 0, 10)),))
    state = VehicleState(0, 3, 12, 0.1, 0.2, 3.0, 0.1, 0.05, 0.02, -0.03)
    outputs = {}
    for lam in (0.5, 1.0):
        ctl = Controller(path, Gains(lam=lam), controller="double")
        ctl.step(state)
        outputs[lam] = ctl.step(state._replace(x=0.06, q=0.03))
    assert outputs[0.5].f_q != outputs[1.0].f_q and outputs[0.5].wrench != outputs[1.0].wrench
