"""A role-agnostic Rerun sink: one process's recording of a run (autopilot, plant or both in one
process), with no knowledge of what a role logs (`autopilot.telemetry`, `plant.telemetry`).

Each process makes one `RerunSink` with the same application id (`APP_ID`) and the recording id
chosen by the launcher (`new_recording_id()`), and writes its own `.rrd` (or streams to a viewer
the user started, `connect_url`); the launcher merges the files (`tools.rerun_tools.merge_rrd`,
i.e. `rerun rrd merge`). Everything temporal is on the `sim_time` timeline (a duration, seconds
of simulated time; no `log_time` / `log_tick` columns). The world is NED with depth down: `world`
carries `ViewCoordinates.FRD` (x forward = north, y right = east, z down), logged by the sink.
Events go to `events/<role>` (TextLog).

A role logs a stream of per-step rows (`add_stream`, `append`): appending a row costs the caller
a list append; once a stream holds `flush_every` rows and `batch_wall` wall seconds have passed
since its last hand-off (or it holds `max_batch` rows), the rows are handed to a background thread
that turns them into columns (the role's function) and sends them in one Arrow record batch
(`send_batch`, i.e. `RecordingStream.send_record_batch`). A batch costs about 1.5 ms whatever its
length (Arrow arrays, rerun's chunk, its file writer), so a loop faster than real time (lockstep:
20 steps per wall millisecond would otherwise be 40 batches a second) sends longer batches rather
than more of them: in real time at 50 Hz, 50 steps take a second and the batches are as before
(issue 15, docs/benchmarks.md "CAN lockstep path"). With `drop_when_behind` (the processes) the
hand-off never blocks: if the sender falls `max_pending` batches behind (a stuck sink), further
batches are dropped and counted (`dropped_batches`); without it (the in-process runner) the
caller waits, so an offline run keeps every sample. Rerun's own sinks (file, gRPC client) run on
Rust threads, and attaching them (which waits about 5 s for a viewer that is not there) is the
sender's first job, so a slow or absent viewer does not reach the control loop; `close()` then
waits up to about 5 s more while rerun gives the viewer a last chance, and a file sink beside it
is still complete.

Checked against rerun-sdk 0.41.0 (installed sources, not the docs of other versions).
"""

from __future__ import annotations

import atexit
import queue
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

APP_ID = "auv-autopilot"
TIMELINE = "sim_time"
LEVELS = ("CRITICAL", "ERROR", "WARN", "INFO", "DEBUG", "TRACE")
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"


@dataclass(frozen=True)
class Series:
    """One plotted scalar: its entity path, the record column it comes from, its legend."""

    entity: str
    column: str
    label: str
    degrees: bool = False


def wrench_series(kind: str) -> tuple[Series, ...]:
    """The three plotted channels of a wrench (tau_u [N], tau_q, tau_r [N m]) as `kind` says
    it is, e.g. "commanded" by the autopilot or "applied" by the plant: control/tau_*/<kind>."""
    return tuple(Series(f"control/tau_{c}/{kind}", f"tau_{c}", f"tau_{c} {kind} [{unit}]")
                 for c, unit in (("u", "N"), ("q", "N m"), ("r", "N m")))


def new_recording_id() -> str:
    """A fresh recording id for the launcher to hand to every process of one run."""
    return str(uuid.uuid4())


