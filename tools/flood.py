"""`python -m tools.flood`: a bounded MAVLink / CAN flood and fuzz generator (issue 6,
"Nothing lost, nobody let in"), the helpers that watch a vehicle while it is flooded, and the
flood-versus-quiet benchmark of the control loop.

    python -m tools.flood --mavlink udp:127.0.0.1:14551 --count 10000 --seconds 10 --seed 1
    python -m tools.flood --can ws://127.0.0.1:PORT/ --count 1000 --rate 200 --seed 1
    python -m tools.flood --bench          # bench_flood_jitter(): loop figures, quiet vs flooded

Both modes stop by themselves after `--count` packets or `--seconds` seconds, whichever comes
first, at `--rate` packets per second, and print a JSON report: packets sent per category,
what came back (MAVLink replies tallied by type and result), the time taken. The same seed gives
the same packets in the same order. Loopback addresses only: this is a test tool. With
`--go-on-stdin` the process sets itself up, prints ``ready`` and floods only once a line arrives
on stdin (`start_flood_process` / `go`), so a test pays the start-up cost before its window.

Watching the vehicle (`VehicleWatcher`, `download_fingerprints`, `read_params`): a pymavlink
ground station that records HEARTBEAT times, MISSION_CURRENT, NAV_CONTROLLER_OUTPUT, positions,
SYS_STATUS.errors_comm and STATUSTEXT (chunks joined) while it keeps its own HEARTBEAT going, and
compares missions field by field with floats as float32 bit patterns. `fly_realtime` flies the
example helix in real time with or without a flood and returns the loop and mission figures.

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

CAN categories (`CAN_CATEGORIES`), every one rejected by the receivers' decoders
(`link.can.decoder.Decoder`): ``unknown_id`` (ids outside the contract, 11 and 29 bit),
``truncated_state`` / ``truncated_actuator`` (FD frames shorter than the DBC length),
``nan_state`` / ``inf_actuator`` (non-finite values), ``out_of_range_state``,
``wrong_profile`` (classic parts on the FD profile), ``fd_flag`` (an FD message sent as a
classic frame), ``remote_frame``. None is a valid frame of the contract: a spoofed valid frame
cannot be told from the plant on an unauthenticated bus, so it is not "bad input".
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import math
import os
import random
import select
import socket
import struct
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

ROOT = Path(__file__).resolve().parents[1]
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
CAN_CATEGORIES: dict[str, int] = {
    "unknown_id": 3, "truncated_state": 2, "truncated_actuator": 1, "nan_state": 2, "inf_actuator": 1,
    "out_of_range_state": 1, "wrong_profile": 1, "fd_flag": 1, "remote_frame": 1,
}

_ARDUSUB_MODES = (0, 2, 3, 4, 9, 16, 19)
_PX4_MAIN_MODES = (1, 2, 3, 4, 6, 7)  # the main modes of the generic (PX4-layout) identity
#: per identity: DO_SET_MODE param2 values and SET_MODE custom modes that name no mode it has
_UNKNOWN_MODE_NUMBERS = {"ardusub": (1.0, 5.0, 7.0, 1000.0, 3.5, -3.0),
                         "generic": (0.0, 5.0, 8.0, 9.0, 1000.0, 3.5, -3.0)}
_UNKNOWN_CUSTOM_MODES = {"ardusub": (1, 5, 6, 7, 13, 1000, 2**32 - 1, 4 << 16 | 4 << 24),
                         "generic": (1, 5 << 16, 8 << 16, 4 << 16 | 99 << 24, 2**32 - 1, 19)}
_BAD_FLOATS = (math.nan, math.inf, -math.inf)
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48)
#: command ids no MAVLink dialect defines (a defined one may be implemented some day)
_UNDEFINED_COMMANDS = tuple(c for c in (0, 1, 2, 7, 99, 2999, 7777, 29999, 55555, 65535)
                            if c not in mavlink.enums["MAV_CMD"])


@dataclass
class FloodReport:
    """What a flood did: packets `sent` per category, `replies` tallied (MAVLink), `seconds`."""

    target: str
    seed: int
    sent: dict[str, int] = field(default_factory=dict)
    replies: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    errors: int = 0

    @property
    def total(self) -> int:
        return sum(self.sent.values())

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "total": self.total}, indent=1, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> FloodReport:
        data = json.loads(text)
        data.pop("total", None)
        return cls(**data)


# --------------------------------------------------------------------------- addresses

def loopback_host_port(spec: str) -> tuple[str, int]:
    """(host, port) of `udp:HOST:PORT` / `udpout:HOST:PORT` / `HOST:PORT`; ValueError unless the
    host is a loopback address (this tool never sends anywhere else)."""
    text = spec.split(":", 1)[1] if spec.split(":", 1)[0] in ("udp", "udpout", "udpin") else spec
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"{spec!r}: expected udp:HOST:PORT")
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{spec!r}: only loopback addresses (127.0.0.0/8) are flooded")
    return host, int(port)


def check_loopback_url(url: str) -> str:
    """A ws:// hub URL on a loopback address; ValueError otherwise."""
    rest = url.split("://", 1)[-1]
    host = rest.split("/", 1)[0].rsplit(":", 1)[0]
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{url!r}: only loopback addresses (127.0.0.0/8) are flooded")
    return url


