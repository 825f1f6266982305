"""MAVLink 2 message signing for the vehicle (docs/mavlink-clients.md R10), done right.

pymavlink's `MAVLink.check_signature` records a stream's timestamp *before* it checks the
signature, so one forged packet with a far-future timestamp locks the real signed sender out.
`SignatureChecker` checks the signature first and only then advances the stream's timestamp.

Frame layout (MAVLink 2): header (10 bytes from STX to msgid), payload, CRC (2), then the
13-byte signature block: link_id (1), timestamp (6, little-endian, 10 us since 2015-01-01),
signature (6) = sha256(secret_key + frame without the last 6 bytes)[:6].

Keys: 32 bytes, given as 64 hex digits, as a passphrase (key = sha256(passphrase), what
MAVProxy's `signing setup PASS` and `signing key PASS` use), or in a file holding either.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable, Iterable
from pathlib import Path

#: Unix time of the MAVLink signing epoch, 2015-01-01T00:00:00Z.
SIGNING_EPOCH = 1420070400
#: A new stream's timestamp may lag the vehicle's clock by at most this much (10 us units).
NEW_STREAM_WINDOW = 60 * 100_000
SIGNATURE_BLOCK = 13
#: Telemetry requests that may stay unsigned: HEARTBEAT, RADIO_STATUS (R10: read-only allow-list).
DEFAULT_UNSIGNED_OK = frozenset({0, 109})


def carries_signature(msg) -> bool:
    """Whether a parsed pymavlink message came as a MAVLink 2 frame with the signed flag (only
    `SignatureChecker.check` says whether the signature is good: pymavlink's own `get_signed()`
    is False whenever the parser itself holds no key)."""
    raw = msg.get_msgbuf()
    return len(raw) > 10 and raw[0] == 0xFD and bool(raw[2] & 0x01)


def key_from_text(text: str) -> bytes:
    """A 32-byte key from 64 hex digits, or sha256 of a passphrase (as MAVProxy does)."""
    text = text.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError("an empty signing passphrase is not a key")
    return hashlib.sha256(text.encode()).digest()


def key_from_file(path: Path) -> bytes:
    try:
        return key_from_text(Path(path).read_text())
    except OSError as exc:
        raise ValueError(f"cannot read signing key file {path}: {exc}") from None


def signing_timestamp(now: float | None = None) -> int:
    """The current MAVLink signing timestamp (10 us units since 2015-01-01)."""
    return int(((time.time() if now is None else now) - SIGNING_EPOCH) * 100_000)


class SignatureChecker:
    """Accepts signed frames with a valid signature and a fresh timestamp, and unsigned ones
    only for `unsigned_ok` message ids. `check(msg)` returns None (accept) or the reason.

    `floor`: a timestamp every frame must be later than, the vehicle's memory across a restart
    (the stream timestamps live in memory; without it a frame captured before a restart could be
    replayed after it). `high_water` is the latest timestamp accepted so far, what to persist."""

    def __init__(self, key: bytes, unsigned_ok: Iterable[int] = DEFAULT_UNSIGNED_OK,
                 wall_clock: Callable[[], float] = time.time, floor: int = 0) -> None:
        if len(key) != 32:
            raise ValueError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        self.key = key
        self.unsigned_ok = frozenset(unsigned_ok)
        self.wall_clock = wall_clock
        self.floor = floor
        self.timestamp = max(signing_timestamp(wall_clock()), floor)  # the vehicle's own clock
        self.high_water = floor
        self.streams: dict[tuple[int, int, int], int] = {}
        self.rejected: dict[str, int] = {"unsigned": 0, "bad_signature": 0, "replay": 0, "stale_stream": 0}
        self.accepted = 0

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason

    def check(self, msg) -> str | None:
        """Verify one parsed pymavlink message (its raw bytes: `msg.get_msgbuf()`)."""
        raw = bytes(msg.get_msgbuf())
        if not carries_signature(msg):
            return None if msg.get_msgId() in self.unsigned_ok else self._reject("unsigned")
        expected = hashlib.sha256(self.key + raw[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, raw[-6:]):
            return self._reject("bad_signature")
        link_id = raw[-13]
        timestamp = int.from_bytes(raw[-12:-6], "little")
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if (last is not None and timestamp <= last) or timestamp <= self.floor:
            return self._reject("replay")
        self.timestamp = max(self.timestamp, signing_timestamp(self.wall_clock()))
        if last is None and timestamp + NEW_STREAM_WINDOW < self.timestamp:
            return self._reject("stale_stream")
        # only a verified frame moves the stream's clock (the fix to pymavlink's order)
        self.streams[stream] = timestamp
        self.timestamp = max(self.timestamp, timestamp)
        self.high_water = max(self.high_water, timestamp)
        self.accepted += 1
        return None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())


def enable_outgoing(mav, key: bytes, link_id: int = 0, timestamp: int | None = None) -> None:
    """Make a pymavlink MAVLink encoder sign everything it packs (and parse nothing itself)."""
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = signing_timestamp() if timestamp is None else timestamp
