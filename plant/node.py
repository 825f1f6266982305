"""The plant on a CAN bus: reads actuator frames, integrates, answers with navigation state.

Counter semantics (the contract of link/auv.dbc): the plant publishes NavigationState with
counter k for the state at t = k * period; an ActuatorCommand with counter k is the command
computed on that state and is applied from t_k to t_k+1.
- lockstep: the plant advances from k to k+1 only when the command for k has arrived; while it
  waits it re-publishes state k every `announce_interval` wall seconds, so a lost frame, a
  restarted autopilot or a restarted hub costs time, never a step.
- real time: the plant holds its initial state until the first command answers it, then
  advances every period (wall clock / speedup) with the last valid command; when no new
  command has arrived for `command_timeout` simulated seconds it applies zero forces (fault
  RX_TIMEOUT) until commands return.
- a state the model cannot represent (non-finite, |pitch| > 85 deg where eq (1) is singular,
  beyond the CAN contract's ranges) is never published: the plant holds its last valid state,
  reports NON_FINITE in its status frame and keeps answering.
Malformed frames are rejected by the decoder, counted and reported in the status frame.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path

from link.can_contract import (
    ActuatorFrame,
    Fault,
    LockstepCommand,
    NodeId,
    NodeMode,
    encode_lockstep,
    encode_state,
    encode_status,
)
from link.loop import CanEndpoint, CsvLog, LoopStats, Pacer, percentile
from link.vehicle import ZERO_WRENCH, VehicleState, Wrench
from plant.plant import Plant

log = logging.getLogger("plant")

PLANT_COLUMNS = ("t", "x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
                 "tau_u", "tau_q", "tau_r", "command_counter")


def published_values(state: VehicleState) -> tuple[float, ...]:
    """The 10 state values the plant puts on the wire: psi wrapped to [-pi, pi] so the float32
    signal keeps its resolution however many turns the vehicle has made."""
    return (*state[:4], math.remainder(state.psi, 2 * math.pi), *state[5:])


#: |pitch| beyond which eqs (1)-(2) are not a model of the vehicle (psi' = r / cos(theta) is
#: singular at 90 deg)
MAX_PITCH = math.radians(85.0)


def invalid_state(state: VehicleState) -> str | None:
    """Why `state` is outside what the 5-DOF model and the wire can carry, or None."""
    if not all(math.isfinite(v) for v in state):
        return "non-finite state"
    if abs(state.theta) > MAX_PITCH:
        return f"pitch {math.degrees(state.theta):.1f} deg beyond +-{math.degrees(MAX_PITCH):.0f} deg"
    if max(abs(state.x), abs(state.y)) > 1e6 or abs(state.z) > 1e5 or max(map(abs, state[5:])) > 1000:
        return "state outside the CAN contract's ranges"
    return None


class PlantNode:
    """One plant process's loop over a python-can bus (see module docstring)."""

    def __init__(self, bus, plant: Plant, period: float = 0.02, profile: str = "fd", lockstep: bool = True,
                 speedup: float = 1.0, command_timeout: float = 0.1, announce_interval: float = 0.25,
                 duration: float | None = None, log_path: Path | None = None,
                 clock: Callable[[], float] = time.monotonic, telemetry=None) -> None:
        plant.substeps(period)  # validates period against the RK4 step
        self.bus = bus
        self.plant = plant
        self.period = period
        self.profile = profile
        self.lockstep = lockstep
        self.speedup = speedup
        self.command_timeout = command_timeout
        self.announce_interval = announce_interval
        self.duration = duration
        self.clock = clock
        self.telemetry = telemetry
        self.k = 0
        self.stats = LoopStats("plant", "lockstep" if lockstep else f"realtime x{speedup:g}")
        self.link = CanEndpoint(bus, profile, self.stats, log)
        self.faults = 0  # RX_TIMEOUT and NON_FINITE; the link adds TX_FAILED and RX_REJECTED
        self.stale_commands = 0
        self.diverged: str | None = None
        self.round_trips: list[float] = []
        self._published_at: dict[int, float] = {}
        self.csv = CsvLog(log_path, PLANT_COLUMNS)
        self._last_status = -math.inf

    # ---------------------------------------------------------------- wire
    def _send(self, messages) -> None:
        self.link.send(messages)

    def publish_state(self) -> None:
        self._published_at.setdefault(self.k, self.clock())
        self._send(encode_state(self.profile, self.k, self.plant.t, published_values(self.plant.state)))

    def _status(self, now: float, mode: NodeMode) -> None:
        if now - self._last_status >= 1.0:
            self._last_status = now
            self._send(encode_status(self.profile, NodeId.PLANT, mode, self.faults | self.link.faults,
                                     self.link.decoder.rejected_total))

    def _receive(self, timeout: float) -> ActuatorFrame | None:
        frame = self.link.receive(timeout)
        return frame if isinstance(frame, ActuatorFrame) else None

    # --------------------------------------------------------------- physics
    def _advance(self, wrench: Wrench, counter: int) -> None:
        if self.diverged is not None:
            return  # the model left its domain: hold the last valid state, keep answering
        self._log_row(wrench, counter)
        before = (self.plant.state, self.plant.t, self.plant.steps)
        self.plant.advance(wrench, self.period)
        problem = invalid_state(self.plant.state)
        if problem is not None:
            self.plant.state, self.plant.t, self.plant.steps = before
            self.diverged = f"t={self.plant.t:.2f} s: {problem}; the plant holds its last valid state"
            self.faults |= Fault.NON_FINITE
            log.error("vehicle state invalid at %s", self.diverged)
            return
        self._published_at.pop(self.k, None)
        self.k += 1
        self.stats.steps += 1
        if self.telemetry is not None:
            t = self.plant.t
            self.telemetry.plant_step(t, self.plant.state, wrench, self.plant.disturbance(t))

    def _log_row(self, wrench: Wrench, counter: int) -> None:
        if self.csv.enabled:
            self.csv.append((self.plant.t, *self.plant.state, *wrench, counter))

    def _done(self) -> bool:
        return self.duration is not None and self.plant.t >= self.duration - 1e-9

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
            self.stats.sim_time_s = self.plant.t
            self.stats.extra = {
                "stale_commands": self.stale_commands,
                "diverged": self.diverged,
                "round_trip_p50_ms": percentile(self.round_trips, 0.5) * 1e3,
                "round_trip_p99_ms": percentile(self.round_trips, 0.99) * 1e3,
                "rejected_by_reason": self.link.rejected_by_reason(),
            }
            self._send(encode_lockstep(self.profile, self.k, LockstepCommand.END, self.period))
        return self.stats

    def _accept_round_trip(self, frame: ActuatorFrame) -> None:
        sent = self._published_at.get(frame.counter)
        if sent is not None and len(self.round_trips) < 200_000:
            self.round_trips.append(self.clock() - sent)

    def _run_lockstep(self, should_stop: Callable[[], bool]) -> None:
        self._send(encode_lockstep(self.profile, self.k, LockstepCommand.READY, self.period))
        self.publish_state()
        last_publish = self.clock()
        while not should_stop() and not self._done():
            now = self.clock()
            self._status(now, NodeMode.FAULT if self.diverged else NodeMode.RUNNING)
            wait = self.announce_interval - (now - last_publish)
            frame = self._receive(max(0.0, wait))
            if frame is None:
                if self.clock() - last_publish >= self.announce_interval:
                    self._send(encode_lockstep(self.profile, self.k, LockstepCommand.READY, self.period))
                    self.publish_state()
                    last_publish = self.clock()
                continue
            if frame.counter != self.k:
                self.stale_commands += 1
                continue
            self._accept_round_trip(frame)
            self._advance(Wrench(frame.tau_u, frame.tau_q, frame.tau_r), frame.counter)
            if self.diverged is None:  # a held state is only re-announced, not echoed at once
                self.publish_state()
                last_publish = self.clock()

    def _wait_first_command(self, should_stop: Callable[[], bool]) -> ActuatorFrame | None:
        """Hold the initial state (re-published every announce_interval) until the autopilot
        answers it: the simulated clock starts when there is someone to fly the vehicle."""
        last_publish = -math.inf
        while not should_stop():
            if self.clock() - last_publish >= self.announce_interval:
                self.publish_state()
                last_publish = self.clock()
            frame = self._receive(0.05)
            if frame is not None and frame.counter == self.k:
                self._accept_round_trip(frame)
                return frame
        return None

    def _run_realtime(self, should_stop: Callable[[], bool]) -> None:
        # a floor of 100 ms wall: at high speedups a hub or scheduler hiccup is not a lost autopilot
        timeout_wall = max(self.command_timeout / self.speedup, 0.1)
        timed_out = True
        command = self._wait_first_command(should_stop)
        command_time = self.clock()
        pacer = Pacer(self.period, self.speedup, self.clock)
        while not should_stop() and not self._done():
            now = pacer.wait()
            for frame in self.link.drain():
                if not isinstance(frame, ActuatorFrame):
                    continue
                newer = command is None or frame.counter > command.counter or frame.counter + 50 < command.counter
                if newer:
                    self._accept_round_trip(frame)
                    command, command_time = frame, now
                else:
                    self.stale_commands += 1
            if command is None or now - command_time > timeout_wall:
                if not timed_out:
                    log.warning("no actuator command for %.3f s: zero forces", self.command_timeout)
                timed_out = True
                self.faults |= Fault.RX_TIMEOUT
                wrench, counter = ZERO_WRENCH, -1
            else:
                if timed_out and command is not None:
                    log.info("actuator commands resumed at counter %d", command.counter)
                timed_out = False
                self.faults &= ~Fault.RX_TIMEOUT
                wrench, counter = Wrench(command.tau_u, command.tau_q, command.tau_r), command.counter
            self._status(now, NodeMode.FAULT if timed_out or self.diverged else NodeMode.RUNNING)
            self._advance(wrench, counter)
            self.publish_state()
        self.stats.take(pacer)
