"""The CAN contract: encode and decode the frames described in ``link/can/auv.dbc``.

The DBC file is the single source of truth (ids, bit layouts, units, scaling, ranges, FD
format and bit rate switch, the classic part layout). This module only loads it with cantools
and adds the rules a DBC cannot express: never encode NaN/inf, reassemble classic parts of
one snapshot, reject malformed frames without raising.

Profiles (``"fd"`` is the project default):

- ``"fd"``: one CAN FD frame per snapshot: ActuatorCommand (32 bytes), NavigationState
  (64 bytes), both with bit rate switch. Counter uint32, t float64, values float32.
- ``"classic"``: one multiplexed 8-byte message per snapshot kind, sent as parts:
  ActuatorCommandClassic (5 parts), NavigationStateClassic (12 parts). Byte 0 is the part
  index, bytes 1-3 the low 24 bits of the counter (in every part), bytes 4-7 the part payload:
  part 0 the high 8 bits of the counter (and the actuator flags), part 1 t (float32), then one
  float32 value per part. An 8-byte frame cannot hold two float32 values *and* a counter, so
  classic carries one value per frame. The decoder assembles only parts with the same
  counter; a part of another counter (or a repeated part) drops the pending snapshot.

LockstepControl and AutopilotStatus/PlantStatus are classic 8-byte frames in both profiles.

Counter semantics (see the DBC network comment): k is the control step. NavigationState k is
the plant state at t_k; ActuatorCommand k is computed from NavigationState k and applied over
[t_k, t_k+1). In lockstep the plant advances to k+1 only when ActuatorCommand k arrives. Equal
counter: repeat; lower: stale; jump > 1: lost steps. The counter, not t, identifies a sample.

Float32 rounding: decoded values equal ``float32(value)``; classic t is float32 (resolution
1 ms beyond 2.3 h), FD t is float64.

Speed (issue 15, docs/benchmarks.md "CAN lockstep path"): what is looked up in the DBC per
signal (ranges, units, BRS) is looked up once per message (:func:`_signal_limits`). A snapshot is
encoded by cantools without its own ``strict`` re-check when every signal of the message has a
DBC range, since this module has then checked every value against it already (finite, inside
the range, ints as ints); it was half of the encoding time. The FD snapshots' signals all have
scale 1 and offset 0, so cantools' scaling step (identity for them) is skipped as well.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import can
import cantools
from cantools.database.can import Database
from cantools.database.can import Message as DbcMessage

Profile = Literal["fd", "classic"]
PROFILES: tuple[Profile, ...] = ("fd", "classic")
DEFAULT_PROFILE: Profile = "fd"

DBC_PATH = Path(__file__).with_name("auv.dbc")

STATE_FIELDS: tuple[str, ...] = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")
"""Order of ``StateFrame.values`` and of ``encode_state(values=...)``; units m, rad, m/s, rad/s."""

ACTUATOR_FIELDS: tuple[str, ...] = ("tau_u", "tau_q", "tau_r")
"""Surge force [N], pitch moment [N m], yaw moment [N m]."""

COUNTER_MAX = 2**32 - 1
CLASSIC_COUNTER_LO_BITS = 24
_COUNTER_LO_MASK = (1 << CLASSIC_COUNTER_LO_BITS) - 1

ACTUATOR_MESSAGE: Mapping[Profile, str] = {
    "fd": "ActuatorCommand",
    "classic": "ActuatorCommandClassic",
}
STATE_MESSAGE: Mapping[Profile, str] = {
    "fd": "NavigationState",
    "classic": "NavigationStateClassic",
}
LOCKSTEP_MESSAGE = "LockstepControl"


class ActuatorFlags(enum.IntFlag):
    """Bits of ActuatorCommand.flags (DBC comment of the signal)."""

    ARMED = 0x01
    FAILSAFE = 0x02
    LOCKSTEP = 0x04


class NodeId(enum.IntEnum):
    """Node ids of NodeStatus.node_id."""

    AUTOPILOT = 1
    PLANT = 2


class NodeMode(enum.IntEnum):
    """NodeStatus.mode values (VAL_ table of the DBC)."""

    INIT = 0
    READY = 1
    RUNNING = 2
    FAULT = 3
    STOPPED = 4


class Fault(enum.IntFlag):
    """Bits of NodeStatus.faults (DBC comment of the signal)."""

    RX_TIMEOUT = 0x01
    RX_REJECTED = 0x02
    TX_FAILED = 0x04
    STEP_GAP = 0x08
    NON_FINITE = 0x10
    OVERRUN = 0x20
    SECOND_SENDER = 0x40  # frames of the peer's kind from another sender on the bus


class LockstepCommand(enum.IntEnum):
    """LockstepControl.command values (VAL_ table of the DBC)."""

    READY = 0
    RESET = 1
    END = 2


STATUS_MESSAGE: Mapping[NodeId, str] = {
    NodeId.AUTOPILOT: "AutopilotStatus",
    NodeId.PLANT: "PlantStatus",
}

REJECT_REASONS: tuple[str, ...] = (
    "not_data_frame",  # remote or error frame
    "unknown_id",  # id (or 29-bit id) not in the DBC
    "wrong_profile",  # a frame of the other profile (classic part on an FD decoder, ...)
    "fd_flag",  # is_fd differs from the DBC's VFrameFormat
    "length",  # data length / DLC differs from the DBC length
    "decode_error",  # cantools could not decode (e.g. unknown part index)
    "non_finite",  # a decoded float is NaN or inf
    "out_of_range",  # a decoded value is outside the DBC range
    "inconsistent",  # a status frame whose node_id does not match its frame id
    "mixed_counter",  # classic: pending parts dropped, a part of another counter arrived
    "duplicate_part",  # classic: pending parts dropped, the same part arrived again
)


# --------------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class ActuatorFrame:
    """Decoded actuator command for step ``counter`` at sample time ``t`` [s].

    tau_u [N], tau_q [N m], tau_r [N m]; flags: :class:`ActuatorFlags` bits.
    """

    counter: int
    t: float
    tau_u: float
    tau_q: float
    tau_r: float
    flags: int


@dataclass(frozen=True)
class StateFrame:
    """Decoded navigation state for step ``counter`` at sample time ``t`` [s].

    ``values`` follow :data:`STATE_FIELDS`: x y z [m], theta psi [rad], u v w [m/s],
    q r [rad/s].
    """

    counter: int
    t: float
    values: tuple[float, ...]

    def as_dict(self) -> dict[str, float]:
        """``{"x": ..., ..., "r": ...}``."""
        return dict(zip(STATE_FIELDS, self.values))


@dataclass(frozen=True)
class StatusFrame:
    """Decoded node status: node_id (:class:`NodeId`), mode (:class:`NodeMode`),
    faults (:class:`Fault` bits), rejected (total frames rejected by that node)."""

    node_id: int
    mode: int
    faults: int
    rejected: int


@dataclass(frozen=True)
class LockstepFrame:
    """Decoded lockstep announcement: step k, command (:class:`LockstepCommand`),
    control period [s] (1 us resolution)."""

    step: int
    command: int
    period: float


Frame = ActuatorFrame | StateFrame | StatusFrame | LockstepFrame


# ------------------------------------------------------------------------------- database


@functools.cache
def database() -> Database:
    """The contract, loaded once from :data:`DBC_PATH` (strict: overlapping signals fail)."""
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert isinstance(db, Database)
    return db


@functools.cache
def dbc_message(name: str) -> DbcMessage:
    """The DBC message called ``name`` (KeyError if there is none)."""
    return database().get_message_by_name(name)


def frame_id(name: str) -> int:
    """CAN id of the DBC message ``name``."""
    return dbc_message(name).frame_id


@dataclass(frozen=True)
class _Limits:
    """What the checks need of one DBC signal: its range (None: unbounded), unit, and whether a
    decoded value is an int (no scaling, not a float signal)."""

    low: float | None
    high: float | None
    unit: str
    integer: bool


@functools.cache
def _signal_limits(name: str) -> Mapping[str, _Limits]:
    """The :class:`_Limits` of every signal of DBC message ``name``, looked up once."""
    limits = {}
    for signal in dbc_message(name).signals:
        integer = not signal.is_float and signal.scale == 1 and signal.offset == 0
        limits[signal.name] = _Limits(signal.minimum, signal.maximum, signal.unit or "", integer)
    return MappingProxyType(limits)


@functools.cache
def _fully_bounded(name: str) -> bool:
    """Whether every signal of DBC message ``name`` has a DBC minimum and maximum: the checks of
    this module then cover what cantools' ``strict`` encoding would check again."""
    return all(lim.low is not None and lim.high is not None for lim in _signal_limits(name).values())


