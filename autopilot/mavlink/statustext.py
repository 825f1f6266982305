"""STATUSTEXT, sans-IO: the rate limit and the chunking (docs/mavlink-clients.md R2.1, R12).

`TextLimiter.admit(severity, text, now)` says what may go out now: at most TEXT_RATE texts per
second on average (bursts of TEXT_BURST) below MAV_SEVERITY_CRITICAL, so a flood of refusable
packets does not flood every ground station (and the log) in turn; what is held back is counted
and announced with the next text that goes out. CRITICAL and worse always pass.
`statustext_messages(severity, text, text_id)` cuts a long text into 50-byte STATUSTEXT chunks
with id / chunk_seq (MAVLink 2), an empty chunk after an unterminated last one.
"""

from __future__ import annotations

import logging
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

log = logging.getLogger(__name__)

STATUSTEXT_LEN = 50
MAX_CHUNKS = 4  # a longer text is cut
TEXT_RATE = 10.0  # STATUSTEXT per second below CRITICAL, on average
TEXT_BURST = 20  # and at most this many at once


class TextLimiter:
    """A token bucket over STATUSTEXT (see the module docstring); `suppressed` counts every
    text held back so far."""

    def __init__(self, rate: float = TEXT_RATE, burst: int = TEXT_BURST) -> None:
        self.rate = rate
        self.burst = burst
        self.suppressed = 0
        self._tokens = float(burst)
        self._time: float | None = None
        self._held = 0  # held back since the last text that went out

    def admit(self, severity: int, text: str, now: float) -> list[tuple[int, str]]:
        """The texts to send now for `text` at `now` [s]: none if it is held back, else it,
        after a notice of how many were held back before it."""
        if self._time is not None:
            self._tokens = min(self.burst, self._tokens + (now - self._time) * self.rate)
        self._time = now
        if severity > mavlink.MAV_SEVERITY_CRITICAL:
            if self._tokens < 1.0:
                self._held += 1
                self.suppressed += 1
                log.debug("statustext suppressed: %s", text)
                return []
            self._tokens -= 1.0
        out = []
        if self._held:
            out.append((mavlink.MAV_SEVERITY_NOTICE, f"{self._held} messages suppressed (rate limit)"))
            self._held = 0
        log.log(logging.WARNING if severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO,
                "statustext: %s", text)
        out.append((severity, text))
        return out


def statustext_messages(severity: int, text: str, text_id: int) -> list[Any]:
    """STATUSTEXT for `text` (ASCII, cut at MAX_CHUNKS chunks): one message with id 0 if it
    fits, else chunks with id `text_id` (1..65535) and chunk_seq 0, 1, ..."""
    raw = text.encode("ascii", errors="replace")[:MAX_CHUNKS * STATUSTEXT_LEN]
    if len(raw) <= STATUSTEXT_LEN:
        return [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
    chunks = [raw[i:i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
    if len(chunks[-1]) == STATUSTEXT_LEN:
        chunks.append(b"")  # an unterminated last chunk needs an empty one after it
    return [mavlink.MAVLink_statustext_message(severity, chunk, text_id, seq)
            for seq, chunk in enumerate(chunks)]


class StatusText:
    """The STATUSTEXT part of the vehicle: texts queued, admitted by the limiter, and the
    messages built with a fresh id for each chunked text."""

    def __init__(self, limiter: TextLimiter | None = None) -> None:
        self.limiter = limiter if limiter is not None else TextLimiter()
        self._pending: list[tuple[int, str]] = []
        self._text_id = 0

    def queue(self, severity: int, text: str, now: float) -> None:
        self._pending.extend(self.limiter.admit(severity, text, now))

    def take_messages(self) -> list[Any]:
        """The STATUSTEXT messages of everything admitted since the last call, in order."""
        pending, self._pending = self._pending, []
        out: list[Any] = []
        for severity, text in pending:
            if len(text.encode("ascii", errors="replace")) > STATUSTEXT_LEN:
                self._text_id = self._text_id % 65535 + 1
            out.extend(statustext_messages(severity, text, self._text_id))
        return out