class _Sender:
    """Runs jobs in order on one daemon thread (or inline). A full queue drops the job
    (drop_when_behind) or waits for room."""

    def __init__(self, threaded: bool, max_pending: int, drop_when_behind: bool) -> None:
        self.drop_when_behind = drop_when_behind
        self.dropped = 0
        self.failures = 0
        self.first_error: BaseException | None = None
        self._queue: queue.Queue | None = None
        if threaded:
            self._queue = queue.Queue(maxsize=max_pending)
            self._thread = threading.Thread(target=self._run, name="rerun-telemetry", daemon=True)
            self._thread.start()

    def submit(self, job: Callable[[], None], wait: float | None = None) -> None:
        """Queue `job`; with `wait` [s] block up to that long for room instead of dropping."""
        if self._queue is None:
            self._execute(job)
            return
        try:
            if wait is not None:
                self._queue.put(job, timeout=wait)
            else:
                self._queue.put(job, block=not self.drop_when_behind)
        except queue.Full:
            self.dropped += 1
            if self.dropped == 1:
                warnings.warn("rerun telemetry: the sender is behind, dropping batches "
                              "(is the sink stuck?)", RuntimeWarning, stacklevel=3)

    def drain(self, timeout: float) -> bool:
        """Wait until every job submitted so far has run; False on timeout."""
        if self._queue is None:
            return True
        done = threading.Event()
        try:
            self._queue.put(done.set, timeout=timeout)
        except queue.Full:
            return False
        return done.wait(timeout)

    def stop(self, timeout: float) -> bool:
        if self._queue is None:
            return True
        try:
            self._queue.put(None, timeout=timeout)
        except queue.Full:
            return False
        self._thread.join(timeout)
        return not self._thread.is_alive()

    def _execute(self, job: Callable[[], None]) -> None:
        try:
            job()
        except Exception as exc:  # telemetry must never take the loop down
            self.failures += 1
            if self.first_error is None:
                self.first_error = exc

    def _run(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            self._execute(job)


class RerunSink:
    """One process's Rerun recording (see the module docstring).

    role: the name of what logs here ("autopilot", "plant", "inprocess"): events go to
    `events/<role>`. rrd_path: write the `.rrd` there; connect_url: stream to a viewer the user
    started (e.g. DEFAULT_CONNECT_URL); both: tee. enabled=False makes every call a no-op (rerun
    is then not even imported). flush_every: rows per batch at least; batch_wall: wall seconds
    since a stream's last batch before its next (a faster loop sends longer batches); max_batch:
    rows per batch at most (default 20 x flush_every); clock: the wall clock of batch_wall;
    threaded=False sends the batches inline (deterministic timing for debugging, not for a
    control loop). drop_when_behind: when `max_pending` batches wait for the sender, drop new ones
    (the loop never waits) or wait for room (an offline run wants every sample). Append rows
    from the control-loop thread; events and static logs may come from any thread.
    """

    def __init__(self, role: str, recording_id: str | None = None, rrd_path: str | Path | None = None,
                 connect_url: str | None = None, enabled: bool = True, *, app_id: str = APP_ID,
                 flush_every: int = 50, threaded: bool = True, max_pending: int = 256,
                 drop_when_behind: bool = True, recording_name: str | None = None, batch_wall: float = 0.25,
                 max_batch: int | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.max_batch = _batch_bounds(flush_every, max_batch, batch_wall)
        self.role = role
        self.enabled = enabled
        self.rrd_path = Path(rrd_path) if rrd_path is not None else None
        self.connect_url = connect_url
        self.flush_every = flush_every
        self.batch_wall = batch_wall
        self.batches = 0  # batches of rows handed to the sender
        self._clock = clock
        self._created = clock()
        self._handed: dict[str, float] = {}  # stream -> wall time of its last hand-off
        self._rows: dict[str, list[tuple]] = {}
        self._send: dict[str, Callable[[list[tuple]], None]] = {}
        self._active = False  # enabled and not closed: the per-step calls check only this
        self.recording_id = recording_id or new_recording_id()
        if not enabled:
            return
        if self.rrd_path is None and connect_url is None:
            raise ValueError("a Rerun sink needs rrd_path or connect_url (or enabled=False)")
        import rerun as rr

        self.rr = rr
        self.rec = rr.RecordingStream(app_id, recording_id=self.recording_id)
        sinks = self._sinks()
        self._specs = _component_specs(rr)
        self._schemas: dict[str, Any] = {}
        self._sender = _Sender(threaded, max_pending, drop_when_behind)
        # attaching a gRPC sink waits for the viewer (about 5 s when there is none): the sender
        # does it, with everything else this object sends, so the caller never waits
        self._sender.submit(partial(self._open, sinks, recording_name))
        self._active = True
        atexit.register(self.close)  # a process that forgets close() still gets a whole .rrd

    @property
    def active(self) -> bool:
        """Enabled and not closed."""
        return self._active

    @property
    def dropped_batches(self) -> int:
        return self._sender.dropped if self.enabled else 0

    def add_stream(self, name: str, send: Callable[[list[tuple]], None]) -> None:
        """A stream of per-step rows, turned into a batch by `send(rows)` on the sender thread."""
        self._rows[name] = []
        self._send[name] = send
        self._handed[name] = self._created

    def append(self, name: str, row: tuple) -> None:
        """One row of stream `name`; costs the caller a list append (module docstring)."""
        rows = self._rows[name]
        rows.append(row)
        if len(rows) >= self.flush_every and self._due(name, len(rows)):
            self._rows[name] = []
            self._hand_over(name, rows)

    def submit(self, job: Callable[[], None], wait: float | None = None) -> None:
        """Run `job` on the sender thread, in order with the batches (static entities, a path)."""
        if self._active:
            self._sender.submit(job, wait)

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        """A line in the event log (`events/<role>`) at t [s]: mode change, mission item reached,
        failsafe, link fault. level: one of LEVELS."""
        if level not in LEVELS:
            raise ValueError(f"event level must be one of {LEVELS}, got {level!r}")
        if not self._active:
            return
        self._sender.submit(partial(self._send_event, t, text, level))

    def flush(self, timeout: float = 5.0) -> None:
        """Send everything buffered so far and wait for the sender (not for the sinks); for
        the end of a phase or a test, not for every step of a control loop."""
        if not self._active:
            return
        self._flush_rows()
        if not self._sender.drain(timeout):
            warnings.warn(f"rerun telemetry: sender did not drain in {timeout} s",
                          RuntimeWarning, stacklevel=2)
        self._raise_failures()

    def close(self, timeout: float = 10.0) -> None:
        """Flush, finalize the sinks (the .rrd gets its footer) and stop the sender, waiting
        at most `timeout` [s]. A file sink finalizes at once; an unreachable viewer holds the
        finalization for about 5 s (rerun's last connection attempt), after which its pending
        messages are dropped."""
        if not self._active:
            return
        self._active = False
        atexit.unregister(self.close)
        self._flush_rows()
        self._sender.submit(self._finalize, wait=timeout)
        if not self._sender.stop(timeout):
            warnings.warn(f"rerun telemetry: the sinks were not finalized within {timeout} s",
                          RuntimeWarning, stacklevel=2)
        self._raise_failures()

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def time_index(self, t: float):
        """The sim_time index of one row at t [s], for `rec.send_columns`."""
        return [self.rr.TimeColumn(TIMELINE, duration=[t])]

    # --- internals ---------------------------------------------------------------------------

    def _sinks(self) -> list:
        rr = self.rr
        sinks = []
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.rrd_path)))
        if self.connect_url is not None:
            try:
                sinks.append(rr.GrpcSink(self.connect_url))
            except RuntimeError as exc:  # rerun checks the URL here, without connecting
                raise ValueError(f"connect_url {self.connect_url!r}: {exc}") from None
        return sinks

    def _raise_failures(self) -> None:
        s = self._sender
        if s.first_error is not None:
            error, s.first_error = s.first_error, None
            raise RuntimeError(f"rerun telemetry: {s.failures} batch(es) failed to send; "
                               f"first error: {error!r}") from error

    def _due(self, name: str, buffered: int) -> bool:
        """`flush_every` rows of stream `name` are buffered: is their batch due (module docstring)?"""
        now = self._clock()
        if buffered < self.max_batch and now - self._handed[name] < self.batch_wall:
            return False
        self._handed[name] = now
        return True

    def _hand_over(self, name: str, rows: list[tuple]) -> None:
        self.batches += 1
        self._sender.submit(partial(self._send[name], rows))

    def _flush_rows(self) -> None:
        for name, rows in self._rows.items():
            if rows:
                self._rows[name] = []
                self._hand_over(name, rows)

    def _open(self, sinks: list, recording_name: str | None) -> None:
        self.rec.set_sinks(*sinks)
        if recording_name:
            self.rec.send_recording_name(recording_name)
        self.rec.log("world", self.rr.ViewCoordinates.FRD, static=True)

    def _finalize(self) -> None:
        # disconnect() flushes every sink and writes the .rrd footer; an unreachable viewer's
        # part is dropped by rerun after its last connection attempt (about 5 s)
        self.rec.disconnect()

    def _send_event(self, t: float, text: str, level: str) -> None:
        self.rec.send_columns(f"events/{self.role}", indexes=self.time_index(t),
                              columns=self.rr.TextLog.columns(text=[text], level=[level]))

    def send_batch(self, side: str, t: np.ndarray, vectors: dict, series: Sequence[Series],
                    columns: dict[str, np.ndarray]) -> None:
        """One Arrow record batch of `side`'s stream (sender thread): the sim_time index `t`, the
        vector components (entity, component) -> (n, k) values, the scalars of `series` taken
        from `columns` (in degrees where the series says so)."""
        import pyarrow as pa

        n = len(t)
        schema = self._schemas.get(side)
        if schema is None:
            schema = self._schemas[side] = _batch_schema(self._specs, list(vectors), series)
        offsets = pa.array(np.arange(n + 1, dtype=np.int32))
        ns = np.rint(t * 1e9).astype(np.int64)
        arrays = [pa.array(ns.astype("timedelta64[ns]"), pa.duration("ns"))]
        for (_, component), values in vectors.items():
            spec = self._specs[component]
            flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).ravel())
            inner = pa.FixedSizeListArray.from_arrays(flat, type=spec.type.value_type)
            arrays.append(pa.ListArray.from_arrays(offsets, inner, type=spec.type))
        scalar_type = self._specs["Scalars:scalars"].type
        for s in series:
            values = columns[s.column]
            if s.degrees:
                values = np.degrees(values)
            arrays.append(pa.ListArray.from_arrays(offsets, pa.array(values, pa.float64()),
                                                   type=scalar_type))
        self.rec.send_record_batch(pa.RecordBatch.from_arrays(arrays, schema=schema))


