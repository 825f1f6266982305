"""auv-bench: the report (table, JSON, Markdown), skipped and failed benchmarks, and the batch
and sweep figures measured from real runs (small sizes)."""

from __future__ import annotations

import json

import pytest

from tools.bench.cli import BENCHMARKS, main
from tools.bench.compute import bench_batch_helix, bench_sweep_scaling
from tools.bench.figures import BenchmarkSkipped, Figure, calibrated, require


def test_report_is_written_as_json_and_markdown_with_the_machine_and_every_figure(tmp_path, capsys):
    out, md = tmp_path / "b.json", tmp_path / "docs" / "benchmarks.md"
    assert main(["--only", "control", "--only", "plant", "--repeats", "1", "--json", str(out),
                 "--markdown", str(md)]) == 0
    report = json.loads(out.read_text())
    names = [f["name"] for f in report["figures"]]
    assert names == ["control step (single-input)", "control step (double-input)", "plant RK4 step"]
    assert all(f["median"] > 0 and f["repeats"] == 1 for f in report["figures"])
    assert report["machine"]["cpus"] and report["skipped"] == [] and report["failed"] == []
    page = md.read_text()
    assert f"| cpus | {report['machine']['cpus']} |" in page
    for f in report["figures"]:
        assert f"| {f['name']} | {f['median']:.4g} |" in page
    assert "plant RK4 step" in capsys.readouterr().out
    # every figure is also given in the run's calibration unit, measured in the same run
    samples = report["calibration"]["samples_us"]
    assert report["calibration"]["workload"] == "sum(range(1000))" and len(samples) == 3
    assert f"**1 cal = {report['calibration']['unit_us']:.4g} us**" in page
    for f in report["figures"]:  # in the calibration just before and after their benchmark
        group = 1 if f["name"].startswith("control") else 2
        assert f["cal_unit"] == "cal"
        assert f["cal_us"] == pytest.approx(0.5 * (samples[group - 1] + samples[group]), rel=1e-3)
        assert f["cal_median"] == pytest.approx(f["median"] / f["cal_us"])
        assert f"| {f['name']} | {f['median']:.4g} | {f['low']:.4g}..{f['high']:.4g} | us | {f['cal_median']:.4g} |" \
            in page
    # the page is rendered from the JSON alone, without running anything again
    again = tmp_path / "again.md"
    assert main(["--from-json", str(out), "--markdown", str(again)]) == 0
    assert again.read_text() == page


def test_every_named_hook_is_registered_for_the_owner_to_run():
    assert {"control", "plant", "helix", "batch", "sweep", "lockstep", "jitter", "roundtrip", "mission",
            "telemetry"} <= set(BENCHMARKS)


def test_a_benchmark_whose_module_is_missing_is_skipped_with_the_reason(tmp_path, monkeypatch):
    def needs_absent_module(repeats: int) -> list:
        require("link.no_such_bus", "a bus that is not written yet")
        return []

    monkeypatch.setitem(BENCHMARKS, "absent", needs_absent_module)
    out, md = tmp_path / "b.json", tmp_path / "b.md"
    assert main(["--only", "plant", "--only", "absent", "--repeats", "1", "--json", str(out),
                 "--markdown", str(md)]) == 0
    report = json.loads(out.read_text())
    assert [f["name"] for f in report["figures"]] == ["plant RK4 step"]
    assert report["skipped"][0]["benchmark"] == "absent"
    assert "link.no_such_bus" in report["skipped"][0]["reason"]
    assert "a bus that is not written yet" in md.read_text()
    with pytest.raises(BenchmarkSkipped, match="link.no_such_bus"):
        needs_absent_module(1)


def test_a_failing_benchmark_is_reported_and_the_command_exits_1(tmp_path, monkeypatch):
    def broken(repeats: int) -> list:
        raise RuntimeError("helix flight timed out")

    monkeypatch.setitem(BENCHMARKS, "broken", broken)
    out = tmp_path / "b.json"
    assert main(["--only", "broken", "--only", "plant", "--repeats", "1", "--json", str(out)]) == 1
    report = json.loads(out.read_text())
    assert report["failed"] == [{"benchmark": "broken", "error": "RuntimeError: helix flight timed out"}]
    assert [f["name"] for f in report["figures"]] == ["plant RK4 step"]


def test_batch_benchmark_reports_the_batch_the_single_vehicle_and_their_ratio_from_the_same_rounds():
    batch, single, ratio = bench_batch_helix(3, vehicles=20, duration=2.0)  # one round
    assert (batch.name, batch.unit, batch.repeats) == ("batch helix, 20 vehicles", "veh-s/s", 1)
    assert (single.name, ratio.unit) == ("in-process helix, 1 vehicle", "x")
    assert batch.median > 0 and single.median > 0
    assert ratio.median == pytest.approx(batch.median / single.median)


