"""CAN bus construction from python-can's own settings, behind a bus that survives its hub.

Settings are resolved like python-can does (``can.util.load_config``): explicit arguments
first, then ``can.rc``, the environment (``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``,
``CAN_CONFIG`` as JSON, optionally with a ``_CONTEXT`` suffix) and the config files
(``~/.canrc``, ``~/.can``, ``/etc/can.conf`` or the file given with ``--can-config``). When
none of them names an interface the project default is used: the embedded hub, i.e.
python-can-remote's client ``interface="remote"`` with channel ``ws://127.0.0.1:54701/``
(see :mod:`link.can.hub`). ``fd`` defaults to True (the FD profile); ``--no-can-fd`` selects
the classic profile. For a HIL bench, ``--can-interface socketcan --can-channel can0`` (or
pcan, kvaser, ...) works the same.

:func:`open_bus` returns a :class:`ReconnectingBus`: ``send`` returns False and ``recv``
returns None (both counted in ``stats``) while the underlying bus is gone, a background
thread reconnects with bounded exponential backoff, and traffic resumes when it is back.
The control loops never see an exception from a dead hub.

On the embedded hub's ``remote`` interface the client's websocket masks what it sends (RFC 6455)
with one integer operation per frame (:class:`_MaskingWebSocket`) instead of python-can-remote
0.3.0's loop over every byte: the same frames, a quarter of the cost; and it reads through a
buffer, one ``recv`` for the frames that have arrived instead of two per frame (issue 15,
docs/benchmarks.md "CAN lockstep path").
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import can
from can.bus import CanProtocol
from can_remote import RemoteBus
from can_remote.websocket import WebSocket, WebsocketClosed

from link.can.contract import Profile
from link.can.hub import DEFAULT_HUB_PORT, BufferedReading, hub_url

DEFAULT_INTERFACE = "remote"
DEFAULT_CHANNEL = hub_url(DEFAULT_HUB_PORT)
DEFAULT_FD = True

_CONFIG_ERRORS = (can.CanInterfaceNotImplementedError, ValueError, TypeError, KeyError)
"""Errors of a first connection attempt that retrying cannot fix (bad settings)."""

_log = logging.getLogger(__name__)


# ---------------------------------------------------------------------------- settings


def _configured_interface(config_file: str | None, context: str | None) -> str | None:
    """The interface named by python-can's own sources (rc, environment, files), if any."""
    sources: list[Mapping[str, Any]] = [
        can.rc,
        can.util.load_environment_config(context),
        can.util.load_environment_config(),
        can.util.load_file_config(config_file, context) if context else {},
        can.util.load_file_config(config_file),
    ]
    for source in sources:
        value = source.get("interface") or source.get("bustype")
        if value:
            return str(value)
    return None


def resolve_config(
    interface: str | None = None,
    channel: Any = None,
    bitrate: int | None = None,
    fd: bool | None = None,
    *,
    config_file: str | None = None,
    context: str | None = None,
    **kwargs: Any,
) -> dict[str, Any]:
    """The python-can bus config (``interface``, ``channel``, ``fd``, ...) after defaults.

    Arguments that are None fall back to python-can's config sources, then to the project
    defaults (``remote`` on the embedded hub's default URL, FD on).
    """
    given: dict[str, Any] = {
        k: v
        for k, v in {"interface": interface, "channel": channel, "bitrate": bitrate, "fd": fd}.items()
        if v is not None
    }
    given.update({k: v for k, v in kwargs.items() if v is not None})
    if "interface" not in given and _configured_interface(config_file, context) is None:
        given["interface"] = DEFAULT_INTERFACE
    config = dict(can.util.load_config(path=config_file, config=given, context=context))
    if config["interface"] == "remote" and not config.get("channel"):
        config["channel"] = DEFAULT_CHANNEL
    if config.get("fd") is None:
        config["fd"] = DEFAULT_FD
    return config


# ----------------------------------------------------------------------------- the bus


