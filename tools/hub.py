"""``auv-hub``: the embedded virtual CAN hub (`link.can.hub`) as a command of its own."""

from __future__ import annotations

import logging
import signal
import sys
import threading
from collections.abc import Sequence
from types import FrameType

from autopilot.kernel.runtime import CommandParser, add_priority_argument, set_realtime_priority
from link.can.hub import DEFAULT_HUB_PORT, HUB_HOST, start_hub


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``auv-hub [--port N]`` (or ``python -m tools.hub``); serves until
    SIGINT/SIGTERM."""
    parser = CommandParser(
        prog="auv-hub",
        description="Embedded virtual CAN hub (python-can-remote server on 127.0.0.1). Prints "
        "'CAN hub listening on ws://127.0.0.1:PORT/' once it listens; give that URL to --can-channel.",
    )
    parser.add_argument(
        "--port",
        type=int,
        default=DEFAULT_HUB_PORT,
        help=f"TCP port on 127.0.0.1 (0: pick a free one; default {DEFAULT_HUB_PORT})",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log connections (default: warnings only)")
    add_priority_argument(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s %(message)s",
    )
    # before the server starts: its per-client threads relay every frame and inherit it
    set_realtime_priority(args.rt_priority, logging.getLogger("can_hub"))
    try:
        hub = start_hub(args.port)
    except OSError as exc:
        print(f"CAN hub: cannot listen on {HUB_HOST}:{args.port}: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()

    def _on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    print(f"CAN hub listening on {hub.url}", flush=True)
    while not stop.wait(0.5):
        pass
    hub.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
