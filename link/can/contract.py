"""The CAN contract: encode and decode the frames described in ``link/can/auv.dbc``.

The DBC file is the single source of truth (ids, bit layouts, units, scaling, ranges, FD
format and bit rate switch, the classic part layout). This module loads it with cantools,
generates the enums of its value tables (VAL_) at import, and encodes frames with the rules a DBC
cannot express: never encode NaN/inf, split a classic snapshot into parts. Decoding (reassembling
classic parts, rejecting malformed frames without raising) is :mod:`link.can.decoder`; bus time
and load are :mod:`link.can.busload`.

CAN profiles (:data:`CanProfile`; ``"fd"`` is the project default):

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
signal (ranges, units, BRS) is looked up once per message (:func:`signal_limits`). A snapshot is
encoded by cantools without its own ``strict`` re-check when every signal of the message has a
DBC range, since this module has then checked every value against it already (finite, inside
the range, ints as ints); it was half of the encoding time. The FD snapshots' signals all have
scale 1 and offset 0, so cantools' scaling step (identity for them) is skipped as well, and a
checked snapshot whose message is whole bytes (the FD ones) is packed by one ``struct`` call of the
layout read from the DBC (:func:`frame_layout`, :mod:`link.can.layout`: the same bytes, a fraction
of cantools' time), which the decoder unpacks the same way.

Enums: :class:`ActuatorFlags`, :class:`NodeId`, :class:`NodeMode`, :class:`Fault` and
:class:`LockstepCommand` are built from the VAL_ tables of their signals (a member per label,
with the label's value); a signal carried by two messages must have the same table in both.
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

from link.can.layout import StructLayout, struct_layout

CanProfile = Literal["fd", "classic"]
"""A CAN profile of the contract (not a disturbance profile, `plant.disturbance`)."""
CAN_PROFILES: tuple[CanProfile, ...] = ("fd", "classic")
DEFAULT_CAN_PROFILE: CanProfile = "fd"

DBC_PATH = Path(__file__).with_name("auv.dbc")

STATE_FIELDS: tuple[str, ...] = ("x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r")
"""Order of ``StateFrame.values`` and of ``encode_state(values=...)``; units m, rad, m/s, rad/s."""

ACTUATOR_FIELDS: tuple[str, ...] = ("tau_u", "tau_q", "tau_r")
"""Surge force [N], pitch moment [N m], yaw moment [N m]."""

COUNTER_MAX = 2**32 - 1
CLASSIC_COUNTER_LO_BITS = 24
_COUNTER_LO_MASK = (1 << CLASSIC_COUNTER_LO_BITS) - 1

ACTUATOR_MESSAGE: Mapping[CanProfile, str] = {
    "fd": "ActuatorCommand",
    "classic": "ActuatorCommandClassic",
}
STATE_MESSAGE: Mapping[CanProfile, str] = {
    "fd": "NavigationState",
    "classic": "NavigationStateClassic",
}
LOCKSTEP_MESSAGE = "LockstepControl"
STATUS_MESSAGES: tuple[str, ...] = ("AutopilotStatus", "PlantStatus")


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


@functools.cache
def frame_layout(name: str) -> StructLayout | None:
    """The ``struct`` layout of DBC message ``name`` (:mod:`link.can.layout`; None: cantools packs it)."""
    return struct_layout(dbc_message(name))


def frame_id(name: str) -> int:
    """CAN id of the DBC message ``name``."""
    return dbc_message(name).frame_id


@dataclass(frozen=True)
class SignalLimits:
    """What the checks need of one DBC signal: its range (None: unbounded), unit, and whether a
    decoded value is an int (no scaling, not a float signal)."""

    low: float | None
    high: float | None
    unit: str
    integer: bool


@functools.cache
def signal_limits(name: str) -> Mapping[str, SignalLimits]:
    """The :class:`SignalLimits` of every signal of DBC message ``name``, looked up once."""
    limits = {}
    for signal in dbc_message(name).signals:
        integer = not signal.is_float and signal.scale == 1 and signal.offset == 0
        limits[signal.name] = SignalLimits(signal.minimum, signal.maximum, signal.unit or "", integer)
    return MappingProxyType(limits)


@functools.cache
def _fully_bounded(name: str) -> bool:
    """Whether every signal of DBC message ``name`` has a DBC minimum and maximum: the checks of
    this module then cover what cantools' ``strict`` encoding would check again."""
    return all(lim.low is not None and lim.high is not None for lim in signal_limits(name).values())


@functools.cache
def _bounds(name: str) -> Mapping[str, tuple[float, float]] | None:
    """``{signal: (low, high)}`` of DBC message ``name`` when every signal has both (else None)."""
    if not _fully_bounded(name):
        return None
    return MappingProxyType({k: (lim.low, lim.high) for k, lim in signal_limits(name).items()})  # type: ignore[misc]


