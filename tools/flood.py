"""`python -m tools.flood`: a bounded MAVLink / CAN flood and fuzz generator (issue 6,
"Nothing lost, nobody let in"), and the harness that runs it as a child process.

    python -m tools.flood --mavlink udp:127.0.0.1:14551 --count 10000 --seconds 10 --seed 1
    python -m tools.flood --can ws://127.0.0.1:PORT/ --count 1000 --rate 200 --seed 1

Both modes stop by themselves after `--count` packets or `--seconds` seconds, whichever comes
first, at `--rate` packets per second, and print a JSON report: packets sent per category,
what came back (MAVLink replies tallied by type and result), the time taken. The same seed gives
the same packets in the same order. Loopback addresses only: this is a test tool. With
`--go-on-stdin` the process sets itself up, prints ``ready`` and floods only once a line arrives
on stdin (`start_flood_process` / `go`), so a test pays the start-up cost before its window.

What is sent: `tools/mavlink_fuzz.py` (`MAVLINK_CATEGORIES`) and `tools/can_fuzz.py`
(`CAN_CATEGORIES`) describe each category. The flood-versus-quiet benchmark of the control loop
is `tools/flood_bench.py`.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import select
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.kernel.runtime import CommandParser
from tools.can_fuzz import CanFuzzer
from tools.mavlink_fuzz import IDENTITIES, MAVLINK_CATEGORIES, MavlinkFuzzer

ROOT = Path(__file__).resolve().parents[1]


@dataclass
class FloodReport:
    """What a flood did: packets `sent` per category, `replies` tallied (MAVLink), `seconds`."""

    target: str
    seed: int
    sent: dict[str, int] = field(default_factory=dict)
    replies: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    errors: int = 0

    @property
    def total(self) -> int:
        return sum(self.sent.values())

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "total": self.total}, indent=1, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> FloodReport:
        data = json.loads(text)
        data.pop("total", None)
        return cls(**data)


# --------------------------------------------------------------------------- addresses

def loopback_host_port(spec: str) -> tuple[str, int]:
    """(host, port) of `udp:HOST:PORT` / `udpout:HOST:PORT` / `HOST:PORT`; ValueError unless the
    host is a loopback address (this tool never sends anywhere else)."""
    text = spec.split(":", 1)[1] if spec.split(":", 1)[0] in ("udp", "udpout", "udpin") else spec
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"{spec!r}: expected udp:HOST:PORT")
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{spec!r}: only loopback addresses (127.0.0.0/8) are flooded")
    return host, int(port)


def check_loopback_url(url: str) -> str:
    """A ws:// hub URL on a loopback address; ValueError otherwise."""
    rest = url.split("://", 1)[-1]
    host = rest.split("/", 1)[0].rsplit(":", 1)[0]
    if not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{url!r}: only loopback addresses (127.0.0.0/8) are flooded")
    return url


# --------------------------------------------------------------------------- sending