@functools.cache
def _identity_scaling(name: str) -> bool:
    """Whether every signal of DBC message ``name`` has scale 1, offset 0 and no value table: its
    physical values are its raw values, and cantools' scaling step changes nothing."""
    return all(s.scale == 1 and s.offset == 0 and not s.choices for s in dbc_message(name).signals)


@functools.cache
def _bitrate_switch(message: DbcMessage) -> bool:
    """BRS of an FD message from the DBC attribute ``CANFD_BRS`` (default of its definition)."""
    if not message.is_fd:
        return False
    attribute = message.dbc.attributes.get("CANFD_BRS") if message.dbc else None
    if attribute is not None:
        return str(attribute.value) == "1"
    definition = database().dbc.attribute_definitions.get("CANFD_BRS")
    return definition is None or str(definition.default_value) == "1"


@functools.cache
def _parts(name: str) -> tuple[tuple[str, ...], ...]:
    """Classic message ``name``: the payload signal names of each part, from the DBC mux tree."""
    message = dbc_message(name)
    for node in message.signal_tree:
        if isinstance(node, dict) and "part" in node:
            tree = node["part"]
            return tuple(tuple(tree[index]) for index in sorted(tree))
    raise ValueError(f"DBC message {name} has no 'part' multiplexer")


def _check_profile(profile: str) -> Profile:
    if profile not in PROFILES:
        raise ValueError(f"CAN profile must be one of {PROFILES}, got {profile!r}")
    return profile  # type: ignore[return-value]


