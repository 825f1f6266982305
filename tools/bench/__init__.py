"""`auv-bench`: speed figures of the project, printed as a table and written to JSON (and Markdown).

Each benchmark is repeated; the median and the spread (min..max) over the repeats are reported
with a description of the machine. Figures, not pass/fail: targets are listed beside them.
`--only NAME` runs a subset; `--json PATH` writes the results (default runs/benchmarks.json);
`--markdown PATH` writes them as a Markdown page (docs/benchmarks.md); `--from-json PATH`
renders an earlier JSON again without running anything.

Benchmarks (BENCHMARKS, in order):
- control, plant, helix: one control step (single and double input), one RK4 plant step, the
  300 s helix in-process;
- batch: the helix flown by 1,000 vehicles at once (`tools.simulate`, `vehicles=1000`), in vehicle-seconds per
  wall-second on one core;
- sweep: 1,000 short line runs (`tools.sweep`) on a local Dask cluster of 1 and of 2 workers;
- lockstep, jitter, roundtrip: the 3-process helix over CAN (`tools.launch`) in lockstep, and in
  real time at 10x (loop period percentiles, overruns, state-to-command round trip);
- mission, telemetry: a 100-item MAVLink mission upload over UDP loopback
  (`autopilot.mavlink.vehicle`) and the per-step cost of Rerun telemetry (`tools.recording`).
A benchmark whose module cannot be imported here is skipped with the reason; one that raises is
reported as failed (exit status 1) and the others still run.

Calibration units: absolute figures move by a factor of about 5 between machines of one kind (and
with the other load on a shared one), so every run also times a fixed pure-Python workload,
CALIBRATION_WORKLOAD (`sum(range(1000))`), the way `python3 -m timeit` does (the best of 5
repeats of an auto-ranged loop), before the first benchmark, between benchmarks and after the
last. The figures of a benchmark are reported in the mean of the timings just before and just
after it (the load of a shared machine changes during a run), 1 cal, next to their absolute
values (`calibrated`, `cal_us`): a time in cal (multiples of the workload's time), a rate per cal
(what gets done in the time of one workload), a count or ratio unchanged (no time in it). The
median of all the timings is the run's unit as a whole.
"""

