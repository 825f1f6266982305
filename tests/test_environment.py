import math
import subprocess
import sys

import numpy as np
import pytest

from autopilot.kernel.vehicle import TABLE7
from link.wire import VehicleState, Wrench
from plant.disturbance import NoProfile, SineProfile
from plant.environment import (
    CALM,
    PAPER,
    CalmWater,
    CurrentProcess,
    OceanCurrent,
    PaperEnvironment,
    body_current,
    environment_from_dict,
    environment_from_options,
    environment_to_dict,
)
from plant.plant import Plant
from plant.scenario import PlantSetup

START = VehicleState(90.0, -5.0, 55.0, 0.1, 3.0 * math.pi / 4.0, 2.0, 0.1, -0.1, 0.01, 0.02)


# ------------------------------------------------------------------ options and JSON
def test_options_default_to_the_paper_water_and_to_the_documented_current():
    assert environment_from_options(None) == PAPER
    assert environment_from_options("paper") == PAPER
    assert environment_from_options("calm") == CALM
    assert environment_from_options("current") == OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 1)
    assert environment_from_options("current", "0.2,-0.1,0.05", 0.0, 30.0, 7) == OceanCurrent(
        (0.2, -0.1, 0.05), 0.0, 30.0, 7)


@pytest.mark.parametrize("args, option", [
    (("ocean",), "--environment"),
    (("current", "1,2"), "--current"),
    (("current", "a,b,c"), "--current"),
    (("current", "nan,0,0"), "--current"),
    (("current", None, -0.1), "--current-sigma"),
    (("current", None, None, 0.0), "--current-tau"),
    (("current", None, None, None, -3), "--current-seed"),
    (("calm", "0,1,0"), "--current"),
    (("paper", None, None, None, 4), "--current-seed"),
])
def test_bad_options_raise_value_errors_that_name_the_option(args, option):
    with pytest.raises(ValueError, match=option):
        environment_from_options(*args)


def test_environment_json_round_trips_and_absent_means_the_paper_disturbance():
    current = OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 1)
    for env in (PAPER, CALM, current):
        assert environment_from_dict(environment_to_dict(env)) == env
    assert environment_from_dict(None) == PAPER
    assert environment_from_dict({"kind": "current", "mean": [1, 0, 0]}) == OceanCurrent((1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="environment"):
        environment_from_dict({"kind": "tide"})
    with pytest.raises(ValueError, match="environment"):
        environment_from_dict({"kind": "current", "speed": 3})


def test_scenario_selects_the_environment_and_keeps_todays_json_for_the_paper_water():
    base = PlantSetup(START, SineProfile()).to_dict()
    assert "environment" not in base                      # the paper's scenarios are unchanged
    assert PlantSetup.from_dict(base).environment == PAPER
    data = {**base, "environment": {"kind": "current", "mean": [0.0, 0.5, 0.0], "sigma": 0.05, "tau": 60.0,
                                    "seed": 1}}
    setup = PlantSetup.from_dict(data)
    assert setup.environment == OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 1)
    assert PlantSetup.from_dict(setup.to_dict()) == setup
    with pytest.raises(ValueError, match="environment"):
        PlantSetup.from_dict({**base, "environment": {"kind": "storm"}})


# ------------------------------------------------------------------ the current process
def test_current_is_deterministic_from_its_seed_whatever_order_it_is_asked_in():
    spec = OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 3)
    a, b = CurrentProcess(spec), CurrentProcess(spec)
    late = b(500.05)
    times = [0.0, 0.05, 0.1, 12.34, 250.0, 500.05]
    values = [a(t) for t in times]
    assert late == values[-1]
    assert [b(t) for t in times] == values
    assert CurrentProcess(OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 4))(250.0) != values[4]


def test_current_is_interpolated_between_its_grid_points_so_rk4_stages_see_one_continuous_water():
    process = CurrentProcess(OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 1))
    g = process.spec.grid
    left, right, mid = process(10 * g), process(11 * g), process(10.5 * g)
    assert mid == pytest.approx(tuple(0.5 * (a + b) for a, b in zip(left, right)), abs=1e-15)
    assert left != right


