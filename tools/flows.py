"""Real ground-station clients fly the helix mission, N times each, and a table says how often
they succeeded and why they failed (`python -m tools.flows`).

Two flows, each the way its users write it (docs/ground-stations.md):

* ``mavsdk``: MAVSDK-Python 4.x (the native binding, `pip install mavsdk`) against the vehicle's
  ``generic`` identity: connect, wait for the autopilot, upload ``examples/helix.waypoints``
  through ``mission_raw`` (the Mission plugin cannot express LOITER_TURNS), arm, wait 1.5 s of wall
  time, ``start_mission()``, follow ``mission_progress``. The client runs in a child process, so
  a crash of the C++ library is a failed run with its exit code, not a dead harness.
* ``mavproxy``: MAVProxy's console against the ``ardusub`` identity: ``wp load``,
  ``arm throttle``, wait, ``mode auto``, follow its ``waypoint N`` lines.

Clocks: ``lockstep`` (simulated time runs as fast as the processes allow; the whole mission must
complete) and ``rt5`` (``--realtime --speedup 5``; the helix mission takes minutes of wall time
there, so the run watches until the helix is the current item (`RT_TARGET`), i.e. the entry
waypoint was reached, and then `RT_HOLD` more wall seconds). Every run uses the helix scenario's environment:
the paper's start state and disturbance.

A run passes when the mission progressed in order up to its target and the run's files show a
healthy vehicle: the plant's CSV (one row per step) is finite and kept advancing as long as the
autopilot did, and neither the plant's nor the autopilot's log reports a plant fault. A tumble is
not a failure: the section-4 water tumbles a vehicle left in MANUAL while the operator waits, as
it would a real one, and AUTO recovers it (docs/ground-stations.md); the table counts them.
Otherwise the table lists why (plant fault, stopped plant, timeout, client error).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.modes import Identity
from tools.demo import DEFAULT_MISSION, MissionRun
from tools.mission_files import for_autopilot, read_mission

FLOWS = ("mavsdk", "mavproxy")
#: the identity each client needs (docs/mavlink-clients.md R3): MAVSDK starts missions only under generic,
#: MAVProxy's `mode auto` only under ardusub
IDENTITY = {"mavsdk": "generic", "mavproxy": "ardusub"}
#: MISSION_CURRENT seq a real-time run watches for: examples/helix.waypoints' entry waypoint
#: reached, the helix current (3 under ardusub; 2 under generic, which is sent no planned home)
RT_TARGET = {"mavsdk": 2, "mavproxy": 3}
RT_HOLD = 2.0  # wall seconds watched after the real-time target
TUMBLE_PITCH_DEG = 85.0  # |pitch| beyond which a run's vehicle is counted as having tumbled
ARM_WAIT = 1.5  # wall seconds between arming and starting the mission, as MAVSDK's examples do
ARM_ATTEMPTS = 10  # `arm throttle` tries (1 s apart) of the MAVProxy operator before giving up


@dataclass(frozen=True)
class Clock:
    """How the processes keep time: lockstep, or real time `speedup` times faster."""

    name: str
    lockstep: bool
    speedup: float = 1.0
    timeout: float = 300.0  # wall seconds a run may take to reach its target


CLOCKS = {"lockstep": Clock("lockstep", True, 1.0, 300.0), "rt5": Clock("rt5", False, 5.0, 150.0)}


@dataclass(frozen=True)
class ClientReport:
    """What a client saw: the current mission item at each change, whether the mission completed,
    the vehicle's STATUSTEXTs, and the client's own error if it gave up."""

    currents: tuple[int, ...] = ()
    complete: bool = False
    error: str | None = None
    texts: tuple[str, ...] = ()

    def to_json(self) -> str:
        return json.dumps({"currents": list(self.currents), "complete": self.complete, "error": self.error,
                           "texts": list(self.texts)})

    @classmethod
    def from_json(cls, text: str) -> ClientReport:
        d = json.loads(text)
        return cls(tuple(d["currents"]), bool(d["complete"]), d["error"], tuple(d["texts"]))


@dataclass(frozen=True)
class FlowRun:
    """One run of one flow on one clock, judged."""

    flow: str
    clock: str
    wall_s: float
    report: ClientReport
    reasons: tuple[str, ...]
    run_dir: Path
    tumbles: int = 0  # pitched beyond TUMBLE_PITCH_DEG (and recovered, if the run passed)

    @property
    def passed(self) -> bool:
        return not self.reasons


# ------------------------------------------------------------------ judging (pure, files in)
def progress_problems(report: ClientReport, target: int | None) -> list[str]:
    """Why the client's view of the mission is not a success: items out of order, the target
    (a MISSION_CURRENT seq; None = the whole mission) not reached, or the client's error."""
    problems = []
    if report.error:
        problems.append(report.error)
    if any(b < a for a, b in zip(report.currents, report.currents[1:])):
        problems.append(f"items out of order: current went {list(report.currents)}")
    if target is None:
        if not report.complete:
            last = report.currents[-1] if report.currents else None
            problems.append(f"mission not completed (last current item {last})")
    elif not report.complete and (not report.currents or max(report.currents) < target):
        last = max(report.currents) if report.currents else None
        problems.append(f"item {target} never current (last current item {last})")
    return problems


