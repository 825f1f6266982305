import math

import pytest

from autopilot.path import Helix, Line, PathSequence
from tools.cases import paper_helix


def numeric_derivative(segment, w, h=1e-6):
    a, b = segment.position(w - h), segment.position(w + h)
    return tuple((bb - aa) / (2 * h) for aa, bb in zip(a, b))


def test_line_is_parameterised_by_arc_length():
    line = Line((0.0, 0.0, 10.0), (3.0, 4.0, 10.0))
    assert line.length == 5.0 and line.w_end == 5.0
    assert line.position(5.0) == pytest.approx((3.0, 4.0, 10.0))
    assert line.derivative(1.0) == pytest.approx((0.6, 0.8, 0.0))


def test_helix_derivative_matches_numerical_derivative_both_directions():
    for clockwise in (True, False):
        h = Helix(10.0, -5.0, 30.0, clockwise, 0.7, 40.0, -2.0, turns=2.0)
        for w in (0.0, 1.0, 5.0):
            assert h.derivative(w) == pytest.approx(numeric_derivative(h, w), abs=1e-5)


def test_paper_helix_reproduces_section_4_2_parameterisation():
    h = paper_helix()
    for w_paper in (0.0, 3.0, 17.5):
        angle = 0.2618 * w_paper
        expected = (80 * math.cos(0.2618 * w_paper), 80 * math.sin(0.2618 * w_paper), 50 - 0.5 * w_paper)
        assert h.position(angle) == pytest.approx(expected)
    # 12 m climbed per turn and an elevation of 1.37 deg
    assert h.position(2 * math.pi)[2] - h.position(0.0)[2] == pytest.approx(-12.0, abs=0.01)
    tx, ty, tz = h.derivative(0.0)
    assert math.degrees(math.atan2(-tz, math.hypot(tx, ty))) == pytest.approx(1.37, abs=0.005)


def test_clockwise_helix_turns_from_north_towards_east():
    h = Helix(0.0, 0.0, 10.0, True, 0.0, 0.0, 0.0)
    assert h.position(math.pi / 2) == pytest.approx((0.0, 10.0, 0.0), abs=1e-12)
    ccw = Helix(0.0, 0.0, 10.0, False, 0.0, 0.0, 0.0)
    assert ccw.position(math.pi / 2) == pytest.approx((0.0, -10.0, 0.0), abs=1e-12)


def test_sequence_hands_over_to_the_next_segment_with_the_remaining_parameter():
    seq = PathSequence((Line((0, 0, 0), (10, 0, 0)), Line((10, 0, 0), (10, 10, 0))))
    assert seq.advance(0, 4.0) == (0, 4.0)
    assert seq.advance(0, 12.5) == (1, 2.5)
    assert not seq.finished(1, 9.0)
    assert seq.finished(1, 10.0)


def test_invalid_segments_are_rejected_with_a_reason():
    with pytest.raises(ValueError, match="zero length"):
        Line((1, 1, 1), (1, 1, 1))
    with pytest.raises(ValueError, match="radius"):
        Helix(0, 0, 0.0, True, 0, 0, 0)
    with pytest.raises(ValueError, match="turns"):
        Helix(0, 0, 5.0, True, 0, 0, 0, turns=float("nan"))
    with pytest.raises(ValueError, match="finite"):
        Line((float("nan"), 0, 0), (1, 0, 0))


def test_parameter_below_the_segment_start_is_clamped_there():
    """Guard not in the paper: a negative eq (10) rate never takes w before the segment's start
    (on an extended line that would run back up off the path)."""
    seq = PathSequence((Line((0, 0, 0), (10, 0, 0), extend=True),))
    assert seq.advance(0, -0.3) == (0, 0.0)
    two = PathSequence((Line((0, 0, 0), (10, 0, 0)), Line((10, 0, 0), (10, 10, 0))))
    assert two.advance(1, -2.0) == (1, 0.0)  # never back onto the previous segment either
    assert two.advance(0, 3.0) == (0, 3.0)


def test_clamp_to_domain_start_works_on_arrays():
    import numpy as np

    from autopilot.path import clamp_to_domain_start
    assert list(clamp_to_domain_start(np.array([-1.0, 0.0, 2.5]), np.maximum)) == [0.0, 0.0, 2.5]
    assert clamp_to_domain_start(-1e-12) == 0.0


def test_path_elevation_is_eq4_elevation_magnitude():
    from autopilot.path import path_elevation
    assert path_elevation(Line((0, 0, 0), (1, 0, 1))) == pytest.approx(math.pi / 4)
    assert path_elevation(Line((0, 0, 1), (1, 0, 0))) == pytest.approx(math.pi / 4)
    assert path_elevation(paper_helix()) == pytest.approx(math.radians(1.37), abs=1e-4)
