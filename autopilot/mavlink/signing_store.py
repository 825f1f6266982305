"""Signing keys and the timestamp kept across restarts (docs/mavlink-clients.md R10, docs/security.md).

`setup_signing` decides what a SETUP_SIGNING does (sans-IO): honoured only when signed with the
current key or received on a trusted link; an all-zero key turns signing off.

After a restart nothing accepted before it can be replayed: the high-water mark of accepted
signed frames is saved (at most every SIGNING_SAVE_INTERVAL s) plus that interval's worth of
timestamps, atomically, in `SIGNING_FILE` of the state directory (ArduPilot stores its signing
timestamp too). A station whose clock is behind is refused for at most that long after a restart.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.persist import DurableWriter, atomic_write, encode_document, read_document
from link.mavlink.signing import SignatureChecker, carries_signature

log = logging.getLogger(__name__)

SIGNING_FILE = "signing.json"  # in state_dir: the signing timestamp kept across restarts
SIGNING_SCHEMA = "auv-autopilot/signing"
SIGNING_SAVE_INTERVAL = 1.0  # s between saves of it (while signed frames arrive)


class SigningStore:
    """`SIGNING_FILE` in `state_dir` (None: nothing is kept), written through `writer` (off the
    loop; None: at once)."""

    def __init__(self, state_dir: Path | None, writer: DurableWriter | None) -> None:
        self.path = None if state_dir is None else Path(state_dir) / SIGNING_FILE
        self._writer = writer
        self._saved = -math.inf
        self._mark = 0  # the high-water mark last persisted

    def floor(self) -> tuple[int, str]:
        """(the timestamp persisted before a restart, 0 if none; the problem reading it, or "")."""
        if self.path is None:
            return 0, ""
        loaded = read_document(self.path, SIGNING_SCHEMA, lambda p: int(p["timestamp"]))
        return loaded.value or 0, loaded.problem or ""

    def save(self, checker: SignatureChecker | None, now: float) -> None:
        """Persist `checker`'s high-water mark if it moved and SIGNING_SAVE_INTERVAL has passed."""
        if self.path is None or checker is None or now - self._saved < SIGNING_SAVE_INTERVAL:
            return
        if checker.high_water <= max(checker.floor, self._mark):
            return  # nothing newer accepted (unsigned telemetry requests, say): nothing to write
        self._saved, self._mark = now, checker.high_water
        margin = int(2 * SIGNING_SAVE_INTERVAL * 100_000)  # 10 us units
        data = encode_document(SIGNING_SCHEMA, {"timestamp": checker.high_water + margin})
        try:
            if self._writer is not None:
                self._writer.submit(self.path, data)  # no answer waits for it
            else:
                atomic_write(self.path, data)
        except OSError as exc:
            log.warning("signing timestamp not saved: %s", exc)

    def not_saved(self, error: OSError) -> None:
        """The writer could not save it: say so, and let the next save try again."""
        log.warning("signing timestamp not saved: %s", error)
        if self._writer is not None and self.path is not None:
            self._writer.resume(self.path)


@dataclass(frozen=True)
class KeyChange:
    """What a SETUP_SIGNING does: `changed` (else refused), then `checker` (None: signing off),
    and the operator's STATUSTEXT (MAV_SEVERITY_* `severity`, `text`)."""

    changed: bool
    checker: SignatureChecker | None
    severity: int
    text: str


def setup_signing(msg: Any, current: SignatureChecker | None, trusted: bool,
                  floor: Callable[[], int]) -> KeyChange:
    """SETUP_SIGNING `msg` under the `current` checker (it verified msg if it carries a
    signature); trusted: received on a trusted link; floor: the persisted timestamp, for a
    first key (a new key keeps the current high-water mark, so nothing can be replayed)."""
    if not (current is not None and carries_signature(msg)) and not trusted:
        return KeyChange(False, current, mavlink.MAV_SEVERITY_WARNING,
                         "SETUP_SIGNING refused: not signed with the current key")
    key = bytes(msg.secret_key)
    if not any(key):
        return KeyChange(True, None, mavlink.MAV_SEVERITY_WARNING, "signing disabled")
    checker = SignatureChecker(key, floor=current.high_water if current is not None else floor())
    return KeyChange(True, checker, mavlink.MAV_SEVERITY_NOTICE, "signing key installed")
