"""Telemetry to Rerun: what the autopilot knows and what the plant does, in one recording.

Each process makes one `RerunTelemetry` with the same application id (`APP_ID`) and the
recording id chosen by the launcher (`new_recording_id()`), and writes its own `.rrd` (or
streams to a viewer the user started, `connect_url`); the launcher merges the files
(`tools.rerun_tools.merge_rrd`, i.e. `rerun rrd merge`). The in-process runner uses one
object with role ``"inprocess"``, which logs both sides.

Everything temporal is on the `sim_time` timeline (a duration, seconds of simulated time; no
`log_time` / `log_tick` columns). The world is NED with depth down: `world` carries
`ViewCoordinates.FRD` (x forward = north, y right = east, z down), so the viewer draws depth
downwards. Lengths in metres, speeds in m/s, rates in rad/s, forces N, moments N m; angles are
plotted in degrees (human-readable output), everything else stays SI.

Entity tree (who logs it; rows per call)::

    world                        ViewCoordinates FRD (NED), static               both
    world/path                   LineStrips3D, one strip per segment            autopilot, once per path change
    world/target                 Points3D, virtual target p_P(w)                autopilot
    world/los                    Arrows3D from the vehicle along (chi_d, ups_d) autopilot
    world/vehicle                Transform3D, p and R_z(psi) R_y(theta)          plant
    world/vehicle/body           Ellipsoids3D hull, static                      plant
    world/trail                  Points3D, one per step (shown with history)    plant
    errors/track/off_track       |p - p_P| [m]                                  autopilot
    errors/track/along|cross|vertical   x_e, y_e, z_e of eq (6) [m]              autopilot
    errors/angle/azimuth         chi_P - chi [deg]                              autopilot
    errors/angle/elevation       ups_P - ups [deg]                              autopilot
    speed/U, speed/U_d           resultant speed and its desired value [m/s]     autopilot
    velocity/u|v|w               body speeds, ground truth [m/s]                plant
    velocity/u_d                 desired surge, eq (16) [m/s]                   autopilot
    rates/q|r                    pitch and yaw rates, ground truth [rad/s]      plant
    rates/q_d|r_d                desired rates, eq (21) [rad/s]                 autopilot
    flow/alpha, flow/beta        angle of attack, sideslip [deg]                autopilot
    control/tau_u|tau_q|tau_r/commanded   saturated law output [N, N m]         autopilot
    control/tau_u|tau_q|tau_r/applied     wrench the plant integrates [N, N m]  plant
    fuzzy/u|q|r/d                fuzzy input per channel (eq 24 signed distance, or the
                                 scaled error for the double-input controller) autopilot
    fuzzy/u|q|r/f                fuzzy output per channel (eq 32 / Table 4)     autopilot
    disturbance/tau_Eu|tau_Ev|tau_Ew|tau_Eq|tau_Er   tau_E(t) of section 4      plant
    status/mode                  StateChange, the vehicle mode                  autopilot
    events/<role>                TextLog: modes, mission items, failsafes, link faults
                                 (events/autopilot, events/plant, events/inprocess)

Cost to the caller: `autopilot_step` and `plant_step` only append a tuple of references to a
list (the derived row is `autopilot.record.record_row`, computed later); once the list holds
`flush_every` steps and `batch_wall` wall seconds have passed since the last hand-off (or it
holds `max_batch` steps), it is handed to a background thread that builds the columns with numpy
and sends them in one Arrow record batch (`RecordingStream.send_record_batch`). A batch costs
about 1.5 ms whatever its length (Arrow arrays, rerun's chunk, its file writer), so a loop
faster than real time (lockstep: 20 steps per wall millisecond would otherwise be 40 batches a
second) sends longer batches rather than more of them: in real time at 50 Hz, 50 steps take a
second and the batches are as before (issue 15, docs/benchmarks.md "CAN lockstep path"). For the process roles
the hand-off never blocks: if the sender falls `max_pending` batches behind (a stuck sink),
further batches are dropped and counted (`dropped_batches`); the in-process runner waits
instead, so an offline run keeps every sample. Rerun's own sinks (file, gRPC client) run on Rust
threads, and attaching them (which waits about 5 s for a viewer that is not there) is the
sender's first job, so a slow or absent viewer does not reach the control loop; `close()`
then waits up to about 5 s more while rerun gives the viewer a last chance, and a file sink
beside it is still complete.

The blueprint (`log_blueprint`) is sent by the autopilot (or the in-process runner), never by
the plant: the autopilot is always there (the plant may be a HIL bench) and knows the layout.

Checked against rerun-sdk 0.41.0 (installed sources, not the docs of other versions).
"""

