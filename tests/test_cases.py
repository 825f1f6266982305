"""The paper's two cases flown in-process, end to end (section 4)."""

import math

import numpy as np
import pytest

from autopilot.control import DOUBLE_INPUT
from autopilot.params import Gains
from tools.cases import helix_case, line_case
from tools.metrics import line_criteria, response, steady_figures
from tools.simulate import simulate


@pytest.fixture(scope="module")
def helix_run():
    return simulate(helix_case())


@pytest.fixture(scope="module")
def line_runs():
    return {s: simulate(line_case(), Gains(sigma=s)) for s in (-0.15, 0.0, 0.15)}


def test_helix_converges_to_millimetres_at_the_desired_speed_and_path_elevation(helix_run):
    f = steady_figures(helix_run, 100.0)
    assert f.off_track_max < 0.05
    assert abs(f.speed_min - 4.5) < 0.045 and abs(f.speed_max - 4.5) < 0.045
    path_elevation = math.degrees(math.atan(0.5 / (80 * 0.2618)))
    assert abs(f.elevation_mean_deg - path_elevation) < 0.05
    assert abs(path_elevation - 1.37) < 0.005


def test_helix_starts_off_the_path_and_the_error_shrinks(helix_run):
    assert helix_run["off_track"][0] > 5.0
    assert helix_run["off_track"][helix_run.at(50.0)] < helix_run["off_track"][0] / 10


def test_line_converges_and_holds_the_disturbed_attitude_of_the_notes(line_runs):
    run = line_runs[0.15]
    assert run["off_track"][-1] < 0.01
    during = run.at(55.0)
    # the stated disturbances need about -20 deg pitch and 20 deg sideslip to hold the line
    assert -25 < math.degrees(run["theta"][during]) < -15
    assert 15 < math.degrees(run["beta"][during]) < 25


def test_line_response_criteria_follow_the_papers_sigma_ordering_for_the_drops(line_runs):
    crit = {s: line_criteria(r) for s, r in line_runs.items()}
    for field in ("off_track_drop", "elevation_drop", "azimuth_drop"):
        values = [getattr(crit[s], field) for s in (0.15, 0.0, -0.15)]
        assert values[0] < values[1] < values[2], field
    # magnitudes as in Table 8: decimetres and a degree or two
    assert 0.05 < crit[0.15].off_track_drop < 0.5
    assert 5.0 < crit[0.15].elevation_recovery < 20.0


def test_response_criteria_definition_on_a_known_signal():
    # 0.5 until the event at 60 s, a half sine of amplitude 1 for 10 s, then settled at 0
    t = np.arange(0.0, 100.0, 0.5)
    e = np.where(t <= 60, 0.5, np.where(t < 70, 0.5 + np.sin(np.pi * (t - 60) / 10), 0.0))
    r = response(t, e, 60.0)
    assert r.drop == pytest.approx(1.0)          # peak |e - e(60)| at 65 s
    assert r.recovery_time == pytest.approx(9.5)  # last sample outside 5 % of the drop: 69.5 s


def test_double_input_controller_also_follows_the_helix():
    run = simulate(helix_case(), controller=DOUBLE_INPUT, duration=150.0)
    assert steady_figures(run, 100.0).off_track_max < 0.05


def test_slower_control_period_still_converges_on_the_helix():
    run = simulate(helix_case(), control_period=0.05, duration=150.0)
    assert steady_figures(run, 100.0).off_track_max < 0.1
