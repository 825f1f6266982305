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
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from autopilot.control import Controller, ControlOutput
from autopilot.record import COLUMNS, record_row
from link.can_contract import (
    ActuatorFlags,
    Fault,
    LockstepCommand,
    LockstepFrame,
    NodeId,
    NodeMode,
    StateFrame,
    StatusFrame,
    encode_actuator,
    encode_status,
)
from link.loop import CanEndpoint, CsvLog, LoopStats, Pacer, percentile
from link.vehicle import ZERO_WRENCH, VehicleState, Wrench

log = logging.getLogger("autopilot")


class Brain(Protocol):
    """What the node asks of whatever decides the forces (path follower, MAVLink vehicle)."""

    def step(self, t: float, state: VehicleState, periods: int = 1) -> tuple[Wrench, ControlOutput | None]: ...

    def plant_lost(self, t: float) -> None: ...

    def plant_back(self, t: float, restarted: bool) -> None: ...

    def finished(self, t: float) -> bool: ...

    def poll(self, now: float) -> None: ...

    def observe(self, t: float, state: VehicleState) -> None: ...

    def plant_ended(self, t: float) -> bool: ...

    def idle(self, seconds: float) -> None: ...

    @property
    def armed(self) -> bool: ...


class PathFollower:
    """The brain of a scenario run: follow a fixed path with the paper's controller until
    `duration` [s] (no MAVLink; the vehicle counts as armed)."""

    armed = True

    def __init__(self, controller: Controller, duration: float | None = None) -> None:
        self.controller = controller
        self.duration = duration

    def step(self, t: float, state: VehicleState, periods: int = 1) -> tuple[Wrench, ControlOutput | None]:
        out = self.controller.step(state, periods=periods)
        return out.wrench, out

    def plant_lost(self, t: float) -> None:
        log.warning("t=%.2f s: navigation state lost: zero forces", t)

    def plant_back(self, t: float, restarted: bool) -> None:
        log.info("t=%.2f s: navigation state back%s", t, " (plant restarted)" if restarted else "")
        if restarted:  # a new plant: integrals and filters of the old one no longer apply
            self.controller.reset()

    def finished(self, t: float) -> bool:
        return self.duration is not None and t >= self.duration - 1e-9

    def poll(self, now: float) -> None:
        return None

    def observe(self, t: float, state: VehicleState) -> None:
        return None

    def plant_ended(self, t: float) -> bool:
        """The plant finished the scenario: so does the run."""
        return True

    def idle(self, seconds: float) -> None:
        time.sleep(seconds)


