"""Embedded virtual CAN hub: python-can-remote's server on python-can's ``virtual`` bus.

Every client (``can.Bus(interface="remote", channel="ws://127.0.0.1:PORT/")``) gets its own
server-side ``virtual`` bus instance on one channel private to this hub, so a frame sent by
one client reaches every other client (not the sender: ``virtual`` does not echo by default).
The hub listens on 127.0.0.1 only; nothing here binds a wildcard address.

Run it::

    auv-hub --port 0      # (tools/hub.py) free port; prints the URL line and serves
    auv-hub               # can_remote's default port 54701

It prints exactly one line ``CAN hub listening on ws://127.0.0.1:PORT/`` (flushed) once the
socket accepts connections, then serves until SIGINT/SIGTERM. In-process::

    hub = start_hub(port=0); ...; hub.stop()

The hub answers the websocket upgrade and nothing else: python-can-remote's own handler serves
its web trace page, and with it any file the hub's user can read (it appends the raw request path
to its web folder). Here a plain GET gets 403, and so does an upgrade whose ``Origin`` header (sent
by web browsers, never by python-can) is not a loopback origin: a web page cannot drive the bus.

CAN FD through the hub (checked against python-can-remote 0.3.0 sources and by the tests):
the client negotiates the ``can.binary+json.v1`` websocket subprotocol, whose binary message
header (``protocol.BINARY_MSG_STRUCT`` = ``>dIBB``: timestamp, arbitration id, dlc, flags)
carries the flags IS_FD, IS_BRS and IS_ESI, followed by the raw data bytes of any length; the
``dlc`` byte holds python-can's ``Message.dlc``, which for FD frames is the data length (up to
64), so 64-byte frames, ``is_fd`` and ``bitrate_switch`` survive end to end. The JSON fallback
subprotocol (``can.json.v1``, only used if a client does not offer the binary one) also
carries ``is_fd``/``bitrate_switch`` (from the source; not exercised here). The ``virtual`` bus
copies messages unchanged. No patch is needed; the only thing FD does not get is a per-client
FD capability check (the hub forwards FD frames to every client, as a real FD bus would).

Clients that vanish (killed process, reset connection): in python-can-remote 0.3.0 a reset
makes the server's close raise, so the dead client is never unlisted and its ``virtual`` bus
never shut down (its queue keeps collecting every frame), and a send to it kills the sender
thread with a traceback. The hub serves clients with a small protocol subclass that ends such
a client cleanly instead (``_HubProtocol``; tested by resetting a client's connection).

Relaying (issue 15: a lockstep step spent 0.8 ms, most of it in the transport, docs/benchmarks.md):
python-can-remote's server puts a client's frame on its ``virtual`` bus, whose ``send`` deep-copies
it into every other client's queue, where that client's sender thread wakes up, packs it and
writes it: two thread hand-offs and a copy per frame and hop. Here the thread that read the frame
writes it on to every other client at once (``_HubProtocol.relay``: the websocket frame is built
once and sent without blocking); only when a client's socket cannot take it whole right away (a
client that reads slowly or not at all) does the rest go through that client's queue and sender
thread, after which everything for that client does until the queue is empty again (order kept),
and the 2 s hang-up applies as before. Periodic tasks still run on the client's ``virtual`` bus
and reach the others through their queues. The server side unmasks a client's frame in one
integer operation instead of python-can-remote's byte loop (``link.can.websocket.HubWebSocket``),
reads it without a ``select`` first, and relays a binary CAN message as the bytes it came in, its
timestamp restamped (``link.can.websocket.relayed_ws_frame``), instead of decoding it into a
``can.Message`` and building the frame again (issue 15: the hub relays two frames per lockstep
step, both on the chain); the bytes relayed are the same.

Stopping: python-can-remote's server has no "close all clients" call. ``Hub.stop`` stops the
accept loop, closes the listening socket (so the port can be reused at once), sends every
client a websocket close frame, shuts the client sockets down and waits (bounded) for the
per-client threads (woken by one frame on the hub's channel), which then shut their
``virtual`` buses down.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import queue
import socket
import struct
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from urllib.parse import urlsplit

import can
from can_remote import RemoteServer
from can_remote.protocol import BINARY_MESSAGE_TYPE, BINARY_MSG_STRUCT, NoTypeError, RemoteError
from can_remote.server import ClientRequestHandler, RemoteServerProtocol
from can_remote.websocket import WebSocket, WebsocketClosed, get_accept_key

from link.can.websocket import binary_ws_frame, hub_websocket, message_of, relayed_ws_frame

HUB_HOST = "127.0.0.1"
"""The only address the hub binds."""

DEFAULT_HUB_PORT = 54701
"""python-can-remote's default port (``can_remote.DEFAULT_PORT``)."""

