"""The brain of a scenario run (`auv-autopilot --follow-scenario`): the paper's controller on a
fixed path, no MAVLink (the `autopilot.node.Brain` the node steps)."""

from __future__ import annotations

import logging
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller, ControlOutput
from link.wire import VehicleState, Wrench

log = logging.getLogger("autopilot")

class PathFollower:
    """The brain of a scenario run: follow a fixed path with the paper's controller until
    `duration` [s] (no MAVLink; the vehicle counts as armed)."""

    armed = True
    vehicle = None

    def __init__(self, controller: Controller, duration: float | None = None) -> None:
        self.controller = controller
        self.duration = duration
        self._conditions: dict[str, int] = {}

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
        """No ground station to serve."""

    def observe(self, t: float, state: VehicleState) -> None:
        """Every sample is stepped (the vehicle counts as armed): nothing only to watch."""

    def plant_ended(self, t: float) -> bool:
        """The plant finished the scenario: so does the run."""
        return True

    def idle(self, seconds: float) -> None:
        time.sleep(seconds)

    def condition(self, key: str, severity: int | None, text: str) -> None:
        """No ground station to tell: log each change."""
        if severity is None:
            if self._conditions.pop(key, None) is not None:
                log.info("%s", text)
        elif self._conditions.get(key) != severity:
            self._conditions[key] = severity
            log.log(logging.ERROR if severity <= mavlink.MAV_SEVERITY_CRITICAL else logging.WARNING, "%s", text)