class AutopilotNode:
    """One autopilot process's loop over a python-can bus (see module docstring)."""

    def __init__(self, bus, brain: Brain, period: float = 0.02, profile: str = "fd", lockstep: bool = True,
                 speedup: float = 1.0, stale_periods: float = 2.5, lockstep_timeout: float = 1.0,
                 log_path: Path | None = None, path_of: Callable[[], object] | None = None,
                 clock: Callable[[], float] = time.monotonic, telemetry=None) -> None:
        self.bus = bus
        self.brain = brain
        self.period = period
        self.profile = profile
        self.lockstep = lockstep
        self.speedup = speedup
        # a floor of 50 ms wall keeps scheduling and hub hiccups of a loaded machine at high
        # speedups from reading as a lost plant; at speedup 1 the 2.5 periods (50 ms) apply as such
        self.stale_wall = max(stale_periods * period / speedup, 0.05)
        self.lockstep_timeout = lockstep_timeout
        self.clock = clock
        self.telemetry = telemetry
        self._logged_path = None
        self.stats = LoopStats("autopilot", "lockstep" if lockstep else f"realtime x{speedup:g}")
        self.link = CanEndpoint(bus, profile, self.stats, log)
        self.faults = 0  # RX_TIMEOUT; the link adds TX_FAILED and RX_REJECTED
        self.last_counter: int | None = None
        self.last_t = 0.0
        self.lost = False
        self.lost_events = 0
        self.zero_commands = 0
        self.restarts = 0
        self.detect_delays: list[float] = []
        self.compute_times: list[float] = []
        self.sample_waits: list[float] = []  # real time: wake-up to the plant's sample (or give-up)
        self._last_frames: list = []
        self._waiting: StateFrame | None = None
        self.plant_faults = 0
        self._last_status = -math.inf
        self._path_of = path_of
        self.csv = CsvLog(log_path, COLUMNS)

    # ---------------------------------------------------------------- wire
    def _send(self, messages) -> None:
        self.link.send(messages)

    def _send_actuator(self, counter: int, t: float, wrench: Wrench) -> None:
        flags = ActuatorFlags.LOCKSTEP if self.lockstep else 0
        if self.brain.armed:
            flags |= ActuatorFlags.ARMED
        if self.lost:
            flags |= ActuatorFlags.FAILSAFE
        self._last_frames = encode_actuator(self.profile, counter, t, *wrench, flags=int(flags))
        self._send(self._last_frames)

    def _status(self, now: float) -> None:
        if now - self._last_status >= 1.0:
            self._last_status = now
            mode = NodeMode.FAULT if self.lost else NodeMode.RUNNING
            self._send(encode_status(self.profile, NodeId.AUTOPILOT, mode, self.faults | self.link.faults,
                                     self.link.decoder.rejected_total))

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
        wrench, out = self.brain.step(t, state, periods)
        self.compute_times.append(time.perf_counter() - started) if len(self.compute_times) < 200_000 else None
        self._send_actuator(frame.counter, t, wrench)
        self.last_counter, self.last_t = frame.counter, t
        self.stats.steps += 1
        if self.telemetry is not None and out is not None and self._path_of is not None:
            path = self._path_of()
            if path is not self._logged_path:
                self._logged_path = path
                self.telemetry.log_path(path, t=t)
            self.telemetry.autopilot_step(t, out, self.brain_speed(), state)
        if self.csv.enabled and out is not None and self._path_of is not None:
            self.csv.append(record_row(t, state, out, self._path_of(), self.brain_speed(),
                                       getattr(self.brain, "current_item", -1)))

    def brain_speed(self) -> float:
        controller = getattr(self.brain, "controller", None)
        return controller.gains.speed if controller is not None else math.nan

    def _on_state(self, frame: StateFrame, now: float) -> bool:
        """Handle a state frame; True when the brain says the run is finished."""
        if self.lockstep and not self.brain.armed:
            # lockstep holds the plant while disarmed: simulated time starts at arming
            self.brain.observe(self.sample_time(frame), VehicleState(*frame.values))
            self._waiting = frame
            return False
        restarted = self.last_counter is not None and frame.counter < self.last_counter
        if restarted:
            self.restarts += 1
        if self.lost or restarted:
            self.lost = False
            self.faults &= ~Fault.RX_TIMEOUT
            self.brain.plant_back(self.sample_time(frame), restarted)
        if frame.counter == self.last_counter and self._last_frames:
            self._send(self._last_frames)  # the plant re-announced: our frame was lost
            return False
        self._control(frame)
        return self.brain.finished(self.sample_time(frame))

    def _is_new_state(self, frame) -> bool:
        return isinstance(frame, StateFrame) and frame.counter != self.last_counter

    def _plant_status(self, frame: StatusFrame) -> None:
        if frame.node_id == NodeId.PLANT and frame.faults != self.plant_faults:
            self.plant_faults = frame.faults
            names = [f.name for f in Fault if f & frame.faults] or ["none"]
            log.warning("plant status %s, faults: %s", NodeMode(frame.mode).name, ", ".join(map(str, names)))

    def _declare_lost(self, since: float, now: float) -> None:
        if self.last_counter is None:
            return  # no plant seen yet: nothing to answer, nothing lost
        if not self.lost:
            self.lost = True
            self.lost_events += 1
            self.detect_delays.append(now - since)
            self.faults |= Fault.RX_TIMEOUT
            self.brain.plant_lost(self.last_t)
        self._send_actuator(self.last_counter or 0, self.last_t, ZERO_WRENCH)
        self.zero_commands += 1

    # ------------------------------------------------------------------ loops
    def run(self, should_stop: Callable[[], bool] = lambda: False) -> LoopStats:
        start = self.clock()
        try:
            if self.lockstep:
                self._run_lockstep(should_stop)
            else:
                self._run_realtime(should_stop)
        finally:
            self.csv.flush()
            self.stats.wall_time_s = self.clock() - start
            self.stats.sim_time_s = self.last_t
            self.stats.extra = {
                "plant_lost_events": self.lost_events,
                "zero_force_commands": self.zero_commands,
                "plant_restarts": self.restarts,
                "plant_lost_detect_ms": [d * 1e3 for d in self.detect_delays],
                "compute_p50_ms": percentile(self.compute_times, 0.5) * 1e3,
                "compute_p99_ms": percentile(self.compute_times, 0.99) * 1e3,
                "sample_wait_p50_ms": percentile(self.sample_waits, 0.5) * 1e3,
                "sample_wait_p99_ms": percentile(self.sample_waits, 0.99) * 1e3,
                "sample_wait_max_ms": max(self.sample_waits, default=math.nan) * 1e3,
                "rejected_by_reason": self.link.rejected_by_reason(),
                "mavlink": dict(getattr(getattr(self.brain, "vehicle", None), "stats", {}) or {}),
            }
        return self.stats

    def _run_lockstep(self, should_stop: Callable[[], bool]) -> None:
        last_state = self.clock()
        while not should_stop():
            now = self.clock()
            self.brain.poll(now)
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
            elif now - last_state > self.lockstep_timeout and self.brain.armed:
                self._declare_lost(last_state, now)
                last_state = now

    def _run_realtime(self, should_stop: Callable[[], bool]) -> None:
        pacer = Pacer(self.period, self.speedup, self.clock)
        last_state = self.clock()
        while not should_stop():
            now = pacer.wait(self.brain.idle)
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
            if len(self.sample_waits) < 200_000:
                self.sample_waits.append(pacer.begin_work() - now)
            self.brain.poll(now)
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
        self.stats.take(pacer)
