"""Parameters over MAVLink (docs/mavlink-clients.md R8): the store and the PARAM_* protocol.

`ParamStore` holds the values of `autopilot.params.PARAM_TABLE`: control gains, read by the
loop through `gains()`, and mission limits, `config()`; the MAVLink index of a parameter is its
row in that table. A set is range-checked with `ParamSpec.check` and, for gains, with the
cross-field `check_gains` (FUZ_SIGMA against FUZ_LAMBDA); NaN is refused. Accepted values are written atomically to
`state_dir/params.json` *before* the PARAM_VALUE that confirms them is produced.

`handle_param_message` is the pure protocol: a decoded PARAM_REQUEST_LIST /
PARAM_REQUEST_READ / PARAM_SET in, the PARAM_VALUE replies (MAV_PARAM_TYPE_REAL32, with
param_count and param_index) and STATUSTEXT-worthy notices out. A refused set is answered
with PARAM_VALUE carrying the unchanged value, plus a notice saying why.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.params import GAIN_PARAMS, PARAM_TABLE, PARAMS_BY_NAME, VEHICLE_PARAMS, Gains, ParamSpec, VehicleConfig
from autopilot.persist import DurableWriter, encode_document, read_document, write_document

PARAMS_SCHEMA = "auv-autopilot/params"


class ParamRejected(ValueError):
    """A PARAM_SET that was refused; str() says why, naming the parameter."""


def parse_param_assignments(items: list[str], option: str = "--param") -> dict[str, float]:
    """`NAME=VALUE` command-line settings, checked against the parameter table before anything
    starts: raises ValueError with one line naming the option and the parameter (unknown name,
    not a number, NaN, out of range, a fraction for an integer parameter). Cross-parameter checks
    (FUZ_SIGMA against FUZ_LAMBDA) happen when the values are set on a `ParamStore`."""
    values: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip().upper()
        if not sep or not name:
            raise ValueError(f"{option} expects NAME=VALUE, got {item!r}")
        spec = PARAMS_BY_NAME.get(name)
        if spec is None:
            raise ValueError(f"{option} {name}: unknown parameter (the table is in the README)")
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{option} {name}: {text.strip()!r} is not a number") from None
        try:
            spec.check(value)
        except ValueError as exc:
            raise ValueError(f"{option} {exc}") from None
        values[name] = value
    return values


class ParamStore:
    """Current parameter values, persisted to `state_dir/params.json` (None: not persisted).

    `load_problem` says why a persisted file was not used (corrupt: moved aside, defaults
    used) or which stored names are unknown to this version (ignored). `version` counts
    accepted changes, so a loop can notice them cheaply.
    """

    FILENAME = "params.json"

    def __init__(self, state_dir: Path | None, wall_clock: Callable[[], float] = time.time,
                 writer: DurableWriter | None = None) -> None:
        self.writer = writer
        self._saving: dict[int, dict[str, float]] = {}  # writer ticket -> the values it saves
        self.specs: tuple[ParamSpec, ...] = PARAM_TABLE
        self._index = {spec.name: i for i, spec in enumerate(self.specs)}
        self._values = {spec.name: float(spec.default) for spec in self.specs}
        self.path = None if state_dir is None else Path(state_dir) / self.FILENAME
        self.load_problem: str | None = None
        self.version = 0
        if self.path is not None:
            loaded = read_document(self.path, PARAMS_SCHEMA, self._parse, wall_clock=wall_clock)
            self.load_problem = loaded.problem
            if loaded.value is not None:
                values, unknown = loaded.value
                self._values.update(values)
                if unknown:
                    self.load_problem = (f"{self.path.name}: unknown parameters ignored: "
                                         + ", ".join(sorted(unknown)))
        self._gains, self._config = self._build(self._values)
        self._accepted = self._values  # newest accepted values, the last ones maybe still being saved

    # ----------------------------------------------------------------- reading

    def __len__(self) -> int:
        return len(self.specs)

    def index(self, name: str) -> int | None:
        """MAVLink param_index of `name`, or None if there is no such parameter."""
        return self._index.get(name)

    def value(self, name: str) -> float:
        return self._values[name]

    def gains(self) -> Gains:
        """Current guidance and control gains (a new object after each accepted change)."""
        return self._gains

    def config(self) -> VehicleConfig:
        """Current mission limits."""
        return self._config

    # ----------------------------------------------------------------- writing

    def set(self, name: str, value: float) -> float:
        """Set `name` to `value`, persist (before returning), and return the stored value.

        Raises ParamRejected (nothing changes) if the name is unknown, the value is NaN or
        out of range, or the combination breaks `check_gains`; OSError if it cannot be saved.
        """
        candidate, gains, config = self._candidate(name, value)
        if self.path is not None:
            write_document(self.path, PARAMS_SCHEMA, {"values": candidate})
        self._values = self._accepted = candidate
        self._gains, self._config = gains, config
        self.version += 1
        return candidate[name]

    def request(self, name: str, value: float) -> int | None:
        """Accept a set and hand its saving to `writer`: returns the writer's ticket, or None if
        the value is already durable (no writer: saved by `set`). The new value takes effect
        (`value`, `gains`, `version`) once `settle` hears the ticket was written; a later
        request is checked against it already. Raises ParamRejected or OSError as `set`."""
        if self.writer is None or self.path is None:
            self.set(name, value)
            return None
        candidate, _, _ = self._candidate(name, value)
        ticket = self.writer.submit(self.path, encode_document(PARAMS_SCHEMA, {"values": candidate}))
        self._accepted = candidate
        self._saving[ticket] = candidate
        return ticket

    def settle(self, ticket: int, error: OSError | None) -> bool:
        """The writer finished `ticket`: on success its values take effect; on failure every
        value not yet on disk is dropped (they were built on the lost one). False if the
        ticket is not this store's."""
        values = self._saving.pop(ticket, None)
        if values is None:
            return False
        if error is None:
            self._values = values
            self._gains, self._config = self._build(values)
            self.version += 1
        else:
            self._accepted = dict(self._values)
            assert self.writer is not None and self.path is not None
            self.writer.resume(self.path)
        return True

    def _candidate(self, name: str, value: float) -> tuple[dict[str, float], Gains, VehicleConfig]:
        """All accepted values with `name` = `value`, checked; raises ParamRejected saying why."""
        spec = self.specs[self._index[name]] if name in self._index else None
        if spec is None:
            raise ParamRejected(f"unknown parameter {name!r}")
        value = float(value)
        stays = self._accepted[name]
        if math.isnan(value):
            raise ParamRejected(f"{name}: NaN refused, value stays {stays:g}")
        candidate = dict(self._accepted)
        candidate[name] = value
        try:
            spec.check(value)
            gains, config = self._build(candidate)
        except ValueError as exc:
            raise ParamRejected(f"{exc}; value stays {stays:g}") from None
        return candidate, gains, config

    # ----------------------------------------------------------------- helpers

    def _build(self, values: dict[str, float]) -> tuple[Gains, VehicleConfig]:
        """Gains and VehicleConfig from {name: value}; raises ValueError (a value out of its
        range, or check_gains)."""
        return (Gains(**{spec.field: values[spec.name] for spec in GAIN_PARAMS}),
                VehicleConfig(**{spec.field: values[spec.name] for spec in VEHICLE_PARAMS}))

    def _parse(self, payload: Any) -> tuple[dict[str, float], set[str]]:
        raw = payload["values"]
        if not isinstance(raw, dict):
            raise TypeError("values is not an object")
        values: dict[str, float] = {}
        unknown: set[str] = set()
        for name, value in raw.items():
            if name not in self._index:
                unknown.add(name)
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f"{name}: {value!r} is not a number")
            values[name] = float(value)
        merged = dict(self._values)
        merged.update(values)
        self._build(merged)  # every value in range and check_gains holds, or it is corrupt
        return values, unknown

    def param_value(self, index: int) -> mavlink.MAVLink_param_value_message:
        """PARAM_VALUE for parameter `index` (REAL32, with param_count and param_index): the
        newest accepted value, even while it is being saved (a read sees what was set)."""
        spec = self.specs[index]
        return mavlink.MAVLink_param_value_message(
            spec.name.encode("ascii"), self._accepted[spec.name], mavlink.MAV_PARAM_TYPE_REAL32,
            len(self.specs), index)


