"""The MAVLink transport: links, peers, encoders and signing behind one factory (`open_transport`).

Connections are pymavlink connection strings. ``udpin:HOST:PORT`` listens and ``udpout:HOST:PORT``
sends to a ground station that listens (as ArduPilot SITL does); both are served by this module's
own sockets (`UdpLink`). Every other string (tcp:, tcpin:, serial devices, ...) is opened with
`pymavlink.mavutil.mavlink_connection` and its bytes are parsed as a stream (`StreamLink`).

What the transport does for the vehicle (docs/mavlink-clients.md R1.2, R10, R11):
* every UDP datagram is parsed on its own by a fresh parser (R11.2); bad bytes are counted in
  `stats`, at most `MAX_DATAGRAMS` datagrams per link and `MAX_FRAMES` frames per datagram are
  handled per receive, and input handling stops after `RECEIVE_BUDGET_S` of work (R11.1);
* telemetry goes to every udpout target and every address heard from in the last `PEER_TIMEOUT`
  seconds (at most `MAX_PEERS` per link; a verified signed station keeps its slot);
* with a `SignatureChecker` in `signing`, every frame sent is signed (one encoder per
  destination, with its own sequence numbers), and only frames it verifies are handed over
  (unsigned HEARTBEAT and RADIO_STATUS pass; SETUP_SIGNING also from a trusted link, R10);
* the vehicle's own traffic echoed back is dropped.

It knows nothing of what the messages mean: the vehicle (autopilot/mavlink/vehicle.py) decides.
"""

from __future__ import annotations

import logging
import select
import socket
import struct
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from link.mavlink.signing import SignatureChecker, carries_signature, enable_outgoing

log = logging.getLogger(__name__)

COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1  # R1.1: MAVSDK only sees compid 1 as an autopilot
MAX_DATAGRAMS = 256  # per link and receive
MAX_FRAMES = 32  # per datagram
MAX_READ = 4096  # bytes per datagram / stream read (a MAVLink frame is at most 280)
PEER_TIMEOUT = 15.0  # s: stream telemetry to an address heard from this recently
MAX_PEERS = 16  # per link
RECEIVE_BUDGET_S = 0.004  # wall seconds of MAVLink input handling per receive
UDP_SCHEMES = ("udpin", "udp", "udpout")
TRANSPORT_STATS = ("datagrams", "messages", "bad_frames", "unknown_messages", "dropped_frames", "send_errors",
                   "telemetry_errors", "signature_rejected", "budget_exhausted")

# what the transport hands over for each message parsed: (message, link index, address)
MessageHandler = Callable[[Any, int, Any], None]


class PacketLog(Protocol):
    """Where every packet sent and received is recorded (link.mavlink.tlog.TelemetryLog)."""

    def packet(self, data: bytes) -> None: ...


def new_parser() -> mavlink.MAVLink:
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    return parser


def _host_port(text: str, spec: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"connection {spec!r}: expected HOST:PORT after the scheme")
    return host, int(port)


class UdpLink:
    """A UDP socket: bound (udpin) and/or with a fixed target (udpout). Loopback by default."""

    stream = False

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.targets: list[tuple[str, int]] = []
        scheme, _, rest = spec.partition(":")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if scheme in ("udpin", "udp"):
                self.sock.bind(_host_port(rest, spec))
            else:
                host, port = _host_port(rest, spec)
                target = (socket.gethostbyname(host), port)
                self.targets.append(target)
                local = "127.0.0.1" if target[0].startswith("127.") else "0.0.0.0"
                self.sock.bind((local, 0))
            self.sock.setblocking(False)
        except OSError:
            self.sock.close()
            raise

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def receive(self) -> Iterator[tuple[bytes, Any]]:
        """The waiting datagrams, read one at a time as they are asked for (what is not asked
        for stays in the socket for the next receive)."""
        for _ in range(MAX_DATAGRAMS):
            try:
                data, address = self.sock.recvfrom(MAX_READ)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ECONNREFUSED reported for an earlier send
                return
            yield data, address

    def send(self, data: bytes, address: Any) -> None:
        self.sock.sendto(data, address)

    def close(self) -> None:
        self.sock.close()