@functools.cache
def _identity_scaling(name: str) -> bool:
    """Whether every signal of DBC message ``name`` has scale 1 and offset 0: its physical values
    are its raw values, and cantools' scaling step changes nothing (a value table would matter
    only for a label given instead of a number; this module checks that ints are ints)."""
    return all(s.scale == 1 and s.offset == 0 for s in dbc_message(name).signals)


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
def classic_parts(name: str) -> tuple[tuple[str, ...], ...]:
    """Classic message ``name``: the payload signal names of each part, from the DBC mux tree."""
    message = dbc_message(name)
    for node in message.signal_tree:
        if isinstance(node, dict) and "part" in node:
            tree = node["part"]
            return tuple(tuple(tree[index]) for index in sorted(tree))
    raise ValueError(f"DBC message {name} has no 'part' multiplexer")


def check_profile(profile: str) -> CanProfile:
    """``profile`` if it is one of :data:`CAN_PROFILES`, else ValueError."""
    if profile not in CAN_PROFILES:
        raise ValueError(f"CAN profile must be one of {CAN_PROFILES}, got {profile!r}")
    return profile  # type: ignore[return-value]


# --------------------------------------------------------------------- enums of the DBC


def value_table(message: str, signal: str) -> dict[str, int]:
    """``{label: value}`` of the VAL_ table of ``signal`` in DBC message ``message`` (empty: none)."""
    choices = dbc_message(message).get_signal_by_name(signal).choices or {}
    return {str(label): int(value) for value, label in choices.items()}


def _shared_table(signal: str, messages: Iterable[str]) -> dict[str, int]:
    """The VAL_ table of ``signal``, the same in each of ``messages`` (ValueError if not, or none)."""
    tables = {name: value_table(name, signal) for name in messages}
    first = next(iter(tables.values()))
    if not first or any(table != first for table in tables.values()):
        raise ValueError(f"{DBC_PATH.name}: {signal} needs one value table in {sorted(tables)}, got {tables}")
    return first


ActuatorFlags = enum.IntFlag("ActuatorFlags", _shared_table("flags", ACTUATOR_MESSAGE.values()), module=__name__)
ActuatorFlags.__doc__ = "Bits of ActuatorCommand.flags (VAL_ table of the DBC)."
_NODE_IDS = {label.upper(): value for label, value in _shared_table("node_id", STATUS_MESSAGES).items()}
NodeId = enum.IntEnum("NodeId", _NODE_IDS, module=__name__)
NodeId.__doc__ = "Node ids of NodeStatus.node_id (VAL_ table of the DBC: the node names, here upper case)."
NodeMode = enum.IntEnum("NodeMode", _shared_table("mode", STATUS_MESSAGES), module=__name__)
NodeMode.__doc__ = "NodeStatus.mode values (VAL_ table of the DBC)."
Fault = enum.IntFlag("Fault", _shared_table("faults", STATUS_MESSAGES), module=__name__)
Fault.__doc__ = "Bits of NodeStatus.faults (VAL_ table of the DBC)."
LockstepCommand = enum.IntEnum("LockstepCommand", _shared_table("command", [LOCKSTEP_MESSAGE]), module=__name__)
LockstepCommand.__doc__ = "LockstepControl.command values (VAL_ table of the DBC)."

STATUS_MESSAGE: Mapping[int, str] = MappingProxyType(
    {NodeId[dbc_message(name).senders[0].upper()]: name for name in STATUS_MESSAGES}
)
"""The status message each node sends (the DBC's sender of the message)."""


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


# -------------------------------------------------------------------------------- encoding


def _check_value(message: DbcMessage, name: str, value: float) -> float:
    """Finite and inside the DBC range of signal ``name``, else ValueError."""
    value = float(value)
    limits = signal_limits(message.name)[name]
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
    limits = signal_limits(message.name)[name]
    if not limits.low <= value <= limits.high:  # type: ignore[operator]
        raise ValueError(f"{message.name}.{name} = {value} is outside [{limits.low}, {limits.high}]")
    return value


def _to_can(message: DbcMessage, signals: Mapping[str, float | int], checked: bool = False) -> can.Message:
    """The frame of ``signals``; ``checked``: every value passed this module's checks (cantools'
    own strict check is then skipped for a message whose signals are all bounded)."""
    fast = checked and _fully_bounded(message.name)
    scaling = not (fast and _identity_scaling(message.name))  # ints are ints already (checked)
    layout = frame_layout(message.name) if fast else None
    if layout is not None:  # the same bytes as cantools (tests/test_can_layout.py), one struct call
        data = layout.pack(signals)  # type: ignore[arg-type]
    else:
        data = message.encode(dict(signals), scaling=scaling, padding=False, strict=not fast)
    ident, extended, fd, brs = _frame_fields(message.name)
    return can.Message(arbitration_id=ident, is_extended_id=extended, is_fd=fd, bitrate_switch=brs, data=data)


