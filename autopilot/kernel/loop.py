"""Fixed-rate pacing and loop statistics shared by the autopilot and plant processes."""

from __future__ import annotations

import csv
import functools
import io
import logging
import math
import statistics
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

#: lockstep: the longest a node's loop waits for the GIL while its Rerun sender thread runs Python
#: (the switch interval it sets, autopilot.kernel.runtime.favour_the_control_thread); the default is 5 ms
LOCKSTEP_GIL_WAIT = 1e-4


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) of `values` by nearest rank; NaN when empty."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


def json_safe(value):
    """`value` with every non-finite float replaced by None (JSON null), recursively: strict JSON
    parsers refuse NaN and Infinity, which `json.dumps` writes by default."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


class Every:
    """`due(now)` is True at most once per `interval` seconds of `now`: for log lines and notices
    that repeat (a flood must not become a flood of log)."""

    def __init__(self, interval: float = 1.0) -> None:
        self.interval = interval
        self._last = -math.inf

    def due(self, now: float) -> bool:
        if now - self._last < self.interval:
            return False
        self._last = now
        return True


class Pacer:
    """Wall-clock pacing of a loop at `period` / `speedup` seconds per iteration.

    `wait()` sleeps until the next deadline and returns the wake-up time. An *overrun* is an
    iteration whose own work took longer than the interval: from the wake-up, or from
    `begin_work()` when the loop first waits for its input (a sensor sample), to the next
    `wait()`. A *missed deadline* is a return to `wait()` more than one interval late for any
    reason: the wait for input or the machine not scheduling the process included. Missed deadlines are
    skipped, not caught up: the deadlines stay on the grid of the first wake-up. With
    `rebase=True` (a loop whose speedup is a ceiling, see docs/realtime.md) any late return
    re-bases the grid instead: the next deadline is one interval after the late wake-up, so a
    loop that waited for its input slows down rather than running the following iterations
    back to back. Periods between wake-ups and the work of each iteration are kept
    for the jitter and budget figures (bounded to `keep` samples), and the first `keep_overruns`
    overruns as (seconds since the first wake-up, work in ms).
    """

    def __init__(self, period: float, speedup: float = 1.0, clock=time.monotonic, keep: int = 200_000,
                 keep_overruns: int = 100, rebase: bool = False) -> None:
        if not period > 0 or not speedup > 0:
            raise ValueError(f"period and speedup must be > 0, got {period}, {speedup}")
        self.interval = period / speedup
        self.rebase = rebase
        self.clock = clock
        self.next = clock()
        self.last_wake: float | None = None
        self.work_start: float | None = None
        self.periods: list[float] = []
        self.works: list[float] = []
        self.overruns = 0
        self.missed_deadlines = 0
        self.keep = keep
        self.keep_overruns = keep_overruns
        self.first_wake: float | None = None
        self.overrun_log: list[tuple[float, float]] = []

    def wait(self, idle=None) -> float:
        """Sleep until the next deadline, or spend that time in `idle(seconds)` (which must return
        by then, e.g. a MAVLink poll that waits on its sockets); return the wake-up time."""
        now = self.clock()
        if self.work_start is not None:
            work = now - self.work_start
            if len(self.works) < self.keep:
                self.works.append(work)
            if work > self.interval:
                self.overruns += 1
                if len(self.overrun_log) < self.keep_overruns:
                    self.overrun_log.append((round(self.work_start - self.first_wake, 4), round(work * 1e3, 3)))
        if now > self.next + self.interval:
            missed = int((now - self.next) / self.interval)
            self.missed_deadlines += 1
            self.next += missed * self.interval
        if self.rebase and now > self.next:
            self.next = now
        delay = self.next - now
        if delay > 0:
            (idle or time.sleep)(delay)
            remaining = self.next - self.clock()
            if remaining > 0:
                time.sleep(remaining)
        wake = self.clock()
        if self.last_wake is not None and len(self.periods) < self.keep:
            self.periods.append(wake - self.last_wake)
        self.last_wake = self.work_start = wake
        if self.first_wake is None:
            self.first_wake = wake
        self.next += self.interval
        return wake

    def begin_work(self) -> float:
        """The iteration's input is in after a wait that followed the wake-up: its own work, the
        span an overrun is measured over, starts now. Returns the time."""
        self.work_start = self.clock()
        return self.work_start


@dataclass
class LoopStats:
    """Figures a process reports at exit (written as JSON beside its log)."""

    role: str
    mode: str
    steps: int = 0
    overruns: int = 0
    missed_deadlines: int = 0
    period_p50_ms: float = float("nan")
    period_p99_ms: float = float("nan")
    period_max_ms: float = float("nan")
    jitter_p99_ms: float = float("nan")
    work_p50_ms: float = float("nan")  # an iteration's own work (see Pacer), of the period's budget
    work_p99_ms: float = float("nan")
    frames_sent: int = 0
    frames_received: int = 0
    frames_rejected: int = 0
    bus_time_1mbit_s: float = 0.0
    send_failures: int = 0
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0
    overrun_log: list | None = None
    rt_priority: int = 0  # SCHED_FIFO priority of the loop, 0: normal scheduling
    requested_speedup: float | None = None  # real time only: --speedup (a ceiling above 1)
    achieved_speedup: float = float("nan")  # simulated s / wall s since the simulated clock started
    achieved_speedup_recent: float = float("nan")  # the same over the last few wall seconds
    extra: dict | None = None

    def take(self, pacer: Pacer) -> None:
        """The figures of a finished real-time loop paced by `pacer`."""
        self.overruns = pacer.overruns
        self.missed_deadlines = pacer.missed_deadlines
        self.overrun_log = pacer.overrun_log
        periods = pacer.periods
        if periods:
            self.period_p50_ms = statistics.median(periods) * 1e3
            self.period_p99_ms = percentile(periods, 0.99) * 1e3
            self.period_max_ms = max(periods) * 1e3
            self.jitter_p99_ms = percentile([abs(p - pacer.interval) for p in periods], 0.99) * 1e3
        if pacer.works:
            self.work_p50_ms = statistics.median(pacer.works) * 1e3
            self.work_p99_ms = percentile(pacer.works, 0.99) * 1e3

    def take_speedup(self, meter: SpeedupMeter) -> None:
        """The achieved speedup figures of `meter`."""
        self.requested_speedup = meter.requested
        self.achieved_speedup = meter.overall
        self.achieved_speedup_recent = meter.recent


class TimingWatch:
    """Real time: can the loop keep its period? Each period is late when it overran (its own work
    took longer than the interval) or missed its deadline (`Pacer` counts both). More
    than `trip` of the last `window` periods late: it cannot (`add` returns True once); it can
    again (`add` returns False once) when no more than `recover` of them are late. `load` is the
    mean work over the interval of the same periods (1.0 = the whole period)."""

    def __init__(self, window: int = 50, trip: float = 0.2, recover: float = 0.04) -> None:
        self.window, self.trip, self.recover = window, trip, recover
        self._late: deque[bool] = deque(maxlen=window)
        self._load: deque[float] = deque(maxlen=window)
        self.failing = False

    @property
    def late_fraction(self) -> float:
        """Late periods among the last `window` (those not yet run count as on time)."""
        return sum(self._late) / self.window

    @property
    def load(self) -> float:
        return sum(self._load) / len(self._load) if self._load else 0.0

    def add(self, late: bool, work_fraction: float) -> bool | None:
        """One period: True when the loop starts failing its period, False when it recovers,
        None when nothing changed."""
        self._late.append(late)
        self._load.append(work_fraction)
        if not self.failing and self.late_fraction > self.trip:
            self.failing = True
            return True
        if self.failing and self.late_fraction <= self.recover:
            self.failing = False
            return False
        return None


class SpeedupMeter:
    """The speedup a loop achieves: simulated seconds per wall second since (`wall0`, `sim0`)
    (`overall`) and over the last `window` wall seconds (`recent`; NaN before any wall time
    has passed). `record(wall, sim)` after each step returns a warning sentence, at most once
    every `warn_every` wall seconds, while `recent` is below `warn_below` of the `requested`
    speedup (None, lockstep: never)."""

    def __init__(self, requested: float | None, wall0: float, sim0: float = 0.0, window: float = 5.0,
                 warn_every: float = 10.0, warn_below: float = 0.9) -> None:
        self.requested = requested
        self.wall0, self.sim0 = wall0, sim0
        self.window, self.warn_every, self.warn_below = window, warn_every, warn_below
        self.wall, self.sim = wall0, sim0
        self._samples: deque[tuple[float, float]] = deque([(wall0, sim0)])
        self._last_warning = wall0

    @staticmethod
    def _ratio(sim: float, wall: float) -> float:
        return sim / wall if wall > 0 else math.nan

    @property
    def overall(self) -> float:
        return self._ratio(self.sim - self.sim0, self.wall - self.wall0)

    @property
    def recent(self) -> float:
        wall, sim = self._samples[0]
        return self._ratio(self.sim - sim, self.wall - wall)

    def record(self, wall: float, sim: float) -> str | None:
        self.wall, self.sim = wall, sim
        if wall - self._samples[-1][0] >= self.window / 20:
            self._samples.append((wall, sim))
        while len(self._samples) > 1 and self._samples[1][0] <= wall - self.window:
            self._samples.popleft()
        if self.requested is None or wall - self._last_warning < self.warn_every:
            return None
        recent = self.recent
        if not recent < self.warn_below * self.requested:
            return None
        self._last_warning = wall
        return (f"simulated time runs at {recent:.1f}x over the last {self.window:.0f} s "
                f"({self.overall:.1f}x since the start), below the requested x{self.requested:g}: "
                "the machine or a process cannot keep the period")


class CsvLog:
    """A CSV file written a row at a time and flushed every `block` rows (a kill loses at most
    one block). Rows are formatted as they come, never `block` at once: formatting 500 rows in
    one step took 10-35 ms, an overrun of a 2 ms real-time period once per 500 steps. A row of
    numbers (int, float) only, one per column, is formatted by one `%` of a `%r,%r,...\\r\\n`
    template, a third cheaper than `csv.writer.writerow` (issue 15, docs/benchmarks.md "CAN
    lockstep path") and the same text: csv writes a number as its `repr` (`str` of a float is
    its `repr`), never quoted, and ends lines with `\\r\\n`; any other row goes through
    `csv.writer`. The lines of a block are written to the file in one call at its flush."""

    def __init__(self, path: Path | None, columns: tuple[str, ...], block: int = 500) -> None:
        self.block = block
        self._lines: list[str] = []
        self._file = None
        self._width = len(columns)
        self._template = ",".join(["%r"] * len(columns)) + "\r\n"
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("w", newline="", buffering=1 << 16)
            self._text = io.StringIO()
            self._writer = csv.writer(self._text)
            self._file.write(self._line(columns))

    @property
    def enabled(self) -> bool:
        return self._file is not None

    def _line(self, row: tuple) -> str:
        """`row` as csv.writer writes it."""
        if len(row) == self._width and _NUMBERS.issuperset(map(type, row)):
            return self._template % row
        self._writer.writerow(row)
        line = self._text.getvalue()
        self._text.seek(0)
        self._text.truncate()
        return line

    def append(self, row: tuple) -> None:
        if self._file is not None:
            self._lines.append(self._line(row))
            if len(self._lines) >= self.block:
                self.flush()

    def flush(self) -> None:
        if self._file is not None and self._lines:
            self._file.write("".join(self._lines))
            self._lines.clear()
            self._file.flush()


_NUMBERS = frozenset((int, float))  # what the `%r` template writes as csv.writer does (not bool)


@functools.cache
def _bus_seconds(length: int, fd: bool, brs: bool, extended: bool) -> float:
    """Seconds at 1 Mbit/s (both phases) of a frame of that shape (`link.can.busload.frame_bits`:
    worst-case stuffing, the same for any data), computed once per shape: every frame sent is
    counted (issue 15)."""
    from link.can.busload import frame_bits

    return frame_bits(length, fd=fd, brs=fd and brs, extended=extended).seconds(1e6, 1e6)


class CanEndpoint:
    """One node's side of the CAN bus: sends frame lists and decodes what arrives, counting
    frames, bus time at 1 Mbit/s, send failures and rejected frames into `stats`; `faults`
    holds the TX_FAILED / RX_REJECTED bits of the node's status frame. Rejected frames are
    logged at most once per `log_interval` wall seconds: the first one in full, then how many
    were rejected since (a flood of garbage must not become a flood of log)."""

    def __init__(self, bus, profile: str, stats: LoopStats, log: logging.Logger, log_interval: float = 1.0,
                 clock=time.monotonic) -> None:
        from link.can.decoder import Decoder

        self.bus = bus
        self.profile = profile
        self.stats = stats
        self.log = log
        self.decoder = Decoder(profile)
        self.faults = 0
        self.clock = clock
        self._log_rejection = Every(log_interval)
        self._unlogged = 0  # rejected since the last log line

    def send(self, messages) -> bool:
        ok = True
        for msg in messages:
            if self.bus.send(msg) is False:
                from link.can.contract import Fault

                self.stats.send_failures += 1
                self.faults |= Fault.TX_FAILED
                ok = False
            else:
                self.stats.frames_sent += 1
                self.stats.bus_time_1mbit_s += _bus_seconds(len(msg.data), bool(msg.is_fd), bool(msg.bitrate_switch),
                                                            bool(msg.is_extended_id))
        return ok

    def receive(self, timeout: float):
        """The next decoded frame (a snapshot, status or lockstep frame), or None."""
        return self.decode(self.bus.recv(timeout))

    def drain(self, wait: float = 0.0, until=None):
        """Every frame waiting on the bus, decoded (rejected ones and incomplete classic parts
        are skipped, never a reason to stop reading). While `until(frame)` has not yet been
        true, keep waiting up to `wait` seconds in all for more messages."""
        deadline = time.monotonic() + wait
        waiting = wait > 0.0
        while True:
            msg = self.bus.recv(max(0.0, deadline - time.monotonic()) if waiting else 0.0)
            if msg is None:
                return
            frame = self.decode(msg)
            if frame is not None:
                if waiting and until is not None and until(frame):
                    waiting = False
                yield frame

    def decode(self, msg):
        """Decode one received message (None in, None out), counting and reporting rejections."""
        if msg is None:
            return None
        self.stats.frames_received += 1
        frame = self.decoder.feed(msg)
        if self.decoder.rejected_total != self.stats.frames_rejected:
            from link.can.contract import Fault

            self._unlogged += self.decoder.rejected_total - self.stats.frames_rejected
            self.stats.frames_rejected = self.decoder.rejected_total
            self.faults |= Fault.RX_REJECTED
            now = self.clock()
            if self._log_rejection.due(now):
                more = f" (and {self._unlogged - 1} more since the last report)" if self._unlogged > 1 else ""
                self.log.warning("rejected CAN frame: %s%s", self.decoder.last_rejection_detail, more)
                self._unlogged = 0
        return frame

    def rejected_by_reason(self) -> dict[str, int]:
        return {k: v for k, v in self.decoder.rejected.items() if v}
