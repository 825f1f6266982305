import math

import numpy as np
import pytest

from link.vehicle import TABLE7, VehicleState, Wrench
from plant.disturbance import Disturbance, SineProfile, StepProfile
from plant.dynamics import rk4_step, state_derivative
from plant.plant import Plant

CALM = (0.0, 0.0, 0.0, 0.0, 0.0)


def calm(t):
    return CALM


def test_surge_decays_exponentially_with_d11_over_m11():
    s = VehicleState(0, 0, 0, 0, 0, 3.0, 0, 0, 0, 0)
    t = 0.0
    for _ in range(1000):
        s = rk4_step(s, t, 0.01, Wrench(0, 0, 0), calm, TABLE7)
        t += 0.01
    assert s.u == pytest.approx(3.0 * math.exp(-TABLE7.d11 / TABLE7.m11 * 10.0), rel=1e-9)
    # and the vehicle travelled the integral of u north
    assert s.x == pytest.approx(3.0 * TABLE7.m11 / TABLE7.d11 * (1 - math.exp(-TABLE7.d11 / TABLE7.m11 * 10)),
                                rel=1e-9)


def test_surge_force_equal_to_damping_keeps_speed_constant():
    s = VehicleState(0, 0, 0, 0, 0, 2.0, 0, 0, 0, 0)
    d = state_derivative(s, Wrench(TABLE7.d11 * 2.0, 0, 0), CALM, TABLE7)
    assert d[5] == 0.0 and d[0] == 2.0


def test_kinematics_eq1_pitched_down_moves_deeper_and_yaw_rate_scales_with_cos_theta():
    s = VehicleState(0, 0, 0, -0.3, 0.5, 2.0, 0, 0, 0, 0.1)
    d = state_derivative(s, Wrench(0, 0, 0), CALM, TABLE7)
    assert d[2] == pytest.approx(2.0 * math.sin(0.3))
    assert d[4] == pytest.approx(0.1 / math.cos(0.3))
    assert d[0] == pytest.approx(math.cos(0.3) * math.cos(0.5) * 2.0)


def test_restoring_moment_pitches_back_to_level():
    d = state_derivative(VehicleState(0, 0, 0, 0.2, 0, 0, 0, 0, 0, 0), Wrench(0, 0, 0), CALM, TABLE7)
    assert d[8] == pytest.approx(-TABLE7.G * TABLE7.h * math.sin(0.2) / TABLE7.m55)


def test_disturbances_of_section_4_scale_with_the_masses_and_profile():
    dist = Disturbance(TABLE7, StepProfile(0.0, 60.0))
    assert dist(30.0) == pytest.approx((-0.2 * 1116, 0.1 * 2133, -0.1 * 2133, 0.1 * 4061, -0.2 * 4061))
    assert dist(60.5) == (0.0, 0.0, 0.0, 0.0, 0.0)
    sine = SineProfile()
    assert sine(math.pi / 0.4) == pytest.approx(1.1)


def test_state_derivative_works_element_wise_on_arrays():
    s = VehicleState(*(np.full(3, v) for v in (1, 2, 3, 0.1, 0.2, 3.0, 0.1, 0.2, 0.01, 0.02)))
    arr = state_derivative(s, Wrench(10, 1, 1), CALM, TABLE7)
    one = state_derivative(VehicleState(1, 2, 3, 0.1, 0.2, 3.0, 0.1, 0.2, 0.01, 0.02), Wrench(10, 1, 1), CALM,
                           TABLE7)
    assert np.allclose([a[1] for a in arr], one)


def test_plant_rejects_periods_that_are_not_whole_rk4_steps_and_non_finite_states():
    p = Plant(VehicleState(0, 0, 0, 0, 0, 1, 0, 0, 0, 0))
    assert p.substeps(0.02) == 2
    with pytest.raises(ValueError, match="multiple"):
        p.advance(Wrench(0, 0, 0), 0.015)
    with pytest.raises(ValueError, match="finite"):
        Plant(VehicleState(float("nan"), 0, 0, 0, 0, 1, 0, 0, 0, 0))