def _read_csv(path: Path) -> np.ndarray | None:
    if not path.exists() or path.stat().st_size == 0:
        return None
    data = np.genfromtxt(path, delimiter=",", names=True)
    return data if data.size >= 1 else None


INVALID_STATE = re.compile(r"vehicle state invalid at t=(?P<t>[-\d.]+) s: (?P<why>[^;]+)")
PLANT_STATUS = re.compile(r"plant status (?P<mode>\w+), faults: (?P<faults>.*)")


class PlantWatch:
    """Reads plant.log as it grows; `__call__` returns why to abort a run (the plant refused an
    invalid state: nothing more can happen in it) or None."""

    def __init__(self, log_path: Path) -> None:
        self.log_path = log_path
        self.offset = 0
        self.reason: str | None = None

    def __call__(self) -> str | None:
        if self.reason is None and self.log_path.exists():
            with self.log_path.open("rb") as f:
                f.seek(self.offset)
                chunk = f.read()
            end = chunk.rfind(b"\n") + 1
            self.offset += end
            for line in chunk[:end].decode(errors="replace").splitlines():
                if m := INVALID_STATE.search(line):
                    self.reason = f"plant refused an invalid state ({m['why'].strip()})"
                    break
        return self.reason


def tumbles(run_dir: Path) -> int:
    """How many times the run's vehicle pitched beyond TUMBLE_PITCH_DEG (plant.csv): physics,
    not a failure (module docstring)."""
    plant = _read_csv(run_dir / "plant.csv")
    if plant is None:
        return 0
    theta = np.remainder(np.atleast_1d(plant["theta"]) + math.pi, 2 * math.pi) - math.pi
    over = np.abs(np.nan_to_num(theta)) > math.radians(TUMBLE_PITCH_DEG)
    return int(np.count_nonzero(over[1:] & ~over[:-1]) + (1 if over.size and over[0] else 0))


def health_problems(run_dir: Path, lag: float = 1.0) -> list[str]:
    """Why the run's files show an unhealthy vehicle, or []: a non-finite state (plant.csv), the
    plant refusing a state (plant.log), a plant fault the autopilot was told about, or a plant
    that stopped advancing more than `lag` simulated seconds before the autopilot's last step."""
    problems: list[str] = []
    plant = _read_csv(run_dir / "plant.csv")
    if plant is None:
        problems.append("plant wrote no state (plant.csv empty)")
    else:
        t, theta = np.atleast_1d(plant["t"]), np.atleast_1d(plant["theta"])
        bad = ~np.isfinite(theta)
        if bad.any():
            problems.append(f"non-finite pitch at t={t[np.argmax(bad)]:.2f} s (plant.csv)")
        if t.size > 1 and np.any(np.diff(t) <= 0):
            problems.append("plant time did not advance between rows (plant.csv)")
    log_path = run_dir / "plant.log"
    if log_path.exists():
        for line in log_path.read_text(errors="replace").splitlines():
            if m := INVALID_STATE.search(line):
                problems.append(f"plant fault: {m['why'].strip()} at t={float(m['t']):.2f} s (plant.log)")
                break
    log_path = run_dir / "autopilot.log"
    if log_path.exists():
        for line in log_path.read_text(errors="replace").splitlines():
            if (m := PLANT_STATUS.search(line)) and m["mode"] != "RUNNING":
                problems.append(f"plant fault: status {m['mode']} ({m['faults'].strip()}) (autopilot.log)")
                break
    autopilot = _read_csv(run_dir / "autopilot.csv")
    if plant is not None and autopilot is not None:
        plant_end, autopilot_end = float(np.max(plant["t"])), float(np.max(autopilot["t"]))
        if plant_end < autopilot_end - lag:
            problems.append(f"plant stopped advancing at t={plant_end:.2f} s "
                            f"(the autopilot ran to t={autopilot_end:.2f} s)")
    return problems