# --------------------------------------------------------------------------- MAVLink frames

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
        return self.rng.choice(_BAD_FLOATS)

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


# --------------------------------------------------------------------------- sending

def _tally_reply(data: bytes, replies: Counter) -> None:
    """Count one datagram the vehicle sent back (each parsed on its own)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - a reply we cannot parse is counted, not fatal
        replies["unparsable"] += 1
        return
    for msg in msgs:
        kind = msg.get_type()
        if kind == "COMMAND_ACK":
            result = mavlink.enums["MAV_RESULT"].get(msg.result)
            replies[f"COMMAND_ACK {result.name if result else msg.result}"] += 1
        elif kind == "MISSION_ACK":
            result = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
            replies[f"MISSION_ACK {result.name if result else msg.type}"] += 1
        else:
            replies[kind] += 1


def _paced(count: int, seconds: float, rate: float) -> Iterator[int]:
    """Yield 0..count-1 at `rate` per second, stopping after `seconds`."""
    started = time.monotonic()
    for i in range(count):
        now = time.monotonic()
        if now - started >= seconds:
            return
        due = started + i / rate
        if due > now:
            time.sleep(due - now)
        yield i


def mavlink_flood(target: str, count: int = 10_000, seconds: float = 10.0, seed: int = 1,
                  rate: float = 2000.0, linger: float = 0.5,
                  categories: dict[str, int] | None = None, finale: bool = True,
                  identity: str = "ardusub") -> FloodReport:
    """Send up to `count` hostile datagrams to `target` (udp:127.0.0.1:PORT) within `seconds`
    at `rate` per second from one UDP socket, tallying what comes back (for `linger` seconds
    more at the end). With `finale` the last datagram is `MavlinkFuzzer.finale()`: an upload
    is left open, so the vehicle must time it out after the flood. Deterministic for a seed
    except for the timing."""
    host, port = loopback_host_port(target)
    fuzzer = MavlinkFuzzer(seed, categories, identity)
    report = FloodReport(target, seed)
    sent: Counter = Counter()
    replies: Counter = Counter()
    started = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)

        def drain() -> None:
            while True:
                try:
                    data = sock.recv(65536)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    report.errors += 1
                    return
                _tally_reply(data, replies)

        for i in _paced(count, seconds, rate):
            last = i == count - 1 or time.monotonic() - started >= seconds - 1.0 / rate
            category, datagram = ("mission_abuse", fuzzer.finale()) if last and finale else fuzzer.next()
            try:
                sock.sendto(datagram, (host, port))
                sent[category] += 1
            except OSError:  # ENOBUFS, ECONNREFUSED of an earlier send: count and go on
                report.errors += 1
            if i % 16 == 0:
                drain()
            if last and finale:
                break
        report.seconds = time.monotonic() - started
        end = time.monotonic() + linger
        while time.monotonic() < end:
            time.sleep(0.01)
            drain()
    report.sent, report.replies = dict(sorted(sent.items())), dict(sorted(replies.items()))
    return report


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
        data[offset:offset + 4] = struct.pack("<f", self.rng.choice(_BAD_FLOATS))
        if self.rng.random() < 0.3:
            data[8:16] = struct.pack("<d", math.nan)  # t
        return self._message("NavigationState", data)

    def _inf_actuator(self) -> Any:
        data = self._actuator()
        offset = 16 + 4 * self.rng.randrange(3)
        data[offset:offset + 4] = struct.pack("<f", self.rng.choice(_BAD_FLOATS))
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


def can_flood(url: str, count: int = 1000, seconds: float = 10.0, seed: int = 1, rate: float = 200.0,
              profile: str = "fd") -> FloodReport:
    """Send up to `count` corrupt frames to the hub at `url` (python-can remote, loopback only)
    within `seconds` at `rate` frames per second."""
    import can

    fuzzer = CanFuzzer(seed, profile)
    report = FloodReport(check_loopback_url(url), seed)
    sent: Counter = Counter()
    started = time.monotonic()
    with can.Bus(interface="remote", channel=url, receive_own_messages=False) as bus:
        for _ in _paced(count, seconds, rate):
            category, msg = fuzzer.next()
            try:
                bus.send(msg)
                sent[category] += 1
            except (can.CanError, OSError, ValueError):
                report.errors += 1
    report.seconds = time.monotonic() - started
    report.sent = dict(sorted(sent.items()))
    return report


def start_flood_process(args: list[str], ready_timeout: float = 30.0) -> subprocess.Popen:
    """`python -m tools.flood --go-on-stdin ARGS` as a child process, returned once it is set up
    and waiting; `go()` starts the flood, `finish_flood_process()` collects its JSON report."""
    proc = subprocess.Popen([sys.executable, "-m", "tools.flood", "--go-on-stdin", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], ready_timeout)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != "ready":
        proc.kill()
        _, err = proc.communicate()
        raise RuntimeError(f"flood process {proc.pid} not ready within {ready_timeout} s: {line!r} {err.strip()}")
    return proc


def stop_flood_process(proc: subprocess.Popen | None) -> None:
    """Kill a flood child by its PID if it is still running (None: nothing was started)."""
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def go(*procs: subprocess.Popen) -> None:
    """Start the floods of processes made by `start_flood_process`."""
    for proc in procs:
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()


def finish_flood_process(proc: subprocess.Popen, timeout: float) -> FloodReport:
    """Wait for a flood child (killed by its PID after `timeout`) and parse its report."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise RuntimeError(f"flood process {proc.pid} did not stop by itself within {timeout} s") from None
    if proc.returncode != 0:
        raise RuntimeError(f"flood process exited with {proc.returncode}: {err.strip()}")
    return FloodReport.from_json(out)


