"""A python-can bus that survives its hub: :class:`ReconnectingBus`.

``send`` returns False and ``recv`` returns None (both counted in ``stats``) while the underlying
bus is gone, a background thread reconnects with bounded exponential backoff, and traffic resumes
when it is back. The control loops never see an exception from a dead hub. On the embedded hub's
``remote`` interface the connection's websocket is made the cheaper :class:`MaskingWebSocket`
and its protocol the cheaper :class:`ClientProtocol` (``link.can.websocket``), and Nagle is turned off.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can
from can.bus import CanProtocol
from can_remote import RemoteBus
from can_remote.client import RemoteClientProtocol
from can_remote.websocket import WebSocket, WebsocketClosed

from link.can.contract import CanProfile
from link.can.websocket import ClientProtocol, MaskingWebSocket

DEFAULT_FD = True
"""CAN FD (the ``"fd"`` profile) unless a setting says otherwise."""

CONFIG_ERRORS = (can.CanInterfaceNotImplementedError, ValueError, TypeError, KeyError)
"""Errors of a first connection attempt that retrying cannot fix (bad settings)."""

_log = logging.getLogger(__name__)


@dataclass
class LinkStats:
    """Counters of a :class:`ReconnectingBus` (all since construction)."""

    sent: int = 0
    send_failed: int = 0  # send() returned False: bus down or the send failed
    received: int = 0
    recv_unavailable: int = 0  # recv() returned None because the bus was down
    errors: int = 0  # exceptions raised by the underlying bus
    connects: int = 0
    disconnects: int = 0
    connect_failures: int = 0
    last_error: str | None = None


def _close_socket(sock: socket.socket | None) -> None:
    """Shut a socket down (wakes threads blocked on it) and close it, ignoring errors."""
    if sock is None:
        return
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    try:
        sock.close()
    except OSError:
        pass


def _close_bus(bus: can.BusABC, graceful: bool) -> None:
    """Close ``bus`` without raising and without unbounded waits.

    python-can-remote's own ``RemoteBus.shutdown`` waits without limit for the server's
    close reply and raises on a dead socket, so remote buses are closed here: a websocket
    close frame (if ``graceful``), at most 0.5 s for the reply, then the socket.
    """
    if not isinstance(bus, RemoteBus):
        try:
            bus.shutdown()
        except Exception as exc:  # a dying backend may raise anything here
            _log.debug("closing %s: %s", bus, exc)
        return
    if graceful:
        try:
            bus.remote_protocol.close()
            deadline = time.monotonic() + 0.5
            while (remaining := deadline - time.monotonic()) > 0:
                bus.remote_protocol.recv(remaining)
        except Exception:  # WebsocketClosed is the expected end; OSError if it died
            pass
    _close_socket(bus.socket)
    can.BusABC.shutdown(bus)  # mark shut down, stop periodic tasks; socket already closed


class ReconnectingBus(can.BusABC):
    """A python-can bus that keeps its caller alive when the underlying bus goes away.

    ``connect`` builds the underlying bus (for example ``lambda: can.Bus(...)``). The first
    attempt runs in the constructor: bad settings raise at once, any other failure (hub not
    up yet) leaves the bus disconnected and the background thread retries. Retries wait
    ``backoff_initial`` s, doubling up to ``backoff_max`` s, and restart from the initial
    delay after each loss.

    ``send(msg)`` returns True when the frame was handed to the underlying bus, else False.
    ``recv(timeout)`` returns a message or None; while disconnected it waits (up to
    ``timeout``) for the reconnection instead of spinning. Software filters
    (``set_filters``) apply to every backend. Safe to use from a sending and a receiving
    thread at the same time.
    """

    def __init__(
        self,
        connect: Callable[[], can.BusABC],
        *,
        description: str = "reconnecting bus",
        fd: bool = DEFAULT_FD,
        config: Mapping[str, Any] | None = None,
        backoff_initial: float = 0.05,
        backoff_max: float = 1.0,
    ) -> None:
        if not 0 < backoff_initial <= backoff_max:
            raise ValueError(f"need 0 < backoff_initial <= backoff_max, got {backoff_initial}, {backoff_max}")
        self._connect = connect
        self._backoff = (backoff_initial, backoff_max)
        self._lock = threading.Lock()
        self._inner: can.BusABC | None = None
        self._connected = threading.Event()
        self._lost = threading.Event()
        self._closing = threading.Event()
        self.stats = LinkStats()
        self.fd = fd
        self.config: dict[str, Any] = dict(config or {})
        self.channel_info = description
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        try:
            first = connect()
        except CONFIG_ERRORS:
            raise
        except Exception as exc:  # hub not reachable yet: retried in the background
            self._note_error("connect", exc)
            self.stats.connect_failures += 1
            self._lost.set()
        else:
            self._install(first)
        super().__init__(channel=description)
        self._thread = threading.Thread(target=self._reconnect_loop, name=f"can-reconnect {description}", daemon=True)
        self._thread.start()

    # -- state

    @property
    def connected(self) -> bool:
        """True while an underlying bus is open."""
        return self._connected.is_set()

    @property
    def profile(self) -> CanProfile:
        """The CAN contract profile this bus carries: ``"fd"`` or ``"classic"``."""
        return "fd" if self.fd else "classic"

    def wait_connected(self, timeout: float | None = None) -> bool:
        """Block until connected (True) or ``timeout`` s passed (False)."""
        return self._connected.wait(timeout) and not self._closing.is_set()

    def _note_error(self, where: str, exc: BaseException) -> None:
        self.stats.errors += 1
        self.stats.last_error = f"{where}: {type(exc).__name__}: {exc}"
        _log.debug("%s %s", self.channel_info, self.stats.last_error)

    def _install(self, bus: can.BusABC) -> None:
        if isinstance(bus, RemoteBus):
            try:  # one websocket message per CAN frame: don't let Nagle hold back bursts
                bus.socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass
            websocket = bus.remote_protocol._ws
            if type(websocket) is WebSocket and websocket.mask:
                websocket.__class__ = MaskingWebSocket  # the same connection, cheaper masking
            if type(bus.remote_protocol) is RemoteClientProtocol:
                bus.remote_protocol.__class__ = ClientProtocol  # the same protocol, cheaper sends
        with self._lock:
            self._inner = bus
            self.stats.connects += 1
            self._lost.clear()
            self._connected.set()
        _log.info("%s connected: %s", self.channel_info, bus.channel_info)

    def _drop(self, bus: can.BusABC, where: str, exc: BaseException) -> None:
        """The underlying ``bus`` failed: forget it (once) and let the thread reconnect."""
        with self._lock:
            self._note_error(where, exc)
            if self._inner is not bus:
                return
            self._inner = None
            self._connected.clear()
            self.stats.disconnects += 1
            self._lost.set()
        _log.warning("%s lost (%s); reconnecting", self.channel_info, self.stats.last_error)
        _close_bus(bus, graceful=False)

    def _reconnect_loop(self) -> None:
        initial, maximum = self._backoff
        delay = initial
        while True:
            self._lost.wait()
            if self._closing.wait(delay):
                return
            try:
                bus = self._connect()
            except Exception as exc:  # keep trying whatever the backend raises
                with self._lock:
                    self._note_error("connect", exc)
                    self.stats.connect_failures += 1
                delay = min(2 * delay, maximum)
                continue
            if self._closing.is_set():
                _close_bus(bus, graceful=True)
                return
            self._install(bus)
            delay = initial

    # -- python-can API

    def send(self, msg: can.Message, timeout: float | None = None) -> bool:  # type: ignore[override]
        """Send ``msg``; True if handed to the bus, False if the bus is down or it failed."""
        bus = self._inner
        if bus is None:
            self.stats.send_failed += 1
            return False
        try:
            bus.send(msg, timeout)
        except (can.CanOperationError, can.CanTimeoutError) as exc:
            # The bus is there but refused this frame (e.g. full TX queue): keep it.
            with self._lock:
                self._note_error("send", exc)
            self.stats.send_failed += 1
            return False
        except Exception as exc:  # OSError, WebsocketClosed, ...: the connection is gone
            self.stats.send_failed += 1
            self._drop(bus, "send", exc)
            return False
        self.stats.sent += 1
        return True

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Next message matching the filters, or None after ``timeout`` s (None: wait)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._closing.is_set():
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            bus = self._inner
            if bus is None:
                if remaining == 0.0:
                    self.stats.recv_unavailable += 1
                    return None
                self._connected.wait(remaining)
                continue
            try:
                msg = bus.recv(remaining)
            except (WebsocketClosed, OSError) as exc:
                self._drop(bus, "recv", exc)
                continue
            except can.CanError as exc:  # e.g. an error event from the hub: bus still up
                with self._lock:
                    self._note_error("recv", exc)
                return None
            except Exception as exc:  # anything else from a dying backend
                self._drop(bus, "recv", exc)
                continue
            if msg is None:
                return None
            if self._matches_filters(msg):
                self.stats.received += 1
                return msg
            if remaining == 0.0:
                return None
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def shutdown(self) -> None:
        """Stop reconnecting and close the underlying bus (gracefully, bounded)."""
        if self._is_shutdown:
            return
        self._closing.set()
        self._lost.set()
        self._connected.set()  # wake recv() waiters; they see _closing
        with self._lock:
            bus, self._inner = self._inner, None
        if bus is not None:
            _close_bus(bus, graceful=True)
        self._thread.join(1.0)
        super().shutdown()