@functools.cache
def _frame_fields(name: str) -> tuple[int, bool, bool, bool]:
    """The python-can fields of every frame of DBC message ``name`` (id, extended id, FD, BRS),
    read from the DBC once."""
    message = dbc_message(name)
    return message.frame_id, message.is_extended_frame, message.is_fd, _bitrate_switch(message)


def _encode_snapshot(
    name: str, counter: int, floats: Mapping[str, float], ints: Mapping[str, int]
) -> list[can.Message]:
    """Validate and encode one snapshot as one FD frame or as classic parts."""
    message = dbc_message(name)
    if isinstance(counter, bool) or not isinstance(counter, int) or not 0 <= counter <= COUNTER_MAX:
        raise ValueError(f"{name}: counter must be an int in [0, 2**32 - 1], got {counter!r}")
    multiplexed = message.is_multiplexed()
    values: dict[str, float | int] = {} if multiplexed else {"counter": counter}
    bounds = _bounds(name)
    if bounds is not None:  # the common case, checked inline: a value outside (or NaN) gets the full check
        for key, value in floats.items():
            number = float(value)
            low, high = bounds[key]
            values[key] = number if low <= number <= high else _check_value(message, key, number)
    else:
        values.update({k: _check_value(message, k, v) for k, v in floats.items()})
    for key, value in ints.items():
        values[key] = _check_int(message, key, value)
    if not multiplexed:
        return [_to_can(message, values, checked=True)]
    values["counter_hi"] = counter >> CLASSIC_COUNTER_LO_BITS
    low = counter & _COUNTER_LO_MASK
    return [
        _to_can(message, {"part": part, "counter_lo": low, **{s: values[s] for s in payload}}, checked=True)
        for part, payload in enumerate(classic_parts(name))
    ]


def encode_actuator(
    profile: CanProfile,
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
    name = ACTUATOR_MESSAGE[check_profile(profile)]
    floats = {"t": t, "tau_u": tau_u, "tau_q": tau_q, "tau_r": tau_r}
    return _encode_snapshot(name, counter, floats, {"flags": flags})


@functools.cache
def actuator_ranges(profile: CanProfile) -> Mapping[str, tuple[float, float]]:
    """The DBC range [low, high] of each of :data:`ACTUATOR_FIELDS` in ``profile``'s message."""
    message = dbc_message(ACTUATOR_MESSAGE[check_profile(profile)])
    ranges = {}
    for name in ACTUATOR_FIELDS:
        signal = message.get_signal_by_name(name)
        ranges[name] = (float(signal.minimum), float(signal.maximum))
    return MappingProxyType(ranges)


def clamp_actuator(profile: CanProfile, tau_u: float, tau_q: float, tau_r: float) -> tuple[tuple[float, float, float],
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


def encode_state(profile: CanProfile, counter: int, t: float, values: Sequence[float]) -> list[can.Message]:
    """Frames of the navigation state for step ``counter`` at t [s].

    ``values``: 10 floats in :data:`STATE_FIELDS` order (x y z [m], theta psi [rad],
    u v w [m/s], q r [rad/s]). One FD frame or twelve classic parts. ValueError on a wrong
    count, a non-finite or out-of-range value.
    """
    name = STATE_MESSAGE[check_profile(profile)]
    if len(values) != len(STATE_FIELDS):
        raise ValueError(f"{name}: expected {len(STATE_FIELDS)} values {STATE_FIELDS}, got {len(values)}")
    floats = {"t": t, **dict(zip(STATE_FIELDS, values))}
    return _encode_snapshot(name, counter, floats, {})


def encode_status(profile: CanProfile, node_id: int, mode: int, faults: int = 0,
                  rejected: int = 0) -> list[can.Message]:
    """The status frame of node ``node_id`` (one 8-byte classic frame in both profiles).

    ``rejected`` is sent modulo 2**32. ValueError for an unknown node or out-of-range field.
    """
    check_profile(profile)
    try:
        name = STATUS_MESSAGE[NodeId(node_id)]
    except ValueError:
        raise ValueError(f"unknown node_id {node_id!r}; known: {[int(n) for n in NodeId]}") from None
    message = dbc_message(name)
    fields = {"node_id": int(node_id), "mode": int(mode), "faults": int(faults)}
    signals = {k: _check_int(message, k, v) for k, v in fields.items()}
    signals["rejected"] = int(rejected) % 2**32
    return [_to_can(message, signals)]


def encode_lockstep(profile: CanProfile, step: int, command: int, period: float) -> list[can.Message]:
    """The plant's LockstepControl frame: step k, :class:`LockstepCommand`, period [s]."""
    check_profile(profile)
    message = dbc_message(LOCKSTEP_MESSAGE)
    signals: dict[str, float | int] = {
        "step": _check_int(message, "step", step),
        "command": _check_int(message, "command", int(command)),
        "period": _check_value(message, "period", period),
    }
    return [_to_can(message, signals)]