def test_current_without_variation_is_exactly_its_mean():
    process = CurrentProcess(OceanCurrent((0.1, 0.5, -0.02), 0.0, 60.0, 1))
    assert {process(t) for t in (0.0, 3.3, 1000.0)} == {(0.1, 0.5, -0.02)}


def test_gauss_markov_variation_has_the_stated_spread_and_correlation_time():
    spec = OceanCurrent((0.0, 0.5, 0.0), 0.05, 20.0, 1)
    process = CurrentProcess(spec)
    samples = np.array([process(k * 1.0) for k in range(40000)])
    dev = samples - np.array(spec.mean)
    assert np.allclose(dev.mean(axis=0), 0.0, atol=0.01)
    assert np.allclose(dev.std(axis=0), 0.05, rtol=0.15)
    lag = int(spec.tau)
    corr = np.mean(dev[lag:] * dev[:-lag], axis=0) / dev.var(axis=0)
    assert np.allclose(corr, math.exp(-1.0), atol=0.12)             # V_c' + V_c / tau = w (Fossen 8.3)


# ------------------------------------------------------------------ the plant in the water
def test_a_vehicle_at_rest_in_a_steady_current_drifts_with_it_exactly():
    spec = OceanCurrent((0.3, 0.5, -0.1), 0.0, 60.0, 1)
    s0 = VehicleState(10.0, 20.0, 30.0, 0.2, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0)
    s0 = s0._replace(**dict(zip(("u", "v", "w"), body_current(s0.theta, s0.psi, spec.mean))))
    plant = Plant(s0, environment=spec)
    theta0 = s0.theta
    s = s0
    for _ in range(500):
        s = plant.advance(Wrench(0.0, 0.0, 0.0), 0.02)
    # the restoring moment pitches it back, as in still water; it is carried by the water
    still = Plant(VehicleState(0, 0, 0, theta0, 0.7, 0, 0, 0, 0, 0))
    for _ in range(500):
        still.advance(Wrench(0.0, 0.0, 0.0), 0.02)
    assert s.theta == pytest.approx(still.state.theta, abs=1e-9)
    assert (s.x, s.y, s.z) == pytest.approx((10.0 + 0.3 * 10.0, 20.0 + 0.5 * 10.0, 30.0 - 0.1 * 10.0), abs=1e-9)


def test_a_steady_current_is_a_galilean_change_of_frame_of_the_still_water_motion():
    spec = OceanCurrent((0.2, -0.4, 0.05), 0.0, 60.0, 1)
    wrench = Wrench(120.0, 30.0, -25.0)
    still = Plant(START, environment=CALM)
    water_start = START._replace(**{k: getattr(START, k) + c for k, c in
                                    zip(("u", "v", "w"), body_current(START.theta, START.psi, spec.mean))})
    moving = Plant(water_start, environment=spec)
    for _ in range(1500):
        a, b = still.advance(wrench, 0.02), moving.advance(wrench, 0.02)
    t = 30.0
    uc, vc, wc = body_current(b.theta, b.psi, spec.mean)
    assert (b.theta, b.psi, b.q, b.r) == pytest.approx((a.theta, a.psi, a.q, a.r), abs=1e-9)
    assert (b.u - uc, b.v - vc, b.w - wc) == pytest.approx((a.u, a.v, a.w), abs=1e-9)
    assert (b.x, b.y, b.z) == pytest.approx((a.x + 0.2 * t, a.y - 0.4 * t, a.z + 0.05 * t), abs=1e-8)


def test_paper_and_calm_environments_are_todays_disturbances():
    sine = SineProfile()
    default = Plant(START, TABLE7, sine)
    paper = Plant(START, TABLE7, sine, environment=PaperEnvironment())
    calm = Plant(START, TABLE7, sine, environment=CalmWater())
    none = Plant(START, TABLE7, NoProfile())
    for _ in range(100):
        w = Wrench(50.0, 5.0, -5.0)
        assert default.advance(w, 0.02) == paper.advance(w, 0.02)
        assert calm.advance(w, 0.02) == none.advance(w, 0.02)
    assert calm.disturbance(1.0) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert paper.disturbance(1.0) == default.disturbance(1.0) != calm.disturbance(1.0)


