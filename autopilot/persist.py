"""Crash-safe state files under `--state-dir` (docs/security.md: a kill at any moment loses
nothing that was acknowledged).

Writing: `atomic_write` puts the bytes in a temporary file in the same directory, fsyncs it,
renames it over the target and fsyncs the directory, so the target is always either the old
or the new complete file. `write_document` wraps a JSON payload in an envelope with a schema
name, a version and the SHA-256 of the canonical payload.

Reading: `read_document` returns the parsed payload only if the envelope, the checksum and the
caller's `parse` all agree. Anything else (truncated JSON, wrong schema, checksum mismatch, a
payload `parse` rejects) is reported, the file is renamed aside to
``<name>.corrupt-<UTC timestamp>`` so it can be inspected, and nothing of it is used.

Floats: JSON has no NaN or infinity, and mission items keep NaN params bit-for-bit (R5.4), so
`float_to_json` writes non-finite values as the strings "nan", "inf", "-inf"; finite floats
are written with `repr`, which round-trips exactly.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Generic, TypeVar

T = TypeVar("T")

_TMP_PREFIX = "."
_TMP_SUFFIX = ".tmp"


def atomic_write(path: Path, data: bytes) -> None:
    """Replace `path` by `data` atomically and durably (temp file, fsync, rename, fsync dir)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=_TMP_PREFIX + path.name + ".",
                               suffix=_TMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def float_to_json(value: float) -> float | str:
    """A float as JSON: itself if finite, else "nan", "inf" or "-inf"."""
    if math.isfinite(value):
        return value
    if math.isnan(value):
        return "nan"
    return "inf" if value > 0 else "-inf"