def _tally_reply(data: bytes, replies: Counter) -> None:
    """Count one datagram the vehicle sent back (each parsed on its own)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception:  # noqa: BLE001 - a reply we cannot parse is counted, not fatal
        replies["unparsable"] += 1
        return
    for msg in msgs:
        kind = msg.get_type()
        if kind == "COMMAND_ACK":
            result = mavlink.enums["MAV_RESULT"].get(msg.result)
            replies[f"COMMAND_ACK {result.name if result else msg.result}"] += 1
        elif kind == "MISSION_ACK":
            result = mavlink.enums["MAV_MISSION_RESULT"].get(msg.type)
            replies[f"MISSION_ACK {result.name if result else msg.type}"] += 1
        else:
            replies[kind] += 1


def _paced(count: int, seconds: float, rate: float) -> Iterator[int]:
    """Yield 0..count-1 at `rate` per second, stopping after `seconds`."""
    started = time.monotonic()
    for i in range(count):
        now = time.monotonic()
        if now - started >= seconds:
            return
        due = started + i / rate
        if due > now:
            time.sleep(due - now)
        yield i


def mavlink_flood(target: str, count: int = 10_000, seconds: float = 10.0, seed: int = 1,
                  rate: float = 2000.0, linger: float = 0.5,
                  categories: dict[str, int] | None = None, finale: bool = True,
                  identity: str = "ardusub") -> FloodReport:
    """Send up to `count` hostile datagrams to `target` (udp:127.0.0.1:PORT) within `seconds`
    at `rate` per second from one UDP socket, tallying what comes back (for `linger` seconds
    more at the end). With `finale` the last datagram is `MavlinkFuzzer.finale()`: an upload
    is left open, so the vehicle must time it out after the flood. Deterministic for a seed
    except for the timing."""
    host, port = loopback_host_port(target)
    fuzzer = MavlinkFuzzer(seed, categories, identity)
    report = FloodReport(target, seed)
    sent: Counter = Counter()
    replies: Counter = Counter()
    started = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)

        def drain() -> None:
            while True:
                try:
                    data = sock.recv(65536)
                except (BlockingIOError, InterruptedError):
                    return
                except OSError:
                    report.errors += 1
                    return
                _tally_reply(data, replies)

        for i in _paced(count, seconds, rate):
            last = i == count - 1 or time.monotonic() - started >= seconds - 1.0 / rate
            category, datagram = ("mission_abuse", fuzzer.finale()) if last and finale else fuzzer.next()
            try:
                sock.sendto(datagram, (host, port))
                sent[category] += 1
            except OSError:  # ENOBUFS, ECONNREFUSED of an earlier send: count and go on
                report.errors += 1
            if i % 16 == 0:
                drain()
            if last and finale:
                break
        report.seconds = time.monotonic() - started
        end = time.monotonic() + linger
        while time.monotonic() < end:
            time.sleep(0.01)
            drain()
    report.sent, report.replies = dict(sorted(sent.items())), dict(sorted(replies.items()))
    return report

def can_flood(url: str, count: int = 1000, seconds: float = 10.0, seed: int = 1, rate: float = 200.0,
              profile: str = "fd") -> FloodReport:
    """Send up to `count` corrupt frames to the hub at `url` (python-can remote, loopback only)
    within `seconds` at `rate` frames per second."""
    import can

    fuzzer = CanFuzzer(seed, profile)
    report = FloodReport(check_loopback_url(url), seed)
    sent: Counter = Counter()
    started = time.monotonic()
    with can.Bus(interface="remote", channel=url, receive_own_messages=False) as bus:
        for _ in _paced(count, seconds, rate):
            category, msg = fuzzer.next()
            try:
                bus.send(msg)
                sent[category] += 1
            except (can.CanError, OSError, ValueError):
                report.errors += 1
    report.seconds = time.monotonic() - started
    report.sent = dict(sorted(sent.items()))
    return report


# --------------------------------------------------------------------------- the flood as a child process

def start_flood_process(args: list[str], ready_timeout: float = 30.0) -> subprocess.Popen:
    """`python -m tools.flood --go-on-stdin ARGS` as a child process, returned once it is set up
    and waiting; `go()` starts the flood, `finish_flood_process()` collects its JSON report."""
    proc = subprocess.Popen([sys.executable, "-m", "tools.flood", "--go-on-stdin", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], ready_timeout)
    line = proc.stdout.readline() if ready else ""
    if line.strip() != "ready":
        proc.kill()
        _, err = proc.communicate()
        raise RuntimeError(f"flood process {proc.pid} not ready within {ready_timeout} s: {line!r} {err.strip()}")
    return proc


def stop_flood_process(proc: subprocess.Popen | None) -> None:
    """Kill a flood child by its PID if it is still running (None: nothing was started)."""
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def go(*procs: subprocess.Popen) -> None:
    """Start the floods of processes made by `start_flood_process`."""
    for proc in procs:
        assert proc.stdin is not None
        proc.stdin.write("go\n")
        proc.stdin.flush()


def finish_flood_process(proc: subprocess.Popen, timeout: float) -> FloodReport:
    """Wait for a flood child (killed by its PID after `timeout`) and parse its report."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise RuntimeError(f"flood process {proc.pid} did not stop by itself within {timeout} s") from None
    if proc.returncode != 0:
        raise RuntimeError(f"flood process exited with {proc.returncode}: {err.strip()}")
    return FloodReport.from_json(out)


# --------------------------------------------------------------------------- command line

def parser() -> argparse.ArgumentParser:
    p = CommandParser(prog="python -m tools.flood", description=__doc__,
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    target = p.add_mutually_exclusive_group(required=True)
    target.add_argument("--mavlink", metavar="udp:127.0.0.1:PORT", help="the vehicle's udpin port")
    target.add_argument("--can", metavar="ws://127.0.0.1:PORT/", help="the CAN hub (python-can remote)")
    p.add_argument("--count", type=int, default=10_000, help="packets to send at most (default 10000)")
    p.add_argument("--seconds", type=float, default=10.0, help="stop after this long at most (default 10)")
    p.add_argument("--rate", type=float, default=None, help="packets per second (MAVLink 2000, CAN 200)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--identity", choices=IDENTITIES, default="ardusub",
                   help="the vehicle's MAVLink identity: which mode numbers are hostile (default ardusub)")
    p.add_argument("--profile", choices=("fd", "classic"), default="fd", help="CAN profile of the run")
    p.add_argument("--only", action="append", default=None, metavar="CATEGORY",
                   help="MAVLink: send only these categories (repeatable)")
    p.add_argument("--go-on-stdin", action="store_true",
                   help="print 'ready' once set up, then wait for a line on stdin before flooding "
                        "(so a test pays the start-up cost before its measuring window)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.count < 0 or not args.seconds > 0 or (args.rate is not None and not args.rate > 0):
        print("tools.flood: --count must be >= 0, --seconds and --rate > 0", file=sys.stderr)
        return 2
    if args.go_on_stdin:
        MavlinkFuzzer(args.seed).next()  # the imports and tables the flood needs
        CanFuzzer(args.seed).next()
        print("ready", flush=True)
        if not sys.stdin.readline():
            print("tools.flood: stdin closed before 'go'", file=sys.stderr)
            return 2
    try:
        if args.mavlink:
            only = None
            if args.only:
                unknown = set(args.only) - set(MAVLINK_CATEGORIES)
                if unknown:
                    raise ValueError(f"unknown categories {sorted(unknown)}; known: {sorted(MAVLINK_CATEGORIES)}")
                only = {name: MAVLINK_CATEGORIES[name] for name in args.only}
            report = mavlink_flood(args.mavlink, args.count, args.seconds, args.seed, args.rate or 2000.0,
                                   categories=only, identity=args.identity)
        else:
            report = can_flood(args.can, args.count, args.seconds, args.seed, args.rate or 200.0, args.profile)
    except (ValueError, OSError, RuntimeError) as exc:
        print(f"tools.flood: {exc}", file=sys.stderr)
        return 2
    print(report.to_json())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