# --------------------------------------------------------------------------- watching the vehicle

def float32_bits(value: float) -> int:
    """The float32 bit pattern MAVLink carries for `value` (NaN compares equal to NaN)."""
    return struct.unpack("<I", struct.pack("<f", value))[0]


def item_fingerprint(msg: Any) -> tuple:
    """Every field of a MISSION_ITEM_INT a client compares (R5.4), floats as float32 bits;
    `current` and the addressing are left out."""
    return (msg.seq, msg.frame, msg.command, msg.autocontinue, *(float32_bits(v) for v in (
        msg.param1, msg.param2, msg.param3, msg.param4)), msg.x, msg.y, float32_bits(msg.z), msg.mission_type)


@dataclass
class Watch:
    """What a listening ground station saw, each with its wall time (time.monotonic)."""

    heartbeats: list[tuple[float, int, int]] = field(default_factory=list)  # (t, base_mode, custom_mode)
    mission_current: list[tuple[float, int, int]] = field(default_factory=list)  # (t, seq, mission_state)
    nav: list[tuple[float, float, float]] = field(default_factory=list)  # (t, xtrack_error, alt_error)
    positions: list[tuple[float, float, float, float]] = field(default_factory=list)  # (t, x, y, z)
    errors_comm: list[tuple[float, int]] = field(default_factory=list)  # SYS_STATUS
    statustexts: list[tuple[float, str]] = field(default_factory=list)
    reached: list[int] = field(default_factory=list)
    messages: int = 0

    def heartbeat_gaps(self, start: float, end: float) -> list[float]:
        """Gaps between consecutive HEARTBEATs over [start, end], edges included."""
        times = [start] + [t for t, _, _ in self.heartbeats if start < t < end] + [end]
        return [b - a for a, b in zip(times, times[1:])]

    def max_heartbeat_gap(self, start: float, end: float) -> float:
        return max(self.heartbeat_gaps(start, end))

    def between(self, series: list, start: float, end: float) -> list:
        return [row for row in series if start <= row[0] <= end]


