"""The home position the vehicle tests fly from (the examples' missions start there)."""

from __future__ import annotations

from autopilot.mission import Home

HOME = Home(43.0, 5.0, 0.0)
