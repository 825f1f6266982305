"""The vehicle's state files and the answers that wait for them (docs/mavlink-clients.md R4, R9, R10).

Parameters (autopilot/param_store.py), the mission (autopilot/mission_protocol.py over a
MissionStore) and the signing timestamp (autopilot/mavlink/signing_store.py) are written on a
thread of their own (`autopilot.persist.DurableWriter`); a PARAM_VALUE or MISSION_ACK goes out
only once its file is durable, or the failure with the value or mission unchanged. A state file
that cannot be loaded is a `problem`: told to every ground station, not only logged.
"""

from __future__ import annotations

import logging
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import Outbox, ParamChanged
from autopilot.mavlink.signing_store import SigningStore
from autopilot.mission import Home, MissionStore
from autopilot.mission_protocol import MissionProtocol, Outgoing, Peer
from autopilot.modes import Identity
from autopilot.param_store import ParamStore
from autopilot.persist import DurableWriter

log = logging.getLogger(__name__)

WRITER_CLOSE_TIMEOUT = 5.0  # [s] close() waits this long for state files being written


class VehicleStorage:
    """The state files in `state_dir` (None: nowhere) and what waits for them.

    params: the ParamStore (default: a new one over state_dir); the mission protocol is built
    here for `home` and `identity`; outbox: where ParamChanged events and problems go.
    """

    def __init__(self, state_dir: Path | None, params: ParamStore | None, *, home: Home,
                 identity: Identity, outbox: Outbox) -> None:
        self.outbox = outbox
        self.writer = DurableWriter() if state_dir is not None else None
        self.params = params if params is not None else ParamStore(state_dir, writer=self.writer)
        self.missions = MissionProtocol(MissionStore(state_dir, writer=self.writer), home=home,
                                        config=self.params.config, home_is_item0=identity.home_is_item0)
        self.signing = SigningStore(state_dir, self.writer)
        self.problems = [p for p in (self.missions.store.load_problem, self.params.load_problem) if p]
        self._held_params: dict[int, tuple[Peer, int]] = {}  # writer ticket -> who asked, param index
        for problem in self.problems:  # logged now, announced at the first poll
            outbox.say(mavlink.MAV_SEVERITY_WARNING, problem)

    def hold_param(self, ticket: int, peer: Peer, index: int) -> None:
        """PARAM_SET number `index` from `peer` is answered once ticket `ticket` is written."""
        self._held_params[ticket] = (peer, index)

    def signing_floor(self) -> int:
        """The signing timestamp persisted before a restart (0: none); a file that cannot be
        read is a problem, told to every station as the other state files are."""
        floor, problem = self.signing.floor()
        if problem:
            self.problems.append(problem)
            self.outbox.say(mavlink.MAV_SEVERITY_WARNING, problem)
        return floor

    def settle(self) -> list[Outgoing]:
        """The answers that waited for the writer: PARAM_VALUE for each set, MISSION_ACK for
        each upload or clear, now that their files are durable (or the failure)."""
        if self.writer is None:
            return []
        out: list[Outgoing] = []
        for ticket, error in self.writer.completed():
            if self.params.settle(ticket, error):
                out.append(self._param_settled(ticket, error))
                continue
            replies = self.missions.settle(ticket, error)
            if replies is not None:
                out.extend(replies)
            elif error is not None:  # the signing timestamp, saved without an answer
                self.signing.not_saved(error)
        return out

    def _param_settled(self, ticket: int, error: OSError | None) -> Outgoing:
        peer, index = self._held_params.pop(ticket)
        name = self.params.specs[index].name
        if error is None:
            self.outbox.events.append(ParamChanged(name, self.params.value(name)))
        else:
            self.outbox.say(mavlink.MAV_SEVERITY_ERROR, f"param {name} not saved ({error}); value unchanged")
        return Outgoing(self.params.param_value(index), peer)

    def idle(self, timeout: float) -> bool:
        """Wait up to `timeout` [s] for the files being written; True if nothing is left."""
        return self.writer is None or self.writer.idle(timeout)

    def close(self) -> None:
        """Finish the files being written (up to WRITER_CLOSE_TIMEOUT); settle() still answers."""
        if self.writer is not None and not self.writer.close(timeout=WRITER_CLOSE_TIMEOUT):
            log.warning("state files still being written after %.0f s at close", WRITER_CLOSE_TIMEOUT)