def float_from_json(value: Any) -> float:
    """Inverse of `float_to_json`; raises ValueError for anything that is not a float."""
    if isinstance(value, bool):
        raise ValueError(f"expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if value in ("nan", "inf", "-inf"):
        return float(value)
    raise ValueError(f"expected a number, got {value!r}")


def _canonical(payload: Any) -> bytes:
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def encode_document(schema: str, payload: Any, version: int = 1) -> bytes:
    """The bytes `write_document` writes: `payload` (JSON-able, no NaN) in a checksummed envelope."""
    envelope = {
        "schema": schema,
        "version": version,
        "sha256": hashlib.sha256(_canonical(payload)).hexdigest(),
        "payload": payload,
    }
    return (json.dumps(envelope, indent=1, sort_keys=True, allow_nan=False) + "\n").encode()


def write_document(path: Path, schema: str, payload: Any, version: int = 1) -> None:
    """Write `payload` atomically inside a checksummed envelope, before returning."""
    atomic_write(path, encode_document(schema, payload, version))


class DurableWriter:
    """State files written by a thread of their own, so a control loop never waits on a disk
    (issue 12: 600 PARAM_SETs, each fsynced on the control thread, stalled the loop).

    `submit(path, data)` queues a complete new content for `path` and returns a ticket; the
    thread writes it with `atomic_write`. Contents submitted for a path before the thread reached
    it are coalesced: only the newest is written (each is a whole snapshot, so it includes the
    older ones) and all their tickets complete together. `completed()` hands the caller the
    tickets that are now durable, or failed with the OSError (in submission order per path): reply to the
    ground station then, never before. After a failure the path refuses (fails) every later
    content until `resume(path)`: those contents were built on the lost one, so the caller goes
    back to what is on disk and resumes.
    """

    def __init__(self, write: Callable[[Path, bytes], None] = atomic_write) -> None:
        self._write = write
        self._lock = threading.Condition()
        self._pending: dict[Path, tuple[bytes, list[int]]] = {}
        self._failed: dict[Path, OSError] = {}
        self._done: list[tuple[int, OSError | None]] = []
        self._next_ticket = 1
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="state-writer", daemon=True)
        self._thread.start()

    def submit(self, path: Path, data: bytes) -> int:
        with self._lock:
            if self._closed:
                raise OSError(f"{Path(path).name}: the state writer is closed")
            ticket = self._next_ticket
            self._next_ticket += 1
            failure = self._failed.get(path)
            if failure is not None:
                self._done.append((ticket, failure))
                return ticket
            tickets = self._pending.pop(path, (b"", []))[1]
            self._pending[path] = (data, [*tickets, ticket])
            self._lock.notify_all()
            return ticket

    def completed(self) -> list[tuple[int, OSError | None]]:
        """(ticket, None if durable else the OSError) for every ticket finished since the last call."""
        with self._lock:
            done, self._done = self._done, []
        return done

    def resume(self, path: Path) -> None:
        """Accept contents for `path` again after a failure."""
        with self._lock:
            self._failed.pop(path, None)

    def idle(self, timeout: float) -> bool:
        """Wait until everything submitted is written (True) or `timeout` [s] has passed (False)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._pending or self._busy:
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return False
                self._lock.wait(remaining)
        return True

    def close(self, timeout: float = 5.0) -> bool:
        """Finish what was submitted (up to `timeout` [s]) and stop; True if nothing was left."""
        flushed = self.idle(timeout)
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        self._thread.join(timeout=1.0)
        return flushed

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._pending and not self._closed:
                    self._lock.wait()
                if not self._pending:
                    return
                path = next(iter(self._pending))
                data, tickets = self._pending.pop(path)
                self._busy = True
            error: OSError | None = None
            try:
                self._write(path, data)
            except OSError as exc:
                error = exc
            with self._lock:
                self._busy = False
                if error is not None:
                    self._failed[path] = error
                    later = self._pending.pop(path, (b"", []))[1]
                    tickets = [*tickets, *later]
                self._done.extend((ticket, error) for ticket in tickets)
                self._lock.notify_all()


@dataclass(frozen=True)
class Loaded(Generic[T]):
    """Result of `read_document`: `value` if the file was sound, else None.

    `problem` says what was wrong (None if the file was fine or absent); `moved_to` is where a
    corrupt file was moved.
    """

    value: T | None
    problem: str | None = None
    moved_to: Path | None = None


#: larger state files are corrupt: a full mission (VehicleConfig.capacity items) is far smaller
MAX_DOCUMENT_BYTES = 16 * 1024 * 1024


def _move_aside(path: Path, wall_clock: Callable[[], float]) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(wall_clock()))
    target = path.with_name(f"{path.name}.corrupt-{stamp}")
    n = 1
    while target.exists():
        target = path.with_name(f"{path.name}.corrupt-{stamp}-{n}")
        n += 1
    os.replace(path, target)
    return target


def _remove_stale_temporaries(path: Path) -> None:
    for tmp in path.parent.glob(f"{_TMP_PREFIX}{path.name}.*{_TMP_SUFFIX}"):
        try:
            tmp.unlink()
        except OSError:
            pass


def read_document(path: Path, schema: str, parse: Callable[[Any], T], version: int = 1,
                  wall_clock: Callable[[], float] = time.time) -> Loaded[T]:
    """Load a file written by `write_document` and `parse` its payload; never half-load.

    Returns Loaded(None) if the file does not exist. If the file is unreadable as a sound
    document of `schema`/`version` (nested deeper than Python's parser goes, or larger than
    MAX_DOCUMENT_BYTES, included), or `parse` raises ValueError/KeyError/TypeError, the
    file is moved aside and Loaded(None, problem, moved_to) is returned. A path that cannot be
    read (a directory in its place, no permission) or a corrupt file that cannot be moved aside
    gives Loaded(None, problem): the caller starts with defaults and says why, never fails.
    Temporary files left by a write that was interrupted are removed.
    """
    path = Path(path)
    if path.parent.is_dir():
        _remove_stale_temporaries(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return Loaded(None)
    except OSError as exc:
        return Loaded(None, f"{path.name} cannot be read ({exc.strerror or exc}); starting from defaults")
    try:
        if len(raw) > MAX_DOCUMENT_BYTES:
            raise ValueError(f"{len(raw)} bytes, more than {MAX_DOCUMENT_BYTES}")
        try:
            envelope = json.loads(raw)
        except RecursionError:
            raise ValueError("nested too deeply to parse") from None
        if not isinstance(envelope, dict):
            raise ValueError("not a JSON object")
        if envelope.get("schema") != schema:
            raise ValueError(f"schema {envelope.get('schema')!r}, expected {schema!r}")
        if envelope.get("version") != version:
            raise ValueError(f"version {envelope.get('version')!r}, expected {version}")
        payload = envelope["payload"]
        digest = hashlib.sha256(_canonical(payload)).hexdigest()
        if envelope.get("sha256") != digest:
            raise ValueError("checksum mismatch (file modified or partly written)")
        value = parse(payload)
    except (ValueError, KeyError, TypeError) as exc:
        try:
            moved = _move_aside(path, wall_clock)
        except OSError as move_error:
            return Loaded(None, f"{path.name} is corrupt ({exc}) and could not be moved aside "
                                f"({move_error.strerror or move_error}); starting from defaults")
        return Loaded(None, f"{path.name} is corrupt ({exc}); moved aside to {moved.name}",
                      moved)
    return Loaded(value)