# -------------------------------------------------------------------------------- encoding


def _check_value(message: DbcMessage, name: str, value: float) -> float:
    """Finite and inside the DBC range of signal ``name``, else ValueError."""
    value = float(value)
    limits = _signal_limits(message.name)[name]
    if not math.isfinite(value):
        raise ValueError(
            f"{message.name}.{name} is {value}: non-finite values are never put on the bus; "
            "the caller decides what to send instead"
        )
    low, high = limits.low, limits.high
    if (low is not None and value < low) or (high is not None and value > high):
        unit = f" {limits.unit}" if limits.unit else ""
        raise ValueError(f"{message.name}.{name} = {value}{unit} is outside the DBC range [{low}, {high}]")
    return value


def _check_int(message: DbcMessage, name: str, value: int) -> int:
    """An int (not bool/float) inside the DBC range of signal ``name``, else ValueError."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{message.name}.{name} must be an int, got {value!r}")
    limits = _signal_limits(message.name)[name]
    if not limits.low <= value <= limits.high:  # type: ignore[operator]
        raise ValueError(f"{message.name}.{name} = {value} is outside [{limits.low}, {limits.high}]")
    return value


def _to_can(message: DbcMessage, signals: Mapping[str, float | int], checked: bool = False) -> can.Message:
    """The frame of ``signals``; ``checked``: every value passed this module's checks (cantools'
    own strict check is then skipped for a message whose signals are all bounded)."""
    fast = checked and _fully_bounded(message.name)
    scaling = not (fast and _identity_scaling(message.name))  # ints are ints already (checked)
    data = message.encode(dict(signals), scaling=scaling, padding=False, strict=not fast)
    return can.Message(
        arbitration_id=message.frame_id,
        is_extended_id=message.is_extended_frame,
        is_fd=message.is_fd,
        bitrate_switch=_bitrate_switch(message),
        data=data,
    )


def _encode_snapshot(
    name: str, counter: int, floats: Mapping[str, float], ints: Mapping[str, int]
) -> list[can.Message]:
    """Validate and encode one snapshot as one FD frame or as classic parts."""
    message = dbc_message(name)
    counter_signal = "counter" if not message.is_multiplexed() else "counter_lo"
    if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter <= COUNTER_MAX:
        raise ValueError(f"{name}: counter must be an int in [0, 2**32 - 1], got {counter!r}")
    values: dict[str, float | int] = {}
    if _fully_bounded(name):  # the common case, checked inline: a value outside (or NaN) gets the full check
        limits = _signal_limits(name)
        for key, value in floats.items():
            number = float(value)
            lim = limits[key]
            values[key] = number if lim.low <= number <= lim.high else _check_value(message, key, number)  # type: ignore[operator]
    else:
        values.update({k: _check_value(message, k, v) for k, v in floats.items()})
    values.update({k: _check_int(message, k, v) for k, v in ints.items()})
    if counter_signal == "counter":
        return [_to_can(message, {"counter": counter, **values}, checked=True)]
    values["counter_hi"] = counter >> CLASSIC_COUNTER_LO_BITS
    low = counter & _COUNTER_LO_MASK
    return [
        _to_can(message, {"part": part, "counter_lo": low, **{s: values[s] for s in payload}}, checked=True)
        for part, payload in enumerate(_parts(name))
    ]


def encode_actuator(
    profile: Profile,
    counter: int,
    t: float,
    tau_u: float,
    tau_q: float,
    tau_r: float,
    flags: int = 0,
) -> list[can.Message]:
    """Frames of the actuator command for step ``counter`` (t [s], tau_u [N], tau_q/tau_r [N m]).

    One FD frame (``"fd"``) or five 8-byte parts (``"classic"``). ValueError on a non-finite
    or out-of-range value, a counter outside uint32 or flags outside uint8 (a sender that must
    not fail on the forces clamps them first with :func:`clamp_actuator`).
    """
    name = ACTUATOR_MESSAGE[_check_profile(profile)]
    floats = {"t": t, "tau_u": tau_u, "tau_q": tau_q, "tau_r": tau_r}
    return _encode_snapshot(name, counter, floats, {"flags": flags})


@functools.cache
def actuator_ranges(profile: Profile) -> Mapping[str, tuple[float, float]]:
    """The DBC range [low, high] of each of :data:`ACTUATOR_FIELDS` in ``profile``'s message."""
    message = dbc_message(ACTUATOR_MESSAGE[_check_profile(profile)])
    ranges = {}
    for name in ACTUATOR_FIELDS:
        signal = message.get_signal_by_name(name)
        ranges[name] = (float(signal.minimum), float(signal.maximum))
    return MappingProxyType(ranges)