def test_the_current_is_logged_as_the_damping_force_it_adds():
    east = OceanCurrent((0.0, 0.5, 0.0), 0.0, 60.0, 1)
    plant = Plant(VehicleState(0, 0, 0, 0.0, math.pi / 2, 0.0, 0, 0, 0, 0), environment=east)
    forces = plant.disturbance(0.0)
    assert forces == pytest.approx((TABLE7.d11 * 0.5, 0.0, 0.0, 0.0, 0.0), abs=1e-12)


def test_a_batch_of_vehicles_in_a_current_is_bit_identical_to_each_vehicle_alone():
    spec = OceanCurrent((0.0, 0.5, 0.0), 0.05, 60.0, 2)
    speeds = np.array([1.0, 2.0, 3.0])
    batch = Plant(START._replace(u=speeds), environment=spec, vehicles=3)
    alone = [Plant(START._replace(u=float(u)), environment=spec) for u in speeds]
    for _ in range(200):
        b = batch.advance(Wrench(80.0, 0.0, 10.0), 0.02)
        singles = [p.advance(Wrench(80.0, 0.0, 10.0), 0.02) for p in alone]
    for i, s in enumerate(singles):
        assert tuple(float(v[i]) for v in b) == tuple(s)          # the very same compiled equations
        assert tuple(float(f[i]) for f in batch.disturbance(4.0)) == alone[i].disturbance(4.0)


# ------------------------------------------------------------------ auv-plant's command line
def _plant_cli(*options: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "plant.process", "--scenario", "helix.json", *options],
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("options, named", [
    (("--environment", "tide"), "--environment"),
    (("--environment", "current", "--current", "1,2"), "--current"),
    (("--environment", "current", "--current-tau", "-5"), "--current-tau"),
    (("--environment", "current", "--current-sigma", "x"), "--current-sigma"),
    (("--environment", "calm", "--current-seed", "3"), "--current-seed"),
])
def test_auv_plant_rejects_bad_environment_options_with_exit_2_naming_the_option(options, named):
    done = _plant_cli(*options)
    assert done.returncode == 2
    assert named in done.stderr and "unrecognized" not in done.stderr


def test_auv_plant_options_override_the_scenarios_water(tmp_path):
    from plant.process import environment_from_args, parser
    args = parser().parse_args(["--scenario", "x.json", "--environment", "current", "--current", "0.1,0.2,0",
                                "--current-seed", "5"])
    assert environment_from_args(args) == OceanCurrent((0.1, 0.2, 0.0), 0.05, 60.0, 5)
    assert environment_from_args(parser().parse_args(["--scenario", "x.json"])) is None


# ------------------------------------------------------------------ cases and the report
def test_a_paper_case_scenario_can_carry_another_water_and_todays_scenarios_are_unchanged():
    from tools.cases import CASES, case_to_scenario
    case = CASES["helix"]()
    assert "environment" not in case_to_scenario(case)["plant"]
    east = OceanCurrent((0.0, 0.5, 0.0), 0.0)
    scenario = case_to_scenario(case, environment=east)
    assert PlantSetup.from_dict(scenario["plant"]).build().environment == east


def test_current_report_flies_the_helix_as_simulate_does_and_the_current_moves_it_off_track():
    from tools.cases import helix_case
    from tools.current_report import fly
    from tools.simulate import simulate
    case = helix_case()
    run = simulate(case, duration=64.0)
    after = run["off_track"][run["t"] >= 60.0 - 1e-9]
    paper = fly(case, PAPER, duration=64.0)
    assert paper.max == float(after.max())
    assert paper.final == float(after[-1])
    east = fly(case, OceanCurrent((0.0, 0.5, 0.0), 0.0), duration=64.0)
    assert east.max != paper.max and east.max < 1.0
