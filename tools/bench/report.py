"""The benchmark report as a table and as a Markdown page (`docs/benchmarks.md`)."""

from __future__ import annotations

from typing import Any

from tools.bench.can_path import can_path_breakdown
from tools.bench.figures import Figure


def _cal(value: float | None) -> str:
    return "" if value is None else f"{value:.4g}"


def format_table(figures: list[Figure]) -> str:
    lines = [f"{'benchmark':<44}{'median':>12}{'min..max':>24}  {'unit':<8}{'in cal':>12}  {'cal unit':<10}{'target'}"]
    for f in figures:
        spread = f"{f.low:.4g}..{f.high:.4g}"
        lines.append(f"{f.name:<44}{f.median:>12.4g}{spread:>24}  {f.unit:<8}{_cal(f.cal_median):>12}  "
                     f"{f.cal_unit:<10}{f.target}")
    return "\n".join(lines)


CALIBRATION_TEXT = (
    "Calibration unit (cal): absolute figures move by a factor of about 5 between machines of one kind, and "
    "with the other load on a shared machine, so each run also times the fixed pure-Python workload "
    "`{workload}` as `python3 -m timeit` does (best of 5 repeats of an auto-ranged loop), before the first "
    "benchmark, between benchmarks and after the last; a benchmark's figures are in 1 cal = the mean of the "
    "timings just before and just after it (the `cal us` column: the load of a shared machine changes during a "
    "run). Every figure is also given in cal: a time as a multiple of the workload's time (a control step of "
    "0.5 cal costs half a `{workload}`), a rate per cal (vehicle-seconds, runs, simulated seconds done in "
    "the time of one workload); counts and ratios have no time in them and stay as they are. Compare figures across "
    "machines in cal, within one run in either.")


COMPILED_TEXT = """\
## The compiled maths

Issue 15 (2026-12-16, 1 cal = 10.5-11 us, load average 1-2): every equation of the control step
and the plant step is one plain function of floats compiled by numba (`autopilot/kernel/compiled.py`);
a batch is a compiled loop calling the very same function per vehicle. Interpreted, the control step
cost 9.9 us (0.90 cal), one RK4 step 11.1 us (1.01 cal), the batch of 1000 vehicles 13.3k vehicle-seconds
per second and one vehicle in-process 417; compiled, about 4 us (0.34-0.39 cal), 2.2 us (0.21 cal), 20k
and 1500-1700, and the sweep did about 190 line runs a second on one worker instead of 57. The lockstep
flight over CAN went from 41x to 49-63x real time (medians of three full runs an hour apart: it moves
with the machine's other load). What is left of a control step is Python around one compiled call:
unpacking the state and the virtual target into it (~1.5 us), the path's position and hand-over, and the
`ControlOutput`.

2026-12-17, from `perf` profiles of a batch (what a batch vehicle's step is made of, with nothing
else to hide it): the scalar libm calls took 40 % of it (`sincos` 24 %, `atan2` 12 %), the atomic
reference counts of the arrays each per-vehicle call was passed 17 %, `fmod` 4 %, the first touch of
the recorded arrays' pages 3-6 %. So: the guidance takes each angle's cosine and sine once, or reads
them off the vector the angle is the direction of (23 sin/cos calls a step became 9); `wrap_angle`
returns an angle already inside (-pi, pi] without the modulo; the functions that take a vehicle's
arrays are merged into their caller (`compiled_inline`), and the control law takes one table, a row
per vehicle, instead of six arrays (numba drops the counts of one array in merged code, not of
several): the counts fall to 7 %; the batch reads the plant's state columns where they are. A batch
vehicle-step went from ~1.15 us to ~0.77 us: 25-27k vehicle-seconds a second, 0.28-0.29 veh-s/cal
(recording the path signals is a fifth of it); the sweep went to ~250 runs a second on one worker.
One vehicle's control step went from 4.0 to 3.5-3.9 us (0.29-0.32 cal): one array to pass instead
of six. The lockstep flight over CAN: 54-59x real time (the medians of the day's three full runs).

Issue 15 asked for a batch at 50x the single-vehicle throughput per core, when the single vehicle was
interpreted: 416.8 vehicle-seconds a second at 1 cal = 10.42 us, so 50x is 0.217 veh-s/cal, and the
batch is above it (the target beside the batch figure). Against today's single vehicle, compiled too,
the ratio is 14-17x, and 50x cannot be had that way: one vehicle's step is ~12 us, nearly all Python
(the control step's call ~4 us, the plant's ~3 us, the record of 50 columns, the loop) around ~1 us of
compiled maths, and 50x would put a batch vehicle-step at ~0.24 us, less than its ~45 scalar libm calls
alone take (~0.35 us). Vector maths (SVML) would round differently from the scalar code one vehicle
runs, and a batch vehicle must stay bit-identical to that vehicle flown alone (tests/test_batch.py).
"""


def markdown(report: dict[str, Any]) -> str:
    """The report as a Markdown page: machine, calibration, figures with spread (absolute and in
    calibration units) and targets, skipped/failed, and the notes on what the figures measure."""
    m = report["machine"]
    cal = report.get("calibration")
    lines = ["# Benchmarks", "",
             "Generated by `auv-bench --markdown docs/benchmarks.md` (`tools/bench/`) from its JSON report; "
             "do not edit by hand. Median and min..max over the repeats; targets beside them.", "",
             f"Run {report.get('date', '')}, {report.get('repeats', '')} repeats"
             + (f", {report['wall_s']:g} s for the whole run." if "wall_s" in report else "."), ""]
    if cal:
        samples = cal.get("samples_us", [])
        lines += [CALIBRATION_TEXT.format(workload=cal["workload"]), "",
                  f"**1 cal = {cal['unit_us']:.4g} us** in this run as a whole (median of {len(samples)} timings of "
                  f"`{cal['workload']}`, {min(samples):.4g}..{max(samples):.4g} us).", ""]
    lines += ["| machine | |", "| --- | --- |"]
    lines += [f"| {k} | {v} |" for k, v in m.items()]
    if report.get("benchmark_s"):
        lines += ["", "| benchmark group | wall s |", "| --- | ---: |"]
        lines += [f"| {k} | {v:g} |" for k, v in report["benchmark_s"].items()]
    lines += ["", "| benchmark | median | min..max | unit | median in cal | min..max in cal | cal unit | cal us "
              "| repeats | target | note |",
              "| --- | ---: | ---: | --- | ---: | ---: | --- | ---: | ---: | --- | --- |"]
    previous = None
    for f in report["figures"]:
        note = f.get("note", "")
        shown = "as above" if note and note == previous else note
        previous = note
        has_cal = f.get("cal_median") is not None
        cells = (f["name"], f"{f['median']:.4g}", f"{f['low']:.4g}..{f['high']:.4g}", f["unit"],
                 _cal(f.get("cal_median")), f"{f['cal_low']:.4g}..{f['cal_high']:.4g}" if has_cal else "",
                 f.get("cal_unit", ""), _cal(f.get("cal_us")), str(f["repeats"]), f["target"], shown)
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    lines += ["", COMPILED_TEXT.rstrip()]
    lines += can_path_breakdown(report)
    for title, key, field in (("Skipped", "skipped", "reason"), ("Failed", "failed", "error")):
        if report.get(key):
            lines += ["", f"## {title}", ""] + [f"- `{s['benchmark']}`: {s[field]}" for s in report[key]]
    return "\n".join(lines) + "\n"
