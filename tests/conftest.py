"""Fixtures shared by the test files. The helpers they are built on live in `tests/support/`
(`FakeClock`, `HOME`, the bit-exact comparisons) and `tools/ports.py` (free ports on 127.0.0.1,
which the tools need too); import those where a fixture does not fit."""

from __future__ import annotations

import pytest

from tests.support.clock import FakeClock
from tools.ports import free_udp_port


@pytest.fixture
def fake_clock() -> FakeClock:
    """A clock at 1000 s that moves only when the test moves it."""
    return FakeClock()


@pytest.fixture
def udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to (nobody answers there)."""
    return free_udp_port()
