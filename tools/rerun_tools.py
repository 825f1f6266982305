"""Rerun recordings of a run: merge the per-process `.rrd` files, check them, measure what the
telemetry costs, take a headless screenshot of the default layout.

The `rerun` CLI of the installed rerun-sdk is used (0.41.0: `rerun rrd merge IN... -o OUT`,
`rerun rrd verify IN...`, `rerun rrd stats IN...`), rerun's own reader reads files back
(`rerun.chunk.RrdReader`), and screenshots come from `rerun --headless --renderer vulkan`
driven by `rerun.experimental.ViewerClient`. Every CLI call runs with CI=1, which is how rerun
0.41 switches its usage analytics off (re_analytics: "Analytics disabled on CI"), and a viewer
started here binds 127.0.0.1 only (the CLI's own default is 0.0.0.0).

Command line::

    python -m tools.rerun_tools merge OUT.rrd IN.rrd...   # then verifies OUT
    python -m tools.rerun_tools summary RUN.rrd            # recordings, blueprints, rows per entity
    python -m tools.rerun_tools screenshot RUN.rrd OUT.png [--size 2000x1150]
    python -m tools.rerun_tools bench                      # per-step cost and 50 Hz loop jitter

docs/rerun.png is `auv-case helix --out runs` then `screenshot runs/helix.rrd docs/rerun.png`.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.control import Controller
from autopilot.params import Gains
from link.rerun_sink import TIMELINE, new_recording_id
from plant.plant import Plant
from tools.cases import helix_case
from tools.ports import free_tcp_port
from tools.recording import RerunTelemetry


class RerunToolError(RuntimeError):
    """A rerun CLI call failed; the message carries the command and its stderr."""


def rerun_cli() -> str:
    """Path of the `rerun` binary: $RERUN_CLI_PATH, else the one shipped with the installed
    rerun-sdk (package `rerun_cli`), else `rerun` on PATH."""
    if os.environ.get("RERUN_CLI_PATH"):
        return os.environ["RERUN_CLI_PATH"]
    try:
        import rerun_cli

        bundled = Path(rerun_cli.__file__).parent / "rerun"
        if bundled.exists():
            return str(bundled)
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise RerunToolError("no rerun CLI found: install rerun-sdk==0.41.0 (it ships the CLI) "
                             "or set RERUN_CLI_PATH")
    return found


def cli_env() -> dict[str, str]:
    """The environment for rerun subprocesses: analytics off (CI=1)."""
    return {**os.environ, "CI": "1"}


def run_cli(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    cmd = [rerun_cli(), *map(str, args)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=cli_env())
    except subprocess.TimeoutExpired as exc:
        raise RerunToolError(f"{' '.join(cmd)}: no answer in {timeout} s") from exc
    if done.returncode != 0:
        raise RerunToolError(f"{' '.join(cmd)} exited with {done.returncode}:\n{done.stderr}")
    return done


def merge_rrd(inputs: Sequence[str | Path], output: str | Path, verify: bool = True) -> Path:
    """`rerun rrd merge IN... -o OUT`: one file holding every process's part of the recording
    (same application and recording id) and the blueprint; then `rerun rrd verify OUT`."""
    missing = [str(p) for p in inputs if not Path(p).is_file()]
    if missing:
        raise RerunToolError(f"cannot merge, no such .rrd: {', '.join(missing)}")
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    run_cli("rrd", "merge", *map(str, inputs), "-o", str(output))
    if verify:
        verify_rrd(output)
    return output


def verify_rrd(path: str | Path) -> str:
    """`rerun rrd verify PATH` (footers checked); raises RerunToolError if it fails."""
    done = run_cli("rrd", "verify", str(path))
    return done.stdout + done.stderr


def rrd_stats(path: str | Path) -> str:
    """`rerun rrd stats PATH`: chunk, entity and size statistics as text."""
    return run_cli("rrd", "stats", str(path)).stdout


@dataclass(frozen=True)
class RrdSummary:
    """What a `.rrd` holds: (application id, recording id) of each recording store, the
    number of blueprint stores, temporal rows per entity and the entities with static data."""

    recordings: list[tuple[str, str]]
    blueprints: int
    rows: dict[str, int]
    static: set[str] = field(default_factory=set)
    timelines: set[str] = field(default_factory=set)


def summarize_rrd(path: str | Path) -> RrdSummary:
    """Read `path` back with rerun's own reader (`rerun.chunk.RrdReader`): temporal rows are
    summed per entity over chunks, entity paths without the leading '/'."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    recordings = [(s.application_id, s.recording_id) for s in reader.recordings()]
    rows: dict[str, int] = {}
    static: set[str] = set()
    timelines: set[str] = set()
    for store in reader.recordings():
        for chunk in reader.stream(store=store).to_chunks():
            entity = chunk.entity_path.lstrip("/")
            if chunk.is_static:
                static.add(entity)
                continue
            rows[entity] = rows.get(entity, 0) + chunk.num_rows
            timelines.update(chunk.timeline_names)
    return RrdSummary(recordings, len(reader.blueprints()), rows, static, timelines)