class VehicleWatcher:
    """Reads everything the vehicle sends to a pymavlink GCS connection and records it in a
    `Watch`; sends the GCS HEARTBEAT every `gcs_heartbeat` s (the vehicle's GCS-loss failsafe
    must not fire). Not thread-safe: call `watch()` from the thread that owns the connection."""

    def __init__(self, conn: Any, sysid: int = VEHICLE_SYSID, gcs_heartbeat: float = 0.5) -> None:
        self.conn = conn
        self.sysid = sysid
        self.gcs_heartbeat = gcs_heartbeat
        self.data = Watch()
        self._last_sent = -math.inf
        self._chunks: dict[int, dict[int, str]] = {}

    def beat(self) -> None:
        now = time.monotonic()
        if now - self._last_sent >= self.gcs_heartbeat:
            self._last_sent = now
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def watch(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Record for up to `seconds`; return True as soon as `until()` holds (checked per message)."""
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            self.beat()
            msg = self.conn.recv_match(blocking=True, timeout=min(remaining, 0.1))
            if msg is not None:
                self.record(msg)
            if until is not None and until():
                return True
        return False

    def record(self, msg: Any) -> None:
        if msg.get_srcSystem() != self.sysid:
            return
        now = time.monotonic()
        d = self.data
        d.messages += 1
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcComponent() == VEHICLE_COMPID:
            d.heartbeats.append((now, msg.base_mode, msg.custom_mode))
        elif kind == "MISSION_CURRENT":
            d.mission_current.append((now, msg.seq, getattr(msg, "mission_state", 0)))
        elif kind == "NAV_CONTROLLER_OUTPUT":
            d.nav.append((now, msg.xtrack_error, msg.alt_error))
        elif kind == "LOCAL_POSITION_NED":
            d.positions.append((now, msg.x, msg.y, msg.z))
        elif kind == "SYS_STATUS":
            d.errors_comm.append((now, msg.errors_comm))
        elif kind == "MISSION_ITEM_REACHED":
            d.reached.append(msg.seq)
        elif kind == "STATUSTEXT":
            self._statustext(now, msg)

    def _statustext(self, now: float, msg: Any) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        text = text.split("\x00", 1)[0]
        chunk_id = getattr(msg, "id", 0)
        if chunk_id == 0:
            self.data.statustexts.append((now, text))
            return
        parts = self._chunks.setdefault(chunk_id, {})
        parts[msg.chunk_seq] = text
        if len(text) < 50:  # the last chunk
            self.data.statustexts.append((now, "".join(parts[k] for k in sorted(parts))))
            del self._chunks[chunk_id]

    def texts(self) -> list[str]:
        return [text for _, text in self.data.statustexts]


def _wait_for(watcher: VehicleWatcher, kinds: tuple[str, ...], accept: Callable[[Any], bool],
              timeout: float) -> Any:
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        watcher.beat()
        msg = watcher.conn.recv_match(blocking=True, timeout=min(remaining, 0.1))
        if msg is None:
            continue
        watcher.record(msg)
        if msg.get_srcSystem() == watcher.sysid and msg.get_type() in kinds and accept(msg):
            return msg
    return None


def download_fingerprints(watcher: VehicleWatcher, timeout: float = 2.0, tries: int = 5) -> list[tuple]:
    """Download the mission (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per item, retried)
    and return each item's `item_fingerprint`; RuntimeError if the vehicle does not answer."""
    mav = watcher.conn.mav
    for _ in range(tries):
        mav.mission_request_list_send(VEHICLE_SYSID, VEHICLE_COMPID, 0)
        count = _wait_for(watcher, ("MISSION_COUNT",), lambda m: True, timeout)
        if count is not None:
            break
    else:
        raise RuntimeError("mission download: no MISSION_COUNT")
    items = []
    for seq in range(count.count):
        for _ in range(tries):
            mav.mission_request_int_send(VEHICLE_SYSID, VEHICLE_COMPID, seq, 0)
            item = _wait_for(watcher, ("MISSION_ITEM_INT",), lambda m, s=seq: m.seq == s, timeout)
            if item is not None:
                items.append(item_fingerprint(item))
                break
        else:
            raise RuntimeError(f"mission download: no item {seq}")
    mav.mission_ack_send(VEHICLE_SYSID, VEHICLE_COMPID, 0, 0)
    return items


def read_params(watcher: VehicleWatcher, timeout: float = 3.0) -> dict[str, int]:
    """Every parameter (PARAM_REQUEST_LIST, missing indices re-read one by one) as
    {name: float32 bits of the value}."""
    watcher.conn.mav.param_request_list_send(VEHICLE_SYSID, VEHICLE_COMPID)
    values: dict[int, tuple[str, float]] = {}
    total: int | None = None

    def take(msg: Any) -> bool:
        nonlocal total
        total = msg.param_count
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii")
        values[msg.param_index] = (name.split("\x00", 1)[0], msg.param_value)
        return total is not None and len(values) >= total

    _wait_for(watcher, ("PARAM_VALUE",), take, timeout)
    for index in range(total or 0):
        for _ in range(3):
            if index in values:
                break
            watcher.conn.mav.param_request_read_send(VEHICLE_SYSID, VEHICLE_COMPID, b"", index)
            _wait_for(watcher, ("PARAM_VALUE",), lambda m, i=index: take(m) or m.param_index == i, 1.0)
    if total is None or len(values) < total:
        raise RuntimeError(f"parameters: got {len(values)} of {total}")
    return {name: float32_bits(value) for name, value in values.values()}


def read_param(watcher: VehicleWatcher, name: str, timeout: float = 2.0, tries: int = 3) -> float:
    """One parameter's value by PARAM_REQUEST_READ (by name)."""
    from autopilot.param_store import param_name

    for _ in range(tries):
        watcher.conn.mav.param_request_read_send(VEHICLE_SYSID, VEHICLE_COMPID, name.encode(), -1)
        msg = _wait_for(watcher, ("PARAM_VALUE",), lambda m: param_name(m) == name, timeout)
        if msg is not None:
            return msg.param_value
    raise RuntimeError(f"no PARAM_VALUE for {name}")


# --------------------------------------------------------------------------- real-time flight

NOMINAL_PERIOD_S = 0.02


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] a process has used so far (Linux /proc); NaN if unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan


