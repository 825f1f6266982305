"""The MAVLink vehicle: what ground stations talk to (docs/mavlink-clients.md R1-R12).

`MavlinkVehicle` is a short dispatcher over sans-IO parts, each in its own module:
* the transport (links, peers, encoders, signing): `link/mavlink/transport.py`;
* armed, mode and mission progress, one owner: `FlightState` in `autopilot/mavlink/flight.py`;
* COMMAND_LONG / COMMAND_INT and SET_MODE: the handler table in `autopilot/mavlink/commands.py`;
* telemetry builders and the stream-interval table: `autopilot/mavlink/telemetry.py`;
* STATUSTEXT rate limit and chunking: `autopilot/mavlink/statustext.py`;
* the mission protocol: `autopilot/mission_protocol.py`; parameters: `autopilot/param_store.py`;
* the MAVFTP NAK and PING: `autopilot/mavlink/replies.py`; the signing timestamp across
  restarts: `autopilot/mavlink/signing_store.py`. Events: `autopilot/mavlink/events.py`.

The control loop owns one `MavlinkVehicle` and, once per iteration, in its own thread:

1. ``events = vehicle.poll(now)`` reads every pending datagram or packet, answers it, runs the
   upload retries and sends the telemetry that is due. It never blocks (unless given ``wait``)
   and never raises on bad input. It returns the `VehicleEvent`s since the last poll, in order.
2. ``vehicle.update_telemetry(TelemetrySnapshot(...))`` hands over the navigation state and
   control outputs; they go out at the rates of `DEFAULT_INTERVALS` (adjustable by the ground
   station with SET_MESSAGE_INTERVAL, or once with REQUEST_MESSAGE).
3. As the mission progresses: ``set_current_item(seq)`` when a leg of item seq begins,
   ``item_reached(seq)`` when an item completes, ``mission_finished()`` at the end; and
   ``statustext(severity, text)`` for anything the operator should read. ``set_mode(mode,
   reason)`` and ``disarm(reason)`` on the loop's own account (a failsafe, say).
4. Health: ``set_condition(key, severity, text)`` while something the vehicle cannot do holds
   (every step is fine: it is announced once, and again only when its severity changes),
   ``clear_condition(key, text)`` when its cause is gone (docs/health.md). HEARTBEAT
   system_status and the SYS_STATUS health bits follow the active `conditions`.

Events: `autopilot.mavlink.events` (build a `MissionStart`'s plan with `vehicle.plan(start, first,
last)`).

Rules it enforces here: messages addressed to another system or component are ignored (R1.7,
R11.3); every COMMAND_LONG / COMMAND_INT for this vehicle gets exactly one COMMAND_ACK, to the
sender's sysid/compid and address (R2.1, R2.2); refusals also say why in a STATUSTEXT.
Signing (R10): with `signing_key` every frame sent is signed, and only frames with a valid
signature and a fresh timestamp are obeyed (`link.mavlink.signing`); unsigned HEARTBEAT and
RADIO_STATUS pass; rejections are counted in `stats["signature_rejected"]`. SETUP_SIGNING is
honoured when signed with the current key or received on one of `trusted_links`.

Not implemented: fence and rally items (R4.6: UNSUPPORTED), guided-mode targets.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink import replies
from autopilot.mavlink.commands import CommandContext, command_params, handle_command, handle_set_mode
from autopilot.mavlink.events import ManualInput, MissionReplaced, Outbox, ParamChanged, Refused, VehicleEvent
from autopilot.mavlink.flight import FlightState
from autopilot.mavlink.health import Health
from autopilot.mavlink.signing_store import setup_signing
from autopilot.mavlink.statustext import StatusText
from autopilot.mavlink.storage import WRITER_CLOSE_TIMEOUT, VehicleStorage
from autopilot.mavlink.telemetry import BUILDERS, StreamTable, TelemetryInputs, TelemetrySnapshot
from autopilot.mission import Home, Mission
from autopilot.mission_plan import MissionPlan, build_plan
from autopilot.mission_protocol import Notice, Outgoing, Peer
from autopilot.modes import Identity, Mode
from autopilot.param_store import ParamStore, handle_param_message
from autopilot.path import Vec3
from link.mavlink.signing import SignatureChecker, carries_signature
from link.mavlink.transport import addressed_to, open_transport

log = logging.getLogger(__name__)

DEFAULT_CONNECTIONS = ("udpout:127.0.0.1:14550", "udpin:127.0.0.1:14551")
VEHICLE_STATS = ("datagrams", "messages", "bad_frames", "unknown_messages", "ignored", "handler_errors",
                 "send_errors", "telemetry_errors", "dropped_frames", "signature_rejected",
                 "statustext_suppressed", "budget_exhausted")
# Rerun event level of a MAV_SEVERITY_* (link.rerun_sink.LEVELS)
_EVENT_LEVEL = {mavlink.MAV_SEVERITY_EMERGENCY: "CRITICAL", mavlink.MAV_SEVERITY_ALERT: "CRITICAL",
                mavlink.MAV_SEVERITY_CRITICAL: "CRITICAL", mavlink.MAV_SEVERITY_ERROR: "ERROR",
                mavlink.MAV_SEVERITY_WARNING: "WARN"}
MISSION_MESSAGES = ("MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT",
                    "MISSION_ACK", "MISSION_WRITE_PARTIAL_LIST")
PARAM_MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET")


class MavlinkVehicle:
    """The vehicle side of MAVLink for the control loop (see the module docstring).

    connections: one pymavlink connection string or several; identity: "ardusub" (default)
    or "generic" (R3.3); sysid: MAVLink system id (compid is always 1); state_dir: where the
    mission and parameters are persisted (None: nowhere); home: Home or (lat, lon, alt_amsl)
    [deg, deg, m]; params: the ParamStore (default: a new one over state_dir); clock: seconds,
    used when poll() is not given `now` (inject a fake clock in tests).
    """

    def __init__(self, connections: str | Sequence[str] = DEFAULT_CONNECTIONS, *,
                 identity: Identity | str = Identity.ARDUSUB, sysid: int = 1,
                 state_dir: Path | None = None, home: Home | tuple[float, float, float],
                 params: ParamStore | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 signing_key: bytes | None = None, trusted_links: Sequence[int] = ()) -> None:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid {sysid} must be within 1..255")
        self.identity = Identity(identity)
        self.sysid = sysid
        self.home = home if isinstance(home, Home) else Home(*home)
        self._clock = clock
        self._boot = self._now = clock()
        self.stats: dict[str, int] = dict.fromkeys(VEHICLE_STATS, 0)
        self.outbox = Outbox()
        self.storage = VehicleStorage(state_dir, params, home=self.home, identity=self.identity,
                                      outbox=self.outbox)
        self.params, self.missions = self.storage.params, self.storage.missions
        self.flight = FlightState(self.identity, self.missions, self.outbox)
        self.health = Health(self.outbox, self.storage.problems)
        self._text = StatusText()
        self._streams = StreamTable()
        self._snapshot: TelemetrySnapshot | None = None
        self.loop_load: float | None = None  # the control loop's own figure (set_loop_load)
        self._telemetry = None  # an AutopilotTelemetry (autopilot/telemetry.py): conditions also go there as events
        self.last_gcs_heartbeat: float | None = None
        try:
            self.transport = open_transport(connections, sysid, self.stats, trusted_links)
        except BaseException:
            self.storage.close()
            raise
        if signing_key is not None:
            self.transport.signing = SignatureChecker(signing_key, floor=self.storage.signing_floor())

    # ----------------------------------------------------------------- properties

    @property
    def armed(self) -> bool:
        return self.flight.armed

    @property
    def mode(self) -> Mode:
        return self.flight.mode

    @property
    def clock(self) -> Callable[[], float]:
        """The clock given at construction (the time base of `poll` and ManualInput.time)."""
        return self._clock

    @property
    def mission(self) -> Mission:
        return self.missions.mission

    @property
    def conditions(self) -> dict[str, tuple[int, str]]:
        """Active health conditions: {key: (MAV_SEVERITY_*, text)} (a copy)."""
        return dict(self.health.conditions)

    @property
    def local_addresses(self) -> list[Any]:
        """Bound (host, port) of each link (None for stream links), in connection order."""
        return self.transport.local_addresses

    @property
    def signing(self) -> SignatureChecker | None:
        return self.transport.signing

    @property
    def tlog(self) -> Any:
        """A link.mavlink.tlog.TelemetryLog: every packet sent and received is logged there."""
        return self.transport.tlog

    @tlog.setter
    def tlog(self, log_: Any) -> None:
        self.transport.tlog = log_

    @property
    def telemetry(self) -> Any:
        return self._telemetry

    @telemetry.setter
    def telemetry(self, sink: Any) -> None:
        """Where conditions go as Rerun events; a state file that could not be loaded is told
        there at once (issue 12: corrupt storage says so loudly, not only in STATUSTEXT)."""
        self._telemetry = sink
        for problem in self.storage.problems if sink is not None else ():
            self._event(mavlink.MAV_SEVERITY_WARNING, problem)

    # ----------------------------------------------------------------- loop calls

    def poll(self, now: float | None = None, wait: float = 0.0) -> list[VehicleEvent]:
        """Handle all pending input, run timeouts, send due telemetry; return new events.

        now [s]: the current time on the vehicle's clock (default: clock()). With wait > 0,
        keep handling input as it arrives for up to `wait` seconds (a loop can spend its idle
        time here instead of sleeping; later times are taken from the clock).
        """
        now = self._now = self._clock() if now is None else now
        self.transport.receive(self._dispatch, now)
        deadline = self._clock() + wait
        while wait > 0.0:
            remaining = deadline - self._clock()
            if remaining <= 0.0 or not self.transport.wait_readable(remaining):
                break
            now = self._now = self._clock()
            self.transport.receive(self._dispatch, now)
        self._settle_writes()
        self._send_many(self.missions.tick(now))
        self._react_to_missions()
        self._send_due(now)
        self._flush()
        return self.outbox.take_events()

    def update_telemetry(self, snapshot: TelemetrySnapshot) -> None:
        """Latest navigation state and control outputs (sent at the stream rates)."""
        self._snapshot = snapshot

    def set_loop_load(self, fraction: float) -> None:
        """The control loop's load: its own work over its period (1.0 = the whole period),
        shown in SYS_STATUS.load in per-mille (clamped to 0..1000); it replaces the
        snapshot's `load`."""
        self.loop_load = fraction

    def statustext(self, severity: int, text: str) -> None:
        """Send STATUSTEXT (MAV_SEVERITY_*) to every ground station; long text is chunked."""
        self.outbox.say(severity, text)
        self._flush()

    def set_condition(self, key: str, severity: int, text: str) -> None:
        """Condition `key` holds (MAV_SEVERITY_* `severity`, operator's `text`); call it every
        step while it does. Announced (STATUSTEXT at that severity, an extra HEARTBEAT and
        SYS_STATUS, a Rerun event) when it becomes active or its severity changes; a new text
        alone is kept, not announced. STATUSTEXT goes through the rate limit, which never holds
        back CRITICAL or worse."""
        if self.health.set(key, severity, text):
            self._event(severity, text)
            self._flush()

    def clear_condition(self, key: str, text: str) -> None:
        """Condition `key` no longer holds: announce the recovery (MAV_SEVERITY_NOTICE, `text`)
        the same way; nothing happens if it was not active."""
        if self.health.clear(key, text):
            self._event(mavlink.MAV_SEVERITY_NOTICE, text)
            self._flush()

    def set_current_item(self, seq: int) -> None:
        """The loop now flies item `seq`: MISSION_CURRENT goes out at once if it changed."""
        self.flight.set_current_item(seq)
        self._flush()

    def item_reached(self, seq: int) -> None:
        """Item `seq` is complete: MISSION_ITEM_REACHED(seq) to every ground station (R6.3)."""
        self._send(self.missions.item_reached(seq))

    def mission_finished(self) -> None:
        """The last item is complete: mission COMPLETE, and AUTO -> POSHOLD (R3.4)."""
        self.flight.mission_finished()
        self._flush()

    def set_mode(self, mode: Mode, reason: str = "") -> bool:
        """Change mode on the loop's own account (a failsafe, say); False if refused.

        Entering AUTO follows the same rules as a ground station's request (a mission to fly;
        armed under ardusub) and starts the mission at the current item.
        """
        try:
            self.flight.request_mode(mode)
        except Refused as exc:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"mode {mode.value} refused: {exc}")
            return False
        if reason:
            self.outbox.say(mavlink.MAV_SEVERITY_WARNING, f"mode {mode.value}: {reason}")
        self._flush()
        return True

    def disarm(self, reason: str = "") -> None:
        """Disarm on the loop's own account (leaves AUTO, R3.4)."""
        self.flight.disarm()
        if reason:
            self.outbox.say(mavlink.MAV_SEVERITY_WARNING, f"disarmed: {reason}")
        self._flush()

    def plan(self, start: Vec3, first: int | None = None, last: int | None = None) -> MissionPlan:
        """`autopilot.mission_plan.build_plan` for the active mission with this vehicle's home,
        identity, NAV_SPEED and limits (a DO_CHANGE_SPEED *command* is the loop's to apply:
        it arrives as a SpeedChange event)."""
        return build_plan(self.mission, start=start, home=self.home,
                          default_speed=self.params.gains().speed,
                          home_is_item0=self.identity.home_is_item0,
                          config=self.params.config(), first=first, last=last)

    def settle_storage(self, timeout: float = WRITER_CLOSE_TIMEOUT) -> bool:
        """Wait (up to `timeout` [s]) for the state files being written and send what waited
        for them; True if nothing is left to write. A loop never needs this (each poll sends
        what is durable by then); a caller that must know a reply went out does."""
        idle = self.storage.idle(timeout)
        self._settle_writes()
        self._flush()
        return idle

    def close(self) -> None:
        """Finish the state files being written, send what waited for them, close the links."""
        if self.storage.writer is not None:
            self.storage.close()
            self._settle_writes()
            self._flush()
        self.transport.close()

    def __enter__(self) -> MavlinkVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- effects out

    def _event(self, severity: int, text: str) -> None:
        """`text` as a Rerun event, if there is a sink."""
        if self._telemetry is None:
            return
        try:
            self._telemetry.event(self._now, text, _EVENT_LEVEL.get(severity, "INFO"))
        except Exception:  # noqa: BLE001 - a telemetry sink must never stop the vehicle
            log.warning("cannot log the event to Rerun", exc_info=True)

    def _flush(self) -> None:
        """Send what a change caused (extra HEARTBEAT, MISSION_CURRENT, then STATUSTEXT):
        after the replies to the message being handled, so a COMMAND_ACK comes first."""
        texts, self.outbox.texts = self.outbox.texts, []
        for severity, text in texts:
            self._text.queue(severity, text, self._now)
        self.stats["statustext_suppressed"] = self._text.limiter.suppressed
        urgent, self.outbox.urgent = self.outbox.urgent, {}
        for msg_id in urgent:
            msg = self._build(msg_id)
            if msg is not None:
                self._broadcast(msg)
        for msg in self._text.take_messages():
            self._broadcast(msg)

    def _settle_writes(self) -> None:
        """Send what waited for the state writer (autopilot.mavlink.storage)."""
        self._send_many(self.storage.settle())

    def _react_to_missions(self) -> None:
        """Turn mission-protocol events into vehicle events and STATUSTEXT."""
        for event in self.missions.drain_events():
            if isinstance(event, Notice):
                self.outbox.say(event.severity, event.text)
                continue
            self.outbox.events.append(event)  # type: ignore[arg-type]
            if isinstance(event, MissionReplaced):
                self.flight.mission_replaced()

    # ----------------------------------------------------------------- telemetry and sending

    def _inputs(self) -> TelemetryInputs:
        return TelemetryInputs(
            snapshot=self._snapshot, identity=self.identity, mode=self.flight.mode,
            armed=self.flight.armed, conditions=self.health.conditions, uptime=self._now - self._boot,
            home=self.home, gains=self.params.gains(), sysid=self.sysid, missions=self.missions,
            bad_frames=self.stats["bad_frames"], loop_load=self.loop_load)

    def _build(self, msg_id: int, inputs: TelemetryInputs | None = None) -> Any:
        """Message `msg_id` from the latest snapshot, None if there is no data for it; a
        snapshot value that breaks a builder is counted, never raised out of poll()."""
        try:
            return BUILDERS[msg_id](inputs if inputs is not None else self._inputs())
        except (ArithmeticError, ValueError, TypeError):
            self.stats["telemetry_errors"] += 1
            log.warning("cannot build message %d from the snapshot", msg_id, exc_info=True)
            return None

    def _send_due(self, now: float) -> None:
        due = self._streams.due(now)
        inputs = self._inputs() if due else None
        for msg_id in due:
            msg = self._build(msg_id, inputs)
            if msg is not None:
                for link, address in self.transport.destinations(now):
                    self.transport.send_to(msg, link, address)

    def _broadcast(self, msg: Any) -> None:
        self.transport.broadcast(msg, self._now)

    def _send(self, out: Outgoing) -> None:
        if out.to is None:
            self._broadcast(out.msg)
        else:
            link, address = out.to.address
            self.transport.send_to(out.msg, link, address)

    def _send_many(self, outs: list[Outgoing]) -> None:
        for out in outs:
            self._send(out)

    def _reply(self, peer: Peer, msg: Any) -> None:
        self._send(Outgoing(msg, peer))

    # ----------------------------------------------------------------- receive

    def _dispatch(self, msg: Any, link: int, address: Any) -> None:
        """One verified message from the transport: addressing, then its handler."""
        now, kind = self._now, msg.get_type()
        self.storage.signing.save(self.transport.signing, now)  # verified by the transport
        if not addressed_to(msg, self.sysid):
            self.stats["ignored"] += 1
            return
        handler = _HANDLERS.get(kind)
        if handler is None:
            return
        try:
            handler(self, msg, Peer(msg.get_srcSystem(), msg.get_srcComponent(), (link, address)), now)
        except Exception:  # noqa: BLE001 - a bug in one handler must not stop the loop
            self.stats["handler_errors"] += 1
            log.exception("error handling %s from %s", kind, address)
        self._flush()

    def _commands(self) -> CommandContext:
        return CommandContext(self.flight, self._streams, self.outbox, self._snapshot, self._build)

    def _on_command(self, msg: Any, peer: Peer, now: float) -> None:
        result, followups = handle_command(self._commands(), msg.command, command_params(msg))
        self._reply(peer, mavlink.MAVLink_command_ack_message(msg.command, result, 0, 0, peer.sysid, peer.compid))
        for followup in followups:
            self._reply(peer, followup)

    def _on_set_mode(self, msg: Any, peer: Peer, now: float) -> None:
        """SET_MODE (R3.5), answered, as ArduPilot does, with a COMMAND_ACK whose command is
        the SET_MODE message id (11)."""
        result = handle_set_mode(self._commands(), msg.base_mode, msg.custom_mode)
        self._reply(peer, mavlink.MAVLink_command_ack_message(
            mavlink.MAVLINK_MSG_ID_SET_MODE, result, 0, 0, peer.sysid, peer.compid))

    def _on_mission(self, msg: Any, peer: Peer, now: float) -> None:
        self._send_many(self.missions.handle(msg, peer, now))
        self._react_to_missions()

    def _on_param(self, msg: Any, peer: Peer, now: float) -> None:
        reply = handle_param_message(self.params, msg)
        if reply.ticket is not None and reply.index is not None:  # answered by _settle_writes once saved
            self.storage.hold_param(reply.ticket, peer, reply.index)
        for value in reply.messages:
            self._reply(peer, value)
        for severity, text in reply.notices:
            self.outbox.say(severity, text)
        if reply.changed is not None:
            self.outbox.events.append(ParamChanged(reply.changed, self.params.value(reply.changed)))

    def _on_manual_control(self, msg: Any, peer: Peer, now: float) -> None:
        self.outbox.events.append(ManualInput(msg.x, msg.y, msg.z, msg.r, msg.buttons, now))

    def _on_reply(self, msg: Any, peer: Peer, now: float) -> None:
        """MAVFTP (R8) and PING: `autopilot.mavlink.replies` answers, or says nothing."""
        answer = (replies.ftp_nak if msg.get_type() == "FILE_TRANSFER_PROTOCOL" else replies.ping_reply)(
            msg, peer.sysid, peer.compid)
        if answer is not None:
            self._reply(peer, answer)

    def _on_ignored(self, msg: Any, peer: Peer, now: float) -> None:
        """Accepted and ignored: REQUEST_DATA_STREAM (R7)."""

    def _on_heartbeat(self, msg: Any, peer: Peer, now: float) -> None:
        """A ground station's HEARTBEAT feeds the GCS-loss failsafe (the peer is remembered).
        With signing on, an unsigned one still earns telemetry but not that: anyone could send
        it, and it would keep the failsafe quiet while the real ground station is gone."""
        if msg.type != mavlink.MAV_TYPE_GCS:
            return
        if self.transport.signing is None or carries_signature(msg):
            self.last_gcs_heartbeat = now
        self.health.greet((peer.ids, peer.address), now)

    def _on_setup_signing(self, msg: Any, peer: Peer, now: float) -> None:
        """SETUP_SIGNING (R10): `autopilot.mavlink.signing_store.setup_signing` decides."""
        change = setup_signing(msg, self.transport.signing, peer.address[0] in self.transport.trusted_links,
                               self.storage.signing_floor)
        if change.changed:
            self.transport.signing = change.checker
        self.statustext(change.severity, change.text)


_HANDLERS: dict[str, Callable[[MavlinkVehicle, Any, Peer, float], None]] = {
    "COMMAND_LONG": MavlinkVehicle._on_command,
    "COMMAND_INT": MavlinkVehicle._on_command,
    "SET_MODE": MavlinkVehicle._on_set_mode,
    **dict.fromkeys(MISSION_MESSAGES, MavlinkVehicle._on_mission),
    **dict.fromkeys(PARAM_MESSAGES, MavlinkVehicle._on_param),
    "MANUAL_CONTROL": MavlinkVehicle._on_manual_control,
    "FILE_TRANSFER_PROTOCOL": MavlinkVehicle._on_reply,
    "PING": MavlinkVehicle._on_reply,
    "HEARTBEAT": MavlinkVehicle._on_heartbeat,
    "SETUP_SIGNING": MavlinkVehicle._on_setup_signing,
    "REQUEST_DATA_STREAM": MavlinkVehicle._on_ignored,
}