_log = logging.getLogger(__name__)


def hub_url(port: int, host: str = HUB_HOST) -> str:
    """Websocket URL a ``remote`` client uses as its channel, e.g. ``ws://127.0.0.1:5/``."""
    return f"ws://{host}:{port}/"


#: a client that has not read for this long (its socket's send buffer stays full) is dropped:
#: its frames would otherwise pile up in the hub without bound (issue 12: 32 -> 47 MB in 60 s)
CLIENT_SEND_TIMEOUT_S = 2.0
MIN_PERIODIC_S = 0.005  # the shortest periodic task a client may start on the hub
MAX_PERIODIC_TASKS = 16  # per client


class _Backlog:
    """What a client's socket could not take at once: the rest of a websocket frame, sent by
    that client's sender thread (module docstring, "Relaying")."""

    __slots__ = ("frame",)

    def __init__(self, frame: bytes) -> None:
        self.frame = frame


class _HubProtocol(RemoteServerProtocol):
    """Server side of one client. python-can-remote 0.3.0 lets a send to a vanished client
    (killed process, reset connection) kill the sender thread with a traceback and never shut
    that client's ``virtual`` bus down, so the dead client's queue would collect every later
    frame for ever. Here a failed send or close ends the client cleanly instead, and so does a
    send that cannot go out for CLIENT_SEND_TIMEOUT_S (a client that does not read); periodic
    tasks are bounded. Frames from the client are relayed to the others directly
    (:meth:`relay`, module docstring)."""

    def send_msg(self, msg: can.Message) -> None:
        try:
            super().send_msg(msg)
        except OSError as exc:
            self._gone(exc)

    def send_error(self, exc: Exception) -> None:
        try:
            super().send_error(exc)
        except OSError as error:
            self._gone(error)

    def terminate(self, exc: Exception) -> None:
        try:
            super().terminate(exc)
        except OSError as error:
            self._gone(error)

    def __init__(self, config: dict, websocket: WebSocket, peers: list[_HubProtocol] | None = None) -> None:
        self.peers: list[_HubProtocol] = peers if peers is not None else []  # every client, this one included
        self._relay_lock = threading.Lock()
        self._backlog = 0  # frames handed to the sender thread and not yet written
        self.relayed_late = 0  # frames (or their rest) that went through the sender thread
        self._answered = False  # the bus request is answered: frames may go out directly
        self.running = True
        super().__init__(config, websocket)  # joins `peers` as it answers the bus request
        send_periodic = self.bus.send_periodic

        def bounded_periodic(msg: can.Message, period: float, duration: float | None = None, **kwargs):
            """A client may make the hub send for it, within bounds (issue 12: a 0.5 ms task made
            the hub itself send 2000 frames a second): refused, and the client dropped, beyond."""
            if not period >= MIN_PERIODIC_S or len(self._send_tasks) >= MAX_PERIODIC_TASKS:
                raise ValueError(f"periodic task refused: period {period!r} s (at least {MIN_PERIODIC_S} s), "
                                 f"{len(self._send_tasks)} tasks (at most {MAX_PERIODIC_TASKS})")
            return send_periodic(msg, period, duration, **kwargs)

        self.bus.send_periodic = bounded_periodic

    def send_bus_response(self, channel_info: str) -> None:
        """Take frames from the others, then answer the bus request: a client may send as soon as
        it has the answer, and its peer must be listed by then (the ``virtual`` bus this replaces
        had its queue before the answer went out). Until the answer is out, relayed frames wait
        in the queue (the answer comes first on the wire)."""
        self.peers.append(self)
        try:
            super().send_bus_response(channel_info)
        except BaseException:
            self.peers.remove(self)  # never served: the handler's own removal is not reached
            raise
        with self._relay_lock:
            self._answered = True

    def _gone(self, exc: OSError) -> None:
        if self.running:
            _log.info("CAN hub: client gone (%s)", exc)
        self.running = False  # the sender thread leaves its loop and shuts the bus down
        if isinstance(exc, (BlockingIOError, TimeoutError)):  # alive but not reading: hang up on it
            try:
                self._ws.socket.shutdown(socket.SHUT_RDWR)  # wakes the receiving thread too
            except OSError:
                pass

    # -- relaying (module docstring, "Relaying")

    def _receive_from_client(self) -> None:
        """python-can-remote's loop, except that a CAN frame goes straight to the other clients."""
        while self.running:
            try:
                event = self.recv()
            except WebsocketClosed as exc:
                _log.info("Websocket closed: %s", exc)
                break
            if event is None:
                continue
            if isinstance(event, bytearray):
                self._relay_raw(event)
            elif isinstance(event, can.Message):  # from a client of the JSON subprotocol
                self._relay_to_peers(event)
            elif event["type"] == "periodic_start":
                msg = can.Message(**event["payload"]["msg"])
                if msg.arbitration_id in self._send_tasks:
                    self._send_tasks[msg.arbitration_id].modify_data(msg)
                else:
                    self._send_tasks[msg.arbitration_id] = self.bus.send_periodic(
                        msg, event["payload"]["period"], event["payload"].get("duration"))
            elif event["type"] == "periodic_stop":
                self._send_tasks.pop(event["payload"]).stop()

    def recv(self, timeout: float | None = None):
        """python-can-remote 0.3.0's ``recv`` (an event, a ``can.Message``, None), except that a
        binary CAN message comes back as the bytes it came in (a bytearray, relayed as it is by
        :meth:`_relay_raw`), and that without a timeout the socket is read at once, with no
        ``select`` before it (a read that blocks ends as the select would: data, or the socket
        closed or shut down)."""
        try:
            if timeout is not None and not self._ws.wait(timeout):
                return None
            data = self._ws.read()
            if isinstance(data, bytearray):
                if data[0] != BINARY_MESSAGE_TYPE:
                    return None
                BINARY_MSG_STRUCT.unpack_from(data, 1)  # a short header raises, as python-can-remote's does
                return data
            event = json.loads(data)
            if not isinstance(event, dict):
                raise TypeError("Message is not a dictionary")
            if "type" not in event:
                raise NoTypeError("Message must contain a 'type' key")
            if event["type"] == "error":
                raise RemoteError(event["payload"])
            if event["type"] == "message":
                return can.Message(**event["payload"])
        except (NoTypeError, TypeError, KeyError) as exc:
            _log.warning("An error occurred: %s", exc)
            self.send_error(exc)
            return None
        return event

    def _other_peers(self) -> list:
        """The running clients other than this one."""
        return [peer for peer in list(self.peers) if peer is not self and peer.running]

    def _relay_raw(self, payload: bytearray) -> None:
        """A client's binary CAN message to every other client: the frame that
        :meth:`_relay_to_peers` builds of its ``can.Message``, made from its bytes
        (``link.can.websocket.relayed_ws_frame``), the message decoded only for a client of the
        JSON subprotocol."""
        timestamp = time.time()  # as the virtual bus stamps what it carries
        frame: bytes | None = None
        for peer in self._other_peers():
            frame = frame or relayed_ws_frame(payload, timestamp)  # also stamps the payload
            if peer._use_binary:
                peer.relay(frame)
            else:
                peer.bus.queue.put(message_of(payload))

    def _relay_to_peers(self, msg: can.Message) -> None:
        timestamp = time.time()  # as the virtual bus stamps what it carries
        msg.timestamp = timestamp
        frame: bytes | None = None
        for peer in self._other_peers():
            if peer._use_binary:
                frame = frame or binary_ws_frame(msg, timestamp)
                peer.relay(frame)
            else:  # the JSON subprotocol: through its sender thread, as python-can-remote does
                peer.bus.queue.put(msg)

    def relay(self, frame: bytes) -> None:
        """Write a websocket ``frame`` from another client to this one without blocking: at once
        when nothing of this client's is waiting and its socket takes it whole, else (the rest of)
        it through this client's sender thread, which keeps the order."""
        ws = self._ws
        with self._relay_lock:
            if self._answered and not self._backlog and ws._send_lock.acquire(blocking=False):
                try:
                    if ws.closed or not self.running:
                        return
                    try:
                        sent = ws.socket.send(frame, socket.MSG_DONTWAIT)
                    except BlockingIOError:
                        sent = 0
                    except OSError as exc:
                        self._gone(exc)
                        return
                finally:
                    ws._send_lock.release()
                if sent == len(frame):
                    return
                frame = frame[sent:]
            self._backlog += 1
            self.relayed_late += 1
        self.bus.queue.put(_Backlog(frame))

    def _send_to_client(self) -> None:
        """python-can-remote's sender thread, reading this client's queue: frames of other
        clients' periodic tasks (from the ``virtual`` bus) and the relay's backlog."""
        while self.running:
            try:
                item = self.bus.queue.get(timeout=0.5)
            except queue.Empty:
                continue
            if isinstance(item, _Backlog):
                try:
                    with self._ws._send_lock:
                        if not self._ws.closed:
                            self._ws.socket.sendall(item.frame)
                except OSError as exc:
                    self._gone(exc)
                finally:
                    with self._relay_lock:
                        self._backlog -= 1
            elif self.running:
                self.send_msg(item)
        _log.info("Disconnecting from CAN bus")
        self.bus.shutdown()


