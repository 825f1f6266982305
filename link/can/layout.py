"""Byte layouts of DBC messages as :class:`struct.Struct` (issue 15, docs/benchmarks.md "CAN lockstep
path"): cantools packs and unpacks a frame bit by bit, signal by signal; a message whose signals all
sit on whole bytes packs and unpacks with one ``struct`` call, to the same bytes and values.

The DBC stays the single source of truth: :func:`struct_layout` reads the layout from the DBC
message (start bit, length, byte order, signedness, float or integer of each signal) and returns
None for any message it cannot express exactly, which then stays with cantools: a multiplexed
message (the classic parts), a signal that is big-endian, not byte-aligned, not 8/16/32/64 bits
long, or scaled (scale 1 and offset 0 only: the raw value is the physical one), overlapping
signals. The bytes between and after the signals are zero, as cantools' ``padding=False``
encoding leaves them; ``tests/test_can_layout.py`` checks the bytes and values against cantools.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from cantools.database.can import Message as DbcMessage

#: struct codes of the signals a layout can hold: (length in bits, float, signed) -> code
_CODES: dict[tuple[int, bool, bool], str] = {
    (8, False, False): "B", (16, False, False): "H", (32, False, False): "I", (64, False, False): "Q",
    (8, False, True): "b", (16, False, True): "h", (32, False, True): "i", (64, False, True): "q",
    (32, True, True): "f", (64, True, True): "d", (32, True, False): "f", (64, True, False): "d",
}


@dataclass(frozen=True)
class StructLayout:
    """One DBC message as a little-endian ``struct``: ``packer`` packs the values of ``names``
    (the message's signals in the order of their start bits) into the message's bytes and
    unpacks them back."""

    names: tuple[str, ...]
    packer: struct.Struct

    def pack(self, signals: dict[str, float | int]) -> bytes:
        """The frame's data bytes for ``signals`` (a value for every name; checked by the caller)."""
        return self.packer.pack(*[signals[name] for name in self.names])

    def unpack(self, data: bytes | bytearray) -> zip:
        """(name, value) pairs of a frame's data bytes (of the message's length)."""
        return zip(self.names, self.packer.unpack(data))


def _code(signal) -> str | None:
    """The struct code of one DBC signal, None when a whole-byte little-endian field cannot
    hold it exactly."""
    if signal.byte_order != "little_endian" or signal.start % 8 or signal.scale != 1 or signal.offset != 0:
        return None
    return _CODES.get((signal.length, bool(signal.is_float), bool(signal.is_signed)))


def struct_layout(message: DbcMessage) -> StructLayout | None:
    """The :class:`StructLayout` of ``message``, or None when struct cannot express it (module
    docstring)."""
    if message.is_multiplexed():
        return None
    fields, position = ["<"], 0
    names = []
    for signal in sorted(message.signals, key=lambda s: s.start):
        code = _code(signal)
        if code is None or signal.start < position:
            return None
        fields.append("x" * ((signal.start - position) // 8) + code)
        names.append(signal.name)
        position = signal.start + signal.length
    if position > 8 * message.length:
        return None
    fields.append("x" * (message.length - position // 8))
    packer = struct.Struct("".join(fields))
    assert packer.size == message.length
    return StructLayout(tuple(names), packer)