def clamp_actuator(profile: Profile, tau_u: float, tau_q: float, tau_r: float) -> tuple[tuple[float, float, float],
                                                                                        tuple[str, ...]]:
    """The forces as :func:`encode_actuator` accepts them: each inside its DBC range, a
    non-finite one 0, and the names of the fields that had to change (empty: none did).

    For a sender that must never fail on its own command (the autopilot): what the controller
    asks beyond the contract is saturated at the contract, not a reason to stop.
    """
    ranges = actuator_ranges(profile)
    out: list[float] = []
    changed: list[str] = []
    for name, value in zip(ACTUATOR_FIELDS, (tau_u, tau_q, tau_r)):
        low, high = ranges[name]
        value = float(value)
        safe = min(high, max(low, value)) if math.isfinite(value) else 0.0
        if safe != value:
            changed.append(name)
        out.append(safe)
    return (out[0], out[1], out[2]), tuple(changed)


def encode_state(profile: Profile, counter: int, t: float, values: Sequence[float]) -> list[can.Message]:
    """Frames of the navigation state for step ``counter`` at t [s].

    ``values``: 10 floats in :data:`STATE_FIELDS` order (x y z [m], theta psi [rad],
    u v w [m/s], q r [rad/s]). One FD frame or twelve classic parts. ValueError on a wrong
    count, a non-finite or out-of-range value.
    """
    name = STATE_MESSAGE[_check_profile(profile)]
    if len(values) != len(STATE_FIELDS):
        raise ValueError(f"{name}: expected {len(STATE_FIELDS)} values {STATE_FIELDS}, got {len(values)}")
    floats = {"t": t, **dict(zip(STATE_FIELDS, values))}
    return _encode_snapshot(name, counter, floats, {})