def loopback_origin(origin: str) -> bool:
    """True when a websocket ``Origin`` names this machine (127.0.0.0/8, ::1 or localhost)."""
    host = urlsplit(origin).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _HubHandler(ClientRequestHandler):
    """The websocket upgrade of ``ClientRequestHandler.start_websocket`` (python-can-remote
    0.3.0), serving each client with :class:`_HubProtocol` and always unlisting it; every
    other request is refused (module docstring)."""

    def do_GET(self) -> None:  # noqa: N802 - BaseHTTPRequestHandler's name
        if self.headers.get("Upgrade", "").lower() != "websocket":
            self.send_error(403, "this hub answers CAN websocket upgrades only")
            return
        origin = self.headers.get("Origin")
        if origin is not None and not loopback_origin(origin):
            _log.warning("refused a websocket upgrade from origin %r", origin)
            self.send_error(403, "websocket origin not allowed")
            return
        self.start_websocket()

    def start_websocket(self) -> None:
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "can.json.v1").split(",")]
        subprotocol = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", subprotocol)
        self.end_headers()
        # sends only (SO_SNDTIMEO): a listener that never sends must not be dropped, one that
        # never reads must
        seconds = int(CLIENT_SEND_TIMEOUT_S)
        micros = int((CLIENT_SEND_TIMEOUT_S - seconds) * 1e6)
        self.request.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, struct.pack("ll", seconds, micros))
        # one websocket message per CAN frame, as the clients send theirs (link.can.reconnecting):
        # with Nagle, a frame relayed right after another (a status frame, then the state) waited
        # for the client to acknowledge the first, up to its delayed-ACK timeout (tens of ms)
        self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _HubProtocol(self.server.config, hub_websocket(self.request, subprotocol),
                              peers=self.server.clients)  # lists itself in server.clients
        try:
            client.run()
        finally:
            self.server.clients.remove(client)


