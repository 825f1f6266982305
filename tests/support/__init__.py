"""Test support shared by the test files (never imported by autopilot, plant, link or tools):
`clock.FakeClock`, `home.HOME`, `bits` (bit-exact views of what a vehicle serves). The fixtures
built on them are in `tests/conftest.py`."""