# --- benchmarks --------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepCost:
    """Per-call cost [us] over `samples` calls: median, 99th percentile, maximum."""

    name: str
    p50_us: float
    p99_us: float
    max_us: float
    samples: int


def _cost(name: str, ns: list[int]) -> StepCost:
    a = np.asarray(ns, dtype=float) / 1e3
    return StepCost(name, float(np.percentile(a, 50)), float(np.percentile(a, 99)),
                    float(a.max()), len(a))


def bench_telemetry_cost(steps: int = 5000, flush_every: int = 50,
                         out_dir: str | Path | None = None) -> list[StepCost]:
    """What logging costs the caller per control step, measured around each call in a helix
    run: `autopilot_step` (autopilot process), `plant_step` (plant process), and for scale the
    control step itself. Both telemetry objects write a real .rrd (background sender on)."""
    case = helix_case()
    gains = Gains()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(out_dir or tmp)
        rid = new_recording_id()
        pilot = RerunTelemetry(recording_id=rid, role="autopilot",
                               rrd_path=folder / "bench_autopilot.rrd", flush_every=flush_every)
        truth = RerunTelemetry(recording_id=rid, role="plant", rrd_path=folder / "bench_plant.rrd",
                               flush_every=flush_every)
        ctl = Controller(case.path, gains, 0.02)
        plant = Plant(case.initial, profile=case.profile)
        pilot.log_path(case.path)
        clock = time.perf_counter_ns
        control, auto, plant_ns = [], [], []
        for k in range(steps):
            t = k * 0.02
            s = plant.state
            t0 = clock()
            out = ctl.step(s)
            t1 = clock()
            pilot.autopilot_step(t, out, gains.speed, s)
            t2 = clock()
            truth.plant_step(t, s, out.wrench, plant.disturbance(t))
            t3 = clock()
            control.append(t1 - t0)
            auto.append(t2 - t1)
            plant_ns.append(t3 - t2)
            plant.advance(out.wrench, 0.02)
        pilot.close()
        truth.close()
    return [_cost("control step (no telemetry)", control),
            _cost("telemetry autopilot_step", auto),
            _cost("telemetry plant_step", plant_ns)]


@dataclass(frozen=True)
class Jitter:
    """Wake-up lateness of a paced loop [us] (actual start minus scheduled start)."""

    telemetry: bool
    rate_hz: float
    p50_us: float
    p99_us: float
    max_us: float
    samples: int