class _MaskingWebSocket(BufferedReading, WebSocket):
    """python-can-remote's client websocket whose ``send_frame`` builds the masked frame in one
    integer XOR (python-can-remote 0.3.0 XORs byte by byte in Python): the frame is the one RFC
    6455 defines, with a fresh random 4-byte masking key per frame, written in one ``sendall``.
    It reads through a buffer (``link.can.hub.BufferedReading``: one ``recv`` for whatever frames
    have arrived, not two or three per frame)."""

    def send_frame(self, opcode: int, data: bytes | bytearray = b"") -> None:
        length = len(data)
        if length <= 125:
            frame = bytearray((0x80 | opcode, 0x80 | length))
        elif length <= 65535:
            frame = bytearray((0x80 | opcode, 0x80 | 126)) + struct.pack(">H", length)
        else:
            frame = bytearray((0x80 | opcode, 0x80 | 127)) + struct.pack(">Q", length)
        mask = os.urandom(4)
        frame += mask
        if length:
            key = (mask * (length // 4 + 1))[:length]
            frame += (int.from_bytes(data, "big") ^ int.from_bytes(key, "big")).to_bytes(length, "big")
        with self._send_lock:
            if not self.closed:
                self.socket.sendall(frame)


def client_websocket(sock: socket.socket, subprotocol: str = "can.binary+json.v1") -> WebSocket:
    """The client end of a hub connection over an open socket, as :class:`ReconnectingBus` makes
    a ``remote`` bus's (masking what it sends); for measuring it (``auv-bench``)."""
    websocket = _MaskingWebSocket(None, subprotocol, sock=sock)
    websocket.mask = True
    return websocket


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
        except _CONFIG_ERRORS:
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
    def profile(self) -> Profile:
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
                websocket.__class__ = _MaskingWebSocket  # the same connection, cheaper masking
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


# ------------------------------------------------------------------------------ factory


def open_bus(
    interface: str | None = None,
    channel: Any = None,
    bitrate: int | None = None,
    fd: bool | None = None,
    *,
    config_file: str | None = None,
    context: str | None = None,
    backoff_initial: float = 0.05,
    backoff_max: float = 1.0,
    **kwargs: Any,
) -> ReconnectingBus:
    """Open a :class:`ReconnectingBus` from python-can settings (see :func:`resolve_config`).

    ``kwargs`` are passed to the python-can backend (e.g. ``data_bitrate``). Raises
    ``can.CanInterfaceNotImplementedError``/ValueError for settings that cannot work; an
    unreachable hub is not an error (the bus connects when the hub appears).
    """
    config = resolve_config(interface, channel, bitrate, fd, config_file=config_file, context=context, **kwargs)
    settings = dict(config)
    name, where = settings.pop("interface"), settings.pop("channel")

    def connect() -> can.BusABC:
        return can.Bus(interface=name, channel=where, ignore_config=True, **settings)

    return ReconnectingBus(
        connect,
        description=f"{name} {where}",
        fd=bool(config["fd"]),
        config=config,
        backoff_initial=backoff_initial,
        backoff_max=backoff_max,
    )


def _bus_kwarg(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key, can.util.cast_from_string(value)


def add_can_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``--can-*`` options (python-can's settings, project defaults) to ``parser``."""
    group = parser.add_argument_group(
        "CAN bus",
        "python-can settings; unset options fall back to python-can's config file and "
        "CAN_* environment variables, then to the embedded hub (remote, "
        f"{DEFAULT_CHANNEL}) with CAN FD.",
    )
    group.add_argument(
        "--can-interface",
        choices=sorted(can.VALID_INTERFACES),
        metavar="NAME",
        help="python-can interface: remote (embedded hub), socketcan, pcan, ... "
        "(default: python-can's configuration, else remote)",
    )
    group.add_argument("--can-channel", metavar="CHANNEL",
                       help="e.g. ws://127.0.0.1:PORT/, can0, vcan0 (default: python-can's configuration, "
                            f"else {DEFAULT_CHANNEL})")
    group.add_argument("--can-bitrate", type=int, metavar="BIT/S", help="nominal bit rate (default: the interface's)")
    group.add_argument("--can-data-bitrate", type=int, metavar="BIT/S",
                       help="CAN FD data phase bit rate (default: the interface's)")
    group.add_argument(
        "--can-fd",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="CAN FD profile (one frame per snapshot; default) or classic 8-byte parts",
    )
    group.add_argument("--can-config", metavar="PATH",
                       help="python-can config file (INI, [default] section; default: python-can's search path)")
    group.add_argument("--can-config-context", metavar="SECTION",
                       help="section of the config file to use (default: [default])")
    group.add_argument(
        "--can-bus-kwargs",
        type=_bus_kwarg,
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="extra keyword arguments for the python-can backend (default: none)",
    )
    group.add_argument("--can-connect-timeout", type=float, default=5.0, metavar="S",
                       help="wall seconds to wait for the first connection to a remote hub before giving up "
                            "(0: do not wait)")


#: python-can interfaces whose bus another process can share (docs in README, "CAN interfaces")
IN_PROCESS_INTERFACES = frozenset({"virtual"})

#: what to do when an interface cannot be opened, by interface
_OPEN_HINTS = {
    "socketcan": "for a virtual SocketCAN bus: sudo modprobe vcan && sudo ip link add dev {channel} type vcan "
                 "&& sudo ip link set up {channel}; for hardware: ip link set {channel} up type can bitrate ...",
    "pcan": "is the PEAK driver (PCAN-Basic) installed and the adapter plugged in?",
    "kvaser": "is the Kvaser CANlib driver installed and the adapter plugged in?",
    "remote": "is a hub listening there? auv-run and auv-vehicle print their hub's URL; auv-hub prints its own",
}


def open_checked_bus(args: argparse.Namespace, connect_timeout: float | None = None) -> ReconnectingBus:
    """:func:`bus_from_args`, with the checks a command makes before it starts its loop:

    - an interface that cannot be opened (socketcan without that channel, pcan without its
      driver or adapter, ...) is an OSError at once, naming it and saying what to do;
    - the remote hub must accept the connection within `connect_timeout` s (default the
      ``--can-connect-timeout`` option, 5 s) or it is an OSError naming the URL (a wrong port);
    - ``virtual`` is a bus inside one process: it is warned about (no other process hears it).

    Once connected, a lost hub is reconnected in the background as before.
    """
    interface = getattr(args, "can_interface", None)
    if interface in IN_PROCESS_INTERFACES:
        _log.warning("--can-interface %s is a bus inside this process only: no other process (plant, "
                     "autopilot, logger) hears it; use remote (the embedded hub, the default) or socketcan",
                     interface)
    if connect_timeout is None:
        connect_timeout = getattr(args, "can_connect_timeout", 5.0)
    try:
        bus = bus_from_args(args)
    except (can.CanError, ValueError, TypeError, KeyError) as exc:
        raise OSError(f"CAN bus {interface or ''} {args.can_channel or ''}: {exc}".replace("  ", " ")) from None
    if bus.connected:
        return bus
    name, channel = bus.config.get("interface"), bus.config.get("channel")
    if name == "remote" and connect_timeout > 0:
        bus.wait_connected(connect_timeout)
    if bus.connected:
        return bus
    reason = bus.stats.last_error or "no connection"
    bus.shutdown()
    hint = _OPEN_HINTS.get(str(name), "").format(channel=channel)
    waited = f" within {connect_timeout:g} s" if name == "remote" else ""
    raise OSError(f"CAN interface {name} channel {channel or '(its default)'} cannot be opened{waited} ({reason})"
                  + (f": {hint}" if hint else ""))


def bus_from_args(args: argparse.Namespace, **overrides: Any) -> ReconnectingBus:
    """:func:`open_bus` from options added by :func:`add_can_arguments`."""
    kwargs: dict[str, Any] = dict(getattr(args, "can_bus_kwargs", None) or [])
    kwargs.update(
        interface=args.can_interface,
        channel=args.can_channel,
        bitrate=args.can_bitrate,
        fd=args.can_fd,
        data_bitrate=args.can_data_bitrate,
        config_file=args.can_config,
        context=args.can_config_context,
    )
    kwargs.update(overrides)
    return open_bus(**kwargs)
