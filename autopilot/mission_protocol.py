"""The MAVLink mission protocol, vehicle side, as a pure state machine (docs/mavlink-clients.md
R4 upload, R5 download, R6 clear / set current / progress).

No sockets and no clock of its own: `handle(msg, sender, now)` takes one decoded message
that is already known to be addressed to this vehicle, `tick(now)` runs the upload
retries, and both return the messages to send as `Outgoing` (message + recipient). Events
the rest of the autopilot must know about (mission replaced, current item set by a ground
station, notices for STATUSTEXT) are queued and collected with `drain_events()`.

Upload (R4): MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1), one at a time, in order, to the
sender's sysid/compid (R4.1, R4.2). A wrong or duplicate seq is answered by re-requesting
the expected one; no progress (silence, or only wrong items) by re-requesting every
`retry_timeout` (1.5 s) up to `max_retries` (5) times, then MISSION_ACK OPERATION_CANCELLED (R4.3). Each item is checked
with `autopilot.mission_checks.check_item` (the item alone: every used parameter finite and in
range) and `autopilot.mission_checks.check_leg` (the leg into it from the items before it within
the pitch envelope MIS_MAX_ELEV), and a bad one ends the upload with its MAV_MISSION_RESULT
(R4.5) and a Notice saying which item, what is wrong and what to change. MISSION_ACK
ACCEPTED is sent only after the last item, and only once the new mission has been
persisted (R4.4); a rejected, abandoned or wrong-type upload
leaves the old mission intact. An upload from another ground station is refused (DENIED)
while the current one progresses; once it has made no progress for `retry_timeout` (the
vehicle's own re-requests are not progress) the new upload takes over, and the stalled sender
gets OPERATION_CANCELLED. count = 0 clears (R4.7);
fence and rally (mission_type 1, 2) are UNSUPPORTED (R4.6). If the final ACK is lost and
the sender repeats the last item, the ACK is repeated.

Download (R5): MISSION_REQUEST_LIST -> MISSION_COUNT; every MISSION_REQUEST_INT or
MISSION_REQUEST is answered on its own with MISSION_ITEM_INT, in any order and however many
arrive at once (R5.1, R5.2); out of range -> MISSION_ACK INVALID_SEQUENCE (R5.3); the
client's closing MISSION_ACK is optional. Items go back bit-exact, with `current` = 1 on
the current item only (R5.4).

Clear, current, progress (R6): MISSION_CLEAR_ALL -> clear + ACK ACCEPTED; MISSION_SET_CURRENT
-> MISSION_CURRENT with the new seq at once (or the unchanged one if out of range), for
every ground station; `mission_current()` builds the MISSION_CURRENT the vehicle streams
(seq, total, mission_state, mission_mode); `item_reached(seq)` builds MISSION_ITEM_REACHED.
`progress` and `in_mission_mode` are set by the vehicle, which owns modes.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import CurrentItemSet, MissionReplaced
from autopilot.mission import Home, ItemRejected, Mission, MissionItem, MissionStore
from autopilot.mission_checks import TrackEnd, check_item, check_leg
from autopilot.params import VehicleConfig

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
MISSION_TYPE_ALL = mavlink.MAV_MISSION_TYPE_ALL
UINT16_MAX = 65535

NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
ACTIVE = mavlink.MISSION_STATE_ACTIVE
PAUSED = mavlink.MISSION_STATE_PAUSED
COMPLETE = mavlink.MISSION_STATE_COMPLETE
NO_MISSION = mavlink.MISSION_STATE_NO_MISSION


@dataclass(frozen=True)
class Peer:
    """A ground station: MAVLink sysid/compid, and an opaque transport address to reply to."""

    sysid: int
    compid: int
    address: Hashable = None

    @property
    def ids(self) -> tuple[int, int]:
        return self.sysid, self.compid


@dataclass(frozen=True)
class Outgoing:
    """A message to send: to one peer, or to every ground station when `to` is None."""

    msg: Any
    to: Peer | None


@dataclass(frozen=True)
class Notice:
    """Something to tell the operator (STATUSTEXT with MAV_SEVERITY `severity`)."""

    severity: int
    text: str


@dataclass
class _Upload:
    peer: Peer
    count: int
    mission_type: int
    requested_at: float
    progressed_at: float  # the last item accepted (or the count): what a takeover waits on
    items: list[MissionItem] = field(default_factory=list)
    retries: int = 0
    track: TrackEnd = TrackEnd()  # where the items so far leave the vehicle (check_leg)

    @property
    def expected(self) -> int:
        return len(self.items)


class MissionProtocol:
    """Vehicle side of the mission protocol over a `MissionStore`.

    home: origin of the global frames; config: callable giving the current VehicleConfig
    (it follows parameter changes); home_is_item0: ardusub identity (item 0 is home: not
    checked, not flown, MISSION_CURRENT.total excludes it); retry_timeout [s] and
    max_retries: upload re-requests (R4.3).
    """

    def __init__(self, store: MissionStore, *, home: Home,
                 config: Callable[[], VehicleConfig] = VehicleConfig,
                 home_is_item0: bool = True, retry_timeout: float = 1.5,
                 max_retries: int = 5) -> None:
        self.store = store
        self.home = home
        self.config = config
        self.home_is_item0 = home_is_item0
        self.retry_timeout = retry_timeout
        self.max_retries = max_retries
        self._upload: _Upload | None = None
        self._completed: tuple[tuple[int, int], int] | None = None  # (peer ids, count)
        self._events: list[object] = []
        self._saving: dict[int, tuple[Mission, Peer, int]] = {}  # writer ticket -> mission, its sender
        self.progress = NOT_STARTED  # set by the vehicle: NOT_STARTED/ACTIVE/PAUSED/COMPLETE
        self.in_mission_mode = False  # set by the vehicle: True while in AUTO
        self.current = self._first_flown()

    # ----------------------------------------------------------------- state

    @property
    def mission(self) -> Mission:
        """The active mission: the one flown."""
        return self.store.mission

    def _listed(self) -> Mission:
        """What a download gets: the newest accepted mission, even while its file is still being
        written (MAVProxy lists right after sending the last item, before the ACK)."""
        if self._saving:
            return self._saving[max(self._saving)][0]
        return self.store.mission

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    def has_flown_items(self) -> bool:
        return bool(self.mission.flown_seqs(self.home_is_item0))

    def mission_state(self) -> int:
        """MISSION_STATE_* for MISSION_CURRENT (R6.3): NO_MISSION if nothing to fly."""
        return self.progress if self.has_flown_items() else NO_MISSION

    def _first_flown(self) -> int:
        flown = self.mission.flown_seqs(self.home_is_item0)
        return flown[0] if flown else 0

    def drain_events(self) -> list[object]:
        """MissionReplaced / CurrentItemSet / Notice events since the last call."""
        events, self._events = self._events, []
        return events

    def _notice(self, severity: int, text: str) -> None:
        self._events.append(Notice(severity, text))

    # ----------------------------------------------------------------- messages built here

    def mission_current(self) -> mavlink.MAVLink_mission_current_message:
        """MISSION_CURRENT: seq, total, mission_state, mission_mode (1 in AUTO, 2 otherwise).

        total follows the field's definition: UINT16_MAX without a mission, and the home
        item is excluded under ardusub (so seq == total on the last item, as ArduPilot).
        """
        count = len(self.mission)
        if count == 0:
            total = UINT16_MAX
        else:
            total = count - 1 if self.home_is_item0 else count
        return mavlink.MAVLink_mission_current_message(
            self.current, total, self.mission_state(), 1 if self.in_mission_mode else 2)

    def item_reached(self, seq: int) -> Outgoing:
        """MISSION_ITEM_REACHED(seq) for every ground station (R6.3)."""
        return Outgoing(mavlink.MAVLink_mission_item_reached_message(seq), None)

    def set_current(self, seq: int) -> bool:
        """Make `seq` current if it is an item of the mission; True if it is."""
        if not 0 <= seq < len(self.mission):
            return False
        self.current = seq
        return True

    @staticmethod
    def _ack(peer: Peer, result: int, mission_type: int) -> Outgoing:
        return Outgoing(mavlink.MAVLink_mission_ack_message(
            peer.sysid, peer.compid, result, mission_type), peer)

    @staticmethod
    def _request(peer: Peer, seq: int, mission_type: int) -> Outgoing:
        return Outgoing(mavlink.MAVLink_mission_request_int_message(
            peer.sysid, peer.compid, seq, mission_type), peer)

    # ----------------------------------------------------------------- input

    def handle(self, msg: Any, sender: Peer, now: float) -> list[Outgoing]:
        """Answer one mission-protocol message from `sender`; other message types give []."""
        kind = msg.get_type()
        mission_type = getattr(msg, "mission_type", MISSION)
        if kind == "MISSION_COUNT":
            return self._on_count(msg.count, mission_type, sender, now)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, sender, now)
        if kind == "MISSION_REQUEST_LIST":
            if mission_type != MISSION:
                return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            return [Outgoing(mavlink.MAVLink_mission_count_message(
                sender.sysid, sender.compid, len(self._listed()), MISSION), sender)]
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if mission_type != MISSION:
                return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            listed = self._listed()
            if not 0 <= msg.seq < len(listed):
                return [self._ack(sender, mavlink.MAV_MISSION_INVALID_SEQUENCE, MISSION)]
            item = listed.items[msg.seq]
            return [Outgoing(item.to_mavlink(sender.sysid, sender.compid,
                                             int(item.seq == self.current)), sender)]
        if kind == "MISSION_CLEAR_ALL":
            if mission_type not in (MISSION, MISSION_TYPE_ALL):
                return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
            out = self._abandon_upload(sender)
            return out + self._replace(Mission(), sender, mission_type)
        if kind == "MISSION_SET_CURRENT":
            if self.set_current(msg.seq):
                self._events.append(CurrentItemSet(msg.seq))
            else:
                self._notice(mavlink.MAV_SEVERITY_WARNING,
                             f"mission item {msg.seq} does not exist "
                             f"(mission has {len(self.mission)} items)")
            return [Outgoing(self.mission_current(), None)]
        if kind == "MISSION_ACK":
            upload = self._upload
            if upload is not None and upload.peer.ids == sender.ids:
                self._upload = None
                self._notice(mavlink.MAV_SEVERITY_WARNING,
                             f"mission upload cancelled by the ground station (result {msg.type})")
            return []
        if kind == "MISSION_WRITE_PARTIAL_LIST":
            return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        return []

    def tick(self, now: float) -> list[Outgoing]:
        """Re-request the expected item after `retry_timeout`; give up after max_retries."""
        upload = self._upload
        if upload is None or now - upload.requested_at < self.retry_timeout:
            return []
        if upload.retries >= self.max_retries:
            self._upload = None
            self._notice(mavlink.MAV_SEVERITY_WARNING,
                         f"mission upload cancelled: no item {upload.expected} after "
                         f"{self.max_retries} requests; old mission kept")
            return [self._ack(upload.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                              upload.mission_type)]
        upload.retries += 1
        upload.requested_at = now
        return [self._request(upload.peer, upload.expected, upload.mission_type)]

    # ----------------------------------------------------------------- upload

    def _abandon_upload(self, sender: Peer) -> list[Outgoing]:
        upload, self._upload = self._upload, None
        if upload is None or upload.peer.ids == sender.ids:
            return []
        return [self._ack(upload.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                          upload.mission_type)]

    def _on_count(self, count: int, mission_type: int, sender: Peer, now: float) -> list[Outgoing]:
        if mission_type != MISSION:
            return [self._ack(sender, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)]
        upload = self._upload
        if (upload is not None and upload.peer.ids != sender.ids
                and now - upload.progressed_at < self.retry_timeout):
            self._notice(mavlink.MAV_SEVERITY_WARNING,
                         f"mission upload from {sender.sysid}/{sender.compid} refused: "
                         f"{upload.peer.sysid}/{upload.peer.compid} is uploading")
            return [self._ack(sender, mavlink.MAV_MISSION_DENIED, mission_type)]
        out = self._abandon_upload(sender)
        capacity = self.config().capacity
        if count > capacity:
            self._notice(mavlink.MAV_SEVERITY_WARNING,
                         f"mission of {count} items refused: capacity is {capacity}")
            return out + [self._ack(sender, mavlink.MAV_MISSION_NO_SPACE, mission_type)]
        if count == 0:
            return out + self._replace(Mission(), sender, mission_type)
        self._upload = _Upload(sender, count, mission_type, now, now)
        return out + [self._request(sender, 0, mission_type)]

    def _on_item(self, msg: Any, sender: Peer, now: float) -> list[Outgoing]:
        upload = self._upload
        if upload is None or upload.peer.ids != sender.ids:
            if self._completed == (sender.ids, msg.seq + 1):
                return [self._ack(sender, mavlink.MAV_MISSION_ACCEPTED, MISSION)]
            return []
        upload.peer = sender  # reply to where it comes from now
        if msg.seq != upload.expected:
            # answered, but not progress: the stall timer and the retry count keep running, so
            # a sender repeating wrong items cannot hold the upload (and shut others out) forever
            return [self._request(sender, upload.expected, upload.mission_type)]
        try:
            item = MissionItem.from_mavlink(msg)
            config = self.config()
            home_item = self.home_is_item0 and item.seq == 0
            check_item(item, mission_type=upload.mission_type, home=self.home, config=config,
                       home_item=home_item)
            track = check_leg(item, upload.track, home=self.home, config=config, home_item=home_item)
        except ItemRejected as exc:
            self._upload = None
            self._notice(mavlink.MAV_SEVERITY_WARNING, str(exc))
            return [self._ack(sender, exc.code, upload.mission_type)]
        upload.items.append(item)
        upload.track = track
        upload.retries = 0
        upload.requested_at = upload.progressed_at = now
        if upload.expected < upload.count:
            return [self._request(sender, upload.expected, upload.mission_type)]
        self._upload = None
        return self._replace(Mission(tuple(upload.items)), sender, upload.mission_type)

    def _replace(self, mission: Mission, sender: Peer, mission_type: int) -> list[Outgoing]:
        """Persist and activate `mission`, then ACK ACCEPTED (ERROR if it cannot be saved).
        A store with a writer saves off the caller's thread: the mission becomes active and the
        ACK goes out when `settle` hears its file is durable."""
        try:
            ticket = self.store.submit(mission)
        except OSError as exc:
            return self._not_saved(exc, sender, mission_type)
        if ticket is not None:
            self._saving[ticket] = (mission, sender, mission_type)
            return []
        return self._activate(mission, sender, mission_type)

    def settle(self, ticket: int, error: OSError | None) -> list[Outgoing] | None:
        """The store's writer finished `ticket`: activate and ACK its mission, or ACK ERROR if it
        could not be written (the old mission stays). None if the ticket is not a mission's."""
        saving = self._saving.pop(ticket, None)
        if saving is None:
            return None
        mission, sender, mission_type = saving
        if error is not None:
            self.store.resume()
            return self._not_saved(error, sender, mission_type)
        self.store.replace_saved(mission)
        return self._activate(mission, sender, mission_type)

    def _not_saved(self, error: OSError, sender: Peer, mission_type: int) -> list[Outgoing]:
        self._notice(mavlink.MAV_SEVERITY_ERROR, f"mission not saved ({error}); old mission kept")
        return [self._ack(sender, mavlink.MAV_MISSION_ERROR, mission_type)]

    def _activate(self, mission: Mission, sender: Peer, mission_type: int) -> list[Outgoing]:
        self._completed = (sender.ids, len(mission)) if len(mission) else None
        self.progress = NOT_STARTED
        self.current = self._first_flown()
        self._events.append(MissionReplaced(mission))
        text = (f"mission of {len(mission)} items accepted" if len(mission)
                else "mission cleared")
        self._notice(mavlink.MAV_SEVERITY_INFO, text)
        return [self._ack(sender, mavlink.MAV_MISSION_ACCEPTED, mission_type)]