from __future__ import annotations

import atexit
import math
import queue
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

if TYPE_CHECKING:
    from autopilot.control import ControlOutput
    from autopilot.path import PathSequence
    from link.wire import VehicleState, Wrench

APP_ID = "auv-autopilot"
TIMELINE = "sim_time"
ROLES = ("autopilot", "plant", "inprocess")
LEVELS = ("CRITICAL", "ERROR", "WARN", "INFO", "DEBUG", "TRACE")
DEFAULT_CONNECT_URL = "rerun+http://127.0.0.1:9876/proxy"
#: Length of the LOS arrow drawn from the vehicle [m].
LOS_LENGTH = 10.0
#: How much of an endless segment (extended line, helix without a turn count) is drawn [m].
PATH_EXTENT = 2000.0
#: Hull drawn for the vehicle: half length, half beam, half height [m].
HULL_HALF_SIZES = (2.5, 0.5, 0.5)

#: What the plant logs per step, in order: time, the true state, the applied wrench, tau_E.
PLANT_COLUMNS = (
    "t", "x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
    "tau_u", "tau_q", "tau_r", "tau_Eu", "tau_Ev", "tau_Ew", "tau_Eq", "tau_Er",
)


class _Pending(NamedTuple):
    """A step handed over by `autopilot_step`: its row is built by the sender thread."""

    t: float
    state: Any
    output: Any
    path: Any
    speed_d: float


@dataclass(frozen=True)
class Series:
    """One plotted scalar: its entity path, the record column it comes from, its legend."""

    entity: str
    column: str
    label: str
    degrees: bool = False


#: Scalars the autopilot logs, from the columns of `autopilot.record.COLUMNS`.
AUTOPILOT_SERIES = (
    Series("errors/track/off_track", "off_track", "off-track |p - p_P| [m]"),
    Series("errors/track/along", "x_e", "along-track x_e [m]"),
    Series("errors/track/cross", "y_e", "cross-track y_e [m]"),
    Series("errors/track/vertical", "z_e", "vertical-track z_e [m]"),
    Series("errors/angle/azimuth", "azimuth_error", "azimuth error chi_P - chi [deg]", True),
    Series("errors/angle/elevation", "elevation_error", "elevation error ups_P - ups [deg]", True),
    Series("speed/U", "speed", "resultant speed U [m/s]"),
    Series("speed/U_d", "speed_d", "desired speed U_d [m/s]"),
    Series("velocity/u_d", "u_d", "desired surge u_d [m/s]"),
    Series("rates/q_d", "q_d", "desired pitch rate q_d [rad/s]"),
    Series("rates/r_d", "r_d", "desired yaw rate r_d [rad/s]"),
    Series("flow/alpha", "alpha", "angle of attack alpha [deg]", True),
    Series("flow/beta", "beta", "sideslip beta [deg]", True),
    Series("control/tau_u/commanded", "tau_u", "tau_u commanded [N]"),
    Series("control/tau_q/commanded", "tau_q", "tau_q commanded [N m]"),
    Series("control/tau_r/commanded", "tau_r", "tau_r commanded [N m]"),
    Series("fuzzy/u/d", "d_u", "surge input d_u"),
    Series("fuzzy/u/f", "f_u", "surge output f_u"),
    Series("fuzzy/q/d", "d_q", "pitch input d_q"),
    Series("fuzzy/q/f", "f_q", "pitch output f_q"),
    Series("fuzzy/r/d", "d_r", "yaw input d_r"),
    Series("fuzzy/r/f", "f_r", "yaw output f_r"),
)

