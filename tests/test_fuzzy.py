import math
import random

import numpy as np
import pytest

from autopilot.fuzzy import (
    RULE_INTERCEPTS,
    breakpoints,
    double_input_output,
    fuzzy_surface,
    signed_distance,
    surface_output,
    weighted_average_output,
)
from autopilot.params import sigma_limit

TABLE5_6 = {0.5: (0.0546, 0.0845, 0.2364), 1.0: (0.0532, 0.0807, 0.2045), 1.5: (0.0537, 0.0821, 0.2154)}


@pytest.mark.parametrize("lam", sorted(TABLE5_6))
def test_tables_5_and_6_reproduced_to_four_decimals(lam):
    for sigma, expected in zip((-0.15, 0.0, 0.15), TABLE5_6[lam]):
        s = fuzzy_surface(sigma, lam, a=0.2)
        assert round(surface_output(s, 0.05), 4) == expected
        assert round(surface_output(s, -0.05), 4) == -expected
        assert surface_output(s, 0.0) == 0.0


def test_surface_is_continuous_at_every_breakpoint_for_random_settings():
    rng = random.Random(7)
    for _ in range(300):
        lam = rng.uniform(0.01, 20.0)
        limit = sigma_limit(lam)
        sigma = rng.uniform(-0.999 * limit, 0.999 * limit)
        s = fuzzy_surface(sigma, lam, a=rng.uniform(0.0, 1.0))
        for x in s.x:
            left, right = surface_output(s, x - 1e-10), surface_output(s, x + 1e-10)
            assert abs(left - right) < 1e-6, (lam, sigma, x)


def test_closed_form_eq32_equals_literal_weighted_average_eq28():
    rng = random.Random(3)
    for _ in range(200):
        lam = rng.uniform(0.1, 5.0)
        sigma = rng.uniform(-0.9, 0.9) * sigma_limit(lam)
        s = fuzzy_surface(sigma, lam)
        d = rng.uniform(-2.0, 2.0)
        assert surface_output(s, d) == pytest.approx(weighted_average_output(s, d), abs=1e-12)


def test_kappa_gamma_match_table4_with_the_notes_corrections():
    lam, sigma, a = 0.8, 0.1, 0.2
    s = fuzzy_surface(sigma, lam, a)
    root = math.sqrt(1 + lam * lam)
    assert s.kappa[1] == pytest.approx(2 * root / (1 + lam + 6 * sigma * root) + a)
    assert s.kappa[2] == pytest.approx(2 * root / (1 + lam) + a)
    assert s.kappa[3] == pytest.approx(2 * root / (1 + lam - 6 * sigma * root) + a)
    assert s.gamma[1] == pytest.approx(-6 * sigma * root / (1 + lam + 6 * sigma * root))
    # Table 4 prints 6 sigma; only 2 sigma makes the surface continuous (docs/paper-notes.md).
    assert s.gamma[2] == pytest.approx(-2 * sigma * root / (1 + lam))
    assert s.gamma[5] == pytest.approx(2 * sigma * root / (1 + lam))
    assert (s.kappa[0], s.gamma[0], s.kappa[7], s.gamma[7]) == (a, -1.0, a, 1.0)


def test_surface_is_odd_and_saturates_to_the_outer_rule_lines():
    s = fuzzy_surface(0.1, 0.5, a=0.2)
    for d in (0.01, 0.2, 0.5, 3.0):
        assert surface_output(s, -d) == pytest.approx(-surface_output(s, d))
    assert surface_output(s, 10.0) == pytest.approx(0.2 * 10.0 + 1.0)


def test_convergent_sigma_gives_larger_output_near_zero_than_divergent():
    for lam in (0.5, 1.0, 1.5):
        outputs = [surface_output(fuzzy_surface(s, lam), 0.05) for s in (-0.15, 0.0, 0.15)]
        assert outputs[0] < outputs[1] < outputs[2]


def test_breakpoints_reject_sigma_outside_its_open_interval():
    limit = sigma_limit(1.0)
    with pytest.raises(ValueError, match="sigma"):
        breakpoints(limit, 1.0)
    assert breakpoints(0.0, 1.0)[3] == 0.0


def test_breakpoints_of_a_batch_name_the_first_vehicle_whose_sigma_is_outside():
    with pytest.raises(ValueError, match=r"sigma 0.5 outside .* for lambda 1 \(vehicle 2 of the batch\)"):
        breakpoints(np.array([0.0, 0.1, 0.5, 0.6]), 1.0)
    x = breakpoints(np.array([0.1, 0.0]), np.array([1.0, 0.5]))
    assert x[1][0] == breakpoints(0.1, 1.0)[1] and x[1][1] == breakpoints(0.0, 0.5)[1]


def test_signed_distance_weighs_derivative_by_lambda():
    assert signed_distance(1.0, 0.0, 0.0) == 1.0
    assert signed_distance(0.0, 1.0, 3.0) == pytest.approx(3.0 / math.sqrt(10.0))


def test_double_input_fires_the_toeplitz_rule_on_grid_points():
    for i in range(-3, 4):
        for j in range(-3, 4):
            e, edot = i / 3.0, j / 3.0
            expected = 0.2 * (e + edot) / math.sqrt(2.0) + RULE_INTERCEPTS[min(6, max(0, i + j + 3))]
            assert double_input_output(e, edot) == pytest.approx(expected)


@pytest.mark.parametrize("lam", [0.5, 1.0, 1.5, 3.0])
def test_double_input_with_lambda_fires_the_toeplitz_rule_at_the_single_input_breakpoints(lam):
    # grid point (i, j) of the plane 2 / (1 + lambda) (e, lambda e_dot): rule clamp(i + j), and
    # where no rule is clamped the single-input surface at sigma = 0 gives the same output
    single = fuzzy_surface(0.0, lam)
    scale = 2.0 / (1.0 + lam)
    for i in range(-3, 4):
        for j in range(-3, 4):
            e, edot = i / 3.0 / scale, j / 3.0 / scale / lam
            d = signed_distance(e, edot, lam)
            expected = 0.2 * d + RULE_INTERCEPTS[min(6, max(0, i + j + 3))]
            assert double_input_output(e, edot, 0.2, lam) == pytest.approx(expected)
            if abs(i + j) <= 3:
                assert surface_output(single, d) == pytest.approx(expected)


def test_double_input_slope_lambda_changes_its_output_off_the_switching_line():
    # e_dot alone: lambda weighs it in the distance to L_ZE, as in the single-input controller
    assert double_input_output(0.0, 0.2, 0.2, 0.5) < double_input_output(0.0, 0.2, 0.2, 1.0)
    assert double_input_output(0.0, 0.0, 0.2, 0.5) == 0.0


def test_double_input_agrees_with_single_input_along_the_diagonal():
    single = fuzzy_surface(0.0, 1.0)
    # on the diagonal, where no rule is clamped (|e| <= 1/3) or all are (|e| >= 2/3)
    for e in (-0.9, -0.3, -0.1, 0.0, 0.25, 0.7):
        assert double_input_output(e, e) == pytest.approx(surface_output(single, signed_distance(e, e, 1.0)))