def fly_realtime(run_dir: Path, flight_seconds: float = 22.0, flood_rate: float = 2000.0,
                 flood_seconds: float = 10.0, flood_start: float = 6.0, seed: int = 1,
                 speedup: float = 1.0, flood_args: list[str] | None = None) -> dict[str, Any]:
    """Fly the example helix in real time for `flight_seconds` of wall time after MISSION_START
    while (if flood_rate > 0) a `python -m tools.flood` child floods the vehicle's udpin port at
    `flood_rate` packets/s for `flood_seconds` from `flood_start` s on. Returns the figures:
    the autopilot's loop stats, what the GCS saw (heartbeat gaps, mission progress), the flood
    report and, from autopilot.csv, the control steps logged in the flood window."""
    import numpy as np

    from tools.demo import DEFAULT_MISSION, MissionRun
    from tools.gcs import GroundStation, read_mission

    mission = MissionRun(run_dir, lockstep=False, speedup=speedup, rerun=False)
    gcs = None
    flood = None
    report: FloodReport | None = None
    try:
        mission.start()
        if flood_rate > 0:
            flood = start_flood_process(["--mavlink", f"udp:127.0.0.1:{mission.vehicle_port}",
                                         "--count", str(int(flood_rate * flood_seconds)),
                                         "--seconds", str(flood_seconds), "--rate", str(flood_rate),
                                         "--seed", str(seed), *(flood_args or [])])
        gcs = GroundStation(mission.gcs_connection, printer=lambda text: None)
        gcs.wait_heartbeat(30.0)
        watcher = VehicleWatcher(gcs.conn)
        gcs.upload(read_mission(DEFAULT_MISSION))
        gcs.arm(True)
        gcs.start_mission()
        armed_at = time.monotonic()
        window = (armed_at + flood_start, armed_at + flood_start + flood_seconds)
        watcher.watch(window[0] - time.monotonic())
        cpu_before = {c.name: cpu_seconds(c.pid) for c in mission.fleet.children}
        if flood is not None:
            go(flood)
        watcher.watch(window[1] - time.monotonic())
        cpu_window = {c.name: cpu_seconds(c.pid) - cpu_before[c.name] for c in mission.fleet.children}
        watcher.watch(armed_at + flight_seconds - time.monotonic())
        ended = time.monotonic()
        if flood is not None:
            report = finish_flood_process(flood, timeout=flood_seconds + 30.0)
            flood = None
        gcs.arm(False)
    finally:
        stop_flood_process(flood)
        if gcs is not None:
            gcs.close()
        mission.stop()
    stats = json.loads((run_dir / "autopilot_stats.json").read_text())
    plant = json.loads((run_dir / "plant_stats.json").read_text())
    data = np.genfromtxt(run_dir / "autopilot.csv", delimiter=",", names=True)
    t = np.asarray(data["t"])
    # sim time of the window: the first logged step is the first one after arming
    t0 = t[0] + (window[0] - armed_at) * speedup
    t1 = t[0] + (window[1] - armed_at) * speedup
    in_window = (t >= t0) & (t <= t1)
    steps = np.round(np.diff(t[in_window]) / NOMINAL_PERIOD_S).astype(int)
    positions = np.array([(x, y) for tp, x, y, _ in watcher.data.positions if window[0] <= tp <= window[1]])
    travelled = float(np.sum(np.hypot(*np.diff(positions, axis=0).T))) if len(positions) > 1 else 0.0
    return {
        "flood_rate": flood_rate, "flood_seconds": flood_seconds, "speedup": speedup,
        "period_p50_ms": stats["period_p50_ms"], "period_p99_ms": stats["period_p99_ms"],
        "period_max_ms": stats["period_max_ms"], "jitter_p99_ms": stats["jitter_p99_ms"],
        "overruns": stats["overruns"], "steps": stats["steps"], "wall_time_s": stats["wall_time_s"],
        "compute_p99_ms": (stats.get("extra") or {}).get("compute_p99_ms", math.nan),
        "plant_lost_events": (stats.get("extra") or {}).get("plant_lost_events"),
        "zero_force_commands": (stats.get("extra") or {}).get("zero_force_commands"),
        "plant_diverged": (plant.get("extra") or {}).get("diverged"),
        "plant_stale_commands": (plant.get("extra") or {}).get("stale_commands"),
        "window_steps_logged": int(np.count_nonzero(in_window)),
        "window_steps_nominal": int(round((t1 - t0) / NOMINAL_PERIOD_S)),
        "window_steps_missed": int(np.sum(np.maximum(steps - 1, 0))) if steps.size else 0,
        "window_off_track_max_m": float(np.max(data["off_track"][in_window])) if in_window.any() else math.nan,
        "window_travelled_m": travelled,
        "heartbeat_max_gap_s": watcher.data.max_heartbeat_gap(armed_at, ended),
        "heartbeats": len(watcher.data.heartbeats),
        "mission_current": sorted({seq for _, seq, _ in watcher.data.mission_current}),
        "mission_states": sorted({state for _, _, state in watcher.data.mission_current}),
        "statustexts": len(watcher.data.statustexts),
        "window_cpu_share": {name: round(cpu / flood_seconds, 3) for name, cpu in cpu_window.items()},
        "flood": None if report is None else {"sent": report.total, "seconds": report.seconds,
                                              "replies": sum(report.replies.values())},
    }


