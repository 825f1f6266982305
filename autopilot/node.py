"""The autopilot on a CAN bus: reads navigation-state frames, runs the brain, sends actuators.

- lockstep: event driven; each new state frame k is answered with the actuator frame k (not
  while the brain is disarmed: the plant then waits, so simulated time runs only armed). A state
  frame that repeats k (the plant re-announcing after a lost frame) is answered with the same
  actuator frame again; a counter that goes back means the plant restarted: the controller's
  memories are reset.
- real time: a fixed-rate loop (default 50 Hz, `speedup` to run faster than the wall clock)
  that uses the newest state frame, waiting up to half a period for it when the plant's next
  sample is not in yet (the plant ticks on its own clock). When no new state has arrived for
  `stale_periods` control periods the plant is declared silent: zero forces are commanded, the
  status frame reports RX_TIMEOUT and an event is logged; control resumes when new state arrives
  (with fresh memories if the plant restarted).

Health (docs/health.md): what the node sees goes to `Brain.condition(key, severity, text)`
(MAV_SEVERITY_*; None = cleared), which the MAVLink brain turns into HEARTBEAT, SYS_STATUS and
STATUSTEXT:
- "navigation" CRITICAL: no navigation state (real time: stale; lockstep: none while armed for
  `lockstep_timeout`); forces are zero meanwhile. Cleared when state is back.
- "plant" CRITICAL: the plant's status frame reports NON_FINITE, RX_TIMEOUT or SECOND_SENDER,
  or mode FAULT; cleared when its status is clean of those (RX_REJECTED and TX_FAILED, which a
  node keeps once a bad frame was seen, are only logged).
- "bus" CRITICAL: an ActuatorCommand that is not ours is on the bus (a second sender); cleared
  FOREIGN_HOLD seconds after the last one.
- "plant_stalled" CRITICAL (lockstep): the plant re-announces a counter our command already
  answered for longer than `lockstep_timeout`: it stopped advancing. Cleared when it advances.
- "timing" CRITICAL (real time): more than `TimingWatch.trip` of the last `TimingWatch.window`
  periods overran or missed their deadline (the `Pacer` figures); cleared once no more than
  `TimingWatch.recover` of them do. The loop's load goes to the vehicle's SYS_STATUS.
- "control" EMERGENCY: the brain raised in `step` (zero forces are sent); "software" CRITICAL:
  it raised in `poll` or `idle`. Logged with the traceback at most once a second, cleared after
  a second without error. Nothing a ground station or the bus sends stops the loop.
Forces are clamped to the DBC ranges (non-finite: 0) before they are encoded
(`link.can.contract.clamp_actuator`), counted in `clamped_commands` and logged once a second.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import ControlOutput
from autopilot.kernel.loop import Every, Pacer, TimingWatch, percentile
from autopilot.kernel.node import NodeLoop
from autopilot.record import COLUMNS, step_row
from link.can.contract import (
    ActuatorFlags,
    ActuatorFrame,
    Fault,
    LockstepCommand,
    LockstepFrame,
    NodeId,
    NodeMode,
    StateFrame,
    StatusFrame,
    clamp_actuator,
    encode_actuator,
)
from link.wire import ZERO_WRENCH, VehicleState, Wrench

log = logging.getLogger("autopilot")

CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
EMERGENCY = mavlink.MAV_SEVERITY_EMERGENCY
PLANT_CRITICAL_FAULTS = Fault.NON_FINITE | Fault.RX_TIMEOUT | Fault.SECOND_SENDER  # of the plant's status frame
FOREIGN_HOLD = 5.0  # s without a foreign actuator command before the "bus" condition clears
ERROR_HOLD = 1.0  # s without an error before "control" / "software" clear; also the log interval
# the bits every step tests, as plain ints: an operation with an enum flag costs a microsecond
_LOCKSTEP, _ARMED, _FAILSAFE = int(ActuatorFlags.LOCKSTEP), int(ActuatorFlags.ARMED), int(ActuatorFlags.FAILSAFE)
_SECOND_SENDER = int(Fault.SECOND_SENDER)


class LoopReport(Protocol):
    """Where the loop's own figures go (the MAVLink vehicle: SYS_STATUS's load, the run's stats)."""

    stats: dict[str, int]

    def set_loop_load(self, fraction: float) -> None: ...


