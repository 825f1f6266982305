"""The wire types: the navigation state and the actuator command as they cross the CAN bus.

The frames themselves are described by `link/can/auv.dbc`; these are their decoded values.
"""

from __future__ import annotations

import struct
from typing import NamedTuple


class VehicleState(NamedTuple):
    """Navigation state of eq (1)-(2) in the NED frame.

    x, y, z [m] position (z is depth, positive down); theta, psi [rad] pitch and yaw;
    u, v, w [m/s] body surge, sway, heave speeds; q, r [rad/s] pitch and yaw rates.
    Elements are floats, or numpy arrays of equal shape for a batch of vehicles.
    """

    x: float
    y: float
    z: float
    theta: float
    psi: float
    u: float
    v: float
    w: float
    q: float
    r: float


class Wrench(NamedTuple):
    """Actuator command: surge force tau_u [N], pitch moment tau_q [N m], yaw moment tau_r [N m]."""

    tau_u: float
    tau_q: float
    tau_r: float


ZERO_WRENCH = Wrench(0.0, 0.0, 0.0)


def float32_round(values: tuple[float, ...]) -> tuple[float, ...]:
    """`values` as they come out of the CAN frames' IEEE float32 signals (round to nearest)."""
    fmt = f"<{len(values)}f"
    return struct.unpack(fmt, struct.pack(fmt, *values))