#: Scalars the plant logs, from PLANT_COLUMNS.
PLANT_SERIES = (
    Series("velocity/u", "u", "surge u [m/s]"),
    Series("velocity/v", "v", "sway v [m/s]"),
    Series("velocity/w", "w", "heave w [m/s]"),
    Series("rates/q", "q", "pitch rate q [rad/s]"),
    Series("rates/r", "r", "yaw rate r [rad/s]"),
    Series("control/tau_u/applied", "tau_u", "tau_u applied [N]"),
    Series("control/tau_q/applied", "tau_q", "tau_q applied [N m]"),
    Series("control/tau_r/applied", "tau_r", "tau_r applied [N m]"),
    Series("disturbance/tau_Eu", "tau_Eu", "tau_Eu [N]"),
    Series("disturbance/tau_Ev", "tau_Ev", "tau_Ev [N]"),
    Series("disturbance/tau_Ew", "tau_Ew", "tau_Ew [N]"),
    Series("disturbance/tau_Eq", "tau_Eq", "tau_Eq [N m]"),
    Series("disturbance/tau_Er", "tau_Er", "tau_Er [N m]"),
)

#: 3D entities logged every step, by role side.
AUTOPILOT_3D = ("world/target", "world/los")
PLANT_3D = ("world/vehicle", "world/trail")


def new_recording_id() -> str:
    """A fresh recording id for the launcher to hand to every process of one run."""
    return str(uuid.uuid4())


def expected_entities(role: str) -> tuple[str, ...]:
    """Entity paths that carry one temporal row per step for `role` ("inprocess": both)."""
    autopilot = (*AUTOPILOT_3D, *(s.entity for s in AUTOPILOT_SERIES))
    plant = (*PLANT_3D, *(s.entity for s in PLANT_SERIES))
    return {"autopilot": autopilot, "plant": plant, "inprocess": autopilot + plant}[role]


def body_quaternion(theta, psi):
    """Rotation body -> NED of the 5-DOF vehicle (no roll), R = R_z(psi) R_y(theta), as the
    quaternion (x, y, z, w) = (-s_psi s_th, c_psi s_th, s_psi c_th, c_psi c_th) of the half
    angles; theta, psi [rad], floats or numpy arrays (then an (n, 4) array)."""
    th, ps = np.asarray(theta, dtype=float) * 0.5, np.asarray(psi, dtype=float) * 0.5
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    return np.stack((-sp * st, cp * st, sp * ct, cp * ct), axis=-1)


def los_vectors(chi_d, ups_d, length: float = LOS_LENGTH):
    """Vector of `length` [m] along the desired azimuth chi_d and elevation ups_d [rad]:
    R_z(chi_d) R_y(ups_d) [length, 0, 0] (`autopilot.kernel.geometry.rotate_zy`, the rotation of
    eqs (5), (12); ups > 0 climbs). Floats or arrays -> (3,) or (n, 3)."""
    from autopilot.kernel.geometry import rotate_zy  # autopilot side only: the plant never calls it

    chi, ups = np.asarray(chi_d, dtype=float), np.asarray(ups_d, dtype=float)
    zero = np.zeros_like(chi)
    return np.stack(rotate_zy(chi, ups, (zero + length, zero, zero), xp=np), axis=-1)