class _HubServer(RemoteServer):
    """RemoteServer that remembers its client sockets and handler threads (to close them)."""

    def __init__(self, port: int, channel: str) -> None:
        self.channel = channel
        self._lock = threading.Lock()
        self._requests: set[socket.socket] = set()
        self._handlers: set[threading.Thread] = set()
        super().__init__(host=HUB_HOST, port=port, interface="virtual", channel=channel)
        self.RequestHandlerClass = _HubHandler

    def process_request(self, request: socket.socket, client_address: object) -> None:  # type: ignore[override]
        with self._lock:
            self._requests.add(request)
        super().process_request(request, client_address)

    def process_request_thread(self, request: socket.socket, client_address: object) -> None:  # type: ignore[override]
        with self._lock:
            self._handlers.add(threading.current_thread())
        try:
            super().process_request_thread(request, client_address)
        finally:
            with self._lock:
                self._handlers.discard(threading.current_thread())
                self._requests.discard(request)

    def handle_error(self, request: object, client_address: object) -> None:
        # A client that vanished mid-handshake is routine for a hub: log, don't print a trace.
        _log.info("CAN hub: client %s dropped: %s", client_address, sys.exc_info()[1])

    def close_clients(self, timeout: float) -> None:
        """Close every client connection and wait up to ``timeout`` s for their threads."""
        for protocol in list(self.clients):
            protocol.running = False
            try:
                protocol.close()  # websocket close frame; later sends become no-ops
            except OSError:
                pass
        with self._lock:
            requests = list(self._requests)
            handlers = list(self._handlers)
        for request in requests:
            try:
                request.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        # Each client's sender thread sits in its virtual bus's recv(0.5); one frame on the
        # hub's channel wakes them all now (their websockets are closed: nothing is sent).
        with can.Bus(interface="virtual", channel=self.channel, ignore_config=True) as waker:
            waker.send(can.Message(arbitration_id=0, is_extended_id=False))
        deadline = time.monotonic() + timeout
        for thread in handlers:
            thread.join(max(0.0, deadline - time.monotonic()))


