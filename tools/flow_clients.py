"""The two real ground-station clients of `tools.flows`, each flown the way its users write it
(docs/ground-stations.md): MAVSDK-Python (`fly_mavsdk`, run in a child process by `mavsdk_child`)
and MAVProxy's console (`fly_mavproxy`). Each returns a `ClientReport` of what it saw."""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from autopilot.modes import Identity
from tools.mission_files import for_autopilot, read_mission

ARM_WAIT = 1.5  # wall seconds between arming and starting the mission, as MAVSDK's examples do


ARM_ATTEMPTS = 10  # `arm throttle` tries (1 s apart) of the MAVProxy operator before giving up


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


# ------------------------------------------------------------------ the MAVSDK flow
def _mavsdk_items(mission: Path) -> list:
    """`mission` as MAVSDK mission_raw items, as the generic identity takes it."""
    from mavsdk.plugins.mission_raw import MissionItem

    items = []
    for item in for_autopilot(read_mission(mission), Identity.GENERIC.autopilot):
        x, y = item.to_int_fields()
        items.append(MissionItem(item.seq, item.frame, item.command, item.current, item.autocontinue,
                                 item.param1, item.param2, item.param3, item.param4, x, y, item.z, 0))
    return items


def _follow_progress(events: queue.Queue[tuple[int, int]], texts: list[str], currents: list[int],
                     target: int | None, deadline: float, hold: float) -> bool | None:
    """Follow mission progress into `currents` until MISSION_CURRENT `target` (None: the end) and
    `hold` s more: whether the mission completed, or None at the `deadline` (monotonic s)."""
    complete = False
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
            return complete
    return None


def fly_mavsdk(port: int, mission: Path, target: int | None, timeout: float, wait: float = ARM_WAIT,
               hold: float = 0.0) -> ClientReport:
    """The MAVSDK user's flow (MAVSDK-Python 4.x, synchronous API) against a vehicle that sends
    to udp 127.0.0.1:`port`: upload `mission` with mission_raw, arm, wait `wait` s, start, and
    follow mission progress until MISSION_CURRENT `target` (None: the end) and `hold` s more."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.mission_raw import MissionRaw
    from mavsdk.plugins.telemetry import Telemetry

    deadline = time.monotonic() + timeout
    currents: list[int] = []
    texts: list[str] = []
    events: queue.Queue[tuple[int, int]] = queue.Queue()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = sdk.first_autopilot(30.0)
        if system is None:
            return ClientReport(error="mavsdk: no autopilot within 30 s")
        mission_raw, action, telemetry = MissionRaw(system), Action(system), Telemetry(system)
        telemetry.subscribe_status_text(lambda status, _: texts.append(status.text))
        mission_raw.subscribe_mission_progress(lambda p, _: events.put((p.current, p.total)))
        mission_raw.upload_mission(_mavsdk_items(mission))
        ready_by = time.monotonic() + 30.0  # as MAVSDK's examples wait for health before arming
        while not telemetry.health().is_armable:
            if time.monotonic() > ready_by:
                return ClientReport(error=mavsdk_error(RuntimeError("vehicle not armable within 30 s"), texts),
                                    texts=tuple(texts))
            time.sleep(0.1)  # polling the client's view, not timing the simulation
        action.arm()
        time.sleep(wait)  # the operator's pause this flow is about (docs/mavlink-clients.md R12)
        mission_raw.start_mission()
        complete = _follow_progress(events, texts, currents, target, deadline, hold)
        if complete is None:
            return ClientReport(tuple(currents), False, f"timeout: {timeout:.0f} s wall", tuple(texts))
        try:
            action.disarm()
        except Exception as exc:  # noqa: BLE001 - a refused disarm is reported, the flight already counted
            texts.append(f"(client) disarm failed: {exc}")
        return ClientReport(tuple(currents), complete, None, tuple(texts))
    except Exception as exc:  # noqa: BLE001 - MavsdkError subclasses: the run failed, say where
        time.sleep(0.5)  # the vehicle's STATUSTEXT saying why may follow its refusal
        return ClientReport(tuple(currents), False, mavsdk_error(exc, texts), tuple(texts))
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
