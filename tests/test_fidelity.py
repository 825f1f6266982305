"""The sampled controller follows the continuous law (docs/sensitivity.md, "Fidelity to the
continuous law"): at the default control period the drops of Tables 8 and 9 are those the same
law gives when sampled finely, within 5 % (off-track within 3 %)."""

import pytest

from tools.paper_tables import PAPER_SETTINGS, settings_criteria

#: 68 s covers every drop's peak (the disturbance ends at 60 s, the last peak is at 64.2 s).
DURATION = 68.0
#: Fine enough to stand for the continuous law: its drops are within 1 % of those at 0.00125 s
#: (docs/sensitivity.md, "Fidelity to the continuous law").
FINE_PERIOD = 0.005


@pytest.fixture(scope="module")
def default_and_fine():
    return settings_criteria(duration=DURATION), settings_criteria(FINE_PERIOD, duration=DURATION)


@pytest.mark.parametrize("setting", range(len(PAPER_SETTINGS)),
                         ids=[f"sigma={s:g},lambda={x:g}" for s, x in PAPER_SETTINGS])
def test_default_period_drops_are_within_5_percent_of_the_continuous_law_off_track_3(default_and_fine,
                                                                                        setting):
    ours, fine = (c[setting] for c in default_and_fine)
    assert ours.off_track_drop == pytest.approx(fine.off_track_drop, rel=0.03)
    assert ours.elevation_drop == pytest.approx(fine.elevation_drop, rel=0.05)
    assert ours.azimuth_drop == pytest.approx(fine.azimuth_drop, rel=0.05)
