"""A whole vehicle in one process, in lockstep: the real `MavlinkVehicle` and `MissionBrain` over a
UDP socket on 127.0.0.1, the real `Plant`, and a ground station that speaks MAVLink 2 to it.

No CAN and no processes: the loop is the autopilot node's lockstep loop written out (the plant
advances one control period per brain step, and only while armed), and the vehicle's clock is the
simulated clock, so a session is deterministic and as fast as the machine allows. The ground station
never blocks: every request is sent, then the vehicle is polled (without advancing simulated time)
until the answer is in, as a ground station sees a vehicle that answers within one loop.
"""

from __future__ import annotations

import math
import os
import socket
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from autopilot.brain import MissionBrain  # noqa: E402
from autopilot.control import Controller  # noqa: E402
from autopilot.mavlink.vehicle import MavlinkVehicle  # noqa: E402
from autopilot.modes import Identity, Mode  # noqa: E402
from link.wire import VehicleState  # noqa: E402
from plant.disturbance import NoProfile, Profile  # noqa: E402
from plant.plant import Plant  # noqa: E402
from tests.support.home import HOME  # noqa: E402
from tools.cases import CASES  # noqa: E402
from tools.ground_station import set_mode_params  # noqa: E402
from tools.mission_files import Item  # noqa: E402
from tools.ports import free_udp_port  # noqa: E402

PERIOD = 0.02


class Bench:
    """Vehicle, brain, plant and a ground station (sysid 255) in one thread (module docstring)."""

    def __init__(self, state_dir: Path, initial: VehicleState | None = None, profile: Profile | None = None,
                 identity: str = "ardusub", params: dict[str, float] | None = None) -> None:
        helix = CASES["helix"]()
        self.plant = Plant(initial or helix.initial, profile=helix.profile if profile is None else profile)
        self.t = 0.0
        port = free_udp_port()
        self.vehicle = MavlinkVehicle(f"udpin:127.0.0.1:{port}", identity=identity, state_dir=state_dir,
                                      home=HOME, clock=lambda: self.t)
        for name, value in (params or {}).items():
            self.vehicle.params.set(name, value)
        self.brain = MissionBrain(self.vehicle, Controller(None, self.vehicle.params.gains(), PERIOD))
        self.identity = Identity(identity)
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", 0))
        self.gcs.setblocking(False)
        self.vehicle_address = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.mav.robust_parsing = True
        self.received: list[Any] = []
        self.samples: list[tuple[float, VehicleState, bool]] = []  # (t, state, armed) per step
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        self.brain.observe(self.t, self.plant.state)  # the plant's first sample, as the node gives it
        self.poll()

    def close(self) -> None:
        self.gcs.close()
        self.vehicle.close()

    # ------------------------------------------------------------------ the loop
    def poll(self, rounds: int = 3) -> None:
        """Let the vehicle serve what the ground station sent, at the current simulated time."""
        for _ in range(rounds):
            self._serve()
            self._drain()

    def _serve(self) -> None:
        """One poll of the vehicle; what it saved is answered within it, as if the disk were
        instant, so a session plays the same on any machine (a real loop answers a poll or
        two later)."""
        self.brain.poll(self.t)
        self.vehicle.settle_storage()

    def run(self, seconds: float) -> None:
        """Advance `seconds` of simulated time as the lockstep node does: poll, step, advance the
        plant (only while armed; disarmed, the plant waits); the GCS keeps its 1 Hz heartbeat."""
        steps = max(0, round(seconds / PERIOD))
        for _ in range(steps):
            if self.brain.armed:
                if int(self.t) != int(self.t + PERIOD):
                    self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                        0, 0, 0))
                self._serve()
                wrench, _ = self.brain.step(self.t, self.plant.state)
                self.plant.advance(wrench, PERIOD)
                self.t = round(self.t + PERIOD, 9)
                self.samples.append((self.t, self.plant.state, True))
            else:
                self._serve()
                self.brain.observe(self.t, self.plant.state)
                self.samples.append((self.t, self.plant.state, False))
                return  # lockstep: nothing moves while disarmed
            self._drain()

    # ------------------------------------------------------------ ground station
    def send(self, msg: Any) -> None:
        self.gcs.sendto(msg.pack(self.mav), self.vehicle_address)

    def _drain(self) -> None:
        while True:
            try:
                data = self.gcs.recv(65535)
            except BlockingIOError:
                return
            for msg in self.mav.parse_buffer(data) or []:
                self.received.append(msg)

    def take(self, kind: str) -> list[Any]:
        """Received messages of type `kind` since the last take of that type."""
        found = [m for m in self.received if m.get_type() == kind]
        self.received = [m for m in self.received if m.get_type() != kind]
        return found

    def command(self, command: int, *params: float) -> int:
        """COMMAND_LONG to the vehicle; its COMMAND_ACK result."""
        p = (list(params) + [0.0] * 7)[:7]
        self.take("COMMAND_ACK")
        self.send(self.mav.command_long_encode(1, 1, command, 0, *p))
        for _ in range(10):
            self.poll(1)
            acks = [a for a in self.take("COMMAND_ACK") if a.command == command]
            if acks:
                return acks[-1].result
        raise AssertionError(f"no COMMAND_ACK for command {command}")

    def arm(self, armed: bool = True) -> int:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)

    def set_mode(self, mode: Mode) -> int:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            *set_mode_params(self.identity, mode))

    def start_mission(self) -> int:
        return self.command(mavlink.MAV_CMD_MISSION_START, 0.0, 0.0)

    def upload(self, items: list[tuple[int, int, tuple[float, ...], tuple[float, float, float]]]) -> int:
        """Upload (frame, command, (p1..p4), (x, y, z)) items, local NED frames as given (x, y
        in metres); returns the MISSION_ACK type. Item 0 is sent as given."""
        self.take("MISSION_ACK")
        self.send(self.mav.mission_count_encode(1, 1, len(items), 0))
        for _ in range(4 * len(items) + 10):
            self.poll(1)
            for req in self.take("MISSION_REQUEST_INT") + self.take("MISSION_REQUEST"):
                frame, cmd, p, (x, y, z) = items[req.seq]
                self.send(Item(req.seq, 0, frame, cmd, *p, x, y, z).message(1, 1))  # as auv-gcs sends it
            acks = self.take("MISSION_ACK")
            if acks:
                return acks[-1].type
        raise AssertionError("no MISSION_ACK for the upload")

    def texts(self) -> list[tuple[int, str]]:
        """(severity, text) of the STATUSTEXTs received, long texts joined from their chunks."""
        joined: dict[tuple[int, int], tuple[int, str]] = {}
        for n, m in enumerate(self.take("STATUSTEXT")):
            key = (m.id, 0) if m.id else (0, n)
            severity, text = joined.get(key, (m.severity, ""))
            joined[key] = (severity, text + m.text)
        return list(joined.values())

    def heartbeats(self) -> list[Any]:
        return [m for m in self.take("HEARTBEAT") if m.get_srcSystem() == 1]


def finite(state: VehicleState) -> bool:
    return all(math.isfinite(v) for v in state)


CALM = NoProfile()
