"""PARAM_SET honours param_type under the C-cast encoding the vehicle announces (issue 12: a
bytewise-encoded INT32 2 was stored as GUI_KX = 2.8e-45)."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.telemetry import CAPABILITIES
from autopilot.param_store import ParamStore, handle_param_message


def param_set(name: str, value: float, param_type: int):
    return mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, param_type)


def test_the_vehicle_announces_the_c_cast_encoding():
    assert CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def test_a_bytewise_integer_is_decoded_from_its_bits_and_said_so():
    store = ParamStore(None)
    bytewise_two = struct.unpack("<f", struct.pack("<i", 2))[0]  # 2.8e-45, what PX4's encoding sends for 2
    reply = handle_param_message(store, param_set("FS_GCS_ACTION", bytewise_two, mavlink.MAV_PARAM_TYPE_INT32))
    assert reply.changed == "FS_GCS_ACTION" and store.config().gcs_action == 2.0
    assert any("decoded bytewise as 2" in text for _, text in reply.notices)
    assert reply.messages[0].param_value == 2.0


def test_a_bytewise_value_out_of_range_is_refused_and_nothing_changes():
    store = ParamStore(None)
    bytewise_nine = struct.unpack("<f", struct.pack("<i", 9))[0]
    reply = handle_param_message(store, param_set("FS_GCS_ACTION", bytewise_nine, mavlink.MAV_PARAM_TYPE_INT32))
    assert reply.changed is None and store.config().gcs_action == 1.0
    assert any("FS_GCS_ACTION" in text for _, text in reply.notices)
    assert reply.messages[0].param_value == 1.0  # answered with the unchanged value


def test_a_fraction_for_an_integer_type_is_refused():
    store = ParamStore(None)
    reply = handle_param_message(store, param_set("FS_GCS_ACTION", 2.9999, mavlink.MAV_PARAM_TYPE_INT32))
    assert reply.changed is None and store.config().gcs_action == 1.0
    assert any("not a MAV_PARAM_TYPE_INT32 value" in text for _, text in reply.notices)


def test_a_c_cast_integer_and_a_real32_are_set():
    store = ParamStore(None)
    assert handle_param_message(store, param_set("FS_GCS_ACTION", 2.0, mavlink.MAV_PARAM_TYPE_INT32)).changed
    assert store.config().gcs_action == 2.0
    assert handle_param_message(store, param_set("GUI_KX", 0.4, mavlink.MAV_PARAM_TYPE_REAL32)).changed
    assert abs(store.gains().k_x - 0.4) < 1e-6


def test_an_integer_out_of_its_type_or_an_unknown_type_is_refused():
    store = ParamStore(None)
    assert handle_param_message(store, param_set("FS_GCS_ACTION", 300.0, mavlink.MAV_PARAM_TYPE_UINT8)).notices
    assert handle_param_message(store, param_set("FS_GCS_ACTION", 1.0, 200)).notices
    assert store.config().gcs_action == 1.0
