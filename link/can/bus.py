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

:func:`open_bus` returns a ``link.can.reconnecting.ReconnectingBus``: the control loops never see
an exception from a dead hub; it reconnects in the background.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Mapping
from typing import Any

import can

from link.can.hub import DEFAULT_HUB_PORT, hub_url
from link.can.reconnecting import DEFAULT_FD, ReconnectingBus

DEFAULT_INTERFACE = "remote"
DEFAULT_CHANNEL = hub_url(DEFAULT_HUB_PORT)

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


# ------------------------------------------------------------------------------ factory


def open_bus(*settings: Any, backoff_initial: float = 0.05, backoff_max: float = 1.0,
             **options: Any) -> ReconnectingBus:
    """Open a :class:`ReconnectingBus` from python-can settings: ``settings`` and ``options`` as
    :func:`resolve_config` takes them (interface, channel, bitrate, fd, config_file, context, and
    keyword arguments for the python-can backend, e.g. ``data_bitrate``).

    Raises ``can.CanInterfaceNotImplementedError``/ValueError for settings that cannot work; an
    unreachable hub is not an error (the bus connects when the hub appears).
    """
    config = resolve_config(*settings, **options)
    backend = dict(config)
    name, where = backend.pop("interface"), backend.pop("channel")

    def connect() -> can.BusABC:
        return can.Bus(interface=name, channel=where, ignore_config=True, **backend)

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
