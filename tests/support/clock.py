"""The injectable clock of the tests."""

from __future__ import annotations


class FakeClock:
    """Seconds, as the test sets them (`clock.t`, or `clock.sleep(s)`, which a loop under test
    may also call as its sleep: it advances the clock, never backwards)."""

    def __init__(self, t: float = 1000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += max(0.0, seconds)
