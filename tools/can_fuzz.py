"""Corrupt CAN frames for `python -m tools.flood --can` (issue 6): `CanFuzzer` gives a
deterministic stream of (category, python-can message) for a seed and a CAN profile.

CAN categories (`CAN_CATEGORIES`), every one rejected by the receivers' decoders
(`link.can.decoder.Decoder`): ``unknown_id`` (ids outside the contract, 11 and 29 bit),
``truncated_state`` / ``truncated_actuator`` (FD frames shorter than the DBC length),
``nan_state`` / ``inf_actuator`` (non-finite values), ``out_of_range_state``,
``wrong_profile`` (classic parts on the FD profile), ``fd_flag`` (an FD message sent as a
classic frame), ``remote_frame``. None is a valid frame of the contract: a spoofed valid frame
cannot be told from the plant on an unauthenticated bus, so it is not "bad input".
"""

from __future__ import annotations

import math
import random
import struct
from typing import Any

from tools.mavlink_fuzz import BAD_FLOATS

CAN_CATEGORIES: dict[str, int] = {
    "unknown_id": 3, "truncated_state": 2, "truncated_actuator": 1, "nan_state": 2, "inf_actuator": 1,
    "out_of_range_state": 1, "wrong_profile": 1, "fd_flag": 1, "remote_frame": 1,
}
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48)


class CanFuzzer:
    """Deterministic generator of corrupt CAN frames for the `profile` in use (module docstring)."""

    def __init__(self, seed: int, profile: str = "fd") -> None:
        from link.can import contract as cc

        self.cc = cc
        self.rng = random.Random(seed)
        self.profile = profile
        self.names = list(CAN_CATEGORIES)
        self.weights = [CAN_CATEGORIES[n] for n in self.names]
        self.contract_ids = {m.frame_id for m in cc.database().messages}

    def next(self) -> tuple[str, Any]:
        category = self.rng.choices(self.names, self.weights)[0]
        return category, getattr(self, f"_{category}")()

    def _state(self) -> bytearray:
        r = self.rng
        values = [r.uniform(-100, 100), r.uniform(-100, 100), r.uniform(0, 50), r.uniform(-0.5, 0.5),
                  r.uniform(-3, 3), r.uniform(0, 5), r.uniform(-1, 1), r.uniform(-1, 1), 0.0, 0.0]
        msg = self.cc.encode_state("fd", r.randrange(2**32), r.uniform(0, 1e4), values)[0]
        return bytearray(msg.data)

    def _actuator(self) -> bytearray:
        r = self.rng
        msg = self.cc.encode_actuator("fd", r.randrange(2**32), r.uniform(0, 1e4), r.uniform(-1e3, 1e3),
                                      r.uniform(-1e3, 1e3), r.uniform(-1e3, 1e3))[0]
        return bytearray(msg.data)

    def _message(self, name: str, data: bytes, fd: bool = True, **kw: Any) -> Any:
        import can

        return can.Message(arbitration_id=self.cc.frame_id(name), data=bytes(data), is_fd=fd,
                           bitrate_switch=fd, is_extended_id=False, **kw)

    def _unknown_id(self) -> Any:
        import can

        r = self.rng
        if r.random() < 0.3:  # a 29-bit id (the contract's ids as extended ids are unknown too)
            return can.Message(arbitration_id=r.choice((r.randrange(2**29), 272, 256, 128)),
                               data=r.randbytes(r.randint(0, 8)), is_extended_id=True)
        ident = r.randrange(0x800)
        while ident in self.contract_ids:
            ident = r.randrange(0x800)
        fd = r.random() < 0.3
        data = r.randbytes(r.choice(_FD_LENGTHS + (64,)) if fd else r.randint(0, 8))
        return can.Message(arbitration_id=ident, data=data, is_fd=fd, is_extended_id=False)

    def _truncated_state(self) -> Any:
        return self._message("NavigationState", self._state()[:self.rng.choice(_FD_LENGTHS)])

    def _truncated_actuator(self) -> Any:
        return self._message("ActuatorCommand", self._actuator()[:self.rng.choice(_FD_LENGTHS[:-2])])

    def _nan_state(self) -> Any:
        data = self._state()
        offset = 16 + 4 * self.rng.randrange(10)
        data[offset:offset + 4] = struct.pack("<f", self.rng.choice(BAD_FLOATS))
        if self.rng.random() < 0.3:
            data[8:16] = struct.pack("<d", math.nan)  # t
        return self._message("NavigationState", data)

    def _inf_actuator(self) -> Any:
        data = self._actuator()
        offset = 16 + 4 * self.rng.randrange(3)
        data[offset:offset + 4] = struct.pack("<f", self.rng.choice(BAD_FLOATS))
        return self._message("ActuatorCommand", data)

    def _out_of_range_state(self) -> Any:
        data = self._state()
        slot = self.rng.randrange(10)
        value = 2e6 if slot in (0, 1) else 5e5 if slot in (2, 4) else 5e3
        data[16 + 4 * slot:20 + 4 * slot] = struct.pack("<f", self.rng.choice((value, -value)))
        return self._message("NavigationState", data)

    def _wrong_profile(self) -> Any:
        name = self.rng.choice(("NavigationStateClassic", "ActuatorCommandClassic"))
        return self._message(name, self.rng.randbytes(8), fd=False)

    def _fd_flag(self) -> Any:
        return self._message(self.rng.choice(("NavigationState", "ActuatorCommand")), self.rng.randbytes(8), fd=False)

    def _remote_frame(self) -> Any:
        import can

        return can.Message(arbitration_id=self.cc.frame_id("NavigationState"), is_remote_frame=True, dlc=8,
                           is_extended_id=False)
