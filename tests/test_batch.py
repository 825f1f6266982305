from dataclasses import replace

import numpy as np
import pytest

from autopilot.params import Gains
from tools.batch import batch_gains, simulate_batch
from tools.cases import helix_case, line_case
from tools.simulate import simulate


def test_batch_of_vehicles_matches_single_runs_for_the_same_inputs():
    sigma = np.array([-0.15, 0.0, 0.15])
    scale = np.array([1.0, 0.5, 1.5])
    batch = simulate_batch(line_case(), 3, batch_gains(3, sigma=sigma), duration=80.0, disturbance_scale=scale)
    for i in range(3):
        single = simulate(line_case(), Gains(sigma=float(sigma[i])), duration=80.0,
                          disturbance_scale=float(scale[i]))
        np.testing.assert_allclose(batch.off_track[:, i], single["off_track"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.azimuth_error[:, i], single["azimuth_error"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.elevation_error[:, i], single["elevation_error"], rtol=0, atol=1e-9)


def test_batch_varies_initial_conditions_per_vehicle():
    case = line_case()
    initial = case.initial._replace(y=np.array([15.0, 17.0]), psi=np.array([0.0, 0.2]))
    batch = simulate_batch(case, 2, duration=60.0, initial=initial)
    single = simulate(replace(case, initial=case.initial._replace(y=17.0, psi=0.2)), duration=60.0)
    np.testing.assert_allclose(batch.off_track[:, 1], single["off_track"], rtol=0, atol=1e-9)


def test_batch_of_paper_helices_matches_the_single_helix():
    batch = simulate_batch(helix_case(), 2, batch_gains(2, lam=np.array([0.5, 1.0])), duration=60.0)
    single = simulate(helix_case(), Gains(lam=1.0), duration=60.0)
    np.testing.assert_allclose(batch.off_track[:, 1], single["off_track"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(batch.speed[:, 1], single["speed"], rtol=0, atol=1e-9)


def test_batch_rejects_settings_it_cannot_run():
    with pytest.raises(ValueError, match="sigma"):
        batch_gains(2, sigma=np.array([0.0, 0.5]))