@dataclass
class Hub:
    """A running in-process hub. ``url`` is the channel for ``interface="remote"`` clients."""

    port: int
    channel: str
    _server: _HubServer = field(repr=False)
    _thread: threading.Thread = field(repr=False)

    @property
    def url(self) -> str:
        """``ws://127.0.0.1:PORT/``."""
        return hub_url(self.port)

    @property
    def client_count(self) -> int:
        """Number of connected clients."""
        return len(self._server.clients)

    def stop(self, timeout: float = 2.0) -> None:
        """Stop accepting, free the port, disconnect every client (bounded wait, seconds)."""
        if not self._thread.is_alive():
            return
        self._server.shutdown()
        self._server.server_close()
        self._server.close_clients(timeout)
        self._thread.join(timeout)

    def __enter__(self) -> Hub:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_hub(port: int = 0) -> Hub:
    """Start a hub on 127.0.0.1:``port`` (0: a free port) in a daemon thread and return it.

    Raises OSError if the port is taken.
    """
    channel = f"auv-hub-{uuid.uuid4().hex}"
    server = _HubServer(port, channel)
    actual_port = server.server_address[1]
    thread = threading.Thread(
        target=server.serve_forever,
        kwargs={"poll_interval": 0.1},
        name=f"can-hub-{actual_port}",
        daemon=True,
    )
    thread.start()
    return Hub(port=actual_port, channel=channel, _server=server, _thread=thread)
