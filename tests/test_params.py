import dataclasses
import math

import pytest

from autopilot.params import PARAM_TABLE, Gains, sigma_limit


def test_table_declares_every_gain_once_with_its_default():
    g = Gains()
    assert [f.name for f in dataclasses.fields(g)] == [p.field for p in PARAM_TABLE]
    assert all(getattr(g, p.field) == p.default for p in PARAM_TABLE)
    names = [p.name for p in PARAM_TABLE]
    assert len(set(names)) == len(names) and max(map(len, names)) <= 16
    assert all(p.minimum <= p.default <= p.maximum and p.unit and p.meaning for p in PARAM_TABLE)


def test_with_params_changes_by_mavlink_name_and_rejects_bad_values():
    g = Gains().with_params(GUI_KX=0.8, FUZ_LAMBDA=1.0)
    assert g.k_x == 0.8 and g.lam == 1.0
    with pytest.raises(ValueError, match="GUI_KX.*not finite"):
        Gains().with_params(GUI_KX=math.nan)
    with pytest.raises(ValueError, match="GUI_KCHI.*outside"):
        Gains().with_params(GUI_KCHI=2.0)
    with pytest.raises(KeyError, match="NOPE"):
        Gains().with_params(NOPE=1.0)


def test_sigma_must_lie_in_the_open_interval_of_table2_for_lambda():
    limit = sigma_limit(0.5)
    assert limit == pytest.approx(1.5 / math.sqrt(1.25) / 6)
    with pytest.raises(ValueError, match="FUZ_SIGMA"):
        Gains(sigma=limit)
    Gains(sigma=0.99 * limit)


def test_command_line_param_assignments_are_checked_against_the_table():
    from autopilot.param_store import parse_param_assignments

    assert parse_param_assignments(["fuz_sigma=0.1", "NAV_SPEED = 1.5"]) == {"FUZ_SIGMA": 0.1, "NAV_SPEED": 1.5}
    for item, says in [("NAV_SPEED=abc", "NAV_SPEED: 'abc' is not a number"), ("NOPE=1", "NOPE: unknown"),
                       ("NAV_SPEED", "expects NAME=VALUE"), ("FUZ_SIGMA=nan", "FUZ_SIGMA: value nan"),
                       ("FS_GCS_ACTION=2.5", "not a whole number")]:
        with pytest.raises(ValueError, match=says):
            parse_param_assignments([item])
