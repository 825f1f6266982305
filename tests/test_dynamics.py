import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.kernel.vehicle import TABLE7, coefficients, kinematics
from link.wire import VehicleState, Wrench
from plant.disturbance import Disturbance, SineProfile, StepProfile
from plant.dynamics import STILL_WATER, rk4_step, state_derivative
from plant.plant import Plant

CALM = (0.0, 0.0, 0.0, 0.0, 0.0)
NO_FORCES = (CALM, CALM, CALM)
STILL = (STILL_WATER, STILL_WATER, STILL_WATER)


def stage_forces(disturbance, t, h):
    """tau_E at the stage times of an RK4 step of h from t."""
    return (disturbance(t), disturbance(t + 0.5 * h), disturbance(t + h))


def test_surge_decays_exponentially_with_d11_over_m11():
    s = VehicleState(0, 0, 0, 0, 0, 3.0, 0, 0, 0, 0)
    t = 0.0
    for _ in range(1000):
        s = rk4_step(s, 0.01, Wrench(0, 0, 0), NO_FORCES, coefficients(TABLE7), STILL, False)
        t += 0.01
    s = VehicleState(*s)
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


def test_a_control_period_is_rk4_steps_from_the_plants_clock_with_the_disturbance_at_each_stage_time():
    # the step profile switches off at 0.015 s, inside the second RK4 step of the 0.02 s period
    start = VehicleState(0, 0, 5, 0.1, 0.2, 1.5, 0.1, 0.0, 0.01, 0.02)
    dist = Disturbance(TABLE7, StepProfile(0.0, 0.015))
    plant = Plant(start, profile=dist.profile)
    s, t = start, 0.0
    for _ in range(2):
        s = rk4_step(s, 0.01, (80.0, 5.0, 10.0), stage_forces(dist, t, 0.01), coefficients(TABLE7), STILL, False)
        t += 0.01
    assert tuple(plant.advance(Wrench(80.0, 5.0, 10.0), 0.02)) == s
    assert plant.t == 0.02 and plant.steps == 2
    assert stage_forces(dist, 0.01, 0.01)[2] == CALM != stage_forces(dist, 0.01, 0.01)[1]


def test_state_derivative_takes_the_vehicle_as_its_coefficients_or_as_the_table():
    s = VehicleState(1, 2, 3, 0.1, 0.2, 3.0, 0.1, 0.2, 0.01, 0.02)
    one = state_derivative(s, Wrench(10, 1, 1), CALM, TABLE7)
    assert state_derivative(tuple(map(float, s)), (10.0, 1.0, 1.0), CALM, coefficients(TABLE7)) == one
    assert state_derivative(np.array(s, dtype=float), (10.0, 1.0, 1.0), CALM, TABLE7) == one


def test_a_plant_of_n_vehicles_broadcasts_the_initial_state_and_matches_each_vehicle_alone():
    start = VehicleState(0, 0, 5, 0.1, 0.2, 1.5, 0, 0, 0, 0)
    batch = Plant(start._replace(u=np.array([1.0, 2.0])), profile=SineProfile(), disturbance_scale=[1.0, 0.5],
                  vehicles=2)
    assert all(np.shape(v) == (2,) for v in batch.state)
    alone = [Plant(start._replace(u=u), profile=SineProfile(), disturbance_scale=k)
             for u, k in ((1.0, 1.0), (2.0, 0.5))]
    for _ in range(50):
        b = batch.advance(Wrench(80.0, 5.0, 10.0), 0.02)
        singles = [p.advance(Wrench(80.0, 5.0, 10.0), 0.02) for p in alone]
    for i, s in enumerate(singles):
        assert tuple(float(v[i]) for v in b) == tuple(s)


_angle = st.floats(-3.0, 3.0)
_speed = st.floats(-3.0, 3.0)
_vehicle_start = st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(0, 80), _angle, _angle,
                           _speed, _speed, _speed, st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))
_wrench = st.tuples(st.floats(-500, 500), st.floats(-200, 200), st.floats(-200, 200))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(_vehicle_start, _wrench, st.floats(0.0, 2.0)), min_size=1, max_size=4))
def test_each_vehicle_of_a_batch_plant_is_bit_identical_to_that_vehicle_alone(vehicles):
    starts = [VehicleState(*start) for start, _, _ in vehicles]
    batch = Plant(VehicleState(*(np.array(column) for column in zip(*starts))), profile=SineProfile(),
                  disturbance_scale=np.array([k for _, _, k in vehicles]), vehicles=len(vehicles))
    alone = [Plant(start, profile=SineProfile(), disturbance_scale=k) for start, (_, _, k) in zip(starts, vehicles)]
    wrench = Wrench(*(np.array(column) for column in zip(*(w for _, w, _ in vehicles))))
    for _ in range(5):
        b = batch.advance(wrench, 0.02)
        singles = [p.advance(Wrench(*w), 0.02) for p, (_, w, _) in zip(alone, vehicles)]
    for i, s in enumerate(singles):
        assert tuple(float(v[i]) for v in b) == tuple(s)


