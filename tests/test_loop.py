"""Pacing, loop figures and the CSV log the real-time processes share (autopilot.kernel: loop, runtime)."""

from __future__ import annotations

import csv
import io
import logging
import math

import pytest

from autopilot.kernel.loop import CsvLog, LoopStats, Pacer, SpeedupMeter
from autopilot.kernel.runtime import set_realtime_priority
from tests.support.clock import FakeClock


def test_pacer_counts_overruns_of_the_loops_work_apart_from_missed_deadlines() -> None:
    clock = FakeClock(0.0)
    pacer = Pacer(0.02, speedup=10.0, clock=clock)  # 2 ms interval
    assert pacer.wait(clock.sleep) == 0.0
    clock.t += 0.0005  # 0.5 ms of work: on time
    assert pacer.wait(clock.sleep) == pytest.approx(0.002)
    clock.t += 0.003  # 3 ms of work: an overrun, but the next deadline (4 ms + 2 ms) still holds
    assert pacer.wait(clock.sleep) == pytest.approx(0.005)  # late: no sleep
    assert (pacer.overruns, pacer.missed_deadlines) == (1, 0)
    clock.t += 0.0001
    assert pacer.wait(clock.sleep) == pytest.approx(0.006)  # back in phase
    clock.t = 0.0125  # the machine stalled 6.5 ms: an overrun and a missed deadline, skipped
    assert pacer.wait(clock.sleep) == pytest.approx(0.0125)
    assert (pacer.overruns, pacer.missed_deadlines) == (2, 1)
    assert pacer.overrun_log == [(0.002, 3.0), (0.006, 6.5)]
    clock.t += 0.0001
    assert pacer.wait(clock.sleep) == pytest.approx(0.014)  # the next deadline on the old grid
    assert pacer.periods == pytest.approx([0.002, 0.003, 0.001, 0.0065, 0.0015])


def test_pacer_measures_work_from_begin_work_after_a_wait_for_input() -> None:
    clock = FakeClock(0.0)
    pacer = Pacer(0.02, speedup=10.0, clock=clock)  # 2 ms interval
    pacer.wait(clock.sleep)
    clock.t += 0.0015  # waited 1.5 ms for the sensor sample: input, not work
    assert pacer.begin_work() == pytest.approx(0.0015)
    clock.t += 0.001  # 1 ms of work: ends 0.5 ms past the next deadline
    assert pacer.wait(clock.sleep) == pytest.approx(0.0025)  # no sleep: late, but not by a whole interval
    assert (pacer.overruns, pacer.missed_deadlines) == (0, 0)
    assert pacer.works == pytest.approx([0.001])
    assert pacer.begin_work() == pytest.approx(0.0025)  # no wait this time
    clock.t += 0.0021  # work over the interval: an overrun, measured from begin_work
    pacer.wait(clock.sleep)
    assert pacer.overruns == 1 and pacer.overrun_log == [(0.0025, 2.1)]
    clock.t += 0.004  # 4 ms without begin_work: an overrun from the wake-up, and a missed deadline
    pacer.wait(clock.sleep)
    assert (pacer.overruns, pacer.missed_deadlines) == (2, 1)


def test_loop_stats_take_a_pacers_figures() -> None:
    clock = FakeClock(0.0)
    pacer = Pacer(0.02, speedup=10.0, clock=clock)
    pacer.wait(clock.sleep)
    for work in (0.0005, 0.0005, 0.0045):
        clock.t += work
        pacer.wait(clock.sleep)
    stats = LoopStats("plant", "realtime x10")
    stats.take(pacer)
    assert (stats.overruns, stats.missed_deadlines, len(stats.overrun_log)) == (1, 1, 1)
    assert stats.work_p50_ms == pytest.approx(0.5) and stats.work_p99_ms == pytest.approx(4.5)
    assert stats.period_p50_ms == pytest.approx(2.0) and stats.period_max_ms == pytest.approx(4.5)


def test_pacer_keeps_a_bounded_overrun_log() -> None:
    clock = FakeClock(0.0)
    pacer = Pacer(0.01, clock=clock, keep_overruns=3)
    pacer.wait(clock.sleep)
    for _ in range(10):
        clock.t += 0.05
        pacer.wait(clock.sleep)
    assert pacer.overruns == 10 and len(pacer.overrun_log) == 3


def test_pacer_refuses_a_period_or_speedup_that_is_not_positive() -> None:
    for period, speedup in ((0.0, 1.0), (0.02, 0.0), (float("nan"), 1.0)):
        with pytest.raises(ValueError):
            Pacer(period, speedup)


def test_csv_log_is_readable_after_each_block_without_closing(tmp_path) -> None:
    path = tmp_path / "log.csv"
    log = CsvLog(path, ("t", "x"), block=3)
    for k in range(5):
        log.append((0.1 * k, float(k)))
    rows = list(csv.reader(path.open()))
    assert rows == [["t", "x"], ["0.0", "0.0"], ["0.1", "1.0"], ["0.2", "2.0"]]  # one full block
    log.flush()
    assert len(list(csv.reader(path.open()))) == 6


