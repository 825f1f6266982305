"""Fixed-rate pacing and loop statistics shared by the autopilot and plant processes."""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path


def percentile(values: list[float], q: float) -> float:
    """The q-quantile (0..1) of `values` by nearest rank; NaN when empty."""
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))]


class Pacer:
    """Wall-clock pacing of a loop at `period` / `speedup` seconds per iteration.

    `wait()` sleeps until the next deadline and returns the wake-up time; an iteration that ends
    after its next deadline is an overrun: the missed deadlines are skipped, not caught up.
    Periods between wake-ups are kept for the jitter figures (bounded to `keep` samples).
    """

    def __init__(self, period: float, speedup: float = 1.0, clock=time.monotonic, keep: int = 200_000) -> None:
        if not period > 0 or not speedup > 0:
            raise ValueError(f"period and speedup must be > 0, got {period}, {speedup}")
        self.interval = period / speedup
        self.clock = clock
        self.next = clock()
        self.last_wake: float | None = None
        self.periods: list[float] = []
        self.overruns = 0
        self.keep = keep

    def wait(self) -> float:
        now = self.clock()
        if now > self.next + self.interval:
            missed = int((now - self.next) / self.interval)
            self.overruns += 1
            self.next += missed * self.interval
        delay = self.next - now
        if delay > 0:
            time.sleep(delay)
        wake = self.clock()
        if self.last_wake is not None and len(self.periods) < self.keep:
            self.periods.append(wake - self.last_wake)
        self.last_wake = wake
        self.next += self.interval
        return wake


@dataclass
class LoopStats:
    """Figures a process reports at exit (written as JSON beside its log)."""

    role: str
    mode: str
    steps: int = 0
    overruns: int = 0
    period_p50_ms: float = float("nan")
    period_p99_ms: float = float("nan")
    period_max_ms: float = float("nan")
    jitter_p99_ms: float = float("nan")
    frames_sent: int = 0
    frames_received: int = 0
    frames_rejected: int = 0
    bus_time_1mbit_s: float = 0.0
    send_failures: int = 0
    wall_time_s: float = 0.0
    sim_time_s: float = 0.0
    extra: dict | None = None

    def add_periods(self, periods: list[float], nominal: float) -> None:
        if periods:
            self.period_p50_ms = statistics.median(periods) * 1e3
            self.period_p99_ms = percentile(periods, 0.99) * 1e3
            self.period_max_ms = max(periods) * 1e3
            self.jitter_p99_ms = percentile([abs(p - nominal) for p in periods], 0.99) * 1e3

    def write(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(asdict(self), indent=2, default=float))
        tmp.replace(path)
