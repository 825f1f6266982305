"""What the emulated vehicle's actuators can give, whatever is commanded.

The paper gives no actuator limits. The autopilot saturates its own commands (LIM_TAU_*), but the
plant is the vehicle: a second sender on the bus, a bad parameter or a bug upstream must not push
it with forces no thruster or fin has (issue 12: a second "autopilot" made the plant apply
tau_u = 1e6 N). The defaults are twice the autopilot's default LIM_TAU_*, so the autopilot's own
saturation acts first and the paper's cases (at most 1.2 kN and 8.2 kN m) never reach them.
"""

from __future__ import annotations

from typing import NamedTuple

from autopilot.kernel.limits import saturate_float
from link.wire import Wrench


class ActuatorLimits(NamedTuple):
    """+- limits of the surge force tau_u [N] and the pitch and yaw moments tau_q, tau_r [N m]:
    one per component of a `Wrench`, in its order."""

    tau_u: float = 8000.0
    tau_q: float = 40000.0
    tau_r: float = 40000.0

    def apply(self, wrench: Wrench) -> Wrench:
        """The wrench the actuators give for `wrench`: each component clamped to its limit, a
        non-finite one 0."""
        return Wrench(*map(saturate_float, wrench, self))


VEHICLE_ACTUATORS = ActuatorLimits()
