"""Decode the frames of the CAN contract (``link/can/auv.dbc``, :mod:`link.can.contract`): never raises.

A :class:`Decoder` serves one receiver of one CAN profile. It checks each frame against the DBC (id,
FD flag, length), decodes it (one ``struct`` call for a message whose layout the DBC gives as whole
bytes, :func:`link.can.contract.frame_layout`; cantools for the others), rejects non-finite values
and values outside the DBC ranges, and reassembles the classic profile's parts of one snapshot: only
parts with the same counter are combined; a part of another counter (or a repeated part) drops the
pending snapshot. Every rejection is counted by reason (:data:`REJECT_REASONS`). An FD snapshot
whose values are all inside their ranges goes from the unpacked values straight to its frame
(issue 15: the lockstep chain decodes two of them per step).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from operator import itemgetter

import can
from cantools.database.can import Message as DbcMessage

from link.can.contract import (
    ACTUATOR_FIELDS,
    ACTUATOR_MESSAGE,
    CLASSIC_COUNTER_LO_BITS,
    DEFAULT_CAN_PROFILE,
    LOCKSTEP_MESSAGE,
    STATE_FIELDS,
    STATE_MESSAGE,
    STATUS_MESSAGE,
    ActuatorFrame,
    CanProfile,
    Frame,
    LockstepFrame,
    StateFrame,
    StatusFrame,
    check_profile,
    classic_parts,
    dbc_message,
    frame_id,
    frame_layout,
    signal_limits,
)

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

    def __init__(self, profile: CanProfile = DEFAULT_CAN_PROFILE) -> None:
        self.profile: CanProfile = check_profile(profile)
        self.rejected: dict[str, int] = dict.fromkeys(REJECT_REASONS, 0)
        self._rejected_total = 0
        self.last_rejection: str | None = None
        self.last_rejection_detail: str | None = None
        self.accepted = 0
        other = "classic" if profile == "fd" else "fd"
        own = {ACTUATOR_MESSAGE[profile], STATE_MESSAGE[profile], LOCKSTEP_MESSAGE}
        own.update(STATUS_MESSAGE.values())
        self._own = {(m.frame_id, m.is_extended_frame): m for m in map(dbc_message, sorted(own))}
        self._multiplexed = frozenset(m.name for m in self._own.values() if m.is_multiplexed())
        self._fast = {m.name: fast for m in self._own.values() if (fast := _fast_snapshot(m.name)) is not None}
        self._foreign = {
            frame_id(ACTUATOR_MESSAGE[other]),
            frame_id(STATE_MESSAGE[other]),
        }
        self._pending: dict[str, _Pending] = {}

    @property
    def rejected_total(self) -> int:
        """Sum of all rejections (what NodeStatus.rejected reports; kept as they are counted,
        the receivers compare it after every frame)."""
        return self._rejected_total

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
        self._rejected_total += 1
        self.last_rejection = reason
        self.last_rejection_detail = detail

    def _decode(self, msg: can.Message) -> Frame | None:
        message = self._lookup(msg)
        fast = self._fast.get(message.name)
        if fast is not None:
            values = fast.packer.unpack(msg.data)
            if all(low <= v <= high for v, low, high in zip(values, fast.lows, fast.highs)):  # NaN: False
                return fast.build(values)
        signals = self._signals(message, msg)  # the full checks, and the reason of a rejection
        if message.name in self._multiplexed:
            return self._add_part(message, signals)
        return _build_frame(message.name, signals)

    def _lookup(self, msg: can.Message) -> DbcMessage:
        """The DBC message for ``msg`` after the frame-level checks."""
        if msg.is_error_frame or msg.is_remote_frame:
            raise _Rejected("not_data_frame", f"id 0x{msg.arbitration_id:X}: remote or error frame")
        message = self._own.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if message is None:
            ident = f"id 0x{msg.arbitration_id:X}"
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
        """Decoded physical values, checked finite and inside the DBC ranges. A message whose
        layout is whole bytes (``frame_layout``: the FD snapshots, the status frames) is
        unpacked by one ``struct`` call, to the values cantools decodes (tests/test_can_layout.py)."""
        layout = frame_layout(message.name)
        if layout is not None:  # the length was checked: every payload of it unpacks
            decoded = layout.unpack(msg.data)
        else:
            try:
                decoded = message.decode(bytes(msg.data), decode_choices=False, scaling=True).items()  # type: ignore[union-attr]
            except Exception as exc:  # cantools raises several types for bad payloads
                raise _Rejected("decode_error", f"{message.name}: {exc}") from None
        signals: dict[str, float | int] = {}
        limits = signal_limits(message.name)
        for name, value in decoded:
            number = float(value)  # type: ignore[arg-type]
            lim = limits[name]
            low, high = lim.low, lim.high
            if not math.isfinite(number):
                raise _Rejected("non_finite", f"{message.name}.{name} is {number}")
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
        layout = classic_parts(message.name)
        if len(pending.parts) < len(layout):
            return None
        del self._pending[message.name]
        merged: dict[str, float | int] = {}
        for payload in pending.parts.values():
            merged.update(payload)
        merged["counter"] = (int(merged["counter_hi"]) << CLASSIC_COUNTER_LO_BITS) | low
        return _build_frame(message.name, merged)


@dataclass(frozen=True)
class _FastSnapshot:
    """An FD snapshot message decoded straight from its ``struct`` layout (``frame_layout``):
    the unpacked values (ints for the integer signals, floats for the float ones, as cantools
    decodes them), their DBC ranges in the same order, and ``build``, which makes the frame of
    values that are all inside them (anything else takes the full checks of ``_signals``)."""

    packer: struct.Struct
    lows: tuple[float, ...]
    highs: tuple[float, ...]
    build: Callable[[tuple], Frame]


def _fast_snapshot(name: str) -> _FastSnapshot | None:
    """The :class:`_FastSnapshot` of snapshot message ``name``; None for other messages and for
    one with no ``struct`` layout or an unbounded signal."""
    layout = frame_layout(name)
    if layout is None or name not in (*ACTUATOR_MESSAGE.values(), *STATE_MESSAGE.values()):
        return None
    limits = [signal_limits(name)[n] for n in layout.names]
    if any(lim.low is None or lim.high is None for lim in limits):
        return None
    index = layout.names.index
    if name in ACTUATOR_MESSAGE.values():
        fields = itemgetter(*map(index, ("counter", "t", *ACTUATOR_FIELDS, "flags")))

        def build(values: tuple) -> Frame:
            return ActuatorFrame(*fields(values))
    else:
        head, body = itemgetter(index("counter"), index("t")), itemgetter(*map(index, STATE_FIELDS))

        def build(values: tuple) -> Frame:
            return StateFrame(*head(values), body(values))
    return _FastSnapshot(layout.packer, tuple(lim.low for lim in limits), tuple(lim.high for lim in limits), build)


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
