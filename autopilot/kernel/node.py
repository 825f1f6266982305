"""The skeleton both processes' loops share (`autopilot.node.AutopilotNode`,
`plant.node.PlantNode`): the CAN endpoint and its figures, the CSV, the status frame once a
second, and `run`, which picks the lockstep or real-time loop and leaves the run's figures in
`stats` whatever happened. Each node writes its two loops and says what it adds to the figures."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from autopilot.kernel.loop import LOCKSTEP_GIL_WAIT, CanEndpoint, CsvLog, LoopStats
from autopilot.kernel.runtime import favour_the_control_thread
from link.can.contract import NodeId, NodeMode, encode_status

STATUS_INTERVAL = 1.0  # s between a node's status frames


class NodeLoop:
    """One process's loop over a python-can `bus` (see the module docstring). `faults` holds the
    node's own status bits; the endpoint adds TX_FAILED and RX_REJECTED."""

    role = "node"
    node_id: NodeId

    def __init__(self, bus: Any, period: float, profile: str, lockstep: bool, speedup: float,
                 log_path: Path | None, columns: tuple[str, ...], clock: Callable[[], float],
                 telemetry: Any, log: logging.Logger) -> None:
        self.bus, self.profile, self.telemetry = bus, profile, telemetry
        self.period, self.lockstep, self.speedup, self.clock = period, lockstep, speedup, clock
        self.stats = LoopStats(self.role, "lockstep" if lockstep else f"realtime x{speedup:g}")
        self.link = CanEndpoint(bus, profile, self.stats, log)
        self.faults = 0
        self.csv = CsvLog(log_path, columns)
        self._last_status = -math.inf

    def _send(self, messages) -> None:
        self.link.send(messages)

    def _send_status(self, now: float, mode: NodeMode) -> None:
        """The node's status frame (mode, faults, rejected frames), once every STATUS_INTERVAL."""
        if now - self._last_status >= STATUS_INTERVAL:
            self._last_status = now
            self._send(encode_status(self.profile, self.node_id, mode, self.faults | self.link.faults,
                                     self.link.decoder.rejected_total))

    def run(self, should_stop: Callable[[], bool] = lambda: False) -> LoopStats:
        """The lockstep or the real-time loop until it ends or `should_stop()`; then the CSV is
        flushed and `stats` holds the run's figures (`extra_stats`), whatever happened."""
        if self.lockstep and self.telemetry is not None:
            # the Rerun sender thread builds a batch in Python for a few ms now and then: a frame
            # arriving meanwhile would wait for the GIL up to the default 5 ms switch interval, on
            # the lockstep chain (issue 15); real time gets the same from autopilot.kernel.runtime.run_node
            favour_the_control_thread(LOCKSTEP_GIL_WAIT * 20)
        start = self.clock()
        cpu_start = time.process_time()
        self._starting(start)
        try:
            if self.lockstep:
                self._run_lockstep(should_stop)
            else:
                self._run_realtime(should_stop)
        finally:
            self.csv.flush()
            self.stats.wall_time_s = self.clock() - start
            self.stats.sim_time_s = self.sim_time()
            self.stats.extra = {"loop_cpu_s": time.process_time() - cpu_start,  # the process's, every thread
                                **self.extra_stats(), "rejected_by_reason": self.link.rejected_by_reason()}
            self._stopped()
        return self.stats

    # what each node defines
    def sim_time(self) -> float:
        """Simulated seconds the run reached."""
        raise NotImplementedError

    def extra_stats(self) -> dict[str, Any]:
        """The node's own figures for `stats.extra`."""
        return {}

    def _starting(self, start: float) -> None:
        """Before the loop runs (`start`: the clock's time)."""

    def _stopped(self) -> None:
        """After the loop ended and the figures are taken."""

    def _run_lockstep(self, should_stop: Callable[[], bool]) -> None:
        raise NotImplementedError

    def _run_realtime(self, should_stop: Callable[[], bool]) -> None:
        raise NotImplementedError