def path_strips(path: PathSequence, samples_per_segment: int = 500,
                extent: float = PATH_EXTENT) -> list[np.ndarray]:
    """One (samples, 3) array of NED points per segment of `path`; an endless segment is drawn
    over `extent` metres of path length from its start."""
    if samples_per_segment < 2:
        raise ValueError(f"samples_per_segment must be >= 2, got {samples_per_segment}")
    strips = []
    for segment in path.segments:
        w_end = segment.w_end
        if not math.isfinite(w_end):
            speed = math.sqrt(sum(c * c for c in segment.derivative(0.0)))  # |p_P'(w)|, constant
            w_end = extent / speed
        w = np.linspace(0.0, w_end, samples_per_segment)
        strips.append(np.stack([np.broadcast_to(c, w.shape) for c in segment.position(w, xp=np)],
                               axis=-1))
    return strips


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


class RerunTelemetry:
    """Per-process Rerun logger (see the module docstring for the entity tree).

    role: "autopilot" (path, target, guidance and law signals, modes, events), "plant"
    (ground truth pose, speeds, disturbance, applied wrench) or "inprocess" (both).
    rrd_path: write this process's `.rrd` there; connect_url: stream to a viewer the user
    started (e.g. DEFAULT_CONNECT_URL); both: tee. enabled=False makes every call a no-op
    (rerun is then not even imported). flush_every: steps per batch at least; batch_wall: wall
    seconds since the last batch before the next (a faster loop sends longer batches);
    max_batch: steps per batch at most (default 20 x flush_every); clock: the wall clock of
    batch_wall; threaded=False sends the batches inline (deterministic timing for debugging, not
    for a control loop).
    drop_when_behind: when `max_pending` batches wait for the sender, drop new ones (the
    default for the real-time "autopilot" and "plant" roles: the loop never waits) or wait for
    room (the default for "inprocess": an offline run wants every sample).
    Call the step methods from the control-loop thread; log_path, event and mode may come from
    any thread (each row keeps the path it was computed on).
    """

    def __init__(self, app_id: str = APP_ID, recording_id: str | None = None,
                 role: str = "autopilot", rrd_path: str | Path | None = None,
                 connect_url: str | None = None, enabled: bool = True, *,
                 flush_every: int = 50, threaded: bool = True, max_pending: int = 256,
                 drop_when_behind: bool | None = None,
                 recording_name: str | None = None, batch_wall: float = 0.25,
                 max_batch: int | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        if flush_every < 1:
            raise ValueError(f"flush_every must be >= 1 step, got {flush_every}")
        max_batch = 20 * flush_every if max_batch is None else max_batch
        if max_batch < flush_every:
            raise ValueError(f"max_batch must be >= flush_every ({flush_every}), got {max_batch}")
        if not batch_wall >= 0.0:
            raise ValueError(f"batch_wall must be >= 0 s, got {batch_wall}")
        self.role = role
        self.enabled = enabled
        self.rrd_path = Path(rrd_path) if rrd_path is not None else None
        self.connect_url = connect_url
        self.flush_every = flush_every
        self.max_batch = max_batch
        self.batch_wall = batch_wall
        self.batches = 0  # batches of steps handed to the sender
        self._clock = clock
        self._handed = {"autopilot": clock(), "plant": clock()}  # wall time of the last hand-off
        self._autopilot_rows: list[tuple] = []
        self._plant_rows: list[tuple] = []
        self._path: PathSequence | None = None
        self._active = False  # enabled and not closed: the per-step calls check only this
        self.recording_id = recording_id or new_recording_id()
        if not enabled:
            return
        if self.rrd_path is None and connect_url is None:
            raise ValueError("RerunTelemetry needs rrd_path or connect_url (or enabled=False)")
        import rerun as rr

        self._rr = rr
        if role != "plant":
            from autopilot.record import COLUMNS, record_row

            self._record_row = record_row
            self._record_index = {name: i for i, name in enumerate(COLUMNS)}
        self.rec = rr.RecordingStream(app_id, recording_id=self.recording_id)
        sinks = []
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(self.rrd_path)))
        if connect_url is not None:
            try:
                sinks.append(rr.GrpcSink(connect_url))
            except RuntimeError as exc:  # rerun checks the URL here, without connecting
                raise ValueError(f"connect_url {connect_url!r}: {exc}") from None
        self._specs = _component_specs(rr)
        self._schemas: dict[str, Any] = {}
        if drop_when_behind is None:
            drop_when_behind = role != "inprocess"
        self._sender = _Sender(threaded, max_pending, drop_when_behind)
        # attaching a gRPC sink waits for the viewer (about 5 s when there is none): the sender
        # does it, with everything else this object sends, so the caller never waits
        self._sender.submit(partial(self._open, sinks, recording_name))
        self._active = True
        atexit.register(self.close)  # a process that forgets close() still gets a whole .rrd

    # --- what the processes call -----------------------------------------------------------

    @property
    def dropped_batches(self) -> int:
        return self._sender.dropped if self.enabled else 0

    def log_blueprint(self) -> None:
        """Send the default layout (3D view, grouped plots, event log). Autopilot only."""
        if self.role == "plant":
            raise ValueError("the autopilot sends the blueprint, not the plant "
                             "(one blueprint per recording)")
        if not self._active:
            return
        self._sender.submit(partial(self.rec.send_blueprint, default_blueprint(),
                                    make_active=True, make_default=True), wait=5.0)

    def log_path(self, path: PathSequence, samples_per_segment: int = 500, *, t: float = 0.0,
                 extent: float = PATH_EXTENT) -> bool:
        """Use `path` from now on and draw it at time t [s] as line strips, one per segment;
        a path equal to the current one is not logged again. Returns True if logged."""
        self._require("autopilot")
        if path == self._path:
            return False
        self._path = path
        if not self._active:
            return False
        self._sender.submit(partial(self._send_path, path, t, samples_per_segment, extent))
        return True

    def autopilot_step(self, t: float, output: ControlOutput, speed_d: float,
                       state: VehicleState) -> None:
        """One control step at t [s]: the sampled `state`, the `output` computed on it and the
        desired speed U_d [m/s]. Costs the caller one list append."""
        if not self._active:
            return
        if self._path is None:
            self._require("autopilot")
            raise RuntimeError("call log_path(path) before autopilot_step()")
        self._add_autopilot_row(_Pending(t, state, output, self._path, speed_d))

    def record(self, row: tuple[float, ...]) -> None:
        """One control step's record as the node built it (a row of `autopilot.record.COLUMNS`,
        on the path last given to `log_path`). Costs the caller one list append."""
        if not self._active:
            return
        if self._path is None:
            self._require("autopilot")
            raise RuntimeError("call log_path(path) before record()")
        self._add_autopilot_row(row)

    def _add_autopilot_row(self, row: tuple) -> None:
        rows = self._autopilot_rows
        rows.append(row)
        if len(rows) >= self.flush_every and self._due("autopilot", len(rows)):
            self._autopilot_rows = []
            self._hand_over(self._send_autopilot, rows)

    def plant_step(self, t: float, state: VehicleState, wrench: Wrench,
                   disturbance: Sequence[float]) -> None:
        """One plant sample at t [s]: true `state`, the `wrench` being applied and the
        disturbance tau_E(t) = (tau_Eu, tau_Ev, tau_Ew, tau_Eq, tau_Er) [N, N m]."""
        if not self._active:
            return
        rows = self._plant_rows
        rows.append((t, *state, *wrench, *disturbance))
        if len(rows) >= self.flush_every and self._due("plant", len(rows)):
            self._plant_rows = []
            self._hand_over(self._send_plant, rows)

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        """A line in the event log (`events/<role>`): mode change, mission item reached,
        failsafe, link fault. level: one of LEVELS."""
        if level not in LEVELS:
            raise ValueError(f"event level must be one of {LEVELS}, got {level!r}")
        if not self._active:
            return
        self._sender.submit(partial(self._send_event, t, text, level))

    def mode(self, t: float, mode) -> None:
        """The vehicle entered `mode` (a name or an enum such as autopilot.modes.Mode) at t [s]:
        a state lane (`status/mode`) and an event."""
        self._require("autopilot")
        if not self._active:
            return
        name = getattr(mode, "name", None) or str(mode)
        self._sender.submit(partial(self._send_mode, t, name))
        self.event(t, f"mode {name}")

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

    def __enter__(self) -> RerunTelemetry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals ---------------------------------------------------------------------------

    def _require(self, side: str) -> None:
        if self.role not in (side, "inprocess"):
            raise ValueError(f"a {self.role} RerunTelemetry does not log the {side}'s data")

    def _raise_failures(self) -> None:
        s = self._sender
        if s.first_error is not None:
            error, s.first_error = s.first_error, None
            raise RuntimeError(f"rerun telemetry: {s.failures} batch(es) failed to send; "
                               f"first error: {error!r}") from error

    def _due(self, side: str, buffered: int) -> bool:
        """`flush_every` steps of `side` are buffered: is their batch due (module docstring)?"""
        now = self._clock()
        if buffered < self.max_batch and now - self._handed[side] < self.batch_wall:
            return False
        self._handed[side] = now
        return True

    def _hand_over(self, send: Callable[[list[tuple]], None], rows: list[tuple]) -> None:
        self.batches += 1
        self._sender.submit(partial(send, rows))

    def _flush_rows(self) -> None:
        if self._autopilot_rows:
            rows, self._autopilot_rows = self._autopilot_rows, []
            self._hand_over(self._send_autopilot, rows)
        if self._plant_rows:
            rows, self._plant_rows = self._plant_rows, []
            self._hand_over(self._send_plant, rows)

    def _open(self, sinks: list, recording_name: str | None) -> None:
        self.rec.set_sinks(*sinks)
        if recording_name:
            self.rec.send_recording_name(recording_name)
        self._log_static()

    def _finalize(self) -> None:
        # disconnect() flushes every sink and writes the .rrd footer; an unreachable viewer's
        # part is dropped by rerun after its last connection attempt (about 5 s)
        self.rec.disconnect()

    def _log_static(self) -> None:
        rr = self._rr
        rec = self.rec
        rec.log("world", rr.ViewCoordinates.FRD, static=True)
        series = []
        if self.role != "plant":
            series += AUTOPILOT_SERIES
            rec.log("world/target", rr.Points3D.from_fields(colors=[(255, 60, 60)], radii=-6.0),
                    static=True)
            rec.log("world/los", rr.Arrows3D.from_fields(colors=[(255, 200, 0)], radii=0.25),
                    static=True)
        if self.role != "autopilot":
            series += PLANT_SERIES
            rec.log("world/vehicle/body",
                    rr.Ellipsoids3D(half_sizes=[HULL_HALF_SIZES], colors=[(240, 240, 240)],
                                    fill_mode=rr.components.FillMode.Solid), static=True)
            rec.log("world/vehicle", rr.TransformAxes3D(8.0), static=True)
            rec.log("world/trail", rr.Points3D.from_fields(colors=[(80, 160, 255)], radii=-1.5),
                    static=True)
        for s in series:
            rec.log(s.entity, rr.SeriesLines(names=s.label), static=True)

    def _send_path(self, path: PathSequence, t: float, samples: int, extent: float) -> None:
        rr = self._rr
        strips = path_strips(path, samples, extent)
        self.rec.send_columns(
            "world/path", indexes=[rr.TimeColumn(TIMELINE, duration=[t])],
            columns=rr.LineStrips3D.columns(strips=strips, colors=[(255, 90, 90)] * len(strips),
                                            radii=[-1.5] * len(strips)).partition([len(strips)]))

    def _send_event(self, t: float, text: str, level: str) -> None:
        rr = self._rr
        self.rec.send_columns(f"events/{self.role}",
                              indexes=[rr.TimeColumn(TIMELINE, duration=[t])],
                              columns=rr.TextLog.columns(text=[text], level=[level]))

    def _send_mode(self, t: float, mode: str) -> None:
        rr = self._rr
        self.rec.send_columns("status/mode", indexes=[rr.TimeColumn(TIMELINE, duration=[t])],
                              columns=rr.StateChange.columns(state=[mode]))

    def _send_autopilot(self, rows: list[tuple]) -> None:
        record_row = self._record_row
        data = np.array([record_row(*row) if type(row) is _Pending else row for row in rows], dtype=float)
        col = self._record_index
        columns = {name: data[:, i] for name, i in col.items()}
        position = data[:, [col["x"], col["y"], col["z"]]]
        vectors = {
            ("world/target", "Points3D:positions"): data[:, [col["x_p"], col["y_p"], col["z_p"]]],
            ("world/los", "Arrows3D:origins"): position,
            ("world/los", "Arrows3D:vectors"): los_vectors(columns["chi_d"], columns["ups_d"]),
        }
        self._send_batch("autopilot", columns["t"], vectors, AUTOPILOT_SERIES, columns)

    def _send_plant(self, rows: list[tuple]) -> None:
        data = np.array(rows, dtype=float)
        columns = {name: data[:, i] for i, name in enumerate(PLANT_COLUMNS)}
        position = data[:, 1:4]
        vectors = {
            ("world/vehicle", "Transform3D:translation"): position,
            ("world/vehicle", "Transform3D:quaternion"):
                body_quaternion(columns["theta"], columns["psi"]),
            ("world/trail", "Points3D:positions"): position,
        }
        self._send_batch("plant", columns["t"], vectors, PLANT_SERIES, columns)

    def _send_batch(self, side: str, t: np.ndarray, vectors: dict, series: Sequence[Series],
                    columns: dict[str, np.ndarray]) -> None:
        """One Arrow record batch: the sim_time index, the vector components, the scalars."""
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


