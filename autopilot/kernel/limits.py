"""The one saturation of a command to its limit, for the autopilot (LIM_TAU_*, LIM_RATE) and
for the plant's actuators (`plant/actuators.py`), which may import the kernel and nothing else; compiled
(`autopilot.kernel.compiled`), as the control step calls it."""

from __future__ import annotations

import math

from autopilot.kernel.compiled import compiled


@compiled
def saturate_float(value: float, limit: float) -> float:
    """value clamped to [-limit, limit]; a non-finite value becomes 0 (never reaches a wire)."""
    if not math.isfinite(value):
        return 0.0
    return -limit if value < -limit else (limit if value > limit else value)