@dataclass
class ParamReply:
    """What `handle_param_message` produced: PARAM_VALUEs to send, notices to announce."""

    messages: list[mavlink.MAVLink_param_value_message] = field(default_factory=list)
    notices: list[tuple[int, str]] = field(default_factory=list)
    changed: str | None = None
    #: a set being saved by the store's writer: answer (PARAM_VALUE of `index`) once `settle` has it
    ticket: int | None = None
    index: int | None = None


def param_name(msg: Any) -> str:
    """The param_id of a PARAM_* message as text."""
    raw = msg.param_id
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


#: whole-number MAV_PARAM_TYPEs and their ranges, for the C-cast encoding
_INTEGER_TYPES = {mavlink.MAV_PARAM_TYPE_UINT8: (0, 2**8 - 1), mavlink.MAV_PARAM_TYPE_INT8: (-2**7, 2**7 - 1),
                  mavlink.MAV_PARAM_TYPE_UINT16: (0, 2**16 - 1), mavlink.MAV_PARAM_TYPE_INT16: (-2**15, 2**15 - 1),
                  mavlink.MAV_PARAM_TYPE_UINT32: (0, 2**32 - 1), mavlink.MAV_PARAM_TYPE_INT32: (-2**31, 2**31 - 1)}


#: below this a float32 is subnormal: what the bytewise encoding makes of an integer under 2**23
_SMALLEST_NORMAL_FLOAT32 = 2.0 ** -126


