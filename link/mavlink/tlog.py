"""A MAVLink telemetry log (`.tlog`) as MAVProxy writes it: every packet, sent or received,
preceded by its time as an 8-byte big-endian count of microseconds since the UNIX epoch.

`pymavlink.mavutil.mavlink_connection("x.tlog")`, `mavlogdump.py` and MAVExplorer read it. The
vehicle calls :meth:`TelemetryLog.packet` at its transport for each packet (both directions);
writes go to a buffered file, flushed at most every `flush_interval` seconds and at close, so
the control loop never waits on the disk.
"""

from __future__ import annotations

import logging
import struct
import time
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger(__name__)

_TIMESTAMP = struct.Struct(">Q")


class TelemetryLog:
    """Appends timestamped MAVLink packets to `path` (created with its folder; truncated)."""

    def __init__(self, path: Path, flush_interval: float = 1.0, clock: Callable[[], float] = time.time,
                 buffer_bytes: int = 1 << 16) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("wb", buffering=buffer_bytes)
        self._clock = clock
        self._flush_interval = flush_interval
        self._flushed = clock()
        self.packets = 0
        self.failed: str | None = None  # the first write error; logging stops after it

    def packet(self, data: bytes | bytearray) -> None:
        """Log one MAVLink packet (v1 or v2, as on the wire) at the current wall time."""
        if self._file is None:
            return
        now = self._clock()
        try:
            self._file.write(_TIMESTAMP.pack(int(now * 1e6)) + bytes(data))
            if now - self._flushed >= self._flush_interval:
                self._file.flush()
                self._flushed = now
        except OSError as exc:  # a full disk must not stop the vehicle
            self.failed = f"{self.path}: {exc}"
            log.warning("telemetry log stopped: %s", self.failed)
            self._close_quietly()
            return
        self.packets += 1

    def _close_quietly(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            try:
                file.close()
            except OSError:
                pass

    def close(self) -> None:
        """Flush and close (idempotent)."""
        self._close_quietly()
