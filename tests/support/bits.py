"""Bit-exact views of what a vehicle serves, for tests that must find it unchanged: missions
compared field by field with floats as the float32 bit patterns MAVLink carries (R5.4), and
parameters as the bits of their values. Both are read with the one ground-station client
(`tools.ground_station.GroundStation`)."""

from __future__ import annotations

import struct

from tools.ground_station import GroundStation
from tools.mission_files import Item


def float32_bits(value: float) -> int:
    """The float32 bit pattern MAVLink carries for `value` (NaN compares equal to NaN)."""
    return struct.unpack("<I", struct.pack("<f", value))[0]


def item_fingerprint(item: Item) -> tuple:
    """Every field of an item as MISSION_ITEM_INT carries it (R5.4): floats as float32 bits, x/y
    as the scaled integers; `current` is left out."""
    x, y = item.to_int_fields()
    return (item.seq, item.frame, item.command, item.autocontinue,
            *(float32_bits(v) for v in (item.param1, item.param2, item.param3, item.param4)),
            x, y, float32_bits(item.z))


def mission_fingerprints(gcs: GroundStation, timeout: float = 2.0, tries: int = 5) -> list[tuple]:
    """The vehicle's mission, downloaded (each request retried), as `item_fingerprint`s."""
    return [item_fingerprint(item) for item in gcs.download(timeout, tries)]


def param_bits(gcs: GroundStation, rounds: int = 4) -> dict[str, int]:
    """Every parameter (PARAM_REQUEST_LIST, missing ones re-read) as {name: float32 bits}."""
    return {name: float32_bits(value) for name, value in gcs.param_list(rounds).items()}
