import dataclasses
import math
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.param_store import ParamRejected, ParamStore, handle_param_message, param_name
from autopilot.params import (
    GAIN_PARAMS,
    PARAM_TABLE,
    VEHICLE_PARAMS,
    Gains,
    ParamSpec,
    VehicleConfig,
    gains_from_params,
    sigma_limit,
)

#: what a ground station's PARAM_REQUEST_LIST gets, in param_index order (it must not change)
GROUND_STATION_PARAMS = [
    "GUI_KX", "GUI_KCHI", "GUI_KY", "GUI_DELTA_Y", "GUI_KUPS", "GUI_KZ", "GUI_DELTA_Z",
    "CTL_KTHETA", "CTL_KPSI", "CTL_KE_U", "CTL_KE_Q", "CTL_KE_R", "CTL_KED_U", "CTL_KED_Q",
    "CTL_KED_R", "CTL_KF_U", "CTL_KF_Q", "CTL_KF_R", "FUZ_A", "FUZ_SIGMA", "FUZ_LAMBDA",
    "CTL_DERIV_T", "NAV_SPEED", "LIM_FLOW", "LIM_PITCH", "LIM_RATE", "RCV_PITCH", "LIM_TAU_U",
    "LIM_TAU_Q", "LIM_TAU_R", "MIS_MAX_DEPTH", "MIS_MAX_RANGE", "WP_RADIUS", "FS_GCS_TIMEOUT",
    "FS_GCS_ACTION", "FS_MAX_DEPTH", "FS_MIN_ALT", "SEABED_DEPTH", "MIS_END_ACTION", "MIS_MAX_ELEV",
    "MIS_SPIRAL_RAD",
]


def test_a_ground_station_lists_the_parameters_by_the_same_names_in_the_same_order():
    store = ParamStore(None)
    reply = handle_param_message(store, mavlink.MAVLink_param_request_list_message(1, 1))
    assert [param_name(m) for m in reply.messages] == GROUND_STATION_PARAMS
    assert [(m.param_index, m.param_count) for m in reply.messages] == [
        (i, len(GROUND_STATION_PARAMS)) for i in range(len(GROUND_STATION_PARAMS))]
    assert [m.param_value for m in reply.messages] == pytest.approx([p.default for p in PARAM_TABLE], rel=1e-6)


def test_table_declares_every_gain_and_mission_limit_once_with_its_default():
    g, c = Gains(), VehicleConfig()
    assert [f.name for f in dataclasses.fields(g)] == [p.field for p in GAIN_PARAMS]
    assert [f.name for f in dataclasses.fields(c) if f.name != "capacity"] == [p.field for p in VEHICLE_PARAMS]
    assert GAIN_PARAMS + VEHICLE_PARAMS == PARAM_TABLE  # the gains first, as a ground station sees them
    assert all(getattr(g, p.field) == p.default for p in GAIN_PARAMS)
    assert all(getattr(c, p.field) == p.default for p in VEHICLE_PARAMS)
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
    with pytest.raises(KeyError, match="MIS_MAX_DEPTH is a mission limit"):
        Gains().with_params(MIS_MAX_DEPTH=10.0)


def test_a_vehicle_config_out_of_its_range_is_refused_naming_the_parameter():
    with pytest.raises(ValueError, match="MIS_MAX_ELEV"):
        VehicleConfig(max_elevation=1.5)
    with pytest.raises(ValueError, match="FS_GCS_ACTION.*whole number"):
        VehicleConfig(gcs_action=1.5)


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


# --------------------------------------------------------------------------- the table as a property

def in_range(spec: ParamSpec) -> st.SearchStrategy[float]:
    if spec.integer:
        return st.integers(int(spec.minimum), int(spec.maximum)).map(float)
    return st.floats(spec.minimum, spec.maximum)


def out_of_range(spec: ParamSpec) -> st.SearchStrategy[float]:
    return st.one_of(st.floats(max_value=spec.minimum, exclude_max=True),
                     st.floats(min_value=spec.maximum, exclude_min=True), st.just(math.nan))


def breaks_table2(name: str, value: float) -> bool:
    """Whether setting `name` to `value` on the defaults puts sigma outside Table 2's interval."""
    sigma, lam = Gains().sigma, Gains().lam
    if name == "FUZ_SIGMA":
        sigma = value
    if name == "FUZ_LAMBDA":
        lam = value
    return not abs(sigma) < sigma_limit(lam)


def rows_with(values: Callable[[ParamSpec], st.SearchStrategy[float]]) -> st.SearchStrategy:
    """(row of PARAM_TABLE, a value `values` draws for it)."""
    return st.sampled_from(PARAM_TABLE).flatmap(lambda spec: st.tuples(st.just(spec), values(spec)))


@settings(max_examples=60, deadline=None)
@given(row=rows_with(in_range))
def test_any_value_in_range_round_trips_through_persistence_and_the_dataclasses(row):
    spec, value = row
    with tempfile.TemporaryDirectory() as state_dir:
        store = ParamStore(Path(state_dir))
        if breaks_table2(spec.name, value):
            with pytest.raises(ParamRejected, match="Table 2"):
                store.set(spec.name, value)
            assert store.value(spec.name) == spec.default and store.version == 0
            return
        assert store.set(spec.name, value) == value
        reloaded = ParamStore(Path(state_dir))
        assert reloaded.load_problem is None and reloaded.value(spec.name) == value
        assert reloaded.gains() == store.gains() and reloaded.config() == store.config()
        if spec in GAIN_PARAMS:
            assert (reloaded.gains(), reloaded.config()) == (gains_from_params({spec.name: value}), VehicleConfig())
        else:
            assert (reloaded.gains(), reloaded.config()) == (Gains(), VehicleConfig(**{spec.field: value}))


@settings(max_examples=60, deadline=None)
@given(row=rows_with(out_of_range))
def test_any_value_out_of_range_or_nan_is_refused_and_the_old_value_kept(row):
    spec, value = row
    with tempfile.TemporaryDirectory() as directory:
        state_dir = Path(directory)
        ParamStore(state_dir).set(spec.name, spec.default)  # a file that a refused set must not touch
        store = ParamStore(state_dir)
        with pytest.raises(ParamRejected, match=spec.name if not math.isnan(value) else "NaN"):
            store.set(spec.name, value)
        assert store.value(spec.name) == spec.default and store.version == 0
        assert ParamStore(state_dir).value(spec.name) == spec.default
        assert (store.gains(), store.config()) == (Gains(), VehicleConfig())