def bench_loop_jitter(seconds: float = 20.0, rate_hz: float = 50.0, block: float = 1.0,
                      out_dir: str | Path | None = None) -> tuple[Jitter, Jitter]:
    """A wall-clock paced loop at `rate_hz` running the controller and the plant (the helix)
    for `seconds`, with the autopilot and plant telemetry switched on and off every `block`
    seconds (so the machine's own load hits both alike); returns the lateness of the wake-ups
    (without, with) telemetry."""
    case = helix_case()
    gains = Gains()
    period = 1.0 / rate_hz
    ctl = Controller(case.path, gains, period)
    plant = Plant(case.initial, profile=case.profile, step=period / 2)
    per_block = max(1, round(block * rate_hz))
    late: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(out_dir or tmp)
        rid = new_recording_id()
        pilot = RerunTelemetry(recording_id=rid, role="autopilot",
                               rrd_path=folder / "jitter_autopilot.rrd")
        truth = RerunTelemetry(recording_id=rid, role="plant", rrd_path=folder / "jitter_plant.rrd")
        pilot.log_path(case.path)
        start = time.perf_counter() + period
        for k in range(round(seconds * rate_hz)):
            deadline = start + k * period
            remaining = deadline - time.perf_counter()
            if remaining > 0.0:
                time.sleep(remaining)
            on = (k // per_block) % 2 == 1
            late[on].append(time.perf_counter() - deadline)
            t = k * period
            s = plant.state
            out = ctl.step(s)
            if on:
                pilot.autopilot_step(t, out, gains.speed, s)
                truth.plant_step(t, s, out.wrench, plant.disturbance(t))
            plant.advance(out.wrench, period)
        pilot.close()
        truth.close()

    def figures(on: bool) -> Jitter:
        a = np.asarray(late[on]) * 1e6
        return Jitter(on, rate_hz, float(np.percentile(a, 50)), float(np.percentile(a, 99)),
                      float(a.max()), len(a))

    return figures(False), figures(True)


# --- screenshot --------------------------------------------------------------------------------


def _connect_viewer(viewer: subprocess.Popen, log: Any, url: str, cmd: list[str], renderer: str,
                    deadline: float) -> Any:
    """rerun's ViewerClient of the headless `viewer` once it answers at `url`; RerunToolError if it
    stops or does not answer by `deadline` (monotonic s), with what it logged."""
    from rerun.experimental import ViewerClient

    while True:
        if viewer.poll() is not None or time.monotonic() > deadline:
            log.seek(0)
            text = log.read().decode(errors="replace")
            if "No graphics adapter was found" in text:
                raise RerunToolError(f"the headless viewer found no {renderer} adapter: install Mesa's "
                                     "software driver (Debian/Ubuntu: apt-get install mesa-vulkan-drivers)")
            raise RerunToolError(f"headless viewer did not start ({' '.join(cmd)}):\n" + text[-3000:])
        try:
            client = ViewerClient.connect(url)
            client.get_state()
            return client
        except Exception:
            time.sleep(0.2)


def _loaded_end(client: Any, rrd: Path, deadline: float, timeout: float) -> float:
    """Wait until the viewer has loaded `rrd`; the end of its TIMELINE [s]."""
    while True:
        state = client.get_state()
        lines = [tl for r in state.recordings for tl in r.timelines if tl.name == TIMELINE and tl.end is not None]
        if not state.loading and lines:
            return max(tl.end for tl in lines) / 1e9
        if time.monotonic() > deadline:
            raise RerunToolError(f"the viewer did not finish loading {rrd} in {timeout} s")
        time.sleep(0.2)


def screenshot(rrd: str | Path, png: str | Path, size: str = "2000x1150",
               renderer: str = "vulkan", at: float | None = None, timeout: float = 120.0,
               settle: float = 2.0) -> Path:
    """Open `rrd` in a headless viewer with its own blueprint, put the time cursor at `at`
    [s of sim_time] (default: the end) and save a PNG of the whole window.

    The viewer is `rerun --headless --renderer vulkan` (Vulkan through Mesa's lavapipe:
    Debian's mesa-vulkan-drivers), started here with its gRPC server on 127.0.0.1 and a free
    port, and driven through rerun's ViewerClient (open, wait for the load, set the time,
    save_screenshot); it is stopped when done. Returns the PNG path."""
    rrd, png = Path(rrd).resolve(), Path(png).resolve()
    if not rrd.is_file():
        raise RerunToolError(f"no such .rrd: {rrd}")
    png.parent.mkdir(parents=True, exist_ok=True)
    port = free_tcp_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    cmd = [rerun_cli(), "--headless", "--renderer", renderer, "--window-size", size,
           "--bind", "127.0.0.1", "--port", str(port), "--hide-welcome-screen"]
    with tempfile.TemporaryFile() as log:
        viewer = subprocess.Popen(cmd, env=cli_env(), stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + timeout
            client = _connect_viewer(viewer, log, url, cmd, renderer, deadline)
            client.open(str(rrd))
            end = _loaded_end(client, rrd, deadline, timeout)
            client.set_time(TIMELINE, duration=end if at is None else at, play_state="paused")
            time.sleep(settle)  # let the views fetch and paint
            client.save_screenshot(str(png))
        finally:
            viewer.terminate()
            try:
                viewer.wait(10)
            except subprocess.TimeoutExpired:
                viewer.kill()
                viewer.wait(10)
    if not png.is_file():
        raise RerunToolError(f"the viewer did not write {png}")
    return png


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.rerun_tools", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("merge", help="merge per-process .rrd files, then verify")
    m.add_argument("output", type=Path)
    m.add_argument("inputs", type=Path, nargs="+")
    s = sub.add_parser("summary", help="recordings, blueprints and rows per entity")
    s.add_argument("rrd", type=Path)
    sh = sub.add_parser("screenshot", help="headless screenshot of the default layout")
    sh.add_argument("rrd", type=Path)
    sh.add_argument("png", type=Path)
    sh.add_argument("--size", default="2000x1150")
    sh.add_argument("--at", type=float, default=None, metavar="S",
                    help="time cursor [s of sim_time] (default: the end)")
    b = sub.add_parser("bench", help="telemetry cost per step and 50 Hz loop jitter")
    b.add_argument("--steps", type=int, default=5000)
    b.add_argument("--jitter-seconds", type=float, default=20.0)
    args = p.parse_args(argv)
    try:
        if args.command == "merge":
            print(merge_rrd(args.inputs, args.output))
        elif args.command == "summary":
            summary = summarize_rrd(args.rrd)
            print(f"recordings: {summary.recordings}; blueprints: {summary.blueprints}; "
                  f"timelines: {sorted(summary.timelines)}")
            for entity, n in sorted(summary.rows.items()):
                print(f"{n:>8}  {entity}")
        elif args.command == "screenshot":
            print(screenshot(args.rrd, args.png, args.size, at=args.at))
        else:
            for c in bench_telemetry_cost(args.steps):
                print(f"{c.name:<32} p50 {c.p50_us:8.2f} us  p99 {c.p99_us:8.2f} us  "
                      f"max {c.max_us:9.1f} us  ({c.samples} calls)")
            for j in bench_loop_jitter(args.jitter_seconds):
                print(f"50 Hz loop lateness, telemetry {'on ' if j.telemetry else 'off'}: p50 "
                      f"{j.p50_us:8.1f} us  p99 {j.p99_us:8.1f} us  max {j.max_us:8.1f} us  "
                      f"({j.samples} wake-ups, alternating 1 s blocks)")
    except (RerunToolError, ValueError) as exc:
        print(f"rerun_tools: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