class Brain(Protocol):
    """What the node asks of whatever decides the forces (path follower, MAVLink vehicle).
    `step` returns the wrench and the controller's output (None: no law ran, no record);
    `vehicle` takes the loop's load and figures (None: nobody to tell)."""

    vehicle: LoopReport | None

    def step(self, t: float, state: VehicleState, periods: int = 1) -> tuple[Wrench, ControlOutput | None]: ...

    def plant_lost(self, t: float) -> None: ...

    def plant_back(self, t: float, restarted: bool) -> None: ...

    def finished(self, t: float) -> bool: ...

    def poll(self, now: float) -> None: ...

    def observe(self, t: float, state: VehicleState) -> None: ...

    def plant_ended(self, t: float) -> bool: ...

    def idle(self, seconds: float) -> None: ...

    def condition(self, key: str, severity: int | None, text: str) -> None:
        """Health condition `key` holds with MAV_SEVERITY_* `severity` (None: it cleared);
        called every step while it holds (module docstring, docs/health.md)."""
        ...

    @property
    def armed(self) -> bool: ...


class AutopilotNode(NodeLoop):
    """One autopilot process's loop over a python-can bus (see module docstring)."""

    role = "autopilot"
    node_id = NodeId.AUTOPILOT

    def __init__(self, bus, brain: Brain, period: float = 0.02, profile: str = "fd", lockstep: bool = True,
                 speedup: float = 1.0, stale_periods: float = 2.5, lockstep_timeout: float = 1.0,
                 log_path: Path | None = None, clock: Callable[[], float] = time.monotonic, telemetry=None) -> None:
        super().__init__(bus, period, profile, lockstep, speedup, log_path, COLUMNS, clock, telemetry, log)
        self.brain = brain
        # at speedup 1 the 2.5 periods (50 ms) apply as such. Above it the plant waits for our
        # command up to 100 ms of wall time before it steps on (the speedup is a ceiling,
        # docs/realtime.md), so a state can be that late without anything being lost: a floor of
        # 250 ms keeps a loaded machine's scheduling from reading as a lost plant
        self.stale_wall = max(stale_periods * period / speedup, 0.05 if speedup <= 1.0 else 0.25)
        self.lockstep_timeout = lockstep_timeout
        self._logged_path = None
        self.last_counter: int | None = None
        self.last_t = 0.0
        self.lost = False
        self.lost_events = self.zero_commands = self.restarts = 0
        self.detect_delays: list[float] = []
        self.compute_times: list[float] = []
        self.sample_waits: list[float] = []  # real time: wake-up to the plant's sample (or give-up)
        self._last_frames: list = []
        self._waiting: StateFrame | None = None
        self.plant_faults = 0
        self.foreign_commands = 0  # ActuatorCommand frames from another sender (_foreign_command)
        self._foreign_at = -math.inf
        self._plant_mode: int | None = None
        self.conditions: dict[str, int] = {}  # what the node told the brain: key -> severity
        self._repeat_since: float | None = None  # lockstep: the plant re-announces an answered counter
        self.timing = TimingWatch()
        self.clamped_commands = 0
        self._log_clamp = Every(1.0)
        self._errors: dict[str, float] = {}  # "control" / "software": time of the last error
        self._error_logged: dict[str, float] = {}
        self.brain_errors = 0
        self._work = 0.0  # real time: the last iteration's work over the interval

    # ---------------------------------------------------------------- wire
    def _send_actuator(self, counter: int, t: float, wrench: Wrench) -> None:
        flags = _LOCKSTEP if self.lockstep else 0
        if self.brain.armed:
            flags |= _ARMED
        if self.lost:
            flags |= _FAILSAFE
        forces, changed = clamp_actuator(self.profile, *wrench)
        if changed:
            self.clamped_commands += 1
            if self._log_clamp.due(self.clock()):
                log.warning("t=%.2f s: actuator command %s clamped to the CAN contract's range (%s -> %s); "
                            "%d commands clamped so far", t, ", ".join(changed), tuple(wrench), forces,
                            self.clamped_commands)
        self._last_frames = encode_actuator(self.profile, counter, t, *forces, flags=flags)
        self._send(self._last_frames)

    # --------------------------------------------------------------- health
    def _condition(self, key: str, severity: int | None, text: str) -> None:
        """Tell the brain (every call while a condition holds; a clear only once)."""
        if severity is None:
            if self.conditions.pop(key, None) is None:
                return
        else:
            self.conditions[key] = severity
        try:
            self.brain.condition(key, severity, text)
        except Exception:  # noqa: BLE001 - reporting a problem must not become one
            log.exception("brain.condition(%r) failed", key)

    def _brain_error(self, key: str, severity: int, what: str, exc: Exception) -> None:
        now = self.clock()
        self.brain_errors += 1
        self._errors[key] = now
        if now - self._error_logged.get(key, -math.inf) >= ERROR_HOLD:
            self._error_logged[key] = now
            log.error("%s raised (%d errors so far)", what, self.brain_errors, exc_info=exc)
        self._condition(key, severity, f"internal error in {what}: {type(exc).__name__}: {exc}"[:200])

    def _brain_ok(self, key: str) -> None:
        if key in self.conditions and self.clock() - self._errors.get(key, -math.inf) >= ERROR_HOLD:
            self._condition(key, None, "control back" if key == "control" else "software error gone")

    def _poll(self, now: float) -> None:
        try:
            self.brain.poll(now)
        except Exception as exc:  # noqa: BLE001 - see the module docstring
            self._brain_error("software", CRITICAL, "brain.poll", exc)
        else:
            self._brain_ok("software")

    def _idle(self, seconds: float) -> None:
        try:
            self.brain.idle(seconds)
        except Exception as exc:  # noqa: BLE001 - see the module docstring
            self._brain_error("software", CRITICAL, "brain.idle", exc)

    def _status(self, now: float) -> None:
        self._watch_foreign(now)
        self._send_status(now, NodeMode.FAULT if self.lost else NodeMode.RUNNING)

    def _receive(self, timeout: float):
        return self.link.receive(timeout)

    # --------------------------------------------------------------- control
    def sample_time(self, frame: StateFrame) -> float:
        """t_k = k * period: exact in both profiles (the classic profile carries t as float32)."""
        return frame.counter * self.period

    def _control(self, frame: StateFrame) -> None:
        state = VehicleState(*frame.values)
        t = self.sample_time(frame)
        started = time.perf_counter()
        gap = frame.counter - self.last_counter if self.last_counter is not None else 1
        periods = gap if 1 <= gap <= 50 else 1  # samples a real-time loop missed
        try:
            wrench, out = self.brain.step(t, state, periods)
        except Exception as exc:  # noqa: BLE001 - see the module docstring: zero forces, EMERGENCY
            self._brain_error("control", EMERGENCY, "brain.step", exc)
            wrench, out = ZERO_WRENCH, None
        else:
            self._brain_ok("control")
        self.compute_times.append(time.perf_counter() - started) if len(self.compute_times) < 200_000 else None
        self._send_actuator(frame.counter, t, wrench)
        self.last_counter, self.last_t = frame.counter, t
        self.stats.steps += 1
        if out is not None:
            self._record(t, state, out)

    def _record(self, t: float, state: VehicleState, out: ControlOutput) -> None:
        """The step's record, built once (`autopilot.record.step_row`), to the CSV and Rerun (a
        step on no path yet, e.g. the attitude recovery right after arming, to the CSV only)."""
        telemetry = self.telemetry if out.path is not None else None
        if telemetry is None and not self.csv.enabled:
            return
        row = step_row(t, state, out)
        self.csv.append(row)
        if telemetry is not None:
            if out.path is not self._logged_path:
                self._logged_path = out.path
                telemetry.log_path(out.path, t=t)
            telemetry.record(row)

    def _on_state(self, frame: StateFrame, now: float) -> bool:
        """Handle a state frame; True when the brain says the run is finished."""
        if self.lockstep and not self.brain.armed:
            # lockstep holds the plant while disarmed: simulated time starts at arming
            if self.lost:  # state is here again (a restarted plant is seen as such at arming)
                self._state_back(frame, restarted=False)
            self.brain.observe(self.sample_time(frame), VehicleState(*frame.values))
            self._waiting = frame
            return False
        restarted = self.last_counter is not None and frame.counter < self.last_counter
        if restarted:
            self.restarts += 1
        if self.lost or restarted:
            self._state_back(frame, restarted)
        if frame.counter == self.last_counter and self._last_frames:
            self._send(self._last_frames)  # the plant re-announced: our frame was lost, or it is stuck
            self._check_stalled(frame, now)
            return False
        self._repeat_since = None
        if "plant_stalled" in self.conditions:
            self._condition("plant_stalled", None, f"plant advancing again (step {frame.counter})")
        self._control(frame)
        return self.brain.finished(self.sample_time(frame))

    def _state_back(self, frame: StateFrame, restarted: bool) -> None:
        self.lost = False
        self.faults &= ~Fault.RX_TIMEOUT
        self.brain.plant_back(self.sample_time(frame), restarted)
        self._condition("navigation", None, "navigation state back" + (" (plant restarted)" if restarted else ""))

    def _check_stalled(self, frame: StateFrame, now: float) -> None:
        """Lockstep: the plant re-announces step k although command k was sent. Once is a lost
        frame; for longer than `lockstep_timeout` it has stopped advancing."""
        if not self.lockstep:
            return
        if self._repeat_since is None:
            self._repeat_since = now
        elif now - self._repeat_since > self.lockstep_timeout:
            self._condition("plant_stalled", CRITICAL,
                            f"plant stalled at step {frame.counter} (t={self.sample_time(frame):.2f} s): "
                            "it re-announces the state it was commanded from")

    def _is_new_state(self, frame) -> bool:
        return isinstance(frame, StateFrame) and frame.counter != self.last_counter

    def _plant_status(self, frame: StatusFrame) -> None:
        if frame.node_id != NodeId.PLANT:
            return
        if frame.faults != self.plant_faults or frame.mode != self._plant_mode:
            self.plant_faults, self._plant_mode = frame.faults, frame.mode
            names = [f.name for f in Fault if f & frame.faults] or ["none"]
            normal = frame.mode == NodeMode.RUNNING and not frame.faults
            log.log(logging.INFO if normal else logging.WARNING, "plant status %s, faults: %s",
                    NodeMode(frame.mode).name, ", ".join(map(str, names)))
        problems = [str(f.name) for f in Fault if f & frame.faults & PLANT_CRITICAL_FAULTS]
        if frame.mode == NodeMode.FAULT:
            problems.insert(0, "mode FAULT")
        if problems:
            self._condition("plant", CRITICAL, "plant fault: " + ", ".join(problems))
        else:
            self._condition("plant", None, "plant status clean again")

    def _foreign_command(self, now: float) -> None:
        """An ActuatorCommand on the bus that is not ours (a node never receives its own): a
        second sender is commanding the plant. Reported (the "bus" condition, CRITICAL, the
        SECOND_SENDER fault bit) until none has been seen for FOREIGN_HOLD seconds."""
        self.foreign_commands += 1
        self._foreign_at = now
        self.faults |= Fault.SECOND_SENDER
        self._condition("bus", CRITICAL, f"another sender of actuator commands on the bus "
                                         f"({self.foreign_commands} frames so far)")

    def _watch_foreign(self, now: float) -> None:
        if self.faults & _SECOND_SENDER and now - self._foreign_at > FOREIGN_HOLD:
            self.faults &= ~Fault.SECOND_SENDER
            self._condition("bus", None, f"no other actuator commands for {FOREIGN_HOLD:g} s")

    def _declare_lost(self, since: float, now: float) -> None:
        if self.last_counter is None:
            return  # no plant seen yet: nothing to answer, nothing lost
        if not self.lost:
            self.lost = True
            self.lost_events += 1
            self.detect_delays.append(now - since)
            self.faults |= Fault.RX_TIMEOUT
            self.brain.plant_lost(self.last_t)
        self._condition("navigation", CRITICAL, "navigation state lost: zero forces")
        self._send_actuator(self.last_counter or 0, self.last_t, ZERO_WRENCH)
        self.zero_commands += 1

    # ------------------------------------------------------------------ loops
    def sim_time(self) -> float:
        return self.last_t

    def extra_stats(self) -> dict:
        vehicle = self.brain.vehicle
        return {
            "plant_lost_events": self.lost_events,
            "zero_force_commands": self.zero_commands,
            "plant_restarts": self.restarts,
            "foreign_commands": self.foreign_commands,
            "plant_lost_detect_ms": [d * 1e3 for d in self.detect_delays],
            "compute_p50_ms": percentile(self.compute_times, 0.5) * 1e3,
            "compute_p99_ms": percentile(self.compute_times, 0.99) * 1e3,
            "sample_wait_p50_ms": percentile(self.sample_waits, 0.5) * 1e3,
            "sample_wait_p99_ms": percentile(self.sample_waits, 0.99) * 1e3,
            "sample_wait_max_ms": max(self.sample_waits, default=math.nan) * 1e3,
            "clamped_commands": self.clamped_commands,
            "brain_errors": self.brain_errors,
            "conditions": dict(self.conditions),
            "mavlink": dict(vehicle.stats) if vehicle is not None else {},
        }

    def _run_lockstep(self, should_stop: Callable[[], bool]) -> None:
        last_state = self.clock()
        while not should_stop():
            now = self.clock()
            self._poll(now)
            self._status(now)
            if self._waiting is not None and self.brain.armed:
                frame, self._waiting = self._waiting, None
                if self._on_state(frame, now):
                    return
                continue
            frame = self._receive(min(0.05, self.lockstep_timeout))
            now = self.clock()
            if isinstance(frame, StateFrame):
                last_state = now
                if self._on_state(frame, now):
                    return
            elif isinstance(frame, LockstepFrame) and frame.command == LockstepCommand.END:
                log.info("plant ended the run at step %d", frame.step)
                if self.brain.plant_ended(self.last_t):
                    return
            elif isinstance(frame, StatusFrame):
                self._plant_status(frame)
            elif isinstance(frame, ActuatorFrame):
                self._foreign_command(now)
            elif now - last_state > self.lockstep_timeout and self.brain.armed:
                self._declare_lost(last_state, now)
                last_state = now

    def _run_realtime(self, should_stop: Callable[[], bool]) -> None:
        pacer = Pacer(self.period, self.speedup, self.clock)
        last_state = self.clock()
        seen = (0, 0)  # the pacer's overruns and missed deadlines so far
        while not should_stop():
            now = pacer.wait(self._idle)
            counted = (pacer.overruns, pacer.missed_deadlines)
            self._watch_timing(counted != seen)
            seen = counted
            newest: StateFrame | None = None
            ended = False
            # the plant ticks on its own clock: when its next sample is not in yet, wait for it
            # for up to half a period rather than skip it (the two loops then stay in phase);
            # that wait is the loop's input, not its work (reported as sample_wait_*)
            wait = 0.5 * pacer.interval if self.last_counter is not None and not self.lost else 0.0
            for frame in self.link.drain(wait, until=self._is_new_state):
                if isinstance(frame, StateFrame):
                    newest = frame
                elif isinstance(frame, LockstepFrame) and frame.command == LockstepCommand.END:
                    ended = self.brain.plant_ended(self.last_t)
                elif isinstance(frame, StatusFrame):
                    self._plant_status(frame)
                elif isinstance(frame, ActuatorFrame):
                    self._foreign_command(now)
            if len(self.sample_waits) < 200_000:
                self.sample_waits.append(pacer.begin_work() - now)
            self._poll(now)
            self._status(now)
            if newest is not None and newest.counter != self.last_counter:
                last_state = now
                if self._on_state(newest, now):
                    break
            elif now - last_state > self.stale_wall:
                self._declare_lost(last_state, now)
            if ended:
                log.info("plant ended the run at t=%.2f s", self.last_t)
                break
            self._work = (self.clock() - (pacer.work_start or now)) / pacer.interval
        self.stats.take(pacer)

    def _watch_timing(self, late: bool) -> None:
        """Real time, after each wake-up: was the last period late (Pacer), and what was its work."""
        change = self.timing.add(late, self._work)
        if self.brain.vehicle is not None:
            self.brain.vehicle.set_loop_load(self.timing.load)
        if self.timing.failing:
            self._condition("timing", CRITICAL,
                            f"control loop cannot keep its {self.period * 1e3:g} ms period: "
                            f"{self.timing.late_fraction:.0%} of the last {self.timing.window} late")
        elif change is False:
            self._condition("timing", None, "control loop keeps its period again")