def _batch_bounds(flush_every: int, max_batch: int | None, batch_wall: float) -> int:
    """max_batch (default 20 x flush_every), after checking that the bounds can work."""
    if flush_every < 1:
        raise ValueError(f"flush_every must be >= 1 step, got {flush_every}")
    max_batch = 20 * flush_every if max_batch is None else max_batch
    if max_batch < flush_every:
        raise ValueError(f"max_batch must be >= flush_every ({flush_every}), got {max_batch}")
    if not batch_wall >= 0.0:
        raise ValueError(f"batch_wall must be >= 0 s, got {batch_wall}")
    return max_batch


@dataclass(frozen=True)
class _Spec:
    archetype: str
    component: str
    component_type: str
    type: Any  # the Arrow list type of the column


def _component_specs(rr) -> dict[str, _Spec]:
    """Descriptors and Arrow types of the components sent in batches, as this rerun version
    defines them (taken from its own archetype columns, not written by hand)."""
    columns = [
        *rr.Scalars.columns(scalars=[0.0]),
        *rr.Points3D.columns(positions=[[0.0, 0.0, 0.0]]),
        *rr.Arrows3D.columns(origins=[[0.0, 0.0, 0.0]], vectors=[[1.0, 0.0, 0.0]]),
        *rr.Transform3D.columns(translation=[[0.0, 0.0, 0.0]], quaternion=[[0.0, 0.0, 0.0, 1.0]]),
    ]
    specs = {}
    for c in columns:
        d = c.component_descriptor()
        specs[d.component] = _Spec(d.archetype, d.component, d.component_type,
                                   c.as_arrow_array().type)
    return specs


def _batch_schema(specs: dict[str, _Spec], vectors: list[tuple[str, str]],
                  series: Sequence[Series]):
    import pyarrow as pa

    def field(entity: str, spec: _Spec):
        path = "/" + entity
        return pa.field(f"{path}:{spec.component}", spec.type, metadata={
            b"rerun:kind": b"data", b"rerun:entity_path": path.encode(),
            b"rerun:archetype": spec.archetype.encode(),
            b"rerun:component": spec.component.encode(),
            b"rerun:component_type": spec.component_type.encode()})

    fields = [pa.field(TIMELINE, pa.duration("ns"), nullable=False, metadata={
        b"rerun:kind": b"index", b"rerun:index_name": TIMELINE.encode()})]
    fields += [field(entity, specs[component]) for entity, component in vectors]
    fields += [field(s.entity, specs["Scalars:scalars"]) for s in series]
    return pa.schema(fields)
