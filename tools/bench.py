"""`auv-bench`: speed figures of the project, printed as a table and written to JSON (and Markdown).

Each benchmark is repeated; the median and the spread (min..max) over the repeats are reported
with a description of the machine. Figures, not pass/fail: targets are listed beside them.
`--only NAME` runs a subset; `--json PATH` writes the results (default runs/benchmarks.json);
`--markdown PATH` writes them as a Markdown page (docs/benchmarks.md); `--from-json PATH`
renders an earlier JSON again without running anything.

Benchmarks (BENCHMARKS, in order):
- control, plant, helix: one control step (single and double input), one RK4 plant step, the
  300 s helix in-process;
- batch: the helix flown by 1,000 vehicles at once (`tools.simulate`, `vehicles=1000`), in vehicle-seconds per
  wall-second on one core;
- sweep: 1,000 short line runs (`tools.sweep`) on a local Dask cluster of 1 and of 2 workers;
- lockstep, jitter, roundtrip: the 3-process helix over CAN (`tools.launch`) in lockstep, and in
  real time at 10x (loop period percentiles, overruns, state-to-command round trip);
- mission, telemetry: a 100-item MAVLink mission upload over UDP loopback
  (`autopilot.mavlink_vehicle`) and the per-step cost of Rerun telemetry (`link.rerun_telemetry`).
A benchmark whose module cannot be imported here is skipped with the reason; one that raises is
reported as failed (exit status 1) and the others still run.

Calibration units: absolute figures move by a factor of about 5 between machines of one kind (and
with the other load on a shared one), so every run also times a fixed pure-Python workload,
CALIBRATION_WORKLOAD (`sum(range(1000))`), the way `python3 -m timeit` does (the best of 5
repeats of an auto-ranged loop), before the first benchmark, between benchmarks and after the
last. The figures of a benchmark are reported in the mean of the timings just before and just
after it (the load of a shared machine changes during a run), 1 cal, next to their absolute
values (`calibrated`, `cal_us`): a time in cal (multiples of the workload's time), a rate per cal
(what gets done in the time of one workload), a count or ratio unchanged (no time in it). The
median of all the timings is the run's unit as a whole.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
import timeit
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from autopilot.control import DOUBLE_INPUT, SINGLE_INPUT, Controller
from autopilot.kernel.runtime import CommandParser
from link.wire import Wrench
from plant.plant import Plant
from tools.cases import helix_case
from tools.simulate import simulate


@dataclass(frozen=True)
class Figure:
    name: str
    unit: str
    median: float
    low: float
    high: float
    repeats: int
    target: str = ""
    note: str = ""
    cal_median: float | None = None  # the figure in calibration units (`calibrated`), if it has a time in it
    cal_low: float | None = None
    cal_high: float | None = None
    cal_unit: str = ""
    cal_us: float | None = None  # the calibration unit these cal figures are in [us]


CALIBRATION_WORKLOAD = "sum(range(1000))"
"""The fixed pure-Python workload whose time is the calibration unit (1 cal) of a run."""

#: how each unit converts to calibration units: (factor to seconds, exponent of time, unit in cal).
#: A time (exponent 1) is divided by the unit, a rate (exponent -1) multiplied by it.
CALIBRATED_UNITS: dict[str, tuple[float, int, str]] = {
    "us": (1e-6, 1, "cal"),
    "ms": (1e-3, 1, "cal"),
    "s": (1.0, 1, "cal"),
    "veh-s/s": (1.0, -1, "veh-s/cal"),
    "runs/s": (1.0, -1, "runs/cal"),
    "x real": (1.0, -1, "sim-s/cal"),
}


_CALIBRATION_LOOPS: list[int] = []  # the loop count auto-ranged by the first calibration of the process


def calibration_seconds(repeats: int = 5) -> float:
    """Seconds of one CALIBRATION_WORKLOAD, timed as `python3 -m timeit` does: a loop count
    auto-ranged to >= 0.2 s (once per process; later calibrations reuse it), the best of
    `repeats` loops."""
    timer = timeit.Timer(CALIBRATION_WORKLOAD)
    if not _CALIBRATION_LOOPS:
        _CALIBRATION_LOOPS.append(timer.autorange()[0])
    number = _CALIBRATION_LOOPS[0]
    return min(timer.repeat(repeats, number)) / number


def calibrated(figure: Figure, unit_s: float) -> Figure:
    """`figure` with its value in calibration units of `unit_s` seconds (unchanged for a count
    or a ratio, whose units have no time in them)."""
    if figure.unit not in CALIBRATED_UNITS or not unit_s > 0:
        return figure
    to_seconds, exponent, unit = CALIBRATED_UNITS[figure.unit]
    scale = (to_seconds / unit_s) ** exponent
    return replace(figure, cal_median=figure.median * scale, cal_low=figure.low * scale,
                   cal_high=figure.high * scale, cal_unit=unit, cal_us=unit_s * 1e6)


class BenchmarkSkipped(Exception):
    """A benchmark cannot run on this installation; the message says why and what to do."""


def require(module: str, purpose: str) -> ModuleType:
    """Import `module` for a benchmark, or skip it naming the module and what it is for."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise BenchmarkSkipped(f"needs {module} ({purpose}), which does not import here: {exc}") from None


def _timed_per_call(fn: Callable[[], object], calls: int, repeats: int) -> list[float]:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls)
    return samples


def _figure(name: str, unit: str, samples: list[float], scale: float, target: str = "", note: str = "") -> Figure:
    values = [math.nan if s is None else s * scale for s in samples]  # stats files write null for NaN
    return Figure(name, unit, statistics.median(values), min(values), max(values), len(values), target, note)


