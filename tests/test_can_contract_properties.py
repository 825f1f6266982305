"""Properties of the CAN contract over many values (hypothesis, bounded examples): whatever is
inside the DBC's ranges round-trips through encode and decode, and whatever bytes arrive, the
decoder answers with a frame inside the contract or a counted rejection, never an exception."""

from __future__ import annotations

import struct

import can
from hypothesis import given, settings
from hypothesis import strategies as st

from link.can import contract as cc
from link.can.contract import ActuatorFrame, StateFrame, encode_actuator, encode_state
from link.can.decoder import Decoder


def f32(value: float) -> float:
    """``value`` rounded to IEEE float32, the precision the contract promises."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def in_range(message: str, signal: str) -> st.SearchStrategy[float]:
    """Finite floats inside the DBC range of ``message.signal``."""
    limits = cc.signal_limits(message)[signal]
    return st.floats(min_value=limits.low, max_value=limits.high, allow_nan=False, allow_infinity=False)


def decoded(profile: cc.CanProfile, messages: list[can.Message]) -> list[object]:
    decoder = Decoder(profile)
    frames = [f for f in map(decoder.feed, messages) if f is not None]
    assert decoder.rejected_total == 0, decoder.last_rejection_detail
    return frames


counters = st.integers(min_value=0, max_value=cc.COUNTER_MAX)
profiles = st.sampled_from(cc.CAN_PROFILES)


@settings(max_examples=80, deadline=None)
@given(profile=profiles, counter=counters, flags=st.integers(0, 255), data=st.data())
def test_any_in_range_actuator_command_round_trips_up_to_float32(profile, counter, flags, data) -> None:
    name = cc.ACTUATOR_MESSAGE[profile]
    t = data.draw(in_range(name, "t"))
    forces = [data.draw(in_range(name, field)) for field in cc.ACTUATOR_FIELDS]
    sent_t = t if profile == "fd" else f32(t)  # classic t is float32, FD t float64
    assert decoded(profile, encode_actuator(profile, counter, t, *forces, flags=flags)) == [
        ActuatorFrame(counter, sent_t, *map(f32, forces), flags)
    ]


@settings(max_examples=80, deadline=None)
@given(profile=profiles, counter=counters, data=st.data())
def test_any_in_range_navigation_state_round_trips_up_to_float32(profile, counter, data) -> None:
    name = cc.STATE_MESSAGE[profile]
    t = data.draw(in_range(name, "t"))
    values = [data.draw(in_range(name, field)) for field in cc.STATE_FIELDS]
    sent_t = t if profile == "fd" else f32(t)
    assert decoded(profile, encode_state(profile, counter, t, values)) == [
        StateFrame(counter, sent_t, tuple(map(f32, values)))
    ]


CLASSIC_IDS = sorted(m.frame_id for m in cc.database().messages if not m.is_fd)


@settings(max_examples=150, deadline=None)
@given(profiles, st.sampled_from([*CLASSIC_IDS, 0x0, 0x7FF]), st.binary(min_size=8, max_size=8))
def test_any_8_byte_payload_is_a_frame_inside_the_contract_or_a_counted_rejection(profile, frame_id, payload) -> None:
    decoder = Decoder(profile)
    frame = decoder.feed(can.Message(arbitration_id=frame_id, is_extended_id=False, data=payload))
    if frame is None:  # rejected (counted), or one classic part of a snapshot still incomplete
        name = next((m.name for m in cc.database().messages if m.frame_id == frame_id), None)
        waiting_for_parts = name is not None and cc.dbc_message(name).is_multiplexed()
        assert decoder.rejected_total == 1 or (waiting_for_parts and decoder.rejected_total == 0)
        return
    assert decoder.rejected_total == 0 and decoder.accepted == 1
    message = cc.dbc_message(next(m.name for m in cc.database().messages if m.frame_id == frame_id))
    for field, value in vars(frame).items():
        limits = cc.signal_limits(message.name)[field]
        assert limits.low <= value <= limits.high, (message.name, field, value)
