"""Benchmarks of the three processes over CAN (`tools.bench`): the lockstep helix and the parts of
one lockstep step (transport through the hub, node work), with the table that splits the step."""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot.control import Controller
from link.wire import Wrench
from plant.plant import Plant
from tools.bench.figures import Figure, make_figure, require
from tools.cases import helix_case


def launch_flight(lockstep: bool, speedup: float, duration: float, must_complete: bool = True,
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
    flights = [launch_flight(True, 1.0, duration) for _ in range(max(1, repeats // 3))]
    frames = flights[0]["autopilot"]["frames_sent"]
    note = f"{duration:g} s helix, CAN FD via the embedded hub, {frames} frames sent by the autopilot"
    return [make_figure("lockstep helix over CAN, speed", "x real",
                    [f["autopilot"]["sim_time_s"] / f["autopilot"]["wall_time_s"] for f in flights], 1.0,
                    ">= 50 (issue 15)", note),
            make_figure("lockstep helix over CAN, wall time per step", "us",
                    [f["autopilot"]["wall_time_s"] / max(1, f["autopilot"]["steps"]) for f in flights], 1e6,
                    "<= 400 us (50 x real at 20 ms)", "as above"),
            make_figure(f"lockstep helix over CAN, {duration:g} s launch", "s", [f["wall_s"] for f in flights], 1.0, "",
                    "hub + plant + autopilot, start to stop"),
            *(make_figure(f"lockstep helix over CAN, {role} CPU per step", "us",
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


def echo_client(url: str, answer_bytes: int) -> None:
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
            code = f"from tools.bench.can_path import echo_client; echo_client({url!r}, 32)"
            echo = fleet.start("echo", ["-c", code])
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
    (best of 5 loops): the CAN contract's encoding and decoding of each frame (one struct call of
    the layout the DBC gives the FD frames, `link.can.layout`; the value checks), the
    python-can-remote client's websocket send of each frame (masking included) and read of it,
    the plant's step (RK4 over one control period + the checks before publishing) and the
    autopilot's control step."""
    import socket

    from can_remote.protocol import RemoteProtocolBase

    from link.can.contract import clamp_actuator, encode_actuator, encode_state
    from link.can.decoder import Decoder
    from link.can.websocket import client_websocket, hub_websocket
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
    quiet = [launch_flight(True, 1.0, duration, no_rerun=True) for _ in range(rounds)]
    note = f"{round_trips} round trips 64 B -> 32 B FD through the hub process, no work at either end"
    figures = [
        make_figure("CAN path: transport round trip", "us", [p["wall"] for p in probes], 1e6, "", note),
        make_figure("CAN path: hub CPU per round trip", "us", [p["hub_cpu"] for p in probes], 1e6, "",
                "2 frames relayed; /proc CPU time of the hub process"),
        make_figure("CAN path: each client's CPU per round trip", "us",
                [0.5 * (p["echo_cpu"] + p["near_cpu"]) for p in probes], 1e6, "",
                "python-can remote client: 1 frame sent, 1 received, no work"),
    ]
    labels = {
        "encode_state": "plant: encode NavigationState",
        "decode_state": "autopilot: decode NavigationState",
        "encode_command": "autopilot: clamp + encode ActuatorCommand",
        "decode_command": "plant: decode ActuatorCommand",
        "ws_client_frame": "websocket client -> hub: send 64 B (masked) + read",
        "ws_hub_frame": "websocket hub -> client: send 64 B + read",
        "plant_step": "plant: RK4 over 20 ms + state checks",
        "control_step": "autopilot: control step",
    }
    figures += [make_figure(f"CAN path: {label}", "us", [c[key] for c in costs], 1e6, "",
                        "in-process, each alone, best of 5 loops") for key, label in labels.items()]
    figures.append(make_figure("CAN path: lockstep wall time per step, no Rerun", "us",
                           [f["autopilot"]["wall_time_s"] / max(1, f["autopilot"]["steps"]) for f in quiet], 1e6,
                           "", f"{duration:g} s helix, --no-rerun (CSVs on)"))
    return figures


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
integer operation (`link/can/websocket.py`); the contract caches the DBC look-ups
and skips the strict re-check and the identity scaling (`link/can/contract.py`); the plant
publishes before its bookkeeping (`plant/node.py`). python-can (`remote` interface) stays the
interface and the frames on the wire are the same.

Second round (2026-12-16, per-thread CPU of each process over the steady part of 60 s flights,
and flights with the three processes on one CPU, where the wall time per step is their CPU time
added up and the other load moves it least): the whole Rerun recording was ~115 us of CPU per
step (plant ~45, autopilot ~70: the sender thread and rerun's file writer), nearly all of it a
fixed ~1.5 ms per batch of 50 steps, 40 batches a wall second in lockstep; the autopilot's CSV row
cost 57 us (`csv.writer` formatting 50 floats), the plant's 18 us. Changed: a batch now waits
until 0.25 s of wall time has passed since the last (`link/rerun_sink.py`: at most 20 x
`flush_every` steps; real time at 50 Hz batches as before), which leaves ~10 us per step; CSV
rows of numbers are formatted by one `%` of a `%r` template (`autopilot/kernel/loop.py`, the same bytes, a
third cheaper); the websockets read through a buffer, one `recv` for the frames that have arrived
(`link/can/websocket.py`); lockstep nodes with Rerun lower the GIL switch interval
to 0.1 ms so a frame does not wait for the sender thread. Per step, plant 210-225 -> 175-195 us
and autopilot 250-275 -> 200-215 us of CPU, hub 60-70 us unchanged; on one CPU the step is then
450-560 us (before: 554-594 us in the same alternate runs). What is left is the Python of the two
loops (about 180 us each, twice what their parts cost timed alone in a hot loop: each wake-up
starts on cold caches) and the hub; "the rest" below is mostly the four wake-ups on a shared
machine, which the unpinned figures show.

Third round (2026-12-16, py-spy on the three processes of a lockstep flight, and flights of the
code before and after it alternated, load average 2-6): the lockstep bench flies the path follower
(`--follow-scenario`, no MAVLink vehicle: no telemetry is built), with Rerun and both CSVs on. On
the chain, cantools took ~30 us per step for its four frames (encode and decode of each snapshot),
the hub decoded every frame into a `can.Message` and built the frame again, and enum flag
operations, bus-time arithmetic and the decoder's rejection total cost a few microseconds per frame.
Changed: the FD snapshots and the status frames are packed and unpacked by one `struct` call of the
layout read from the DBC (`link/can/layout.py`; the bytes and values are cantools', a hypothesis test
holds them), an FD snapshot inside its ranges goes from the unpacked values straight to its frame;
the hub relays a client's bytes restamped, reads without a `select` first and sends without Nagle;
the clients build a frame's binary message in one `struct` call; a frame shape's bus time is
computed once. Per piece: encode NavigationState 9-14 -> 6-8 us, decode it 8-13 -> 3 us, clamp and
encode ActuatorCommand 8-9 -> 6-8 us, decode it 6-8 -> 2.5 us; the hub 35-55 -> 30-35 us of CPU
per round trip. Per step (medians of 4 alternated 60 s flights) 487 -> 366 us of wall time,
autopilot 224 -> 167 and plant 208 -> 140 us of CPU; with the three processes on one CPU the step
is what it is unpinned (~300 us at load 2): the step is their CPU time added up. What is left per
step, autopilot: the CSV row (~15 us, `repr` of 50 floats), the Rerun sender (~14 us), the control
step, ~10 us of loop and frame handling, and the send and receive system calls with the wake-ups
they cause; plant: RK4, the encoding, the Rerun sender (~8 us), the CSV (~4 us), the same calls.

The calibration measures how fast this machine computes, not how soon it wakes a process that
a frame has arrived for: on a shared 2-core machine "the rest" grows with the other load (four
wake-ups per step), and so do the lockstep figures in cal. The CPU figures (hub, clients,
encoding, node work) compare across runs and machines in cal; the lockstep speed compares only
at a similar load average (in the machine table).
"""


def _value(by_name: dict[str, Any], unit_us: float, name: str) -> tuple[float, float]:
    """(us, cal) of the figure `name`: in its own benchmark's calibration; (0, 0) if absent."""
    f = by_name.get(name)
    if f is None:
        return 0.0, 0.0
    cal = f.get("cal_median")
    return f["median"], cal if cal is not None else f["median"] / unit_us


def _minus(a: tuple[float, float], *others: tuple[float, float]) -> tuple[float, float]:
    return a[0] - sum(o[0] for o in others), a[1] - sum(o[1] for o in others)


def _breakdown_rows(by_name: dict[str, Any], unit_us: float) -> list[tuple[str, tuple[float, float]]]:
    """The rows of the CAN_PATH_TEXT table: (label, (us, cal))."""

    def value(name: str) -> tuple[float, float]:
        return _value(by_name, unit_us, name)

    def total(*names: str) -> tuple[float, float]:
        parts = [value(f"CAN path: {n}") for n in names]
        return sum(p[0] for p in parts), sum(p[1] for p in parts)

    step = value("lockstep helix over CAN, wall time per step")
    quiet = value("CAN path: lockstep wall time per step, no Rerun")
    transport = value("CAN path: transport round trip")
    clients = value("CAN path: each client's CPU per round trip")
    plant = total("plant: decode ActuatorCommand", "plant: RK4 over 20 ms + state checks",
                  "plant: encode NavigationState")
    autopilot = total("autopilot: decode NavigationState", "autopilot: control step",
                      "autopilot: clamp + encode ActuatorCommand")
    rows = [
        ("transport: 4 websocket hops through the hub, 4 wake-ups (probe round trip)", transport),
        ("... of which the hub's CPU", value("CAN path: hub CPU per round trip")),
        ("... of which the two clients' CPU", (2 * clients[0], 2 * clients[1])),
        ("plant: decode command + RK4 20 ms + checks + encode state", plant),
        ("autopilot: decode state + control step + clamp and encode command", autopilot),
        ("the rest: CSV rows, loop bookkeeping, wake-ups delayed by other load",
         _minus(quiet, transport, plant, autopilot)),
        ("Rerun recording (step with it - step without)", _minus(step, quiet)),
        ("lockstep step as `auv-run` flies it (Rerun and CSVs on)", step),
    ]
    return rows + [(f"CPU per step of the {role} process, every thread (not a part: they overlap)",
                    value(f"lockstep helix over CAN, {role} CPU per step"))
                   for role in ("plant", "autopilot") if f"lockstep helix over CAN, {role} CPU per step" in by_name]


def can_path_breakdown(report: dict[str, Any]) -> list[str]:
    """The CAN_PATH_TEXT table for `report`: the lockstep step split into transport, node work,
    the rest and the Rerun recording (absolute and in cal); [] without the figures it needs."""
    by_name = {f["name"]: f for f in report["figures"]}
    need = ["lockstep helix over CAN, wall time per step", "CAN path: transport round trip",
            "CAN path: lockstep wall time per step, no Rerun"]
    if not all(n in by_name for n in need):
        return []
    unit_us = (report.get("calibration") or {}).get("unit_us") or math.nan
    rows = _breakdown_rows(by_name, unit_us)
    step_us = _value(by_name, unit_us, "lockstep helix over CAN, wall time per step")[0]
    lines = ["", CAN_PATH_TEXT, "| part of one lockstep step | us | cal | share of the step |",
             "| --- | ---: | ---: | ---: |"]
    for label, (us, cal) in rows:
        lines.append(f"| {label} | {us:.4g} | {cal:.3g} | {100 * us / step_us:.0f} % |")
    return lines
