import math
import random

import numpy as np
import pytest

from autopilot.guidance import (
    attack_sideslip,
    desired_azimuth_elevation,
    desired_pitch_yaw,
    desired_surge,
    guidance,
    los_angles,
    path_errors,
    path_parameter_rate,
)
from autopilot.kernel.geometry import (
    azimuth_elevation,
    direction_angles,
    rotate_zy,
    rotate_zy_transposed,
    rotation_trig,
    wrap_angle,
)
from autopilot.params import Gains


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


EX = np.array([1.0, 0.0, 0.0])


def test_wrap_angle_maps_into_minus_pi_excluded_to_pi_included():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(0.3 + 8 * math.pi) == pytest.approx(0.3)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)
    assert wrap_angle(0.3) == 0.3 and wrap_angle(-0.3) == -0.3  # inside: as it is
    assert math.isnan(wrap_angle(math.nan))


def test_rotations_match_matrices_and_transpose_inverts():
    rng = random.Random(1)
    for _ in range(50):
        chi, ups = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5)
        v = tuple(rng.uniform(-5, 5) for _ in range(3))
        assert np.allclose(rotate_zy(chi, ups, v), rz(chi) @ ry(ups) @ np.array(v))
        assert np.allclose(rotate_zy_transposed(rotation_trig(chi, ups), *rotate_zy(chi, ups, v)), v)


def test_direction_angles_trig_is_that_of_the_angles_even_vertical_or_zero():
    rng = random.Random(3)
    vectors = [tuple(rng.uniform(-5, 5) for _ in range(3)) for _ in range(200)]
    vectors += [(0.0, 0.0, 2.0), (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (1e-300, 0.0, 1.0),
                (1e200, -1e200, 3e199)]
    for v in vectors:
        chi, ups, trig = direction_angles(*v)
        assert (chi, ups) == azimuth_elevation(*v)
        assert trig == pytest.approx(rotation_trig(chi, ups), abs=1e-14)

def test_azimuth_elevation_of_velocity_eq19_climbing_is_positive():
    chi, ups = azimuth_elevation(0.0, 1.0, -1.0)
    assert chi == pytest.approx(math.pi / 2)
    assert ups == pytest.approx(math.pi / 4)
    assert azimuth_elevation(0.0, 0.0, 2.0)[1] == pytest.approx(-math.pi / 2)


def test_eq14_satisfies_the_rotation_identity_of_eq13():
    rng = random.Random(2)
    for _ in range(200):
        chi_p, ups_p = rng.uniform(-3.1, 3.1), rng.uniform(-1.2, 1.2)
        chi_r, ups_r = rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)
        chi_d, ups_d, trig = desired_azimuth_elevation(rotation_trig(chi_p, ups_p), rotation_trig(chi_r, ups_r))
        lhs = rz(chi_p) @ ry(ups_p) @ rz(chi_r) @ ry(ups_r) @ EX
        rhs = rz(chi_d) @ ry(ups_d) @ EX
        assert np.allclose(lhs, rhs, atol=1e-12)
        assert trig == pytest.approx(rotation_trig(chi_d, ups_d), abs=1e-12)


def test_eq18_satisfies_the_rotation_identity_of_eq17():
    rng = random.Random(4)
    for _ in range(200):
        chi_d, ups_d = rng.uniform(-3.1, 3.1), rng.uniform(-0.6, 0.6)
        alpha, beta = rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4)
        theta_d, psi_d = desired_pitch_yaw(rotation_trig(chi_d, ups_d), alpha, math.cos(beta), math.sin(beta))
        # R_z^T(-beta) = R_z(beta); R_y^T(alpha) = R_y(-alpha)
        lhs = rz(psi_d) @ ry(theta_d) @ ry(-alpha) @ rz(beta) @ EX
        rhs = rz(chi_d) @ ry(ups_d) @ EX
        assert np.allclose(lhs, rhs, atol=1e-12)


def test_eq18_heading_at_a_vertical_desired_direction_is_the_limit_of_the_nearly_vertical_one():
    for chi_d in (1.0, -2.0, 3.0):
        for beta in (0.0, 0.1, -0.3):
            nearly = desired_pitch_yaw(rotation_trig(chi_d, math.pi / 2 - 1e-9), 0.0, math.cos(beta), math.sin(beta))
            vertical = desired_pitch_yaw((math.cos(chi_d), math.sin(chi_d), 0.0, 1.0), 0.0, math.cos(beta),
                                         math.sin(beta))
            assert vertical[0] == pytest.approx(nearly[0], abs=1e-6)
            assert wrap_angle(vertical[1] - nearly[1]) == pytest.approx(0.0, abs=1e-6)


def test_attack_and_sideslip_follow_remark2_and_vanish_at_rest():
    speed, alpha, beta = attack_sideslip(3.0, 1.0, 0.5)
    assert speed == pytest.approx(math.sqrt(10.25))
    assert beta == pytest.approx(math.asin(1.0 / speed))
    assert alpha == pytest.approx(math.atan2(0.5, 3.0))
    # u = U cos(alpha) cos(beta): eq (16) at U_d = U gives u back
    assert desired_surge(speed, math.cos(alpha), math.cos(beta)) == pytest.approx(3.0)
    assert attack_sideslip(0.0, 0.0, 0.0) == (0.0, 0.0, 0.0)


def test_path_errors_eq6_hand_computed_for_a_north_line():
    # path heading east (chi_p = pi/2), level: vehicle 2 m north of it and 3 m deeper, 1 m ahead
    x_e, y_e, z_e = path_errors(2.0, 1.0, 53.0, 0.0, 0.0, 50.0, rotation_trig(math.pi / 2, 0.0))
    assert (x_e, y_e, z_e) == pytest.approx((1.0, -2.0, 3.0))


def test_los_angles_eq11_steer_back_towards_the_path():
    g = Gains()
    gains = (g.k_chi, g.k_y, g.delta_y, g.k_ups, g.k_z, g.delta_z)
    chi_r, ups_r = los_angles(5.0, 5.0, *gains)   # right of and below the path
    assert chi_r < 0.0 and ups_r > 0.0            # turn left and climb
    assert abs(los_angles(1e6, 1e6, *gains)[0]) == pytest.approx(g.k_chi)


def test_path_parameter_rate_eq10_moves_target_at_desired_speed_on_path():
    assert path_parameter_rate(0.0, 1.0, 1.0, 80.0, 4.5, 0.5) == pytest.approx(4.5 / 80.0)  # chi_r = ups_r = 0
    assert path_parameter_rate(2.0, 1.0, 1.0, 1.0, 4.5, 0.5) == pytest.approx(5.5)


def test_guidance_on_the_path_aligned_asks_for_the_path_direction():
    g = Gains()
    out = guidance((0.0, 10.0, 50.0), 4.5, 0.0, 0.0, (0.0, 10.0, 50.0), (1.0, 0.0, 0.0), g, 4.5)
    assert (out.x_e, out.y_e, out.z_e) == (0.0, 0.0, 0.0)
    assert out.theta_d == pytest.approx(0.0) and out.psi_d == pytest.approx(0.0)
    assert out.u_d == pytest.approx(4.5)
