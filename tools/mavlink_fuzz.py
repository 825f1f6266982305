"""Hostile MAVLink datagrams for `python -m tools.flood` (issue 6, "Nothing lost, nobody let in"):
`MavlinkFuzzer` gives a deterministic stream of (category, datagram) for a seed.

MAVLink categories (`MAVLINK_CATEGORIES`; one UDP datagram each unless said otherwise). The
first group is refused by the parser, the second has a valid CRC and hostile content, which
the vehicle must refuse (and answer where the protocol answers), never obey:

* ``random_bytes`` 1..300 random bytes; ``bad_crc`` a valid frame with its checksum broken;
  ``truncated`` a valid frame cut short; ``length_overflow`` a length byte larger than the
  payload that follows; ``length_short`` a length byte smaller than the payload;
  ``mavlink1_bad_crc`` a MAVLink 1 frame with a broken checksum; ``unknown_msgid`` a
  well-formed MAVLink 2 frame of a message id no dialect defines; ``signed_no_signature`` the
  signed flag set and no signature; ``bad_incompat_flags`` incompat flags other than
  "signed"; ``many_frames`` 40 frames in one datagram (the vehicle handles at most 32).
* ``command`` COMMAND_LONG / COMMAND_INT with NaN / inf / fractional / out-of-range params,
  unknown command ids (MAVLink 1 or 2, some with a garbage signature block, which a vehicle
  without a key ignores): each is answered by a COMMAND_ACK that is not ACCEPTED;
  ``set_mode`` SET_MODE without the custom-mode flag or with a mode number the identity does
  not have (COMMAND_ACK 11 DENIED); ``param_set`` PARAM_SET of NaN, +-inf, out-of-range values
  and unknown names (refused: the unchanged PARAM_VALUE comes back for known names);
  ``mission`` MISSION_COUNT over capacity (NO_SPACE) or of fence / rally type (UNSUPPORTED),
  MISSION_REQUEST(_INT) out of range or of another type, MISSION_SET_CURRENT out of range,
  MISSION_CLEAR_ALL of fence / rally, MISSION_WRITE_PARTIAL_LIST, items with absurd seq;
  ``mission_abuse`` protocol abuse in several datagrams from hostile system ids 200..249:
  uploads started and abandoned, items out of order, interleaved uploads of two senders, an
  upload cut by an invalid item, an upload cancelled by MISSION_ACK (never one that could
  complete); ``other_system`` valid and dangerous commands (disarm, MANUAL, clear the
  mission, count 0, PARAM_SET in range) addressed to another system or component, which
  must be ignored (R11.3).
"""

from __future__ import annotations

import math
import random
import struct
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

VEHICLE_SYSID = 1
VEHICLE_COMPID = 1
HOSTILE_MISSION_SYSIDS = range(200, 250)

MAVLINK_CATEGORIES: dict[str, int] = {  # category: relative weight
    "random_bytes": 8, "bad_crc": 8, "truncated": 8, "length_overflow": 6, "length_short": 4,
    "mavlink1_bad_crc": 4, "unknown_msgid": 6, "signed_no_signature": 5, "bad_incompat_flags": 3,
    "many_frames": 2, "command": 14, "set_mode": 5, "param_set": 8, "mission": 8, "mission_abuse": 6,
    "other_system": 5,
}
#: categories whose every datagram is answered by exactly one COMMAND_ACK (never ACCEPTED)
ANSWERED_BY_COMMAND_ACK = ("command", "set_mode")

_ARDUSUB_MODES = (0, 2, 3, 4, 9, 16, 19)
_PX4_MAIN_MODES = (1, 2, 3, 4, 6, 7)  # the main modes of the generic (PX4-layout) identity
#: per identity: DO_SET_MODE param2 values and SET_MODE custom modes that name no mode it has
_UNKNOWN_MODE_NUMBERS = {"ardusub": (1.0, 5.0, 7.0, 1000.0, 3.5, -3.0),
                         "generic": (0.0, 5.0, 8.0, 9.0, 1000.0, 3.5, -3.0)}