def default_blueprint():
    """The default layout: the NED 3D scene with the event log and mode lane on the left, the
    grouped time series on the right."""
    import rerun as rr
    import rerun.blueprint as rrb

    everything = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    whole_run = rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                     end=rrb.TimeRangeBoundary.infinite()),
                             link="Independent")

    def plot(origin: str, name: str):
        return rrb.TimeSeriesView(origin=origin, name=name, axis_x=whole_run)

    scene = rrb.Spatial3DView(origin="world", name="3D (NED, depth down)",
                              overrides={"world/trail": rrb.VisibleTimeRanges([everything])})
    left = rrb.Vertical(
        scene,
        rrb.StateTimelineView(origin="status", name="mode"),
        rrb.TextLogView(origin="events", name="events"),
        row_shares=[6, 1, 2],
    )
    plots = rrb.Grid(
        plot("errors/track", "track errors [m]"),
        plot("errors/angle", "azimuth / elevation errors [deg]"),
        plot("speed", "resultant speed U vs U_d [m/s]"),
        plot("velocity", "body speeds u v w, u_d [m/s]"),
        plot("rates", "rates q r, q_d r_d [rad/s]"),
        plot("flow", "attack alpha, sideslip beta [deg]"),
        plot("control/tau_u", "tau_u [N]"),
        plot("control/tau_q", "tau_q [N m]"),
        plot("control/tau_r", "tau_r [N m]"),
        plot("fuzzy/u", "fuzzy surge d, f"),
        plot("fuzzy/q", "fuzzy pitch d, f"),
        plot("fuzzy/r", "fuzzy yaw d, f"),
        plot("disturbance", "disturbance tau_E [N, N m]"),
        grid_columns=3,
    )
    return rrb.Blueprint(rrb.Horizontal(left, plots, column_shares=[2, 3]),
                         rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         collapse_panels=True)