def test_a_plant_set_back_to_an_earlier_state_integrates_from_it_again_and_old_states_stay_as_they_were():
    for vehicles in (None, 3):
        plant = Plant(VehicleState(0, 0, 5, 0.1, 0.2, 1.5, 0, 0, 0, 0), profile=SineProfile(), vehicles=vehicles)
        before, t, steps = plant.state, plant.t, plant.steps
        first = plant.advance(Wrench(80.0, 5.0, 10.0), 0.02)
        kept = tuple(np.copy(v) for v in first)
        plant.advance(Wrench(80.0, 5.0, 10.0), 0.02)
        assert all(np.array_equal(a, b) for a, b in zip(first, kept))      # advancing made a new state
        plant.state, plant.t, plant.steps = before, t, steps                # what plant/node.py does
        again = plant.advance(Wrench(80.0, 5.0, 10.0), 0.02)
        assert all(np.array_equal(a, b) for a, b in zip(again, first))
        assert vehicles is None or plant.states.shape == (3, 10)


def test_plant_rejects_periods_that_are_not_whole_rk4_steps_and_non_finite_states():
    p = Plant(VehicleState(0, 0, 0, 0, 0, 1, 0, 0, 0, 0))
    assert p.substeps(0.02) == 2
    with pytest.raises(ValueError, match="multiple"):
        p.advance(Wrench(0, 0, 0), 0.015)
    with pytest.raises(ValueError, match="finite"):
        Plant(VehicleState(float("nan"), 0, 0, 0, 0, 1, 0, 0, 0, 0))


# ------------------------------------------------------------- every attitude is physics
VERTICAL_CONE = math.cos(math.radians(85.0))


def _energy(s, p=TABLE7) -> float:
    """Kinetic energy of eq (2)'s inertias plus the restoring potential G h (1 - cos theta)."""
    ke = 0.5 * (p.m11 * s.u ** 2 + p.m22 * s.v ** 2 + p.m33 * s.w ** 2 + p.m55 * s.q ** 2 + p.m66 * s.r ** 2)
    return ke + p.G * p.h * (1.0 - math.cos(s.theta))


def _energy_bound(force_max, p=TABLE7) -> float:
    """The Coriolis terms of eq (2) do no work, so E' = F.x - sum d_i x_i^2: E only grows inside
    the ellipsoid sum d_i (x_i - F_i / 2 d_i)^2 <= sum F_i^2 / 4 d_i; the largest kinetic energy
    there, plus the whole potential 2 G h, bounds E for ever."""
    masses = (p.m11, p.m22, p.m33, p.m55, p.m66)
    damping = (p.d11, p.d22, p.d33, p.d55, p.d66)
    radius2 = sum(f * f / (4.0 * d) for f, d in zip(force_max, damping))
    return sum(0.5 * m * (abs(f) / (2.0 * d) + math.sqrt(radius2 / d)) ** 2
               for f, m, d in zip(force_max, masses, damping)) + 2.0 * p.G * p.h


def test_unforced_vehicle_in_the_helix_disturbance_tumbles_through_the_vertical_and_keeps_integrating():
    from tools.cases import helix_case
    case = helix_case()
    plant = Plant(case.initial, TABLE7, case.profile)
    force_max = tuple(abs(a) * 1.1 for a in Disturbance(TABLE7, SineProfile(1.0, 1.0, 0.0))(0.0))
    bound = max(_energy(plant.state), _energy_bound(force_max))
    thetas, energies, heading_steps, yaw_rates = [], [], [], []
    for _ in range(6000):                                        # 120 s of zero forces
        psi = plant.state.psi
        s = plant.advance(Wrench(0.0, 0.0, 0.0), 0.02)
        assert all(math.isfinite(v) for v in s)
        thetas.append(s.theta)
        energies.append(_energy(s))
        heading_steps.append(abs(s.psi - psi))
        yaw_rates.append(abs(s.r))
    assert max(abs(t) for t in thetas) > 4.0 * math.pi            # over the top, loop after loop
    assert max(energies) <= bound                                  # no blow-up of u, v, w, q, r
    assert max(heading_steps) <= 1.1 * max(yaw_rates) / VERTICAL_CONE * 0.02   # psi' bounded near the vertical


def test_vehicle_placed_exactly_vertical_with_a_yaw_rate_integrates_with_a_bounded_heading_rate():
    s = VehicleState(0, 0, 0, math.pi / 2, 0.3, 1.0, 0, 0, 0, 0.2)
    d = state_derivative(s, Wrench(0, 0, 0), CALM, TABLE7)
    assert abs(d[4]) <= 0.2 / VERTICAL_CONE
    plant = Plant(s)
    for _ in range(500):
        plant.advance(Wrench(0, 0, 0), 0.02)
    assert all(math.isfinite(v) for v in plant.state)
    assert abs(plant.state.psi - 0.3) <= 10.0 * 0.2 / VERTICAL_CONE


def test_heading_rate_is_eq1_outside_the_vertical_cone_and_continuous_at_its_edge():
    r = 0.1
    for theta in (0.0, 0.7, -1.2, math.radians(84.9), math.pi - 0.3, 2.0 * math.pi + 0.2):
        assert kinematics(VehicleState(0, 0, 0, theta, 0, 0, 0, 0, 0, r))[4] == r / math.cos(theta)
    edge = math.radians(85.0)
    inside = kinematics(VehicleState(0, 0, 0, edge + 1e-9, 0, 0, 0, 0, 0, r))[4]
    assert inside == pytest.approx(r / math.cos(edge), rel=1e-6)
    assert kinematics(VehicleState(0, 0, 0, math.radians(89.0), 0, 0, 0, 0, 0, r))[4] < r / math.cos(edge)
    assert kinematics(VehicleState(0, 0, 0, math.pi - edge - 1e-9, 0, 0, 0, 0, 0, r))[4] == pytest.approx(
        -r / math.cos(edge), rel=1e-6)                             # belly-up side: psi' changes sign with cos