# ------------------------------------------------------------------ the MAVSDK flow
def fly_mavsdk(port: int, mission: Path, target: int | None, timeout: float, wait: float = ARM_WAIT,
               hold: float = 0.0) -> ClientReport:
    """The MAVSDK user's flow (MAVSDK-Python 4.x, synchronous API) against a vehicle that sends
    to udp 127.0.0.1:`port`: upload `mission` with mission_raw, arm, wait `wait` s, start, and
    follow mission progress until MISSION_CURRENT `target` (None: the end) and `hold` s more."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw
    from mavsdk.plugins.telemetry import Telemetry

    deadline = time.monotonic() + timeout
    currents: list[int] = []
    texts: list[str] = []
    events: queue.Queue[tuple[int, int]] = queue.Queue()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    complete = False
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = sdk.first_autopilot(30.0)
        if system is None:
            return ClientReport(error="mavsdk: no autopilot within 30 s")
        mission_raw, action, telemetry = MissionRaw(system), Action(system), Telemetry(system)
        telemetry.subscribe_status_text(lambda status, _: texts.append(status.text))
        mission_raw.subscribe_mission_progress(lambda p, _: events.put((p.current, p.total)))
        items = []
        for item in for_autopilot(read_mission(mission), Identity.GENERIC.autopilot):
            x, y = item.to_int_fields()
            items.append(MissionItem(item.seq, item.frame, item.command, item.current, item.autocontinue,
                                     item.param1, item.param2, item.param3, item.param4, x, y, item.z, 0))
        mission_raw.upload_mission(items)
        ready_by = time.monotonic() + 30.0  # as MAVSDK's examples wait for health before arming
        while not telemetry.health().is_armable:
            if time.monotonic() > ready_by:
                return ClientReport(error=mavsdk_error(RuntimeError("vehicle not armable within 30 s"), texts),
                                    texts=tuple(texts))
            time.sleep(0.1)  # polling the client's view, not timing the simulation
        action.arm()
        time.sleep(wait)  # the operator's pause this flow is about (docs/mavlink-clients.md R12)
        mission_raw.start_mission()
        reached_at = None
        while time.monotonic() < deadline:
            try:
                current, total = events.get(timeout=0.2)
            except queue.Empty:
                current = total = None
            if current is not None and (not currents or currents[-1] != current):
                currents.append(current)
            complete = complete or (total is not None and total > 0 and current >= total) or \
                "mission complete" in texts
            if reached_at is None and (complete or (target is not None and currents and max(currents) >= target)):
                reached_at = time.monotonic()
            if reached_at is not None and (complete or time.monotonic() - reached_at >= hold):
                break
        else:
            return ClientReport(tuple(currents), complete, f"timeout: {timeout:.0f} s wall", tuple(texts))
        try:
            action.disarm()
        except Exception as exc:  # noqa: BLE001 - a refused disarm is reported, the flight already counted
            texts.append(f"(client) disarm failed: {exc}")
        return ClientReport(tuple(currents), complete, None, tuple(texts))
    except Exception as exc:  # noqa: BLE001 - MavsdkError subclasses: the run failed, say where
        time.sleep(0.5)  # the vehicle's STATUSTEXT saying why may follow its refusal
        return ClientReport(tuple(currents), complete, mavsdk_error(exc, texts), tuple(texts))
    finally:
        sdk.destroy()


def mavsdk_error(exc: Exception, texts: Sequence[str]) -> str:
    """`exc` as "mavsdk upload_mission(): INVALID_ARGUMENT", with the vehicle's last STATUSTEXT,
    which says why it refused (MAVSDK's own message repeats the call's arguments)."""
    result, origin = getattr(exc, "result", None), getattr(exc, "origin", None)
    text = f"mavsdk {origin}: {result.name}" if result is not None and origin else f"mavsdk: {exc}"
    return f"{text} (vehicle: {texts[-1]})" if texts else text


def mavsdk_child(port: int, mission: Path, target: int | None, timeout: float, wait: float, hold: float,
                 abort: Callable[[], str | None] = lambda: None) -> ClientReport:
    """`fly_mavsdk` in a child process (the C++ library may crash; that is then the run's error).
    `abort()` is polled: a reason it returns stops the client at once."""
    args = [sys.executable, "-m", "tools.flows", "mavsdk-client", str(port), str(mission),
            "-1" if target is None else str(target), str(timeout), str(wait), str(hold)]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen(args, stdout=out, stderr=err, text=True, cwd=Path(__file__).resolve().parents[1])
        deadline = time.monotonic() + timeout + 60.0
        try:
            while proc.poll() is None:
                if (why := abort()) is not None or time.monotonic() > deadline:
                    proc.kill()
                    proc.wait()
                    return ClientReport(error=f"aborted: {why}" if why else
                                        f"timeout: MAVSDK client hung beyond {timeout + 60.0:.0f} s wall")
                time.sleep(0.2)  # polling a child, not timing the simulation
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        out.seek(0)
        err.seek(0)
        lines = [ln for ln in out.read().splitlines() if ln.startswith("{")]
        if proc.returncode != 0 or not lines:
            tail = (err.read().strip().splitlines() or ["no output"])[-1]
            return ClientReport(error=f"MAVSDK client exited with {proc.returncode}: {tail}")
        return ClientReport.from_json(lines[-1])


# ------------------------------------------------------------------ the MAVProxy flow
MAVPROXY = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
MAVPROXY_MODULES = ("link,signing,log,wp,rally,fence,param,relay,tuneopt,arm,mode,calibration,rc,auxopt,misc,"
                    "cmdlong,battery,terrain,output,adsb,layout")


class MavproxyConsole:
    """MAVProxy run non-interactively: commands on stdin, its output read line by line."""

    def __init__(self, master: str, workdir: Path) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.proc = subprocess.Popen(
            [sys.executable, MAVPROXY, f"--master={master}", "--nowait", f"--state-basedir={workdir}",
             f"--default-modules={MAVPROXY_MODULES}", "--target-system=1", "--target-component=1"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=workdir,
            env={**os.environ, "HOME": str(workdir)})
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        self.currents: list[int] = []  # each new `waypoint N` (MISSION_CURRENT seq), from any line read
        self.complete = False  # the vehicle's "mission complete" STATUSTEXT was printed
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def report(self, error: str | None = None) -> ClientReport:
        texts = tuple(m[1] for line in self.log if (m := AP_TEXT.search(line)))
        return ClientReport(tuple(self.currents), self.complete, error, texts)

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def next_line(self, timeout: float) -> str | None:
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            return None
        self.log.append(line)
        if (m := WAYPOINT.search(line)) and (not self.currents or self.currents[-1] != int(m[1])):
            self.currents.append(int(m[1]))
        self.complete = self.complete or "mission complete" in line
        return line

    def expect(self, pattern: str, timeout: float) -> re.Match:
        """The first line matching `pattern`; TimeoutError with the last lines if none comes."""
        deadline = time.monotonic() + timeout
        regex = re.compile(pattern)
        while time.monotonic() < deadline:
            line = self.next_line(0.2)
            if line is not None and (match := regex.search(line)):
                return match
        raise TimeoutError(f"MAVProxy never printed {pattern!r} within {timeout:.0f} s; last lines:\n"
                           + "\n".join(self.log[-30:]))

    def absent(self, pattern: str, seconds: float) -> None:
        """AssertionError if MAVProxy prints a line matching `pattern` within `seconds`."""
        deadline = time.monotonic() + seconds
        regex = re.compile(pattern)
        while (remaining := deadline - time.monotonic()) > 0:
            line = self.next_line(min(0.2, remaining))
            if line is not None and regex.search(line):
                raise AssertionError(f"MAVProxy printed {line!r}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


WAYPOINT = re.compile(r"\bwaypoint (\d+)\b")
AP_TEXT = re.compile(r"^AP: (.*)$")


def fly_mavproxy(master: str, mission: Path, target: int | None, timeout: float, workdir: Path,
                 wait: float = ARM_WAIT, hold: float = 0.0,
                 abort: Callable[[], str | None] = lambda: None) -> ClientReport:
    """The MAVProxy operator's flow: `wp load`, `arm throttle`, wait `wait` s, `mode auto`, watch
    its `waypoint N` lines until `target` (None: "mission complete") and `hold` s more, or until
    `abort()` gives a reason."""
    deadline = time.monotonic() + timeout
    console = MavproxyConsole(master, workdir)
    try:
        console.expect(r"Detected vehicle|online system 1", 30)
        console.send(f"wp load {mission}")
        ack = console.expect(r"MISSION_ACK: TYPE_MISSION: (\w+)", 30)
        if ack[1] != "ACCEPTED":
            texts = console.report().texts
            return console.report(f"mavproxy wp load: {ack[1]}" + (f" (vehicle: {texts[-1]})" if texts else ""))
        for _attempt in range(ARM_ATTEMPTS):  # an operator tries again when arming is refused
            console.send("arm throttle")
            if (arm := console.expect(r"COMMAND_ACK: COMPONENT_ARM_DISARM: (\w+)", 15))[1] == "ACCEPTED":
                break
            time.sleep(1.0)  # the operator reads the refusal, then types again
        else:
            texts = console.report().texts
            return console.report(f"mavproxy arm throttle: {arm[1]} {ARM_ATTEMPTS} times"
                                  + (f" (vehicle: {texts[-1]})" if texts else ""))
        time.sleep(wait)  # the operator's pause this flow is about (docs/mavlink-clients.md R12)
        console.send("mode auto")
        console.expect(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED", 15)
        reached_at = None
        while time.monotonic() < deadline:
            if (why := abort()) is not None:
                return console.report(f"aborted: {why}")
            console.next_line(0.2)
            target_seen = target is not None and console.currents and max(console.currents) >= target
            if reached_at is None and (console.complete or target_seen):
                reached_at = time.monotonic()
            if reached_at is not None and (console.complete or time.monotonic() - reached_at >= hold):
                break
        else:
            return console.report(f"timeout: {timeout:.0f} s wall")
        console.send("disarm")
        return console.report()
    except TimeoutError as exc:
        why = abort()
        return console.report(f"aborted: {why}; {exc}" if why else f"timeout: {exc}")
    finally:
        console.close()
        (workdir / "mavproxy.out").write_text("\n".join(console.log) + "\n")


# ------------------------------------------------------------------ runs and the table
def run_flow(flow: str, clock: Clock, run_dir: Path, mission: Path = DEFAULT_MISSION, wait: float = ARM_WAIT,
             target: int | None | str = "default", timeout: float | None = None,
             params: Sequence[str] = (), environment: str = "paper") -> FlowRun:
    """Start hub, plant and autopilot (the identity `flow` needs, vehicle parameters `params` as
    NAME=VALUE), fly `flow`, stop, judge. `target`: the MISSION_CURRENT seq to reach ("default":
    the whole mission in lockstep, the flow's `RT_TARGET` in real time; None: the whole mission).
    `environment`: the plant's water (docs/environment.md), "paper" (the helix case's section-4
    disturbance) or "calm"."""
    if target == "default":
        target = None if clock.lockstep else RT_TARGET[flow]
    timeout = clock.timeout if timeout is None else timeout
    hold = 0.0 if clock.lockstep else RT_HOLD
    started = time.monotonic()
    run = MissionRun(run_dir, lockstep=clock.lockstep, speedup=clock.speedup, identity=IDENTITY[flow], rerun=False,
                     extra=[arg for param in params for arg in ("--param", param)])
    if environment != "paper":
        scenario = json.loads(run.scenario_path.read_text())
        scenario["plant"]["environment"] = {"kind": environment}
        run.scenario_path.write_text(json.dumps(scenario, indent=2))
    dead: list[str] = []
    try:
        run.start()
        watch = PlantWatch(run_dir / "plant.log")
        if flow == "mavsdk":
            report = mavsdk_child(run.gcs_port, mission, target, timeout, wait, hold, watch)
        elif flow == "mavproxy":
            report = fly_mavproxy(run.gcs_connection, mission, target, timeout, run_dir / "mavproxy", wait, hold,
                                  watch)
        else:
            raise ValueError(f"unknown flow {flow!r}: choose from {', '.join(FLOWS)}")
        dead = [f"{c.name} died with exit code {c.proc.returncode} during the run" for c in run.fleet.dead()]
    finally:
        run.stop()
    reasons = [*progress_problems(report, target), *dead, *health_problems(run_dir)]
    (run_dir / "flow.json").write_text(json.dumps({"flow": flow, "clock": clock.name, "environment": environment,
                                                   "params": list(params), "reasons": reasons,
                                                   "tumbles": tumbles(run_dir),
                                                   "report": json.loads(report.to_json())}, indent=2))
    return FlowRun(flow, clock.name, time.monotonic() - started, report, tuple(dict.fromkeys(reasons)), run_dir,
                   tumbles(run_dir))


REASON_KIND = (("aborted", "aborted"), ("plant fault", "plant fault"),
               ("non-finite", "non-finite state"), ("plant stopped", "plant stopped"), ("timeout", "timeout"),
               ("out of order", "out of order"), ("not completed", "incomplete"), ("never current", "target missed"),
               ("client exited", "client crash"), ("died with", "process died"), ("no state", "no plant state"))


def reason_kind(reason: str) -> str:
    """The short name of a failure reason, for the table."""
    for needle, kind in REASON_KIND:
        if needle in reason:
            return kind
    reason = reason.split(" (vehicle:")[0]
    return reason if len(reason) <= 50 else reason[:47] + "..."


def table_row(runs: Sequence[FlowRun]) -> tuple[str, str, str, str, str, str]:
    """One row of the pass table for the runs of one flow on one clock."""
    passed = sum(r.passed for r in runs)
    walls = [r.wall_s for r in runs]
    kinds = Counter(reason_kind(reason) for r in runs for reason in r.reasons)
    why = ", ".join(f"{k} x{n}" for k, n in kinds.most_common()) or "-"
    return (runs[0].flow, runs[0].clock, f"{passed}/{len(runs)}", f"{np.median(walls):.1f} (max {max(walls):.1f})",
            str(sum(r.tumbles for r in runs)), why)


def table(runs: Sequence[FlowRun]) -> str:
    """The pass table: flow, clock, passed/runs, wall seconds per run, tumbles (recovered in the
    runs that passed), failure reasons."""
    groups: dict[tuple[str, str], list[FlowRun]] = {}
    for r in runs:
        groups.setdefault((r.flow, r.clock), []).append(r)
    rows = [("flow", "clock", "passed/runs", "wall s (median)", "tumbles", "failure reasons"),
            *(table_row(group) for group in groups.values())]
    widths = [max(len(row[i]) for row in rows) for i in range(6)]
    lines = ["| " + " | ".join(cell.ljust(w) for cell, w in zip(row, widths)) + " |" for row in rows]
    lines.insert(1, "| " + " | ".join("-" * w for w in widths) + " |")
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tools.flows", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=3, help="runs of each flow on each clock")
    p.add_argument("--flows", default=",".join(FLOWS), help=f"comma-separated, from {', '.join(FLOWS)}")
    p.add_argument("--clocks", default="lockstep,rt5", help=f"comma-separated, from {', '.join(CLOCKS)}")
    p.add_argument("--mission", type=Path, default=DEFAULT_MISSION)
    p.add_argument("--wait", type=float, default=ARM_WAIT, help="wall seconds between arming and starting")
    p.add_argument("--timeout", type=float, default=None, help="wall seconds per run (default: per clock)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="vehicle parameter for every run (repeatable), as auv-autopilot --param")
    p.add_argument("--environment", choices=("paper", "calm"), default="paper",
                   help="the plant's water: the paper's section-4 disturbance (default) or calm")
    p.add_argument("--run-dir", type=Path, default=None, help="keep each run's files here (default: a temp dir)")
    return p


def main(argv: list[str] | None = None, printer: Callable[[str], None] = print) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["mavsdk-client"]:  # the child process of mavsdk_child
        port, mission, target, timeout, wait, hold = argv[1:7]
        report = fly_mavsdk(int(port), Path(mission), None if int(target) < 0 else int(target), float(timeout),
                            float(wait), float(hold))
        print(report.to_json(), flush=True)
        return 0
    args = parser().parse_args(argv)
    flows = [f for f in args.flows.split(",") if f]
    clocks = [c for c in args.clocks.split(",") if c]
    for name in flows:
        if name not in FLOWS:
            parser().error(f"unknown flow {name!r}: choose from {', '.join(FLOWS)}")
    for name in clocks:
        if name not in CLOCKS:
            parser().error(f"unknown clock {name!r}: choose from {', '.join(CLOCKS)}")
    root = args.run_dir or Path(tempfile.mkdtemp(prefix="flows-"))
    runs = []
    for flow in flows:
        for clock in clocks:
            for i in range(args.runs):
                r = run_flow(flow, CLOCKS[clock], root / f"{flow}-{clock}-{i}", args.mission, args.wait,
                             timeout=args.timeout, params=args.param, environment=args.environment)
                runs.append(r)
                status = "pass" if r.passed else "FAIL: " + "; ".join(r.reasons)
                printer(f"{flow} {clock} run {i + 1}/{args.runs}: {r.wall_s:.1f} s, "
                        f"items {list(r.report.currents)}: {status}")
    printer(table(runs))
    printer(f"run folders under {root}")
    return 0 if all(r.passed for r in runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
