import os
import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.control import Controller
from autopilot.params import Gains, sigma_limit
from link.wire import VehicleState
from tools.cases import helix_case, line_case
from tools.criteria import batch_steady
from tools.metrics import steady_figures
from tools.simulate import batch_gains, simulate


def test_batch_of_vehicles_matches_single_runs_for_the_same_inputs():
    sigma = np.array([-0.15, 0.0, 0.15])
    scale = np.array([1.0, 0.5, 1.5])
    batch = simulate(line_case(), batch_gains(3, sigma=sigma), duration=80.0, disturbance_scale=scale, vehicles=3)
    assert batch.vehicles == 3
    for i in range(3):
        single = simulate(line_case(), Gains(sigma=float(sigma[i])), duration=80.0,
                          disturbance_scale=float(scale[i]))
        assert single.vehicles is None
        np.testing.assert_array_equal(batch["t"], single["t"])
        for name in ("off_track", "azimuth_error", "elevation_error", "ups", "ups_p", "speed"):
            np.testing.assert_array_equal(batch.vehicle(i)[name], single[name])  # the same compiled code


def test_batch_varies_initial_conditions_per_vehicle():
    case = line_case()
    initial = case.initial._replace(y=np.array([15.0, 17.0]), psi=np.array([0.0, 0.2]))
    batch = simulate(case, duration=60.0, initial=initial, vehicles=2)
    single = simulate(replace(case, initial=case.initial._replace(y=17.0, psi=0.2)), duration=60.0)
    np.testing.assert_allclose(batch["off_track"][:, 1], single["off_track"], rtol=0, atol=1e-9)


def test_a_batch_state_element_may_be_one_float_for_all_and_a_wrong_shape_is_refused():
    path = line_case().path
    state = VehicleState(0.0, 3.0, 12.0, 0.1, 0.2, 3.0, 0.1, 0.05, 0.02, -0.03)
    columns = VehicleState(*(np.full(3, v) for v in state))
    mixed = columns._replace(x=0.0, r=-0.03)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's warning on writeable broadcast views among them
        outputs = [Controller(path, batch=3).step(s) for s in (columns, mixed)]
    np.testing.assert_array_equal(np.array(outputs[0].wrench), np.array(outputs[1].wrench))
    with pytest.raises(ValueError, match="shape"):
        Controller(path, batch=3).step(columns._replace(y=np.zeros(2)))


def test_batch_of_paper_helices_has_the_steady_figures_of_the_single_helix():
    batch = simulate(helix_case(), batch_gains(2, lam=np.array([0.5, 1.0])), duration=60.0, vehicles=2)
    single = simulate(helix_case(), Gains(lam=1.0), duration=60.0)
    np.testing.assert_allclose(batch["off_track"][:, 1], single["off_track"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(batch["speed"][:, 1], single["speed"], rtol=0, atol=1e-9)
    ours, alone = batch_steady(batch, 30.0)[1], steady_figures(single, 30.0)
    assert type(ours) is type(alone)
    np.testing.assert_allclose(np.array(list(vars(ours).values())), np.array(list(vars(alone).values())),
                               rtol=0, atol=1e-9)


def test_steady_figures_need_a_run_as_long_as_the_settling_time():
    with pytest.raises(ValueError, match="need a run that long"):
        steady_figures(simulate(helix_case(), duration=1.0), 5.0)


def test_batch_rejects_settings_it_cannot_run():
    with pytest.raises(ValueError, match="sigma"):
        batch_gains(2, sigma=np.array([0.0, 0.5]))
    with pytest.raises(ValueError, match="wire_float32"):
        simulate(line_case(), duration=1.0, vehicles=2, wire_float32=True)


BATCH_EXAMPLES = int(os.environ.get("AUV_BATCH_EXAMPLES", "6"))


@settings(max_examples=BATCH_EXAMPLES, deadline=None, derandomize=BATCH_EXAMPLES <= 50)
@given(make_case=st.sampled_from([line_case, helix_case]),
       vehicles=st.lists(st.tuples(st.floats(-0.15, 0.15), st.floats(0.3, 2.0), st.floats(0.0, 1.5),
                                   st.floats(-0.6, 0.6), st.floats(-0.5, 0.5)), min_size=1, max_size=4))
def test_every_vehicle_of_a_closed_loop_batch_is_exactly_that_vehicle_flown_alone(make_case, vehicles):
    """Controller and plant of a batch are compiled loops over the very code one vehicle runs:
    whatever the gains (sigma, lambda), disturbance scale and start (offset, heading) of each,
    every recorded signal of each vehicle of the batch, on the line or the helix, is bit for bit its
    own single run (the virtual targets too come from one compiled function).
    `AUV_BATCH_EXAMPLES=200 python3 dev.py test tests/test_batch.py` runs many more."""
    sigma, lam, scale, dy, psi = (np.array(column) for column in zip(*vehicles))
    case = make_case()
    # lambda limits sigma (sigma_limit): keep each vehicle's sigma inside its own band
    sigma = np.clip(sigma, -0.9 * sigma_limit(lam), 0.9 * sigma_limit(lam))
    initial = case.initial._replace(y=case.initial.y + dy, psi=psi)
    batch = simulate(case, batch_gains(len(vehicles), sigma=sigma, lam=lam), duration=6.0, disturbance_scale=scale,
                     vehicles=len(vehicles), initial=initial)
    for i in range(len(vehicles)):
        alone = simulate(replace(case, initial=case.initial._replace(y=float(initial.y[i]), psi=float(psi[i]))),
                         Gains(sigma=float(sigma[i]), lam=float(lam[i])), duration=6.0,
                         disturbance_scale=float(scale[i]))
        for name in ("off_track", "azimuth_error", "elevation_error", "ups", "ups_p", "speed"):
            np.testing.assert_array_equal(batch.vehicle(i)[name], alone[name], err_msg=f"vehicle {i}: {name}")