def bench_flood_jitter(rate: float = 2000.0, flood_seconds: float = 10.0, flight_seconds: float = 22.0,
                       seed: int = 1, run_root: Path | None = None) -> dict[str, dict[str, Any]]:
    """The control loop's pacing with and without a MAVLink flood: the helix flown in real time
    (speedup 1) twice, quiet and flooded at `rate` packets/s for `flood_seconds`; returns the
    figures of `fly_realtime` for both ({"quiet": ..., "flood": ...})."""
    import tempfile

    root = Path(run_root) if run_root is not None else Path(tempfile.mkdtemp(prefix="auv-flood-bench-"))
    return {
        "quiet": fly_realtime(root / "quiet", flight_seconds, 0.0, flood_seconds, seed=seed),
        "flood": fly_realtime(root / "flood", flight_seconds, rate, flood_seconds, seed=seed),
    }


# --------------------------------------------------------------------------- command line

def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.flood", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--mavlink", metavar="udp:127.0.0.1:PORT", help="the vehicle's udpin port")
    target.add_argument("--can", metavar="ws://127.0.0.1:PORT/", help="the CAN hub (python-can remote)")
    target.add_argument("--bench", action="store_true", help="run bench_flood_jitter() and print its figures")
    p.add_argument("--count", type=int, default=10_000, help="packets to send at most (default 10000)")
    p.add_argument("--seconds", type=float, default=10.0, help="stop after this long at most (default 10)")
    p.add_argument("--rate", type=float, default=None, help="packets per second (MAVLink 2000, CAN 200)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--identity", choices=tuple(_UNKNOWN_MODE_NUMBERS), default="ardusub",
                   help="the vehicle's MAVLink identity: which mode numbers are hostile (default ardusub)")
    p.add_argument("--profile", choices=("fd", "classic"), default="fd", help="CAN profile of the run")
    p.add_argument("--only", action="append", default=None, metavar="CATEGORY",
                   help="MAVLink: send only these categories (repeatable)")
    p.add_argument("--go-on-stdin", action="store_true",
                   help="print 'ready' once set up, then wait for a line on stdin before flooding "
                        "(so a test pays the start-up cost before its measuring window)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.count < 0 or not args.seconds > 0 or (args.rate is not None and not args.rate > 0):
        print("tools.flood: --count must be >= 0, --seconds and --rate > 0", file=sys.stderr)
        return 2
    if args.go_on_stdin:
        MavlinkFuzzer(args.seed).next()  # the imports and tables the flood needs
        CanFuzzer(args.seed).next()
        print("ready", flush=True)
        if not sys.stdin.readline():
            print("tools.flood: stdin closed before 'go'", file=sys.stderr)
            return 2
    try:
        if args.bench:
            print(json.dumps(bench_flood_jitter(rate=args.rate or 2000.0, seed=args.seed), indent=1))
            return 0
        if args.mavlink:
            only = None
            if args.only:
                unknown = set(args.only) - set(MAVLINK_CATEGORIES)
                if unknown:
                    raise ValueError(f"unknown categories {sorted(unknown)}; known: {sorted(MAVLINK_CATEGORIES)}")
                only = {name: MAVLINK_CATEGORIES[name] for name in args.only}
            report = mavlink_flood(args.mavlink, args.count, args.seconds, args.seed, args.rate or 2000.0,
                                   categories=only, identity=args.identity)
        else:
            report = can_flood(args.can, args.count, args.seconds, args.seed, args.rate or 200.0, args.profile)
    except (ValueError, OSError, RuntimeError) as exc:
        print(f"tools.flood: {exc}", file=sys.stderr)
        return 2
    print(report.to_json())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