def decode_param_value(name: str, value: float, param_type: int) -> tuple[float, str | None]:
    """PARAM_SET's value as the number it means, and a note if it came bytewise.

    This vehicle announces the C-cast encoding (ArduPilot's, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
    an integer param_type carries the number itself as a float, which must be whole and within
    its type. A client using the bytewise encoding (PX4's: the integer's bits in the float) sends
    a subnormal float for any integer below 2**23, which no C-cast integer can be: that is decoded
    from its bits, so both encodings set what they mean (issue 12: a bytewise 2 was stored as
    GUI_KX = 2.8e-45). Anything else is refused with the reason (ParamRejected)."""
    if param_type in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64):
        return value, None
    if param_type not in _INTEGER_TYPES:
        raise ParamRejected(f"{name}: param_type {param_type} is not supported "
                            "(REAL32 or an integer type up to 32 bits)")
    low, high = _INTEGER_TYPES[param_type]
    kind = mavlink.enums["MAV_PARAM_TYPE"][param_type].name
    note = None
    if value != 0.0 and abs(value) < _SMALLEST_NORMAL_FLOAT32:
        bits = struct.unpack("<I", struct.pack("<f", value))[0]
        value = float(struct.unpack("<i", struct.pack("<I", bits))[0] if low < 0 else bits)
        note = f"{name}: value decoded bytewise as {value:g} (this vehicle announces the C-cast encoding)"
    if not math.isfinite(value) or value != int(value) or not low <= value <= high:
        raise ParamRejected(f"{name}: {value!r} is not a {kind} value (C-cast encoding: the number itself "
                            "as a float, PARAM_ENCODE_C_CAST; or bytewise: its bits)")
    return value, note


def handle_param_message(store: ParamStore, msg: Any) -> ParamReply:
    """Serve one decoded PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET (R8).

    Unknown names get no PARAM_VALUE (as the MAVLink parameter protocol says), but a
    PARAM_SET of an unknown name gets a notice. Target filtering is the caller's job.
    """
    reply = ParamReply()
    kind = msg.get_type()
    if kind == "PARAM_REQUEST_LIST":
        reply.messages = [store.param_value(i) for i in range(len(store))]
    elif kind == "PARAM_REQUEST_READ":
        if msg.param_index >= 0:
            if msg.param_index < len(store):
                reply.messages.append(store.param_value(msg.param_index))
        else:
            index = store.index(param_name(msg))
            if index is not None:
                reply.messages.append(store.param_value(index))
    elif kind == "PARAM_SET":
        name = param_name(msg)
        index = store.index(name)
        try:
            value, note = decode_param_value(name, msg.param_value, msg.param_type)
            if note is not None:
                reply.notices.append((mavlink.MAV_SEVERITY_INFO, note))
            reply.ticket = store.request(name, value)
            if reply.ticket is None:
                reply.changed = name
            else:
                reply.index = index
        except ParamRejected as exc:
            reply.notices.append((mavlink.MAV_SEVERITY_WARNING, f"param set refused: {exc}"))
        except OSError as exc:
            reply.notices.append((mavlink.MAV_SEVERITY_ERROR,
                                  f"param {name} not saved ({exc}); value unchanged"))
        if index is not None and reply.ticket is None:
            reply.messages.append(store.param_value(index))
    return reply
