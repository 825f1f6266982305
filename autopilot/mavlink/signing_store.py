"""The signing timestamp kept across restarts (docs/mavlink-clients.md R10, docs/security.md).

After a restart nothing accepted before it can be replayed: the high-water mark of accepted
signed frames is saved (at most every SIGNING_SAVE_INTERVAL s) plus that interval's worth of
timestamps, atomically, in `SIGNING_FILE` of the state directory (ArduPilot stores its signing
timestamp too). A station whose clock is behind is refused for at most that long after a restart.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from autopilot.persist import DurableWriter, atomic_write, encode_document, read_document
from link.mavlink.signing import SignatureChecker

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
