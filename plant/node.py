"""The plant on a CAN bus: reads actuator frames, integrates, answers with navigation state.

Counter semantics (the contract of link/can/auv.dbc): the plant publishes NavigationState with
counter k for the state at t = k * period; an ActuatorCommand with counter k is the command
computed on that state and is applied from t_k to t_k+1.
- lockstep: the plant advances from k to k+1 only when the command for k has arrived; while it
  waits it re-publishes state k every `announce_interval` wall seconds, so a lost frame, a
  restarted autopilot or a restarted hub costs time, never a step.
- real time (docs/realtime.md): the plant holds its initial state until the first command
  answers it, then advances on the wall clock (period / speedup) with the newest valid command.
  At speedup 1 the wall clock rules, as hardware in the loop: the plant advances every period
  with the last command, late or not. Above 1 the speedup is a ceiling: the plant does not
  advance from k to k+1 before the command for k has arrived, waiting for it up to
  `command_wait` wall seconds (then it applies the held command and counts a stall), and its
  pacer re-bases its deadlines after a late step, so the simulated clock slows down when the
  machine cannot keep the period. In both, when no new command has arrived for
  `command_timeout` seconds (simulated above x1, wall at x1) it applies zero forces (fault
  RX_TIMEOUT, and above x1 no more waiting) until commands return. The achieved speedup is
  reported in the stats and logged every ~10 s while below 90 % of the request.
- every attitude is a state: theta and psi are published wrapped to [-pi, pi]. Only a state the
  wire cannot carry (non-finite, beyond the CAN contract's ranges) is never published: the
  plant then holds its last valid state for the rest of the run, reports NON_FINITE in its
  status frame and keeps answering (re-publishing the held state).
Malformed frames are rejected by the decoder, counted and reported in the status frame.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from autopilot.kernel.loop import Every, Pacer, SpeedupMeter, percentile
from autopilot.kernel.node import NodeLoop
from link.can.contract import (
    STATE_FIELDS,
    STATE_MESSAGE,
    ActuatorFlags,
    ActuatorFrame,
    Fault,
    LockstepCommand,
    NodeId,
    NodeMode,
    dbc_message,
    encode_lockstep,
    encode_state,
)
from link.wire import ZERO_WRENCH, VehicleState, Wrench
from plant.actuators import VEHICLE_ACTUATORS, ActuatorLimits
from plant.plant import Plant

log = logging.getLogger("plant")

SECOND_SENDER_HOLD = 5.0  # s without conflicting commands before SECOND_SENDER clears
SECOND_SENDER_CONFLICTS = 3  # conflicts within SECOND_SENDER_HOLD that make a second sender
# the bits every step tests, as plain ints: an operation with an enum flag costs a microsecond
_FAILSAFE, _SECOND_SENDER = int(ActuatorFlags.FAILSAFE), int(Fault.SECOND_SENDER)

#: Columns of the plant's CSV (plant.csv): time, the true state, the applied wrench and the
#: counter of the command applied (-1: none, zero forces).
PLANT_CSV_COLUMNS = ("t", "x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
                 "tau_u", "tau_q", "tau_r", "command_counter")


def published_values(state: VehicleState) -> tuple[float, ...]:
    """The 10 state values the plant puts on the wire: theta and psi wrapped to [-pi, pi] (IEEE
    remainder, exact inside that range) so the float32 signals keep their resolution however
    many loops or turns the vehicle has made."""
    return (*state[:3], math.remainder(state.theta, 2 * math.pi), math.remainder(state.psi, 2 * math.pi),
            *state[5:])


@functools.cache
def wire_ranges() -> tuple[tuple[str, float, float], ...]:
    """(name, low, high) of each published state value, from the DBC's NavigationState signals
    (the classic profile's parts carry the same ranges)."""
    message = dbc_message(STATE_MESSAGE["fd"])
    signals = (message.get_signal_by_name(name) for name in STATE_FIELDS)
    return tuple((s.name, float(s.minimum), float(s.maximum)) for s in signals)


def invalid_state(state: VehicleState) -> str | None:
    """Why `state` cannot be put on the wire (a non-finite value, a published value outside its
    CAN contract range), or None. Every attitude is valid: the model covers the whole circle."""
    if not all(map(math.isfinite, state)):
        return "non-finite state"
    for (name, low, high), value in zip(wire_ranges(), published_values(state)):
        if not low <= value <= high:
            return f"{name} = {value:g} outside the CAN contract's range [{low:g}, {high:g}]"
    return None


class PlantNode(NodeLoop):
    """One plant process's loop over a python-can bus (see module docstring). Its `faults`:
    RX_TIMEOUT, NON_FINITE and SECOND_SENDER."""

    role = "plant"
    node_id = NodeId.PLANT

    def __init__(self, bus, plant: Plant, period: float = 0.02, profile: str = "fd", lockstep: bool = True,
                 speedup: float = 1.0, command_timeout: float = 0.1, announce_interval: float = 0.25,
                 duration: float | None = None, log_path: Path | None = None,
                 clock: Callable[[], float] = time.monotonic, telemetry=None,
                 command_wait: float | None = None, sleep: Callable[[float], None] = time.sleep,
                 actuators: ActuatorLimits = VEHICLE_ACTUATORS) -> None:
        """`command_wait`: above x1, the wall seconds the plant waits for the command on its
        state before it applies the held one (default max(command_timeout / speedup, 0.1): a hub
        or scheduler hiccup is not a lost autopilot). `clock` and `sleep` are the wall clock's
        (a test injects a simulated one)."""
        plant.substeps(period)  # validates period against the RK4 step
        super().__init__(bus, period, profile, lockstep, speedup, log_path, PLANT_CSV_COLUMNS, clock, telemetry, log)
        self.plant = plant
        self.command_timeout = command_timeout
        self.announce_interval = announce_interval
        self.duration = duration
        self.sleep = sleep
        self.command_wait = max(command_timeout / speedup, 0.1) if command_wait is None else command_wait
        self.k = 0
        self.stale_commands = 0
        self.actuators = actuators  # what the vehicle's actuators can give (plant/actuators.py)
        self.saturated_commands = 0
        self.conflicting_commands = 0
        self._commands_seen: dict[int, tuple[float, float, float]] = {}  # counter -> the first wrench
        self._conflict_at = -math.inf
        self._log_conflict = Every(1.0)
        self._conflicts: deque[float] = deque()  # times of the recent conflicts
        self._log_saturation = Every(1.0)
        self.command_waits = 0  # above x1: steps that waited for their command ...
        self.command_wait_time = 0.0  # ... for this many wall seconds in all
        self.command_stalls = 0  # ... and steps whose command did not come within command_wait
        self.meter: SpeedupMeter | None = None
        self.diverged: str | None = None
        self.round_trips: list[float] = []
        self._published_at: dict[int, float] = {}

    # ---------------------------------------------------------------- wire
    def publish_state(self) -> None:
        self._published_at.setdefault(self.k, self.clock())
        self._send(encode_state(self.profile, self.k, self.plant.t, published_values(self.plant.state)))

    def _status(self, now: float, mode: NodeMode) -> None:
        if self.faults & _SECOND_SENDER and now - self._conflict_at > SECOND_SENDER_HOLD:
            self.faults &= ~Fault.SECOND_SENDER
        self._send_status(now, mode)

    def _receive(self, timeout: float) -> ActuatorFrame | None:
        frame = self.link.receive(timeout)
        if not isinstance(frame, ActuatorFrame):
            return None
        self._note_command(frame)
        return frame

    def _note_command(self, frame: ActuatorFrame) -> None:
        """Two different commands for the same counter: a second sender on the bus (issue 12: a
        second "autopilot" drove the plant). Counted, logged at most once a second, and reported
        as SECOND_SENDER in the status frame once SECOND_SENDER_CONFLICTS of them came within
        SECOND_SENDER_HOLD seconds (a restarted autopilot re-answering one step is not a second
        sender), until none for SECOND_SENDER_HOLD seconds."""
        if frame.flags & _FAILSAFE:
            return  # the autopilot zeroing its last command while it has no state: its own
        wrench = (frame.tau_u, frame.tau_q, frame.tau_r)
        seen = self._commands_seen.get(frame.counter)
        if seen is None:
            self._commands_seen[frame.counter] = wrench
            if len(self._commands_seen) > 256:
                self._commands_seen.pop(next(iter(self._commands_seen)))
            return
        if seen == wrench:
            return  # the autopilot repeating its frame (lockstep re-announce)
        self.conflicting_commands += 1
        now = self.clock()
        self._conflict_at = now
        self._conflicts.append(now)
        while self._conflicts and now - self._conflicts[0] > SECOND_SENDER_HOLD:
            self._conflicts.popleft()
        if len(self._conflicts) >= SECOND_SENDER_CONFLICTS:  # one alone is a restarted autopilot
            self.faults |= Fault.SECOND_SENDER
        if self._log_conflict.due(now):
            log.warning("conflicting actuator commands for step %d: %s and %s (%d so far): a second sender",
                        frame.counter, seen, wrench, self.conflicting_commands)

    # --------------------------------------------------------------- physics
    def _advance(self, wrench: Wrench, counter: int, publish: bool = False) -> None:
        """Apply `wrench` (what the actuators give of it) over one period. `publish` (lockstep):
        put the new state on the bus as soon as it is known, before the CSV row and the telemetry
        of the step are written, which then overlap the autopilot's work instead of delaying it
        (issue 15); what is recorded is the same."""
        if self.diverged is not None:
            return  # the model left its domain: hold the last valid state, keep answering
        applied = self.actuators.apply(wrench)
        if applied != wrench:
            self.saturated_commands += 1
            if self._log_saturation.due(self.clock()):
                log.warning("command %s beyond what the actuators give: applied %s (%d so far)",
                            tuple(round(v, 1) for v in wrench), tuple(round(v, 1) for v in applied),
                            self.saturated_commands)
            wrench = applied
        row = (self.plant.t, *self.plant.state, *wrench, counter) if self.csv.enabled else None
        if not publish and row is not None:
            self.csv.append(row)
        before = (self.plant.state, self.plant.t, self.plant.steps)
        self.plant.advance(wrench, self.period)
        problem = invalid_state(self.plant.state)
        if problem is not None:
            self.plant.state, self.plant.t, self.plant.steps = before
            self.diverged = f"t={self.plant.t:.2f} s: {problem}; the plant holds its last valid state"
            self.faults |= Fault.NON_FINITE
            log.error("vehicle state invalid at %s", self.diverged)
            if publish and row is not None:
                self.csv.append(row)
            return
        self._published_at.pop(self.k, None)
        self.k += 1
        self.stats.steps += 1
        if publish:
            self.publish_state()
            if row is not None:
                self.csv.append(row)
        if self.telemetry is not None:
            t = self.plant.t
            self.telemetry.plant_step(t, self.plant.state, wrench, self.plant.disturbance(t))

    def _done(self) -> bool:
        return self.duration is not None and self.plant.t >= self.duration - 1e-9

    # ------------------------------------------------------------------ loops
    def _record_speed(self) -> None:
        if self.meter is not None:
            warning = self.meter.record(self.clock(), self.plant.t)
            if warning is not None:
                log.warning("%s", warning)

    def sim_time(self) -> float:
        return self.plant.t

    def _starting(self, start: float) -> None:
        if self.lockstep:
            self.meter = SpeedupMeter(None, start, self.plant.t)

    def extra_stats(self) -> dict:
        return {
            "stale_commands": self.stale_commands,
            "saturated_commands": self.saturated_commands,
            "conflicting_commands": self.conflicting_commands,
            "command_waits": self.command_waits,
            "command_wait_s": self.command_wait_time,
            "command_stalls": self.command_stalls,
            "diverged": self.diverged,
            "round_trip_p50_ms": percentile(self.round_trips, 0.5) * 1e3,
            "round_trip_p99_ms": percentile(self.round_trips, 0.99) * 1e3,
        }

    def _stopped(self) -> None:
        if self.meter is not None:
            self.meter.record(self.clock(), self.plant.t)
            self.stats.take_speedup(self.meter)
        self._send(encode_lockstep(self.profile, self.k, LockstepCommand.END, self.period))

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
            held = self.diverged is not None  # a held state is only re-announced, not echoed at once
            self._advance(Wrench(frame.tau_u, frame.tau_q, frame.tau_r), frame.counter, publish=True)
            if not held and self.diverged is None:
                last_publish = self.clock()
            self._record_speed()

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

    def _newer(self, frame: ActuatorFrame, command: ActuatorFrame | None) -> bool:
        """Whether `frame` replaces `command` (a restarted autopilot's counters may go back)."""
        return command is None or frame.counter > command.counter or frame.counter + 50 < command.counter

    def _await_command(self, command: ActuatorFrame,
                       should_stop: Callable[[], bool]) -> tuple[ActuatorFrame | None, bool]:
        """Above x1: wait up to `command_wait` wall seconds for the command on state k (state k is
        re-published once half-way, in case its frame was lost). Returns the newest command that
        came (None: none) and whether it is the one for k (False: a stall)."""
        started = self.clock()
        deadline = started + self.command_wait
        republished = False
        newest: ActuatorFrame | None = None
        while not should_stop() and (now := self.clock()) < deadline:
            if not republished and now >= started + 0.5 * self.command_wait:
                republished = True
                self.publish_state()
            frame = self._receive(min(deadline - now, 0.5 * self.command_wait, 0.05))
            if frame is None:
                continue
            if not self._newer(frame, newest or command):
                self.stale_commands += 1
                continue
            self._accept_round_trip(frame)
            newest = frame
            if frame.counter == self.k:
                break
        self.command_waits += 1
        self.command_wait_time += self.clock() - started
        return newest, newest is not None and newest.counter == self.k

    def _run_realtime(self, should_stop: Callable[[], bool]) -> None:
        ceiling = self.speedup > 1.0
        timeout_wall = max(self.command_timeout / self.speedup, 0.1)  # x1 only
        timed_out = True
        command = self._wait_first_command(should_stop)
        command_time, command_sim = self.clock(), self.plant.t
        pacer = Pacer(self.period, self.speedup, self.clock, rebase=ceiling)
        self.meter = SpeedupMeter(self.speedup, self.clock(), self.plant.t)
        while not should_stop() and not self._done():
            now = pacer.wait(self.sleep)
            for frame in self.link.drain():
                if not isinstance(frame, ActuatorFrame):
                    continue
                self._note_command(frame)
                if self._newer(frame, command):
                    self._accept_round_trip(frame)
                    command, command_time, command_sim = frame, now, self.plant.t
                else:
                    self.stale_commands += 1
            if ceiling:
                stale = command is None or self.plant.t - command_sim > self.command_timeout + 1e-9
                if not stale and command is not None and command.counter != self.k and self.diverged is None:
                    newest, arrived = self._await_command(command, should_stop)
                    if newest is not None:
                        command, command_time, command_sim = newest, self.clock(), self.plant.t
                    if not arrived:
                        self.command_stalls += 1
                    now = pacer.begin_work()  # the wait was input, not work
                    stale = self.plant.t - command_sim > self.command_timeout + 1e-9
            else:
                stale = command is None or now - command_time > timeout_wall
            if stale:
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
            self._record_speed()
        self.stats.take(pacer)
