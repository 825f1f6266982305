"""The ``struct`` layouts read from the DBC (`link.can.layout`) pack every field of every message
they hold to the bytes cantools encodes, and unpack any payload to the values cantools decodes;
the messages they cannot hold exactly are left to cantools; the encoder and the decoder of the
contract take the layout path for the FD snapshots and give the frames cantools' path gives."""

from __future__ import annotations

import math

import can
import cantools
from hypothesis import given, settings
from hypothesis import strategies as st

from link.can import contract as cc
from link.can.decoder import Decoder
from link.can.layout import struct_layout

DB = cantools.database.load_file(str(cc.DBC_PATH), strict=True)
LAID_OUT = [m for m in DB.messages if struct_layout(m) is not None]


def signal_values(message) -> st.SearchStrategy[dict[str, float | int]]:
    """A value for every signal of ``message`` inside its DBC range (ints for integer signals)."""
    fields = {}
    for signal in message.signals:
        low, high = signal.minimum, signal.maximum
        if signal.is_float:
            fields[signal.name] = st.floats(min_value=low, max_value=high, allow_nan=False, allow_infinity=False)
        else:
            fields[signal.name] = st.integers(min_value=int(low), max_value=int(high))
    return st.fixed_dictionaries(fields)


def same(a: float | int, b: float | int) -> bool:
    """Equal, NaN equal to NaN, and of the same type (int or float)."""
    return type(a) is type(b) and (a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)))


def test_the_layouts_are_the_fd_snapshots_and_the_status_frames() -> None:
    """What struct can hold exactly: the whole-byte messages; the classic parts (multiplexed,
    24-bit counter) and LockstepControl (a scaled 24-bit period) stay with cantools."""
    assert sorted(m.name for m in LAID_OUT) == sorted(["ActuatorCommand", "NavigationState", "AutopilotStatus",
                                                       "PlantStatus"])
    for message in LAID_OUT:
        layout = struct_layout(message)
        assert layout.packer.size == message.length
        assert sorted(layout.names) == sorted(s.name for s in message.signals)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_a_layout_packs_any_in_range_values_to_the_bytes_of_cantools(data) -> None:
    message = data.draw(st.sampled_from(LAID_OUT))
    values = data.draw(signal_values(message))
    assert struct_layout(message).pack(values) == message.encode(values, padding=False, strict=True)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_a_layout_unpacks_any_payload_to_the_values_of_cantools(data) -> None:
    message = data.draw(st.sampled_from(LAID_OUT))
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    mine = dict(struct_layout(message).unpack(payload))
    theirs = message.decode(payload, decode_choices=False, scaling=True)
    assert mine.keys() == theirs.keys()
    assert all(same(mine[name], theirs[name]) for name in theirs), (message.name, mine, theirs)


@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_the_decoder_gives_the_frame_or_the_rejection_of_cantools_path(data) -> None:
    """Any payload of an FD snapshot: the decoder's direct path (unpack, range check, frame)
    answers as its checking path (signal by signal, each rejection with its reason) does: the
    same frame, or the same counted rejection."""
    name = data.draw(st.sampled_from([cc.STATE_MESSAGE["fd"], cc.ACTUATOR_MESSAGE["fd"]]))
    message = cc.dbc_message(name)
    if data.draw(st.booleans()):
        payload = cc.frame_layout(name).pack(data.draw(signal_values(message)))
    else:
        payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    msg = can.Message(arbitration_id=message.frame_id, is_extended_id=False, is_fd=True, data=payload)
    fast, slow = Decoder("fd"), Decoder("fd")
    slow._fast = {}  # every frame through the signal-by-signal checks
    assert fast.feed(msg) == slow.feed(msg)
    assert (fast.rejected, fast.last_rejection_detail) == (slow.rejected, slow.last_rejection_detail)