class StreamLink:
    """Any other pymavlink connection (tcp:, tcpin:, serial ...): bytes parsed as a stream."""

    stream = True
    targets = (None,)

    def __init__(self, spec: str, sysid: int) -> None:
        from pymavlink import mavutil

        self.spec = spec
        self.conn = mavutil.mavlink_connection(spec, source_system=sysid,
                                               source_component=COMPID, autoreconnect=True)
        self.parser = new_parser()

    @property
    def local_address(self) -> Any:
        return None

    def fileno(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def receive(self) -> Iterator[tuple[bytes, Any]]:
        for _ in range(MAX_DATAGRAMS):
            try:
                data = self.conn.recv(MAX_READ)
            except OSError:
                return
            if not data:
                return
            yield (data if isinstance(data, bytes) else bytes(data, "latin-1"), None)

    def send(self, data: bytes, address: Any) -> None:
        self.conn.write(data)

    def close(self) -> None:
        self.conn.close()


Link = UdpLink | StreamLink


def addressed_to(msg: Any, sysid: int) -> bool:
    """R1.7, R11.3: `msg` is for vehicle `sysid`: target_system in {sysid, 0} (MANUAL_CONTROL:
    target), target_component in {COMPID, 0}; a message without targets is for everyone."""
    target_system = getattr(msg, "target_system", None)
    if target_system is None:
        target_system = getattr(msg, "target", None)  # MANUAL_CONTROL
    if target_system is not None and target_system not in (0, sysid):
        return False
    target_component = getattr(msg, "target_component", None)
    return target_component is None or target_component in (0, COMPID)


def open_link(spec: str, sysid: int) -> Link:
    """The link for one pymavlink connection string: our own UDP socket, else a stream."""
    if spec.split(":", 1)[0] in UDP_SCHEMES:
        return UdpLink(spec)
    return StreamLink(spec, sysid)


class Transport:
    """The links of one vehicle, the peers heard on each and an encoder per destination.

    sysid: the vehicle's system id (compid is always `COMPID`); stats: counters it adds to
    (`TRANSPORT_STATS`); trusted_links: link numbers on which an unsigned SETUP_SIGNING is
    handed over (the vehicle decides whether to honour it). Set `signing` to sign everything
    sent with its key (None: unsigned), and `tlog` to record every packet sent and received.
    """

    def __init__(self, links: Sequence[Link], sysid: int, stats: dict[str, int],
                 trusted_links: Sequence[int] = ()) -> None:
        self.links = list(links)
        self.sysid = sysid
        self.stats = stats
        self.trusted_links = frozenset(trusted_links)
        for key in TRANSPORT_STATS:
            stats.setdefault(key, 0)
        self.tlog: PacketLog | None = None
        self._signing: SignatureChecker | None = None
        self._encoders: dict[tuple[int, Any], mavlink.MAVLink] = {}
        self._peers: list[dict[Any, float]] = [{} for _ in self.links]
        self._verified_peers: list[set[Any]] = [set() for _ in self.links]  # signed frames verified

    @property
    def signing(self) -> SignatureChecker | None:
        return self._signing

    @signing.setter
    def signing(self, checker: SignatureChecker | None) -> None:
        """A new key (or none): every destination gets a new encoder, signed with it."""
        self._signing = checker
        self._encoders.clear()

    @property
    def local_addresses(self) -> list[Any]:
        """Bound (host, port) of each link (None for stream links), in connection order."""
        return [link.local_address for link in self.links]

    # ----------------------------------------------------------------- receive

    def wait_readable(self, timeout: float) -> bool:
        fds = [fd for fd in (link.fileno() for link in self.links) if fd is not None]
        if not fds:
            return False
        try:
            readable, _, _ = select.select(fds, [], [], timeout)
        except (OSError, ValueError):
            return False
        return bool(readable)

    def receive(self, handle: MessageHandler, now: float) -> None:
        """Parse waiting input and hand each message to `handle`, for at most RECEIVE_BUDGET_S of
        work (each link gets a turn), as ArduPilot's scheduler gives each task a budget: a flood
        (600 PARAM_SETs, each saved to disk before it is answered) waits in the sockets for the
        next receives instead of holding the control loop (issue 12: a 2.6 s HEARTBEAT gap).
        A sender is remembered (`remember`) as heard at `now` [s]."""
        share = RECEIVE_BUDGET_S / max(1, len(self.links))
        for index, link in enumerate(self.links):
            started = time.perf_counter()
            for data, address in link.receive():
                self.stats["datagrams"] += 1
                parser = link.parser if isinstance(link, StreamLink) else new_parser()  # R11.2
                self._parse(parser, data, (index, address, now), handle)
                if time.perf_counter() - started > share:
                    self.stats["budget_exhausted"] += 1
                    break

    def _parse(self, parser: mavlink.MAVLink, data: bytes, source: tuple[int, Any, float],
               handle: MessageHandler) -> None:
        index, address, _ = source
        link = self.links[index]
        try:
            msg = parser.parse_char(data)
            frames = 0
            while msg is not None:
                frames += 1
                if frames > MAX_FRAMES and not link.stream:
                    self.stats["dropped_frames"] += 1
                    return
                self._hand_over(msg, source, handle)
                msg = parser.parse_char(b"")
        except Exception:  # noqa: BLE001 - hostile bytes must never stop the loop (R11.1)
            self.stats["bad_frames"] += 1
            log.debug("unparsable data from %s", address, exc_info=True)
            if isinstance(link, StreamLink):
                link.parser = new_parser()

    def _hand_over(self, msg: Any, source: tuple[int, Any, float], handle: MessageHandler) -> None:
        """Count, record, verify and remember one parsed message, then hand it over."""
        index, address, now = source
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats["bad_frames"] += 1
            return
        if self.tlog is not None:
            self.tlog.packet(msg.get_msgbuf())
        if kind.startswith("UNKNOWN_"):
            self.stats["unknown_messages"] += 1
            return
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (self.sysid, COMPID):
            return  # our own traffic echoed back
        if self._signing is not None:
            refused = self._signing.check(msg)
            if refused is not None and not (kind == "SETUP_SIGNING" and index in self.trusted_links):
                self.stats["signature_rejected"] += 1
                log.debug("%s from %s refused: %s", kind, address, refused)
                return
        self.stats["messages"] += 1
        self.remember(index, address, now, signed=self._signing is not None and carries_signature(msg))
        handle(msg, index, address)

    def remember(self, link: int, address: Any, now: float, signed: bool = False) -> None:
        """Stream telemetry to `address` from now on. Over MAX_PEERS, the stalest unsigned peer
        goes first: with signing on, unsigned senders (allowed HEARTBEATs) never take a slot from
        a station whose frames were verified (issue 12: 20 such sockets blinded a signed GCS)."""
        peers, verified = self._peers[link], self._verified_peers[link]
        if signed:
            verified.add(address)
        peers[address] = now
        if len(peers) > MAX_PEERS:
            unsigned = [a for a in peers if a not in verified]
            stalest = min(unsigned or peers, key=peers.__getitem__)
            del peers[stalest]
            verified.discard(stalest)

    # ----------------------------------------------------------------- send

    def _encoder(self, link: int, address: Any) -> mavlink.MAVLink:
        key = (link, address)
        encoder = self._encoders.get(key)
        if encoder is None:
            if len(self._encoders) > 4 * MAX_PEERS * max(1, len(self.links)):
                self._encoders.clear()
            encoder = self._encoders[key] = mavlink.MAVLink(None, self.sysid, COMPID)
            if self._signing is not None:
                enable_outgoing(encoder, self._signing.key, link_id=link % 256,
                                timestamp=self._signing.timestamp)
        return encoder

    def send_to(self, msg: Any, link: int, address: Any, logged: bool = True) -> None:
        """Send `msg` to `address` on link number `link` (a link that is gone: nothing)."""
        if link >= len(self.links):
            return
        encoder = self._encoder(link, address)
        try:
            data = msg.pack(encoder)
        except (struct.error, TypeError, ValueError):  # a value that does not fit its field
            self.stats["telemetry_errors"] += 1
            log.warning("cannot pack %s", msg.get_type(), exc_info=True)
            return
        encoder.seq = (encoder.seq + 1) % 256
        if logged and self.tlog is not None:
            self.tlog.packet(data)
        try:
            self.links[link].send(data, address)
        except OSError:
            self.stats["send_errors"] += 1

    def destinations(self, now: float) -> list[tuple[int, Any]]:
        """(link, address) of every ground station: udpout targets, then recent peers."""
        out: list[tuple[int, Any]] = []
        for index, link in enumerate(self.links):
            seen = {a for a, t in self._peers[index].items() if now - t <= PEER_TIMEOUT}
            for address in [*link.targets, *sorted(seen - set(link.targets), key=str)]:
                out.append((index, address))
        return out

    def broadcast(self, msg: Any, now: float) -> None:
        """Send `msg` to every ground station; the .tlog holds it once."""
        for index, (link, address) in enumerate(self.destinations(now)):
            self.send_to(msg, link, address, logged=index == 0)

    def close(self) -> None:
        for link in self.links:
            try:
                link.close()
            except OSError:
                pass
        self.links = []


def open_transport(connections: str | Sequence[str], sysid: int, stats: dict[str, int],
                   trusted_links: Sequence[int] = ()) -> Transport:
    """The one factory: a `Transport` over a link for each connection string (all closed again
    if one cannot be opened)."""
    specs = [connections] if isinstance(connections, str) else list(connections)
    links: list[Link] = []
    try:
        for spec in specs:
            links.append(open_link(spec, sysid))
    except BaseException:
        for link in links:
            link.close()
        raise
    return Transport(links, sysid, stats, trusted_links)