def test_sweep_benchmark_reports_runs_per_second_for_each_worker_count_and_the_scaling():
    figures = bench_sweep_scaling(3, runs=4, duration=61.0, chunk=2, workers=(1, 2))
    assert [f.name for f in figures] == ["sweep 4 line runs, 1 worker", "sweep 4 line runs, 2 workers",
                                         "sweep scaling 2 vs 1 workers"]
    assert all(f.median > 0 for f in figures)
    assert figures[2].median == pytest.approx(figures[1].median / figures[0].median)  # one round each
    assert "2 chunks of 2" in figures[0].note


def test_the_machine_probe_counts_every_iteration_whose_work_exceeds_the_interval():
    from tools.bench.realtime import _paced_probe

    late, overruns = _paced_probe(interval=0.002, seconds=0.02, work=0.003)  # 3 ms of work per 2 ms
    assert len(late) == 10 and overruns == 10
    late, overruns = _paced_probe(interval=0.002, seconds=0.02, work=0.0)
    assert len(late) == 10 and overruns == 0 and min(late) >= 0.0


def test_calibration_units_divide_times_multiply_rates_and_leave_counts_alone():
    unit = 20e-6  # 1 cal = 20 us
    step = calibrated(Figure("step", "us", 10.0, 8.0, 12.0, 3), unit)
    assert (step.cal_median, step.cal_low, step.cal_high) == pytest.approx((0.5, 0.4, 0.6)) and step.cal_unit == "cal"
    assert calibrated(Figure("launch", "s", 2.0, 2.0, 2.0, 1), unit).cal_median == pytest.approx(1e5)
    rate = calibrated(Figure("batch", "veh-s/s", 10_000.0, 5_000.0, 20_000.0, 2), unit)
    assert (rate.cal_median, rate.cal_low, rate.cal_unit) == (pytest.approx(0.2), pytest.approx(0.1), "veh-s/cal")
    for unitless in (Figure("overruns", "count", 3.0, 1.0, 5.0, 2), Figure("scaling", "x", 1.9, 1.8, 2.0, 2)):
        assert calibrated(unitless, unit) == unitless and unitless.cal_median is None



def test_the_page_splits_the_lockstep_step_into_transport_node_work_the_rest_and_rerun():
    from tools.bench.report import markdown

    def fig(name: str, us: float) -> dict:
        return {"name": name, "unit": "us", "median": us, "low": us, "high": us, "repeats": 1, "target": "",
                "note": ""}

    figures = [fig("lockstep helix over CAN, wall time per step", 800.0),
               fig("CAN path: lockstep wall time per step, no Rerun", 600.0),
               fig("CAN path: transport round trip", 200.0), fig("CAN path: hub CPU per round trip", 40.0),
               fig("CAN path: each client's CPU per round trip", 25.0),
               fig("CAN path: plant: decode ActuatorCommand", 10.0),
               fig("CAN path: plant: RK4 over 20 ms + state checks", 50.0),
               fig("CAN path: plant: encode NavigationState", 20.0),
               fig("CAN path: autopilot: decode NavigationState", 10.0),
               fig("CAN path: autopilot: control step", 20.0),
               fig("CAN path: autopilot: clamp + encode ActuatorCommand", 10.0)]
    report = {"machine": {}, "figures": figures, "skipped": [], "failed": [],
              "calibration": {"workload": "sum(range(1000))", "unit_us": 20.0, "samples_us": [20.0]}}
    page = markdown(report)
    assert "## CAN lockstep path" in page
    assert "| transport: 4 websocket hops through the hub, 4 wake-ups (probe round trip) | 200 | 10 | 25 % |" in page
    assert "| ... of which the two clients' CPU | 50 | 2.5 | 6 % |" in page
    assert "| plant: decode command + RK4 20 ms + checks + encode state | 80 | 4 | 10 % |" in page
    assert "| the rest: CSV rows, loop bookkeeping, wake-ups delayed by other load | 280 | 14 | 35 % |" in page
    assert "| Rerun recording (step with it - step without) | 200 | 10 | 25 % |" in page
    assert "CPU per step" not in page  # only with the processes' figures
    figures += [fig("lockstep helix over CAN, plant CPU per step", 300.0),
                fig("lockstep helix over CAN, autopilot CPU per step", 400.0)]
    page = markdown(report)
    row = "| CPU per step of the {} process, every thread (not a part: they overlap) | {} |"
    assert row.format("plant", "300 | 15 | 38 %") in page
    assert row.format("autopilot", "400 | 20 | 50 %") in page
    figures.pop(0)  # without the lockstep flight there is nothing to split
    assert "## CAN lockstep path" not in markdown(report)