def encode_status(profile: Profile, node_id: int, mode: int, faults: int = 0, rejected: int = 0) -> list[can.Message]:
    """The status frame of node ``node_id`` (one 8-byte classic frame in both profiles).

    ``rejected`` is sent modulo 2**32. ValueError for an unknown node or out-of-range field.
    """
    _check_profile(profile)
    try:
        name = STATUS_MESSAGE[NodeId(node_id)]
    except ValueError:
        raise ValueError(f"unknown node_id {node_id!r}; known: {[int(n) for n in NodeId]}") from None
    message = dbc_message(name)
    fields = {"node_id": int(node_id), "mode": int(mode), "faults": int(faults)}
    signals = {k: _check_int(message, k, v) for k, v in fields.items()}
    signals["rejected"] = int(rejected) % 2**32
    return [_to_can(message, signals)]


def encode_lockstep(profile: Profile, step: int, command: int, period: float) -> list[can.Message]:
    """The plant's LockstepControl frame: step k, :class:`LockstepCommand`, period [s]."""
    _check_profile(profile)
    message = dbc_message(LOCKSTEP_MESSAGE)
    signals: dict[str, float | int] = {
        "step": _check_int(message, "step", step),
        "command": _check_int(message, "command", int(command)),
        "period": _check_value(message, "period", period),
    }
    return [_to_can(message, signals)]


# -------------------------------------------------------------------------------- decoding