_UNKNOWN_CUSTOM_MODES = {"ardusub": (1, 5, 6, 7, 13, 1000, 2**32 - 1, 4 << 16 | 4 << 24),
                         "generic": (1, 5 << 16, 8 << 16, 4 << 16 | 99 << 24, 2**32 - 1, 19)}
#: the MAVLink identities a flood can target (which mode numbers are hostile depends on it)
IDENTITIES = tuple(_UNKNOWN_MODE_NUMBERS)
BAD_FLOATS = (math.nan, math.inf, -math.inf)
#: command ids no MAVLink dialect defines (a defined one may be implemented some day)
_UNDEFINED_COMMANDS = tuple(c for c in (0, 1, 2, 7, 99, 2999, 7777, 29999, 55555, 65535)
                            if c not in mavlink.enums["MAV_CMD"])


def frame_v2(msgid: int, payload: bytes, *, seq: int, sysid: int, compid: int, incompat: int = 0,
             crc_extra: int | None = None, signature: bytes = b"") -> bytes:
    """A MAVLink 2 frame built by hand (so any field can be wrong); CRC over header and payload
    with `crc_extra` (the dialect's for known ids, 0 for unknown ones)."""
    if crc_extra is None:
        crc_extra = mavlink.mavlink_map[msgid].crc_extra if msgid in mavlink.mavlink_map else 0
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), incompat, 0, seq & 0xFF, sysid, compid,
                         msgid & 0xFFFF, msgid >> 16)
    crc = mavlink.x25crc(bytearray(header[1:]) + bytearray(payload) + bytearray([crc_extra])).crc
    return header + payload + struct.pack("<H", crc) + signature


