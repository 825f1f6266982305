"""Real-time benchmarks (`tools.bench`): the machine's timer floor, loop period jitter and overruns of
the 3-process helix at 10x, and the state-to-command round trip."""

from __future__ import annotations

import math
import time
from typing import Any

from tools.bench.can_path import launch_flight
from tools.bench.figures import Figure, make_figure

#: Real-time flights shared by the jitter and round-trip benchmarks:
#: {(runs, speedup, duration, rt_priority): flights}.
_REALTIME: dict[tuple[int, float, float, int], list[dict[str, Any]]] = {}


#: the SCHED_FIFO priority of the second set of real-time flights (`auv-run --rt-priority`)
RT_PRIORITY = 50


def _realtime_flights(runs: int, speedup: float = 10.0, duration: float = 60.0,
                      rt_priority: int = 0) -> list[dict[str, Any]]:
    """Real-time helix flights (`speedup` x real time), flown once for both benchmarks."""
    key = (runs, speedup, duration, rt_priority)
    if key not in _REALTIME:
        _REALTIME[key] = [launch_flight(False, speedup, duration, must_complete=False, rt_priority=rt_priority)
                          for _ in range(runs)]
    return _REALTIME[key]


def _outcomes(flights: list[dict[str, Any]]) -> str:
    bad = [f for f in flights if f["outcome"] != "completed"]
    if not bad:
        return f"{len(flights)} flight(s) completed"
    why = bad[0]["plant"].get("extra", {}).get("diverged") or bad[0]["outcome"]
    return (f"{len(bad)} of {len(flights)} flight(s) did not complete ({bad[0]['outcome']}; "
            f"{bad[0]['autopilot'].get('extra', {}).get('plant_lost_events', '?')} plant-lost events; {why})")


def _paced_probe(interval: float, seconds: float, work: float) -> tuple[list[float], int]:
    """A loop paced like the real-time nodes with `work` s of pure computation after each
    wake-up (no I/O, no other thread): the lateness of every wake-up, and how many iterations the
    machine stretched past `interval` (overruns that no loop with that much work avoids here)."""
    late, overruns = [], 0
    deadline = time.monotonic()
    for _ in range(round(seconds / interval)):
        deadline += interval
        if (delay := deadline - time.monotonic()) > 0:
            time.sleep(delay)
        woke = time.monotonic()
        late.append(woke - deadline)
        now = woke
        while now - woke < work:
            now = time.monotonic()
        overruns += now - woke > interval
    return late, overruns


def _timer_floor(repeats: int, interval: float = 0.002, seconds: float = 6.0, work: float = 3e-4) -> list[Figure]:
    """What the machine itself does to the x10 loops (2 ms) over as long as a flight (6 s), under
    normal scheduling: a sleeper with no work (wake-ups more than one interval late would be
    missed deadlines of any loop, and the worst one), and one with `work` of computation after
    each wake-up, about what the plant and autopilot spend per step (its overruns are the floor
    under theirs: this VM's hypervisor stops a running vCPU for milliseconds now and then)."""
    stalls, worst, floor = [], [], []
    for _ in range(repeats):
        late, _ = _paced_probe(interval, seconds, 0.0)
        stalls.append(sum(lateness > interval for lateness in late))
        worst.append(max(late))
        floor.append(_paced_probe(interval, seconds, work)[1])
    note = f"{seconds:g} s of {1 / interval:g} Hz wake-ups; the floor under the figures below"
    return [make_figure("machine timer: wake-ups > 2 ms late", "count", stalls, 1.0, "", f"no work; {note}"),
            make_figure("machine timer: latest wake-up", "ms", worst, 1e3, "", f"no work; {note}"),
            make_figure(f"machine timer: overruns of {work * 1e3:g} ms of computation", "count", floor, 1.0, "",
                    f"no I/O, no other thread; {note}")]


def bench_realtime_jitter(repeats: int) -> list[Figure]:
    """Loop period of the autopilot and plant processes flying the 60 s helix in real time at
    10x (nominal period 20 ms / 10 = 2 ms): p50, p99, max, |jitter| p99, work per step, overruns
    and missed deadlines per flight, and the autopilot's plant-lost events (commands it replaced by zero
    forces); under normal scheduling, then with hub, plant and autopilot under SCHED_FIFO
    RT_PRIORITY (where the machine permits it)."""
    figures = _timer_floor(max(1, repeats // 7))
    for priority in (0, RT_PRIORITY):
        flights = _realtime_flights(max(1, repeats // 3), rt_priority=priority)
        applied = {f[role].get("rt_priority", 0) for f in flights for role in ("autopilot", "plant")}
        if priority and applied != {priority}:
            figures.append(Figure(f"real-time x10 FIFO {priority}", "", math.nan, math.nan, math.nan, 0, "",
                                  "SCHED_FIFO not permitted here (needs root or CAP_SYS_NICE)"))
            continue
        name = f"real-time x10{f' FIFO {priority}' if priority else ''}"
        note = _outcomes(flights)
        for role in ("autopilot", "plant"):
            for key, label in (("period_p50_ms", "p50"), ("period_p99_ms", "p99"), ("period_max_ms", "max"),
                               ("jitter_p99_ms", "|jitter| p99")):
                figures.append(make_figure(f"{name} {role} period {label}", "ms", [f[role][key] for f in flights],
                                       1.0, "nominal 2 ms" if label != "|jitter| p99" else "", note))
            for key, label in (("work_p50_ms", "work per step p50"), ("work_p99_ms", "work per step p99")):
                samples = [f[role].get(key, math.nan) for f in flights]
                figures.append(make_figure(f"{name} {role} {label}", "ms", samples, 1.0, "< 2 ms (the period)", note))
            for key, label in (("overruns", "overruns"), ("missed_deadlines", "missed deadlines")):
                figures.append(make_figure(f"{name} {role} {label}", "count", [f[role][key] for f in flights],
                                       1.0, "0", f"of {flights[0][role]['steps']} steps; {note}"))
        figures.append(make_figure(f"{name} plant-lost events", "count",
                               [f["autopilot"].get("extra", {}).get("plant_lost_events", math.nan) for f in flights],
                               1.0, "0", note))
    return figures


def bench_can_round_trip(repeats: int) -> list[Figure]:
    """State frame sent by the plant to command frame received back (the plant's measure), in the
    real-time x10 helix flight over the CAN hub: p50 and p99."""
    flights = _realtime_flights(max(1, repeats // 3))
    note = _outcomes(flights)
    return [make_figure(f"CAN round trip state->command {label}", "ms",
                    [f["plant"]["extra"][key] for f in flights], 1.0, "< 2 ms (period at x10)", note)
            for key, label in (("round_trip_p50_ms", "p50"), ("round_trip_p99_ms", "p99"))]