def bench_control_step(repeats: int) -> list[Figure]:
    """One control step: guidance + three fuzzy channels + law, on a helix-like state."""
    figures = []
    for kind, target in ((SINGLE_INPUT, "<= 0.5 cal (issue 15: half of 1.0 cal)"), (DOUBLE_INPUT, "")):
        case = helix_case()
        ctl = Controller(case.path, controller=kind)
        state = case.initial
        ctl.step(state)
        samples = _timed_per_call(lambda ctl=ctl, state=state: ctl.step(state), 5000, repeats)
        figures.append(_figure(f"control step ({kind}-input)", "us", samples, 1e6, target))
    return figures


def bench_plant_step(repeats: int) -> list[Figure]:
    """One RK4 step of eqs (1)-(2) with disturbance, 0.01 s."""
    case = helix_case()
    plant = Plant(case.initial, profile=case.profile)
    wrench = Wrench(120.0, 10.0, -5.0)
    samples = _timed_per_call(lambda: plant.advance(wrench, 0.01), 5000, repeats)
    return [_figure("plant RK4 step", "us", samples, 1e6)]


def bench_helix_inprocess(repeats: int) -> list[Figure]:
    """The 300 s helix at 0.02 s control period, RK4 at 0.01 s, recording every step."""
    samples = []
    for _ in range(max(1, repeats // 2)):
        t0 = time.perf_counter()
        simulate(helix_case())
        samples.append(time.perf_counter() - t0)
    return [_figure("in-process 300 s helix", "s", samples, 1.0, "<= 2 s")]


def bench_batch_helix(repeats: int, vehicles: int = 1000, duration: float = 60.0) -> list[Figure]:
    """The paper helix flown by `vehicles` vehicles at once for `duration` simulated seconds, each
    vehicle with its own sigma and lambda (as in a sweep): vehicle-seconds per wall-second. The
    batch is one process doing element-wise numpy, so this is also the figure per core. Each
    round also flies one vehicle in-process (`tools.simulate`, recording every step, as
    `in-process 300 s helix`) for as long, and the ratio of the two throughputs is reported:
    both are measured in the same round, so the machine's load cancels out of it."""
    from tools.simulate import batch_gains

    gains = batch_gains(vehicles, sigma=np.linspace(-0.15, 0.15, vehicles), lam=np.linspace(0.5, 1.5, vehicles))
    samples, single, ratio = [], [], []
    for _ in range(max(1, repeats // 3)):
        t0 = time.perf_counter()
        simulate(helix_case(), gains, duration=duration, vehicles=vehicles)
        samples.append(vehicles * duration / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        simulate(helix_case(), duration=duration)
        single.append(duration / (time.perf_counter() - t0))
        ratio.append(samples[-1] / single[-1])
    note = f"{duration:g} s of the helix per vehicle, 1 process (1 core)"
    return [_figure(f"batch helix, {vehicles} vehicles", "veh-s/s", samples, 1.0, ">= 5000 per core", note),
            _figure("in-process helix, 1 vehicle", "veh-s/s", single, 1.0, "", note),
            _figure(f"batch helix, {vehicles} vehicles vs 1 in-process", "x", ratio, 1.0,
                    ">= 50 per core (issue 15)", "throughput ratio, same round")]


def _sweep_plan(runs: int, duration: float) -> tuple[Any, Any]:
    from tools.sweep import SweepSettings, plan_grid

    lambdas = max(1, round(math.sqrt(runs / 1.6)))
    sigmas = math.ceil(runs / lambdas)
    settings = SweepSettings("line", duration=duration)
    plan = plan_grid([("FUZ_SIGMA", tuple(np.linspace(-0.15, 0.15, sigmas))),
                      ("FUZ_LAMBDA", tuple(np.linspace(0.3, 2.0, lambdas)))], settings)
    return plan, settings


def bench_sweep_scaling(repeats: int, runs: int = 1000, duration: float = 62.0, chunk: int = 125,
                        workers: tuple[int, ...] = (1, 2)) -> list[Figure]:
    """A sweep of >= `runs` line runs of `duration` s (criteria after the disturbance ends at
    60 s) over sigma x lambda, in chunks of `chunk` vehicles, on local Dask clusters (127.0.0.1)
    of each worker count: runs per wall-second (cluster start-up and worker imports excluded),
    and the scaling of the largest worker count over the smallest. The clusters are started
    together and the sweeps alternate between them (repeats // 7 rounds: one at the default 7
    repeats, the sweeps being the longest part of `auv-bench`), so a change of the machine's other
    load while the benchmark runs biases no worker count."""
    require("distributed", "the Dask cluster")
    from contextlib import ExitStack

    from tools.sweep import dask_client, run_sweep

    plan, settings = _sweep_plan(runs, duration)
    samples: dict[int, list[float]] = {n: [] for n in workers}
    walls: dict[int, list[float]] = {n: [] for n in workers}
    chunks = 0
    with ExitStack() as stack:
        clients = {n: stack.enter_context(dask_client(workers=n)) for n in workers}
        for client in clients.values():
            client.run(importlib.import_module, "tools.sweep")  # imports done before the clock starts
        for _ in range(max(1, repeats // 7)):
            for n, client in clients.items():
                result = run_sweep(client, plan, settings, chunk_size=chunk, progress=False)
                if result.missing or result.errors:
                    raise RuntimeError(f"sweep lost runs {result.missing[:5]}: {result.errors[:1]}")
                samples[n].append(len(result.table) / result.wall_s)
                walls[n].append(result.wall_s)
                chunks = result.chunks
    figures = [_figure(f"sweep {len(plan.runs)} line runs, {n} worker{'s' * (n > 1)}", "runs/s", samples[n], 1.0,
                       "", f"{duration:g} s runs, {chunks} chunks of {chunk}, wall {statistics.median(walls[n]):.1f} s")
               for n in workers]
    if len(workers) > 1:
        lo, hi = min(workers), max(workers)
        ratio = [b / a for a, b in zip(samples[lo], samples[hi])]
        figures.append(_figure(f"sweep scaling {hi} vs {lo} workers", "x", ratio, 1.0, f"{hi / lo:g} (ideal)",
                               f"{os.cpu_count()} cores; other load on the machine lowers it"))
    return figures


def _launch(lockstep: bool, speedup: float, duration: float, must_complete: bool = True,
            rt_priority: int = 0, no_rerun: bool = False) -> dict[str, Any]:
    """One 3-process helix flight (hub, plant, autopilot) over CAN with tools.launch:
    {"autopilot": stats, "plant": stats, "wall_s": launch wall time, "outcome": ...}.

    A flight that does not complete raises, unless `must_complete` is False and both processes
    wrote their stats (a real-time flight disturbed by the machine still measured its loop)."""
    launch = require("tools.launch", "the 3-process launcher")
    require("link.can.bus", "the CAN link of the processes")
    timeout = 30.0 + 3.0 * duration / (1.0 if lockstep else speedup)
    with tempfile.TemporaryDirectory(prefix="auv-bench-") as tmp:
        run_dir = Path(tmp)
        result = launch.run(argparse.Namespace(
            scenario="helix", run_dir=run_dir, lockstep=lockstep, speedup=speedup, duration=duration,
            can_fd=True, can_channel=None, log_level="WARNING", timeout=timeout, autopilot_arg=[],
            rt_priority=rt_priority, no_rerun=no_rerun))
        paths = {role: run_dir / f"{role}_stats.json" for role in ("autopilot", "plant")}
        if (must_complete and result["outcome"] != "completed") or not all(p.exists() for p in paths.values()):
            logs = {p.name: p.read_text()[-400:] for p in run_dir.glob("*.log")}
            raise RuntimeError(f"helix flight {result['outcome']}; log tails: {logs}")
        flight = {role: json.loads(p.read_text()) for role, p in paths.items()}
    return {**flight, "wall_s": float(result["wall_s"]), "outcome": result["outcome"]}


def bench_lockstep_can(repeats: int, duration: float = 60.0) -> list[Figure]:
    """The helix for `duration` s as 3 processes in lockstep over CAN (tools.launch, as `auv-run`
    flies it: Rerun recording and CSVs on): simulated seconds per wall-second of the autopilot
    loop, the wall time per step, and the wall time of the whole launch."""
    flights = [_launch(True, 1.0, duration) for _ in range(max(1, repeats // 3))]
    frames = flights[0]["autopilot"]["frames_sent"]
    note = f"{duration:g} s helix, CAN FD via the embedded hub, {frames} frames sent by the autopilot"
    return [_figure("lockstep helix over CAN, speed", "x real",
                    [f["autopilot"]["sim_time_s"] / f["autopilot"]["wall_time_s"] for f in flights], 1.0,
                    ">= 50 (issue 15)", note),
            _figure("lockstep helix over CAN, wall time per step", "us",
                    [f["autopilot"]["wall_time_s"] / max(1, f["autopilot"]["steps"]) for f in flights], 1e6,
                    "<= 400 us (50 x real at 20 ms)", "as above"),
            _figure(f"lockstep helix over CAN, {duration:g} s launch", "s", [f["wall_s"] for f in flights], 1.0, "",
                    "hub + plant + autopilot, start to stop"),
            *(_figure(f"lockstep helix over CAN, {role} CPU per step", "us",
                      [f[role]["extra"]["loop_cpu_s"] / max(1, f[role]["steps"]) for f in flights], 1e6, "",
                      "the process's CPU time (every thread: Rerun's too) over its loop, per step")
              for role in ("plant", "autopilot") if "loop_cpu_s" in (flights[0][role].get("extra") or {}))]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process `pid` so far (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return math.nan
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _echo_client(url: str, answer_bytes: int) -> None:
    """The far end of the transport probe (its own process): answer every frame with one frame
    of `answer_bytes` bytes, as the autopilot answers a state with a command, until id 0x7FF."""
    import can

    from link.can.bus import open_bus

    bus = open_bus("remote", url, fd=True)
    reply = can.Message(arbitration_id=0x101, data=bytes(answer_bytes), is_fd=True, bitrate_switch=True,
                        is_extended_id=False)
    try:
        bus.wait_connected(10.0)
        while (msg := bus.recv(10.0)) is not None and msg.arbitration_id != 0x7FF:
            bus.send(reply)
    finally:
        bus.shutdown()


def _transport_probe(round_trips: int) -> dict[str, float]:
    """Round trips of a 64-byte FD frame (a NavigationState's size) answered by a 32-byte one (an
    ActuatorCommand's) through a hub process, between this process and an echo process, both
    python-can `remote` clients opened as the nodes open theirs (`link.can.bus.open_bus`), with no
    encoding and no work at either end: the wall time per round trip, and the CPU time the hub and
    the echo process spend per round trip (each round trip is two frames relayed by the hub)."""
    import can

    from link.can.bus import open_bus
    launch = require("tools.launch", "the hub process")
    with tempfile.TemporaryDirectory(prefix="auv-bench-can-") as tmp:
        fleet = launch.Fleet(Path(tmp))
        try:
            url = launch.start_hub(fleet)
            echo = fleet.start("echo", ["-c", f"from tools.bench import _echo_client; _echo_client({url!r}, 32)"])
            bus = open_bus("remote", url, fd=True)
            try:
                bus.wait_connected(10.0)
                state = can.Message(arbitration_id=0x100, data=bytes(64), is_fd=True, bitrate_switch=True,
                                    is_extended_id=False)
                answered = 0
                deadline = time.monotonic() + 20.0
                while answered < 50 and time.monotonic() < deadline:  # the echo client is up and answering
                    bus.send(state)
                    answered += bus.recv(0.2) is not None
                hub_pid = fleet.children[0].pid
                cpu0 = (_cpu_seconds(hub_pid), _cpu_seconds(echo.pid), time.process_time())
                t0 = time.perf_counter()
                for _ in range(round_trips):
                    bus.send(state)
                    if bus.recv(5.0) is None:
                        raise RuntimeError("the echo client stopped answering through the hub")
                wall = (time.perf_counter() - t0) / round_trips
                cpu1 = (_cpu_seconds(hub_pid), _cpu_seconds(echo.pid), time.process_time())
                bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))
            finally:
                bus.shutdown()
            echo.proc.wait(10.0)
        finally:
            fleet.stop()
    hub, far, near = ((b - a) / round_trips for a, b in zip(cpu0, cpu1))
    return {"wall": wall, "hub_cpu": hub, "echo_cpu": far, "near_cpu": near}


def _node_costs(calls: int = 2000) -> dict[str, float]:
    """In-process seconds of what the nodes do on the lockstep path per step, each timed alone
    (best of 5 loops): the CAN contract's cantools encoding and decoding of each frame, the
    python-can-remote client's websocket send of each frame (masking included) and read of it,
    the plant's step (RK4 over one control period + the checks before publishing) and the
    autopilot's control step."""
    import socket

    from can_remote.protocol import RemoteProtocolBase

    from link.can.bus import client_websocket
    from link.can.contract import Decoder, clamp_actuator, encode_actuator, encode_state
    from link.can.hub import hub_websocket
    from plant.node import invalid_state, published_values

    def best(fn: Callable[[], object], n: int = calls) -> float:
        return min(timeit.repeat(fn, number=n, repeat=5)) / n

    case = helix_case()
    values = published_values(case.initial)
    state_frame = encode_state("fd", 7, 0.14, values)[0]
    command_frame = encode_actuator("fd", 7, 0.14, 120.0, 10.0, -5.0, flags=5)[0]
    decoder = Decoder("fd")
    near, far = socket.socketpair()
    try:  # the websockets of both hops as the project opens them (link.can.bus, link.can.hub)
        client = RemoteProtocolBase(client_websocket(near))
        hub_side = RemoteProtocolBase(hub_websocket(far))
        ws_client = best(lambda: (client.send_msg(state_frame), hub_side.recv(1.0)))
        ws_server = best(lambda: (hub_side.send_msg(state_frame), client.recv(1.0)))
    finally:
        near.close()
        far.close()
    plant = Plant(case.initial, profile=case.profile)
    wrench = Wrench(120.0, 10.0, -5.0)
    ctl = Controller(case.path)
    ctl.step(case.initial)
    return {
        "encode_state": best(lambda: encode_state("fd", 7, 0.14, values)),
        "decode_state": best(lambda: decoder.feed(state_frame)),
        "encode_command": best(lambda: (clamp_actuator("fd", 120.0, 10.0, -5.0),
                                        encode_actuator("fd", 7, 0.14, 120.0, 10.0, -5.0, flags=5))),
        "decode_command": best(lambda: decoder.feed(command_frame)),
        "ws_client_frame": ws_client,
        "ws_hub_frame": ws_server,
        "plant_step": best(lambda: (plant.advance(wrench, 0.02), invalid_state(plant.state)), 200),
        "control_step": best(lambda: ctl.step(case.initial)),
    }


def bench_can_path(repeats: int, round_trips: int = 2000, duration: float = 20.0) -> list[Figure]:
    """Where the time of one lockstep step over CAN goes (docs/benchmarks.md, "CAN lockstep
    path"): the transport alone (a round trip through the hub process with no work at either
    end, and the CPU the hub spends per round trip), the in-process cost of each piece of node
    work on the path (`_node_costs`), and the lockstep helix flown without the Rerun recording
    (its difference to `lockstep helix over CAN` is what the recording costs per step)."""
    rounds = max(1, repeats // 3)
    probes = [_transport_probe(round_trips) for _ in range(rounds)]
    costs = [_node_costs() for _ in range(rounds)]
    quiet = [_launch(True, 1.0, duration, no_rerun=True) for _ in range(rounds)]
    note = f"{round_trips} round trips 64 B -> 32 B FD through the hub process, no work at either end"
    figures = [
        _figure("CAN path: transport round trip", "us", [p["wall"] for p in probes], 1e6, "", note),
        _figure("CAN path: hub CPU per round trip", "us", [p["hub_cpu"] for p in probes], 1e6, "",
                "2 frames relayed; /proc CPU time of the hub process"),
        _figure("CAN path: each client's CPU per round trip", "us",
                [0.5 * (p["echo_cpu"] + p["near_cpu"]) for p in probes], 1e6, "",
                "python-can remote client: 1 frame sent, 1 received, no work"),
    ]
    labels = {
        "encode_state": "plant: encode NavigationState (cantools)",
        "decode_state": "autopilot: decode NavigationState (cantools)",
        "encode_command": "autopilot: clamp + encode ActuatorCommand (cantools)",
        "decode_command": "plant: decode ActuatorCommand (cantools)",
        "ws_client_frame": "websocket client -> hub: send 64 B (masked) + read",
        "ws_hub_frame": "websocket hub -> client: send 64 B + read",
        "plant_step": "plant: RK4 over 20 ms + state checks",
        "control_step": "autopilot: control step",
    }
    figures += [_figure(f"CAN path: {label}", "us", [c[key] for c in costs], 1e6, "",
                        "in-process, each alone, best of 5 loops") for key, label in labels.items()]
    figures.append(_figure("CAN path: lockstep wall time per step, no Rerun", "us",
                           [f["autopilot"]["wall_time_s"] / max(1, f["autopilot"]["steps"]) for f in quiet], 1e6,
                           "", f"{duration:g} s helix, --no-rerun (CSVs on)"))
    return figures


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
        _REALTIME[key] = [_launch(False, speedup, duration, must_complete=False, rt_priority=rt_priority)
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
    return [_figure("machine timer: wake-ups > 2 ms late", "count", stalls, 1.0, "", f"no work; {note}"),
            _figure("machine timer: latest wake-up", "ms", worst, 1e3, "", f"no work; {note}"),
            _figure(f"machine timer: overruns of {work * 1e3:g} ms of computation", "count", floor, 1.0, "",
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
                figures.append(_figure(f"{name} {role} period {label}", "ms", [f[role][key] for f in flights],
                                       1.0, "nominal 2 ms" if label != "|jitter| p99" else "", note))
            for key, label in (("work_p50_ms", "work per step p50"), ("work_p99_ms", "work per step p99")):
                figures.append(_figure(f"{name} {role} {label}", "ms", [f[role].get(key, math.nan) for f in flights],
                                       1.0, "< 2 ms (the period)", note))
            for key, label in (("overruns", "overruns"), ("missed_deadlines", "missed deadlines")):
                figures.append(_figure(f"{name} {role} {label}", "count", [f[role][key] for f in flights],
                                       1.0, "0", f"of {flights[0][role]['steps']} steps; {note}"))
        figures.append(_figure(f"{name} plant-lost events", "count",
                               [f["autopilot"].get("extra", {}).get("plant_lost_events", math.nan) for f in flights],
                               1.0, "0", note))
    return figures


def bench_can_round_trip(repeats: int) -> list[Figure]:
    """State frame sent by the plant to command frame received back (the plant's measure), in the
    real-time x10 helix flight over the CAN hub: p50 and p99."""
    flights = _realtime_flights(max(1, repeats // 3))
    note = _outcomes(flights)
    return [_figure(f"CAN round trip state->command {label}", "ms",
                    [f["plant"]["extra"][key] for f in flights], 1.0, "< 2 ms (period at x10)", note)
            for key, label in (("round_trip_p50_ms", "p50"), ("round_trip_p99_ms", "p99"))]


def _mission_items(mavlink: Any, home: Any, ned_to_geodetic: Callable, count: int) -> list[Any]:
    items = []
    for seq in range(count):
        lat, lon = ned_to_geodetic(10.0 * seq, 5.0 * (seq % 2), home)
        items.append(mavlink.MAVLink_mission_item_int_message(
            1, 1, seq, 3, 16, int(seq == 0), 1, 0.0, 2.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7),
            -10.0 - 0.5 * seq, 0))
    return items


def bench_mission_upload(repeats: int, count: int = 100) -> list[Figure]:
    """A `count`-item mission uploaded the way MAVSDK does it (one MISSION_ITEM_INT per
    MISSION_REQUEST_INT) over UDP loopback to a MavlinkVehicle polled by its own thread, as
    the control loop would: wall time from MISSION_COUNT to MISSION_ACK (persistence included)."""
    import threading

    vehicle_mod = require("autopilot.mavlink_vehicle", "the MAVLink vehicle")
    mission_mod = require("autopilot.mission", "mission items")
    mavutil = require("pymavlink.mavutil", "the ground-station side")
    mavlink = require("pymavlink.dialects.v20.ardupilotmega", "MAVLink 2 messages")
    home = mission_mod.Home(43.0, 5.0, 0.0)
    items = _mission_items(mavlink, home, mission_mod.ned_to_geodetic, count)
    samples = []
    for _ in range(max(1, repeats // 2)):
        with tempfile.TemporaryDirectory(prefix="auv-bench-mission-") as tmp:
            vehicle = vehicle_mod.MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=Path(tmp), home=home)
            stop = threading.Event()

            def poll(vehicle: Any = vehicle, stop: threading.Event = stop) -> None:
                while not stop.is_set():
                    vehicle.poll(wait=0.005)

            thread = threading.Thread(target=poll, daemon=True)
            thread.start()
            gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{vehicle.local_addresses[0][1]}",
                                             source_system=255, source_component=190)
            try:
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5.0) is None:
                    raise RuntimeError("the MAVLink vehicle sent no HEARTBEAT within 5 s")
                t0 = time.perf_counter()
                gcs.mav.mission_count_send(1, 1, count, 0)
                while True:
                    msg = gcs.recv_match(type=["MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=5.0)
                    if msg is None:
                        raise RuntimeError("mission upload stalled: no MISSION_REQUEST_INT or ACK within 5 s")
                    if msg.get_type() == "MISSION_ACK":
                        break
                    gcs.mav.send(items[msg.seq])
                samples.append(time.perf_counter() - t0)
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise RuntimeError(f"the vehicle refused the {count}-item mission: MISSION_ACK type {msg.type}")
            finally:
                stop.set()
                thread.join(5.0)
                gcs.close()
                vehicle.close()
    return [_figure(f"MAVLink {count}-item mission upload", "s", samples, 1.0, "< 5 s",
                    "UDP loopback, vehicle polled at up to 200 Hz, mission persisted before the ACK")]


def bench_telemetry_step(repeats: int, steps: int = 1000) -> list[Figure]:
    """Rerun telemetry of one control step (autopilot_step + plant_step, role "inprocess", to an
    .rrd file): what the control loop pays with the background sender, and the whole cost with
    the batches built and sent inline (threaded=False)."""
    tel_mod = require("link.rerun_telemetry", "Rerun telemetry")
    require("rerun", "the Rerun SDK")
    case = helix_case()
    ctl = Controller(case.path)
    plant = Plant(case.initial, profile=case.profile)
    samples = []
    for k in range(steps):
        s = plant.state
        out = ctl.step(s)
        samples.append((k * 0.02, s, out, plant.disturbance(k * 0.02)))
        plant.advance(out.wrench, 0.02)
    caller, total = [], []
    for _ in range(max(1, repeats // 3)):
        for threaded, sink in ((True, caller), (False, total)):
            with tempfile.TemporaryDirectory(prefix="auv-bench-rerun-") as tmp:
                tel = tel_mod.RerunTelemetry(role="inprocess", rrd_path=Path(tmp) / "bench.rrd", threaded=threaded)
                tel.log_path(case.path)
                t0 = time.perf_counter()
                for t, s, out, tau_e in samples:
                    tel.autopilot_step(t, out, 4.5, s)
                    tel.plant_step(t, s, out.wrench, tau_e)
                sink.append((time.perf_counter() - t0) / steps)
                tel.close()
    return [_figure("telemetry per step, caller side", "us", caller, 1e6, "", "background sender, flush every 50"),
            _figure("telemetry per step, sending inline", "us", total, 1e6, "", "threaded=False: all the work")]


BENCHMARKS: dict[str, Callable[[int], list[Figure]]] = {
    "control": bench_control_step,
    "plant": bench_plant_step,
    "helix": bench_helix_inprocess,
    "batch": bench_batch_helix,
    "sweep": bench_sweep_scaling,
    "lockstep": bench_lockstep_can,
    "canpath": bench_can_path,
    "jitter": bench_realtime_jitter,
    "roundtrip": bench_can_round_trip,
    "mission": bench_mission_upload,
    "telemetry": bench_telemetry_step,
}


def machine() -> dict[str, object]:
    info: dict[str, object] = {
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
        "numpy": np.__version__,
    }
    try:
        models = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")]
        if models:
            info["cpu_model"] = models[0]
    except OSError:
        pass
    try:
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        pass
    return info


def run_benchmarks(names: list[str], repeats: int) -> dict[str, Any]:
    """Run the named benchmarks; the report JSON holds the machine, the figures, and the
    benchmarks skipped (with the reason) or failed (with the error)."""
    figures: list[Figure] = []
    skipped: list[dict[str, str]] = []
    failed: list[dict[str, str]] = []
    load_start = machine().get("load_average")
    started = time.monotonic()
    calibrations = [calibration_seconds()]
    seconds: dict[str, float] = {}
    units: dict[str, float] = {}  # figure name -> the calibration of its benchmark
    for name in names:
        t0 = time.monotonic()
        group: list[Figure] = []
        try:
            group = BENCHMARKS[name](repeats)
        except BenchmarkSkipped as exc:
            skipped.append({"benchmark": name, "reason": str(exc)})
        except Exception as exc:  # report it and carry on with the others
            failed.append({"benchmark": name, "error": f"{type(exc).__name__}: {exc}"})
        seconds[name] = round(time.monotonic() - t0, 2)
        calibrations.append(calibration_seconds())
        figures.extend(group)
        # the load of a shared machine changes during a run: each benchmark's figures are in the
        # mean of the timings just before and just after it
        units.update({f.name: 0.5 * (calibrations[-2] + calibrations[-1]) for f in group})
    unit = statistics.median(calibrations)
    figures = [calibrated(f, units.get(f.name, unit)) for f in figures]
    info = machine()
    info["load_average_at_start"] = load_start  # other work on the machine skews the figures
    info["load_average_at_end"] = info.pop("load_average", None)
    calibration = {"workload": CALIBRATION_WORKLOAD, "unit_us": unit * 1e6,
                   "samples_us": [round(c * 1e6, 3) for c in calibrations]}
    return {"machine": info, "repeats": repeats, "date": time.strftime("%Y-%m-%d %H:%M:%S %z"),
            "calibration": calibration, "wall_s": round(time.monotonic() - started, 1), "benchmark_s": seconds,
            "figures": [asdict(f) for f in figures], "skipped": skipped, "failed": failed}


def _cal(value: float | None) -> str:
    return "" if value is None else f"{value:.4g}"


def format_table(figures: list[Figure]) -> str:
    lines = [f"{'benchmark':<44}{'median':>12}{'min..max':>24}  {'unit':<8}{'in cal':>12}  {'cal unit':<10}{'target'}"]
    for f in figures:
        spread = f"{f.low:.4g}..{f.high:.4g}"
        lines.append(f"{f.name:<44}{f.median:>12.4g}{spread:>24}  {f.unit:<8}{_cal(f.cal_median):>12}  "
                     f"{f.cal_unit:<10}{f.target}")
    return "\n".join(lines)


CALIBRATION_TEXT = (
    "Calibration unit (cal): absolute figures move by a factor of about 5 between machines of one kind, and "
    "with the other load on a shared machine, so each run also times the fixed pure-Python workload "
    "`{workload}` as `python3 -m timeit` does (best of 5 repeats of an auto-ranged loop), before the first "
    "benchmark, between benchmarks and after the last; a benchmark's figures are in 1 cal = the mean of the "
    "timings just before and just after it (the `cal us` column: the load of a shared machine changes during a "
    "run). Every figure is also given in cal: a time as a multiple of the workload's time (a control step of "
    "0.5 cal costs half a `{workload}`), a rate per cal (vehicle-seconds, runs, simulated seconds done in "
    "the time of one workload); counts and ratios have no time in them and stay as they are. Compare figures across "
    "machines in cal, within one run in either.")


CAN_PATH_TEXT = """\
## CAN lockstep path

One lockstep step is a chain: the plant publishes NavigationState k (64-byte FD frame), the hub
relays it, the autopilot decodes it, runs the control step and sends ActuatorCommand k (32
bytes), the hub relays it, the plant decodes it, integrates 20 ms and publishes state k+1. Four
websocket hops (client -> hub -> client, twice) and four process wake-ups per step, nothing in
parallel. The table splits the step measured above (`lockstep helix over CAN`) with the
`canpath` figures of the same run: the transport is the round trip of the probe (same frame
sizes, no work at either end, wake-ups included); the node work is the sum of the pieces timed
in-process; the rest is what neither contains (the CSV rows, the loop's bookkeeping, and the
machine's other load delaying each wake-up); the Rerun recording is the difference to the flight
without it.

Before issue 15 (2026-12-16, same machine, load average 6, 1 cal = 13.9 us) a step took 1152 us
(83 cal): transport 245 us (18 cal) with 140 us of hub CPU per round trip (10 cal: the
`virtual` bus deep-copied each frame into the other client's queue and woke that client's sender
thread; the hub unmasked each byte in a Python loop), 47 us per client (python-can-remote masks
each byte it sends in a Python loop), encoding 24 us (1.7 cal) for a NavigationState and 32 us
(2.3 cal) for an ActuatorCommand (cantools' strict re-check of values already checked, per-call
DBC look-ups), decoding 15-22 us, the plant's RK4 59 us, the control step 22 us, and the plant
wrote its CSV row and telemetry before publishing. Changed: the hub relays from the thread that
read the frame, built once, without blocking (`link/can/hub.py`); both ends mask/unmask in one
integer operation (`link/can/bus.py`, `link/can/hub.py`); the contract caches the DBC look-ups
and skips the strict re-check and the identity scaling (`link/can/contract.py`); the plant
publishes before its bookkeeping (`plant/node.py`). python-can (`remote` interface) stays the
interface and the frames on the wire are the same.

Second round (2026-12-16, per-thread CPU of each process over the steady part of 60 s flights,
and flights with the three processes on one CPU, where the wall time per step is their CPU time
added up and the other load moves it least): the whole Rerun recording was ~115 us of CPU per
step (plant ~45, autopilot ~70: the sender thread and rerun's file writer), nearly all of it a
fixed ~1.5 ms per batch of 50 steps, 40 batches a wall second in lockstep; the autopilot's CSV row
cost 57 us (`csv.writer` formatting 50 floats), the plant's 18 us. Changed: a batch now waits
until 0.25 s of wall time has passed since the last (`link/rerun_telemetry.py`: at most 20 x
`flush_every` steps; real time at 50 Hz batches as before), which leaves ~10 us per step; CSV
rows of numbers are formatted by one `%` of a `%r` template (`autopilot/kernel/loop.py`, the same bytes, a
third cheaper); the websockets read through a buffer, one `recv` for the frames that have arrived
(`link/can/hub.py`, `link/can/bus.py`); lockstep nodes with Rerun lower the GIL switch interval
to 0.1 ms so a frame does not wait for the sender thread. Per step, plant 210-225 -> 175-195 us
and autopilot 250-275 -> 200-215 us of CPU, hub 60-70 us unchanged; on one CPU the step is then
450-560 us (before: 554-594 us in the same alternate runs). What is left is the Python of the two
loops (about 180 us each, twice what their parts cost timed alone in a hot loop: each wake-up
starts on cold caches) and the hub; "the rest" below is mostly the four wake-ups on a shared
machine, which the unpinned figures show.

The calibration measures how fast this machine computes, not how soon it wakes a process that
a frame has arrived for: on a shared 2-core machine "the rest" grows with the other load (four
wake-ups per step), and so do the lockstep figures in cal. The CPU figures (hub, clients,
encoding, node work) compare across runs and machines in cal; the lockstep speed compares only
at a similar load average (in the machine table).
"""


def can_path_breakdown(report: dict[str, Any]) -> list[str]:
    """The CAN_PATH_TEXT table for `report`: the lockstep step split into transport, node work,
    the rest and the Rerun recording (absolute and in cal); [] without the figures it needs."""
    by_name = {f["name"]: f for f in report["figures"]}
    need = ["lockstep helix over CAN, wall time per step", "CAN path: transport round trip",
            "CAN path: lockstep wall time per step, no Rerun"]
    if not all(n in by_name for n in need):
        return []
    unit_us = (report.get("calibration") or {}).get("unit_us") or math.nan

    def value(name: str) -> tuple[float, float]:
        """(us, cal) of the figure `name`: in its own benchmark's calibration; (0, 0) if absent."""
        f = by_name.get(name)
        if f is None:
            return 0.0, 0.0
        cal = f.get("cal_median")
        return f["median"], cal if cal is not None else f["median"] / unit_us

    def total(*names: str) -> tuple[float, float]:
        parts = [value(n) for n in names]
        return sum(p[0] for p in parts), sum(p[1] for p in parts)

    def minus(a: tuple[float, float], *others: tuple[float, float]) -> tuple[float, float]:
        return a[0] - sum(o[0] for o in others), a[1] - sum(o[1] for o in others)

    step = value("lockstep helix over CAN, wall time per step")
    quiet = value("CAN path: lockstep wall time per step, no Rerun")
    transport = value("CAN path: transport round trip")
    clients = value("CAN path: each client's CPU per round trip")
    plant = total(*(f"CAN path: {k}" for k in ("plant: decode ActuatorCommand (cantools)",
                                               "plant: RK4 over 20 ms + state checks",
                                               "plant: encode NavigationState (cantools)")))
    autopilot = total(*(f"CAN path: {k}" for k in ("autopilot: decode NavigationState (cantools)",
                                                   "autopilot: control step",
                                                   "autopilot: clamp + encode ActuatorCommand (cantools)")))
    rows = [
        ("transport: 4 websocket hops through the hub, 4 wake-ups (probe round trip)", transport),
        ("... of which the hub's CPU", value("CAN path: hub CPU per round trip")),
        ("... of which the two clients' CPU", (2 * clients[0], 2 * clients[1])),
        ("plant: decode command + RK4 20 ms + checks + encode state", plant),
        ("autopilot: decode state + control step + clamp and encode command", autopilot),
        ("the rest: CSV rows, loop bookkeeping, wake-ups delayed by other load",
         minus(quiet, transport, plant, autopilot)),
        ("Rerun recording (step with it - step without)", minus(step, quiet)),
        ("lockstep step as `auv-run` flies it (Rerun and CSVs on)", step),
    ]
    rows += [(f"CPU per step of the {role} process, every thread (not a part: they overlap)",
              value(f"lockstep helix over CAN, {role} CPU per step"))
             for role in ("plant", "autopilot") if f"lockstep helix over CAN, {role} CPU per step" in by_name]
    lines = ["", CAN_PATH_TEXT, "| part of one lockstep step | us | cal | share of the step |",
             "| --- | ---: | ---: | ---: |"]
    for label, (us, cal) in rows:
        lines.append(f"| {label} | {us:.4g} | {cal:.3g} | {100 * us / step[0]:.0f} % |")
    return lines


def markdown(report: dict[str, Any]) -> str:
    """The report as a Markdown page: machine, calibration, figures with spread (absolute and in
    calibration units) and targets, skipped/failed, and the notes on what the figures measure."""
    m = report["machine"]
    cal = report.get("calibration")
    lines = ["# Benchmarks", "",
             "Generated by `auv-bench --markdown docs/benchmarks.md` (`tools/bench.py`) from its JSON report; "
             "do not edit by hand. Median and min..max over the repeats; targets beside them.", "",
             f"Run {report.get('date', '')}, {report.get('repeats', '')} repeats"
             + (f", {report['wall_s']:g} s for the whole run." if "wall_s" in report else "."), ""]
    if cal:
        samples = cal.get("samples_us", [])
        lines += [CALIBRATION_TEXT.format(workload=cal["workload"]), "",
                  f"**1 cal = {cal['unit_us']:.4g} us** in this run as a whole (median of {len(samples)} timings of "
                  f"`{cal['workload']}`, {min(samples):.4g}..{max(samples):.4g} us).", ""]
    lines += ["| machine | |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in m.items()]
    if report.get("benchmark_s"):
        lines += ["", "| benchmark group | wall s |", "| --- | ---: |"]
        lines += [f"| {k} | {v:g} |" for k, v in report["benchmark_s"].items()]
    lines += ["", "| benchmark | median | min..max | unit | median in cal | min..max in cal | cal unit | cal us "
              "| repeats | target | note |",
              "| --- | ---: | ---: | --- | ---: | ---: | --- | ---: | ---: | --- | --- |"]
    previous = None
    for f in report["figures"]:
        note = f.get("note", "")
        shown = "as above" if note and note == previous else note
        previous = note
        has_cal = f.get("cal_median") is not None
        cells = (f["name"], f"{f['median']:.4g}", f"{f['low']:.4g}..{f['high']:.4g}", f["unit"],
                 _cal(f.get("cal_median")), f"{f['cal_low']:.4g}..{f['cal_high']:.4g}" if has_cal else "",
                 f.get("cal_unit", ""), _cal(f.get("cal_us")), str(f["repeats"]), f["target"], shown)
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    lines += can_path_breakdown(report)
    for title, key, field in (("Skipped", "skipped", "reason"), ("Failed", "failed", "error")):
        if report.get(key):
            lines += ["", f"## {title}", ""] + [f"- `{s['benchmark']}`: {s[field]}" for s in report[key]]
    return "\n".join(lines) + "\n"


def parser() -> CommandParser:
    p = CommandParser(prog="auv-bench", description=__doc__)
    p.add_argument("--only", action="append", choices=list(BENCHMARKS), help="run only these (default: all)")
    p.add_argument("--repeats", type=int, default=7, help="repetitions of each timed benchmark")
    p.add_argument("--json", type=Path, default=Path("runs/benchmarks.json"), help="where the report is written")
    p.add_argument("--markdown", type=Path, default=None, help="also write the report as Markdown here (default: no)")
    p.add_argument("--from-json", type=Path, default=None,
                   help="render this earlier report; run nothing (default: run the benchmarks)")
    return p


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.from_json is not None:
        report = json.loads(args.from_json.read_text())
    else:
        if args.repeats < 1:
            p.error("--repeats must be >= 1")
        report = run_benchmarks(args.only or list(BENCHMARKS), args.repeats)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2))
    print(f"machine: {report['machine']}")
    print(format_table([Figure(**f) for f in report["figures"]]))
    for s in report["skipped"]:
        print(f"skipped {s['benchmark']}: {s['reason']}")
    for s in report["failed"]:
        print(f"FAILED {s['benchmark']}: {s['error']}", file=sys.stderr)
    if args.from_json is None:
        print(f"written: {args.json}")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(report))
        print(f"written: {args.markdown}")
    return 1 if report["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
