"""Mission items as the tests write them."""

from __future__ import annotations

import math

from autopilot.mission import MissionItem


def local(seq: int, command: int, n: float = 0.0, e: float = 0.0, depth: float = 0.0,
          p1: float = 0.0, p2: float = 0.0, p3: float = 0.0, p4: float = math.nan,
          frame: int = 1) -> MissionItem:
    """An item in LOCAL_NED (frame 1): x/y metres north/east * 1e4, z = depth [m]."""
    return MissionItem(seq, frame, command, 0, 1, p1, p2, p3, p4, round(n * 1e4), round(e * 1e4), depth)