def test_csv_log_writes_the_bytes_csv_writer_writes(tmp_path) -> None:
    """Rows of numbers take a cheaper path than csv.writer (autopilot/kernel/loop.py, CsvLog): the file is
    the same, special floats and ints included, and so are rows that are not all numbers."""
    columns = ("t", "a", "b", "c", "d", "k")
    rows = [(0.1 * k, -0.0, math.nan, math.inf, 1e-300 * k, k) for k in range(7)]
    rows += [(1.0, -math.inf, 123456789.123456789, 5e22, 2.5, -1),
             (1.5, "a,b", None, True, "x\"y", 3), (2.0, 1.0)]
    path = tmp_path / "log.csv"
    log = CsvLog(path, columns, block=4)
    for row in rows:
        log.append(row)
    log.flush()
    expected = io.StringIO()
    writer = csv.writer(expected)
    writer.writerow(columns)
    writer.writerows(rows)
    assert path.read_bytes() == expected.getvalue().encode()


def test_csv_log_without_a_path_writes_nothing(tmp_path) -> None:
    log = CsvLog(None, ("t",))
    log.append((1.0,))
    log.flush()
    assert not log.enabled and not list(tmp_path.iterdir())


def test_an_impossible_rt_priority_is_refused_with_a_warning(caplog) -> None:
    log = logging.getLogger("test-loop")
    assert set_realtime_priority(0, log) == 0  # off: nothing to do, nothing said
    assert not caplog.records
    with caplog.at_level(logging.WARNING):
        assert set_realtime_priority(1000, log) == 0
    assert "--rt-priority 1000 not applied" in caplog.text and "normal priority" in caplog.text


def test_a_rebasing_pacer_measures_the_next_deadline_from_a_late_wake_up_instead_of_catching_up() -> None:
    clock = FakeClock(0.0)
    pacer = Pacer(0.02, speedup=10.0, clock=clock, rebase=True)  # 2 ms interval
    pacer.wait(clock.sleep)
    clock.t += 0.0035  # the input came 3.5 ms late: 1.5 ms past the next deadline
    assert pacer.wait(clock.sleep) == pytest.approx(0.0035)  # no sleep: late
    clock.t += 0.0001
    assert pacer.wait(clock.sleep) == pytest.approx(0.0055)  # one interval after the late wake-up, not at 4 ms
    clock.t += 0.0100  # 10 ms late: a missed deadline, and again no burst of catch-up steps
    assert pacer.wait(clock.sleep) == pytest.approx(0.0155)
    assert pacer.wait(clock.sleep) == pytest.approx(0.0175)
    assert pacer.missed_deadlines == 1


def test_speedup_meter_reports_the_factor_over_the_run_and_the_last_seconds() -> None:
    meter = SpeedupMeter(requested=10.0, wall0=0.0, window=5.0)
    assert math.isnan(meter.overall) and math.isnan(meter.recent)
    for k in range(1, 101):  # 10 s of wall time at x10 ...
        meter.record(0.1 * k, 1.0 * k)
    assert meter.overall == pytest.approx(10.0) and meter.recent == pytest.approx(10.0)
    for k in range(1, 101):  # ... then 10 s at x2
        meter.record(10.0 + 0.1 * k, 100.0 + 0.2 * k)
    assert meter.overall == pytest.approx(120.0 / 20.0)
    assert meter.recent == pytest.approx(2.0, rel=0.05)


def test_speedup_meter_warns_every_ten_wall_seconds_while_below_90_percent_of_the_request() -> None:
    meter = SpeedupMeter(requested=10.0, wall0=0.0, window=5.0, warn_every=10.0)
    fast = [meter.record(0.1 * k, 1.0 * k) for k in range(1, 101)]
    assert not any(fast)
    slow = [meter.record(10.0 + 0.1 * k, 100.0 + 0.5 * k) for k in range(1, 301)]  # 30 s at x5
    warnings = [text for text in slow if text]
    assert len(warnings) == 3  # one per 10 s of wall time, not one per step
    assert "x10" in warnings[0] and "5.0x" in warnings[-1]
    lockstep = SpeedupMeter(requested=None, wall0=0.0)  # nothing requested: nothing to fall short of
    assert not any(lockstep.record(float(k), 0.1 * k) for k in range(1, 100))


def test_a_flood_of_rejected_can_frames_is_logged_once_a_second_with_a_count():
    """Issue 12: one WARNING per rejected frame made 4.4 MB of log a minute under a flood."""
    import logging

    import can

    from autopilot.kernel.loop import CanEndpoint, LoopStats

    class Clock:
        t = 0.0

        def __call__(self) -> float:
            return self.t

    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record.getMessage())

    log = logging.getLogger("test.flood")
    log.addHandler(Keep())
    log.propagate = False
    clock = Clock()
    endpoint = CanEndpoint(None, "fd", LoopStats("test", "lockstep"), log, clock=clock)
    garbage = can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False)
    for i in range(500):
        clock.t = i * 0.01  # 500 frames in 5 s
        endpoint.decode(garbage)
    assert endpoint.stats.frames_rejected == 500
    assert 4 <= len(records) <= 6
    assert all(r.startswith("rejected CAN frame") for r in records)
    assert "(and 99 more since the last report)" in records[1]