class _Rejected(Exception):
    """Internal: a frame was rejected for ``reason``."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


@dataclass
class _Pending:
    """Classic parts received so far for one counter_lo."""

    counter_lo: int
    parts: dict[int, dict[str, float | int]]


class Decoder:
    """Decode frames of one profile for one receiver; never raises on bad input.

    ``feed(msg)`` returns an :data:`Frame` when a snapshot is complete (an FD frame, the last
    missing classic part, a status or lockstep frame) and None otherwise. Rejected frames are
    counted in ``rejected[reason]`` (reasons: :data:`REJECT_REASONS`); ``last_rejection`` is
    the last reason and ``last_rejection_detail`` a sentence saying what was wrong.
    """

    def __init__(self, profile: Profile = DEFAULT_PROFILE) -> None:
        self.profile: Profile = _check_profile(profile)
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        self.last_rejection: str | None = None
        self.last_rejection_detail: str | None = None
        self.accepted = 0
        other = "classic" if profile == "fd" else "fd"
        own = {ACTUATOR_MESSAGE[profile], STATE_MESSAGE[profile], LOCKSTEP_MESSAGE}
        own.update(STATUS_MESSAGE.values())
        self._own = {(m.frame_id, m.is_extended_frame): m for m in map(dbc_message, sorted(own))}
        self._foreign = {
            frame_id(ACTUATOR_MESSAGE[other]),
            frame_id(STATE_MESSAGE[other]),
        }
        self._pending: dict[str, _Pending] = {}

    @property
    def rejected_total(self) -> int:
        """Sum of all rejections (what NodeStatus.rejected reports)."""
        return sum(self.rejected.values())

    def reset(self) -> None:
        """Drop pending classic parts (for example after a lockstep RESET)."""
        self._pending.clear()

    def feed(self, msg: can.Message | None) -> Frame | None:
        """Decode ``msg``; a complete frame, or None (incomplete snapshot, rejected, or
        ``msg`` None as returned by ``bus.recv`` on a timeout, which is not counted)."""
        if msg is None:
            return None
        try:
            frame = self._decode(msg)
        except _Rejected as rejection:
            self._reject(rejection.reason, str(rejection))
            return None
        if frame is not None:
            self.accepted += 1
        return frame

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected[reason] += 1
        self.last_rejection = reason
        self.last_rejection_detail = detail

    def _decode(self, msg: can.Message) -> Frame | None:
        message = self._lookup(msg)
        signals = self._signals(message, msg)
        if message.is_multiplexed():
            return self._add_part(message, signals)
        return _build_frame(message.name, signals)

    def _lookup(self, msg: can.Message) -> DbcMessage:
        """The DBC message for ``msg`` after the frame-level checks."""
        ident = f"id 0x{msg.arbitration_id:X}"
        if msg.is_error_frame or msg.is_remote_frame:
            raise _Rejected("not_data_frame", f"{ident}: remote or error frame")
        message = self._own.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if message is None:
            if msg.arbitration_id in self._foreign and not msg.is_extended_id:
                raise _Rejected("wrong_profile", f"{ident}: frame of the other profile (not {self.profile})")
            kind = "29-bit" if msg.is_extended_id else "11-bit"
            raise _Rejected("unknown_id", f"{ident} ({kind}) is not in the CAN contract")
        if bool(msg.is_fd) != message.is_fd:
            expected = "an FD" if message.is_fd else "a classic"
            raise _Rejected("fd_flag", f"{message.name} must be {expected} frame")
        if len(msg.data) != message.length or msg.dlc != message.length:
            raise _Rejected(
                "length",
                f"{message.name}: {len(msg.data)} data bytes (DLC {msg.dlc}), expected {message.length}",
            )
        return message

    @staticmethod
    def _signals(message: DbcMessage, msg: can.Message) -> dict[str, float | int]:
        """Decoded physical values, checked finite and inside the DBC ranges."""
        try:
            decoded = message.decode(bytes(msg.data), decode_choices=False, scaling=True)
        except Exception as exc:  # cantools raises several types for bad payloads
            raise _Rejected("decode_error", f"{message.name}: {exc}") from None
        assert isinstance(decoded, dict)
        signals: dict[str, float | int] = {}
        limits = _signal_limits(message.name)
        for name, value in decoded.items():
            number = float(value)  # type: ignore[arg-type]
            if not math.isfinite(number):
                raise _Rejected("non_finite", f"{message.name}.{name} is {number}")
            lim = limits[name]
            low, high = lim.low, lim.high
            if (low is not None and number < low) or (high is not None and number > high):
                raise _Rejected(
                    "out_of_range",
                    f"{message.name}.{name} = {number} outside [{low}, {high}]",
                )
            signals[name] = int(number) if lim.integer else number
        return signals

    def _add_part(self, message: DbcMessage, signals: dict[str, float | int]) -> Frame | None:
        """Store a classic part; return the snapshot once every part of one counter arrived."""
        part, low = int(signals["part"]), int(signals["counter_lo"])
        pending = self._pending.get(message.name)
        if pending is not None and pending.counter_lo != low:
            self._reject(
                "mixed_counter",
                f"{message.name}: parts {sorted(pending.parts)} of counter_lo "
                f"{pending.counter_lo} dropped, part {part} has counter_lo {low}",
            )
            pending = None
        elif pending is not None and part in pending.parts:
            self._reject(
                "duplicate_part",
                f"{message.name}: part {part} of counter_lo {low} repeated; parts {sorted(pending.parts)} dropped",
            )
            pending = None
        if pending is None:
            pending = self._pending[message.name] = _Pending(low, {})
        pending.parts[part] = signals
        layout = _parts(message.name)
        if len(pending.parts) < len(layout):
            return None
        del self._pending[message.name]
        merged: dict[str, float | int] = {}
        for payload in pending.parts.values():
            merged.update(payload)
        merged["counter"] = (int(merged["counter_hi"]) << CLASSIC_COUNTER_LO_BITS) | low
        return _build_frame(message.name, merged)


def _build_frame(name: str, s: Mapping[str, float | int]) -> Frame:
    """The frame dataclass for a complete set of decoded signals of DBC message ``name``."""
    if name in ACTUATOR_MESSAGE.values():
        return ActuatorFrame(
            counter=int(s["counter"]),
            t=float(s["t"]),
            tau_u=float(s["tau_u"]),
            tau_q=float(s["tau_q"]),
            tau_r=float(s["tau_r"]),
            flags=int(s["flags"]),
        )
    if name in STATE_MESSAGE.values():
        values = tuple(float(s[f]) for f in STATE_FIELDS)
        return StateFrame(counter=int(s["counter"]), t=float(s["t"]), values=values)
    if name == LOCKSTEP_MESSAGE:
        return LockstepFrame(step=int(s["step"]), command=int(s["command"]), period=float(s["period"]))
    node = next(n for n, m in STATUS_MESSAGE.items() if m == name)
    if int(s["node_id"]) != node:
        raise _Rejected("inconsistent", f"{name} carries node_id {s['node_id']}, expected {int(node)}")
    return StatusFrame(
        node_id=int(s["node_id"]),
        mode=int(s["mode"]),
        faults=int(s["faults"]),
        rejected=int(s["rejected"]),
    )


# -------------------------------------------------------------------------------- bus load


@dataclass(frozen=True)
class FrameBits:
    """Bits of one frame on the wire: ``nominal`` at the arbitration bit rate, ``data`` at
    the data bit rate (0 for classic frames and FD frames without bit rate switch)."""

    nominal: int
    data: int

    def seconds(self, nominal_bitrate: float, data_bitrate: float | None = None) -> float:
        """Time on the bus [s] at ``nominal_bitrate`` and ``data_bitrate`` [bit/s]."""
        return self.nominal / nominal_bitrate + self.data / (data_bitrate or nominal_bitrate)


def frame_bits(length: int, *, fd: bool, brs: bool = False, extended: bool = False) -> FrameBits:
    """Worst-case bits of a data frame with ``length`` data bytes, 3-bit intermission included.

    Classic (ISO 11898-1): stuffed region S = 34 + 8n bits (54 + 8n for 29-bit ids: SOF, id,
    RTR/SRR, IDE, r0/r1, DLC, data, CRC-15); worst-case stuffing floor((S - 1) / 4); then 13
    unstuffed bits (CRC delimiter, ACK, ACK delimiter, EOF 7, IFS 3). 8 bytes: 135 bits.

    FD: arbitration A = 17 bits (SOF, id 11, RRS, IDE, FDF, res, BRS; 36 with a 29-bit id),
    then ESI + DLC + data = 5 + 8n, with worst-case dynamic stuffing floor((A + 5 + 8n - 1)/4)
    of which floor((A - 1)/4) fall in the arbitration phase; then stuff count 4 + CRC
    (17 bits up to 16 bytes, 21 above) + fixed stuff bits (6 resp. 7) + CRC delimiter, all in
    the data phase; then ACK, ACK delimiter, EOF 7, IFS 3 = 12 bits at the nominal rate.
    With ``brs`` the data phase runs at the data bit rate, else everything is nominal.
    64 bytes: 33 nominal + 679 data bits.
    """
    if fd:
        if length not in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64):
            raise ValueError(f"{length} bytes is not a CAN FD frame length")
        arbitration = 36 if extended else 17
        stuffed = arbitration + 5 + 8 * length
        stuff_total = (stuffed - 1) // 4
        stuff_arbitration = (arbitration - 1) // 4
        crc = 17 if length <= 16 else 21
        fixed_stuff = 6 if crc == 17 else 7
        nominal = arbitration + stuff_arbitration + 12
        data = 5 + 8 * length + (stuff_total - stuff_arbitration) + 4 + crc + fixed_stuff + 1
        return FrameBits(nominal, data) if brs else FrameBits(nominal + data, 0)
    if not 0 <= length <= 8:
        raise ValueError(f"{length} bytes is not a classic CAN frame length")
    stuffed = (54 if extended else 34) + 8 * length
    return FrameBits(stuffed + (stuffed - 1) // 4 + 13, 0)


def message_bits(msg: can.Message) -> FrameBits:
    """:func:`frame_bits` of a python-can message (its length, FD, BRS and id format)."""
    return frame_bits(
        len(msg.data),
        fd=bool(msg.is_fd),
        brs=bool(msg.is_fd and msg.bitrate_switch),
        extended=bool(msg.is_extended_id),
    )


def bus_load(
    messages: Iterable[can.Message],
    period: float,
    nominal_bitrate: float = 1_000_000,
    data_bitrate: float | None = None,
) -> float:
    """Fraction of bus time [0..] used by ``messages`` sent once every ``period`` seconds.

    ``data_bitrate`` None means the data phase runs at the nominal rate.
    """
    busy = sum(message_bits(m).seconds(nominal_bitrate, data_bitrate) for m in messages)
    return busy / period


def step_bus_load(
    profile: Profile,
    rate_hz: float = 50.0,
    nominal_bitrate: float = 1_000_000,
    data_bitrate: float | None = None,
) -> float:
    """Bus load of one NavigationState plus one ActuatorCommand per control step at
    ``rate_hz`` [Hz] (status frames at 1 Hz are negligible and not included)."""
    frames = encode_state(profile, 0, 0.0, [0.0] * len(STATE_FIELDS))
    frames += encode_actuator(profile, 0, 0.0, 0.0, 0.0, 0.0)
    return bus_load(frames, 1.0 / rate_hz, nominal_bitrate, data_bitrate)