class _Encoder:
    """Packs messages as a given sysid/compid with a random header seq (MAVLink 1 or 2)."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.mav = mavlink.MAVLink(None)

    def pack(self, msg: Any, sysid: int, compid: int, v1: bool = False) -> bytes:
        self.mav.srcSystem, self.mav.srcComponent = sysid, compid
        self.mav.seq = self.rng.randrange(256)  # absurd sequence numbers are part of the flood
        return bytes(msg.pack(self.mav, force_mavlink1=v1))

    def payload(self, msg: Any, sysid: int, compid: int) -> tuple[int, bytes]:
        frame = self.pack(msg, sysid, compid)
        return msg.id, frame[10:-2]


class MavlinkFuzzer:
    """Deterministic generator of hostile datagrams (see the module docstring); `next()` gives
    (category, datagram). Mission-abuse scripts are spread over several calls."""

    def __init__(self, seed: int, categories: dict[str, int] | None = None, identity: str = "ardusub") -> None:
        if identity not in _UNKNOWN_MODE_NUMBERS:
            raise ValueError(f"identity must be one of {sorted(_UNKNOWN_MODE_NUMBERS)}, got {identity!r}")
        self.identity = identity
        self._valid_modes = _ARDUSUB_MODES if identity == "ardusub" else _PX4_MAIN_MODES
        self.rng = random.Random(seed)
        self.enc = _Encoder(self.rng)
        weights = categories or MAVLINK_CATEGORIES
        self.names = list(weights)
        self.weights = [weights[n] for n in self.names]
        self._script: list[bytes] = []
        from autopilot.param_store import ParamStore

        self._params = ParamStore(None).specs  # names and ranges of the vehicle's parameters

    def next(self) -> tuple[str, bytes]:
        category = self.rng.choices(self.names, self.weights)[0]
        return category, getattr(self, f"_{category}")()

    def finale(self) -> bytes:
        """MISSION_COUNT(5) from hostile system 249, never continued: whether it starts an upload
        or is DENIED because another hostile upload is open, an abandoned upload is left behind,
        which the vehicle must time out (OPERATION_CANCELLED, old mission kept)."""
        return self.enc.pack(mavlink.MAVLink_mission_count_message(VEHICLE_SYSID, VEHICLE_COMPID, 5, 0),
                             HOSTILE_MISSION_SYSIDS[-1], 190)

    # ----------------------------------------------------------------- helpers
    def _sender(self) -> tuple[int, int]:
        """A hostile source: any system but the vehicle itself, sometimes the usual GCS ids."""
        if self.rng.random() < 0.2:
            return 255, 190
        return self.rng.choice(range(2, 255)), self.rng.choice((0, 1, 100, 190, 191, 250))

    def _target(self) -> tuple[int, int]:
        return self.rng.choice(((VEHICLE_SYSID, VEHICLE_COMPID), (VEHICLE_SYSID, 0), (0, 0), (0, VEHICLE_COMPID)))

    def _any_valid_message(self) -> Any:
        return self.rng.choice((self._hostile_command_msg, self._set_mode_msg, self._param_set_msg,
                                self._mission_msg))()

    def _valid_frame(self) -> bytes:
        return self.enc.pack(self._any_valid_message(), *self._sender())

    def _bad_float(self) -> float:
        return self.rng.choice(BAD_FLOATS)

    # ----------------------------------------------------------------- parser-level garbage
    def _random_bytes(self) -> bytes:
        data = bytearray(self.rng.randbytes(self.rng.randint(1, 300)))
        if self.rng.random() < 0.5:
            data[0] = self.rng.choice((0xFD, 0xFE))  # start like a frame, then nonsense
        return bytes(data)

    def _bad_crc(self) -> bytes:
        frame = bytearray(self._valid_frame())
        frame[-1 - self.rng.randrange(2)] ^= 1 << self.rng.randrange(8)
        return bytes(frame)

    def _truncated(self) -> bytes:
        frame = self._valid_frame()
        return frame[:self.rng.randrange(1, len(frame))]

    def _length_overflow(self) -> bytes:
        frame = bytearray(self._valid_frame())
        frame[1] = self.rng.randint(frame[1] + 1, 255)
        return bytes(frame)

    def _length_short(self) -> bytes:
        frame = bytearray(self._valid_frame())
        frame[1] = self.rng.randrange(0, max(1, frame[1]))
        return bytes(frame)

    def _mavlink1_bad_crc(self) -> bytes:
        frame = bytearray(self.enc.pack(self._hostile_command_msg(), *self._sender(), v1=True))
        frame[-1] ^= 0x5A
        return bytes(frame)

    def _unknown_msgid(self) -> bytes:
        msgid = self.rng.choice((0xFFFFFF, 0x7FFFFF, 60001, 59999, 12345, 4242))
        while msgid in mavlink.mavlink_map:
            msgid += 1
        payload = self.rng.randbytes(self.rng.randint(1, 255))
        return frame_v2(msgid, payload, seq=self.rng.randrange(256), sysid=self.rng.randint(2, 255),
                        compid=self.rng.randint(0, 255))

    def _signed_no_signature(self) -> bytes:
        msgid, payload = self.enc.payload(self._hostile_command_msg(), *self._sender())
        return frame_v2(msgid, payload, seq=self.rng.randrange(256), sysid=self.rng.randint(2, 255),
                        compid=190, incompat=mavlink.MAVLINK_IFLAG_SIGNED)

    def _bad_incompat_flags(self) -> bytes:
        msgid, payload = self.enc.payload(self._any_valid_message(), *self._sender())
        return frame_v2(msgid, payload, seq=self.rng.randrange(256), sysid=self.rng.randint(2, 255),
                        compid=190, incompat=self.rng.choice((0x02, 0x04, 0x80, 0xFE)))

    def _many_frames(self) -> bytes:
        return b"".join(self.enc.pack(self._other_system_msg(), *self._sender()) for _ in range(40))

    # ----------------------------------------------------------------- valid CRC, hostile content
    def _hostile_command_msg(self) -> Any:
        r, bad = self.rng, self._bad_float
        ts, tc = self._target()
        choice = r.randrange(11)
        if choice == 0:    # ARM_DISARM: p1 must be exactly 1 or 0
            p = [r.choice((bad(), 2.0, -1.0, 0.5, 1e9)), r.choice((0.0, 21196.0, bad()))]
            cmd = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        elif choice == 1:  # DO_SET_MODE: bad base mode, or a mode number the identity does not have
            if r.random() < 0.5:
                p = [r.choice((bad(), 0.0, 1.5, -1.0, 2.0)), float(r.choice(self._valid_modes))]
            else:
                p = [1.0, r.choice((bad(), *_UNKNOWN_MODE_NUMBERS[self.identity]))]
            cmd = mavlink.MAV_CMD_DO_SET_MODE
        elif choice == 2:  # MISSION_START: items that are not integers or not in the mission
            p = [r.choice((math.inf, -math.inf, -1.0, 1.5, 1000.0, 65535.0)), r.choice((0.0, 1e9, math.inf))]
            cmd = mavlink.MAV_CMD_MISSION_START
        elif choice == 3:  # DO_SET_MISSION_CURRENT: no such item
            p = [r.choice((bad(), -1.0, 1.5, 4.0, 1000.0, 65535.0))]
            cmd = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
        elif choice == 4:  # DO_CHANGE_SPEED: speed not finite or out of NAV_SPEED's range
            p = [1.0, r.choice((bad(), 0.0, -3.0, 11.0, 1e9))]
            cmd = mavlink.MAV_CMD_DO_CHANGE_SPEED
        elif choice == 5:  # REQUEST_MESSAGE: no such message
            p = [r.choice((bad(), -1.0, 1.5, 99999.0, 0.5))]
            cmd = mavlink.MAV_CMD_REQUEST_MESSAGE
        elif choice == 6:  # SET_MESSAGE_INTERVAL: bad id, or bad interval for a real stream
            if r.random() < 0.5:
                p = [r.choice((bad(), -1.0, 99999.0, 2.5)), 1e6]
            else:
                p = [float(r.choice((0, 1, 30, 33))), r.choice((bad(), -5.0, -1e9))]
            cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
        elif choice == 7:  # GET_MESSAGE_INTERVAL of nothing
            p = [r.choice((bad(), -1.0, 99999.0))]
            cmd = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL
        else:              # a command this vehicle does not implement, with garbage params
            cmd = r.choice(_UNDEFINED_COMMANDS)
            p = [r.choice((bad(), r.uniform(-1e9, 1e9))) for _ in range(7)]
        p = (p + [r.choice((math.nan, 0.0, 1e38)) for _ in range(7)])[:7]
        if r.random() < 0.3:
            x, y = r.randint(-2**31, 2**31 - 1), r.randint(-2**31, 2**31 - 1)
            return mavlink.MAVLink_command_int_message(ts, tc, r.randrange(256), cmd, r.randrange(2),
                                                       r.randrange(2), p[0], p[1], p[2], p[3], x, y, p[6])
        return mavlink.MAVLink_command_long_message(ts, tc, cmd, r.randrange(256), *p)

    def _command(self) -> bytes:
        msg, sender = self._hostile_command_msg(), self._sender()
        if self.rng.random() < 0.25 and msg.id < 256:
            return self.enc.pack(msg, *sender, v1=True)
        if self.rng.random() < 0.15:  # a garbage signature: a vehicle without a key ignores it
            msgid, payload = self.enc.payload(msg, *sender)
            return frame_v2(msgid, payload, seq=self.rng.randrange(256), sysid=sender[0], compid=sender[1],
                            incompat=mavlink.MAVLINK_IFLAG_SIGNED, signature=self.rng.randbytes(13))
        return self.enc.pack(msg, *sender)

    def _set_mode_msg(self) -> Any:
        r = self.rng
        if r.random() < 0.5:  # no custom-mode flag
            base = r.randrange(256) & ~mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            custom = r.choice(self._valid_modes) << (0 if self.identity == "ardusub" else 16)
        else:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (r.randrange(256) & 0xFE)
            custom = r.choice(_UNKNOWN_CUSTOM_MODES[self.identity])
        return mavlink.MAVLink_set_mode_message(r.choice((VEHICLE_SYSID, 0)), base, custom)

    def _set_mode(self) -> bytes:
        return self.enc.pack(self._set_mode_msg(), *self._sender())

    def _param_set_msg(self) -> Any:
        r = self.rng
        ts, tc = self._target()
        if r.random() < 0.6:
            spec = r.choice(self._params)
            name = spec.name.encode()
            value = r.choice((math.nan, math.inf, -math.inf, 1e38, -1e38,
                              spec.maximum * 2 + 1, spec.minimum - abs(spec.minimum) - 1))
        else:
            name = r.choice((b"", b"gui_kx", b"GUI_KX ", b"GUI_KX_", b"NOT_A_PARAM", b"\xff\xfe\x00GUI", b"X" * 16,
                             b"\x00GUI_KX", r.randbytes(16)))
            value = r.choice((math.nan, 1.0, 0.0, -1.0, 1e38))
        return mavlink.MAVLink_param_set_message(ts, tc, name, value, r.choice((9, 0, 255)))

    def _param_set(self) -> bytes:
        return self.enc.pack(self._param_set_msg(), *self._sender())

    def _mission_msg(self) -> Any:
        r = self.rng
        ts, tc = self._target()
        choice = r.randrange(8)
        if choice == 0:
            return mavlink.MAVLink_mission_count_message(ts, tc, r.choice((1001, 5000, 65535)), 0)
        if choice == 1:
            return mavlink.MAVLink_mission_count_message(ts, tc, r.randint(1, 20), r.choice((1, 2, 7, 255)))
        if choice == 2:
            return mavlink.MAVLink_mission_request_int_message(ts, tc, r.choice((4, 1000, 65535)), 0)
        if choice == 3:
            return mavlink.MAVLink_mission_request_message(ts, tc, r.randrange(65536), r.choice((1, 2)))
        if choice == 4:
            return mavlink.MAVLink_mission_set_current_message(ts, tc, r.choice((4, 999, 65535)))
        if choice == 5:
            return mavlink.MAVLink_mission_clear_all_message(ts, tc, r.choice((1, 2)))
        if choice == 6:
            return mavlink.MAVLink_mission_write_partial_list_message(ts, tc, r.randint(-5, 5), r.randint(-5, 5))
        return self._item(r.choice((r.randint(50000, 65535), 4000)), ts, tc)  # no upload for it: ignored

    def _mission(self) -> bytes:
        sysid = self.rng.choice(HOSTILE_MISSION_SYSIDS)  # never the GCS ids (a repeated last item is re-ACKed)
        return self.enc.pack(self._mission_msg(), sysid, 190)

    def _item(self, seq: int, ts: int = VEHICLE_SYSID, tc: int = VEHICLE_COMPID, *, bad: bool = False,
              mission_type: int = 0) -> Any:
        """A MISSION_ITEM_INT (or MISSION_ITEM) at `seq`; `bad`: one the vehicle must refuse."""
        r = self.rng
        frame, cmd = 3, 16
        p = [0.0, 2.0, 0.0, math.nan]
        x, y, z = 430000000 + r.randint(-900, 900), 50000000 + r.randint(-900, 900), -20.0
        if bad:
            flaw = r.randrange(7)
            if flaw == 0:
                cmd = r.choice((65000, 31000, 0, 84))
            elif flaw == 1:
                frame = r.choice((99, 14, 200))
            elif flaw == 2:
                cmd, p = 18, [r.choice((math.nan, 0.0, -2.0, math.inf)), 0.0, 80.0, math.nan]
            elif flaw == 3:
                cmd, p = 18, [3.0, 0.0, math.nan, math.nan]
            elif flaw == 4:
                z = r.choice((math.nan, math.inf, -1e6))
            elif flaw == 5:
                mission_type = r.choice((1, 2))
            else:
                x = r.choice((900000000, 2**31 - 1, 0))  # latitude out of range, or 0,0 ... 5000 km away
                y = r.choice((2**31 - 1, -2**31))
        if r.random() < 0.3:  # the float MISSION_ITEM, NaN position when bad
            fx, fy = (math.nan, math.nan) if bad and r.random() < 0.5 else (x / 1e7, y / 1e7)
            return mavlink.MAVLink_mission_item_message(ts, tc, seq, frame, cmd, 0, 1, *p, fx, fy, z, mission_type)
        return mavlink.MAVLink_mission_item_int_message(ts, tc, seq, frame, cmd, 0, 1, *p, x, y, z, mission_type)

    def _mission_abuse(self) -> bytes:
        if not self._script:
            self._script = self._new_script()
        return self._script.pop(0)

    def _new_script(self) -> list[bytes]:
        r = self.rng
        a, b = r.sample(list(HOSTILE_MISSION_SYSIDS), 2)

        def pack(msg: Any, sysid: int) -> bytes:
            return self.enc.pack(msg, sysid, 190)

        def count(n: int, sysid: int) -> bytes:
            return pack(mavlink.MAVLink_mission_count_message(1, 1, n, 0), sysid)

        kind = r.randrange(5)
        if kind == 0:  # started and abandoned
            return [count(r.randint(2, 900), a)]
        if kind == 1:  # items out of order (never the expected seq 0)
            n = r.randint(3, 10)
            return [count(n, a)] + [pack(self._item(s), a) for s in (n - 1, 2, 65535, n + 5)]
        if kind == 2:  # two senders interleaved: the second is DENIED, its items ignored
            # b never sends item 1 and a never item 0, so neither upload can complete
            return [count(3, a), count(3, b), pack(self._item(0), b), pack(self._item(2), a),
                    pack(self._item(2), b), pack(self._item(5), b)]
        if kind == 3:  # the home item, then an item the vehicle must refuse: the upload ends
            return [count(3, a), pack(self._item(0), a), pack(self._item(1, bad=True), a)]
        return [count(4, a), pack(self._item(3), a),  # cancelled by the sender
                pack(mavlink.MAVLink_mission_ack_message(1, 1, mavlink.MAV_MISSION_OPERATION_CANCELLED, 0), a)]

    def _other_system_msg(self) -> Any:
        """Valid, dangerous messages addressed to another system or component (R11.3)."""
        r = self.rng
        ts, tc = r.choice(((r.randint(2, 255), VEHICLE_COMPID), (r.randint(2, 255), 0),
                           (VEHICLE_SYSID, r.randint(2, 255))))
        choice = r.randrange(6)
        if choice == 0:
            return mavlink.MAVLink_command_long_message(ts, tc, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                        0.0, 21196.0, 0, 0, 0, 0, 0)
        if choice == 1:
            return mavlink.MAVLink_command_long_message(ts, tc, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                        1.0, 19.0, 0, 0, 0, 0, 0)
        if choice == 2:
            return mavlink.MAVLink_mission_clear_all_message(ts, tc, 0)
        if choice == 3:
            return mavlink.MAVLink_mission_count_message(ts, tc, 0, 0)
        if choice == 4:
            return mavlink.MAVLink_param_set_message(ts, tc, b"GUI_KX", 3.0, 9)
        return mavlink.MAVLink_set_mode_message(ts if ts != VEHICLE_SYSID else 42,
                                                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19)

    def _other_system(self) -> bytes:
        return self.enc.pack(self._other_system_msg(), *self._sender())
