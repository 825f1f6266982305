"""auv-sweep: the same criteria as single in-process runs, one row per valid run, and nothing lost
or duplicated when a worker process dies mid-sweep. Clusters run on 127.0.0.1 and stop per test."""

from __future__ import annotations

import json
import os
import signal
from dataclasses import astuple

import numpy as np
import pandas as pd
import pytest

from autopilot.params import Gains, sigma_limit
from tools.cases import helix_case, line_case
from tools.criteria import LINE_CRITERIA
from tools.metrics import line_criteria, steady_figures
from tools.simulate import simulate
from tools.sweep import dask_client, main, run_sweep
from tools.sweep_plan import SweepSettings, parse_axis, plan_grid, plan_random

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes on the loopback interface, shared by this module."""
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address="127.0.0.1:0") as c:
        yield c


def test_sweep_criteria_equal_single_in_process_runs_for_the_same_inputs(cluster):
    settings = SweepSettings("line", duration=64.0, base={"CTL_KF_Q": 1.0})
    plan = plan_grid([parse_axis("sigma=-0.15,0.15"), parse_axis("lambda=0.5,1.5"),
                      parse_axis("disturbance_scale=0.5,1.5")], settings)
    with distributed.Client(cluster) as client:
        result = run_sweep(client, plan, settings, chunk_size=3, progress=False)
    assert result.chunks == 3 and not result.missing
    for run in plan.runs:
        p = run.params
        single = simulate(line_case(), Gains(sigma=p["FUZ_SIGMA"], lam=p["FUZ_LAMBDA"], k_f_q=1.0), duration=64.0,
                          disturbance_scale=p["disturbance_scale"])
        row = result.table.set_index("run_id").loc[run.run_id]
        np.testing.assert_allclose([row[c] for c in LINE_CRITERIA], astuple(line_criteria(single)),
                                   rtol=0, atol=1e-6, err_msg=f"run {run.run_id} {p}")


def test_results_table_has_one_row_per_valid_run_and_reports_skipped_ones(cluster, tmp_path):
    # sigma = -0.3 lies outside Table 2's (-c/6, c/6) for both lambdas: run ids 0 and 1 are skipped
    code = main(["line", "--grid", "FUZ_SIGMA=-0.3,0,0.15", "--grid", "FUZ_LAMBDA=0.5,1", "--duration", "62",
                 "--scheduler", cluster.scheduler_address, "--out", str(tmp_path), "--csv", "--no-progress"])
    assert code == 0
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert table["run_id"].tolist() == [2, 3, 4, 5]
    assert list(table.columns) == ["run_id", "FUZ_SIGMA", "FUZ_LAMBDA", *LINE_CRITERIA, "finite"]
    assert table["finite"].all()
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "results.csv"), table, check_dtype=False)
    report = json.loads((tmp_path / "sweep.json").read_text())
    assert [s["run_id"] for s in report["skipped"]] == [0, 1]
    assert all("FUZ_SIGMA" in s["reason"] and "Table 2" in s["reason"] for s in report["skipped"])
    assert (report["planned"], report["valid"], report["completed"]) == (6, 4, 4)
    for figure in [*LINE_CRITERIA, "criteria"]:
        assert (tmp_path / f"{figure}.png").stat().st_size > 1000


def test_helix_sweep_gives_the_steady_figures_of_single_runs(cluster):
    settings = SweepSettings("helix", duration=20.0, steady_from=10.0)
    plan = plan_grid([parse_axis("lambda=0.5,1")], settings)
    with distributed.Client(cluster) as client:
        table = run_sweep(client, plan, settings, chunk_size=2, progress=False).table
    for run, row in zip(plan.runs, table.itertuples()):
        single = simulate(helix_case(), Gains(lam=run.params["FUZ_LAMBDA"]), duration=20.0)
        f = steady_figures(single, 10.0)
        settled = single["t"] >= 10.0
        np.testing.assert_allclose(
            [row.off_track_max, row.off_track_rms, row.speed_min, row.speed_max, row.azimuth_error_max_deg,
             row.elevation_error_mean_deg],
            [f.off_track_max, f.off_track_rms, f.speed_min, f.speed_max, f.azimuth_error_max_deg,
             np.degrees(single["elevation_error"][settled]).mean()], rtol=0, atol=1e-9)


def test_worker_killed_mid_sweep_loses_and_duplicates_no_run():
    settings = SweepSettings("line", duration=62.0)
    plan = plan_grid([parse_axis("sigma=-0.15:0.15:4"), parse_axis("lambda=0.5,1,2")], settings)
    killed: list[int] = []
    with dask_client(workers=2) as client:
        def kill_a_busy_worker(done: int, total: int) -> None:
            if killed or done >= total:
                return
            busy = [w for w, keys in client.processing().items() if keys]
            if not busy:
                return
            pids = client.run(os.getpid, workers=busy[:1])
            for pid in pids.values():
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        result = run_sweep(client, plan, settings, chunk_size=2, progress=False, on_chunk=kill_a_busy_worker)
        pids_after = set(client.run(os.getpid).values())
    assert len(killed) == 1 and killed[0] not in pids_after, "the test did not kill a busy worker mid-sweep"
    assert result.table["run_id"].tolist() == [r.run_id for r in plan.runs] == list(range(12))
    assert result.missing == [] and result.errors == []
    assert result.table["run_id"].is_unique and result.table["finite"].all()


def test_random_sample_is_reproducible_from_its_seed_and_skips_what_table_2_forbids():
    settings = SweepSettings()
    ranges = [("FUZ_SIGMA", -0.3, 0.3), ("FUZ_LAMBDA", 0.2, 3.0)]
    a, b = plan_random(ranges, 200, 7, settings), plan_random(ranges, 200, 7, settings)
    assert a == b and a != plan_random(ranges, 200, 8, settings)
    assert sorted([r.run_id for r in a.runs] + [s.run_id for s in a.skipped]) == list(range(200))
    assert a.runs and a.skipped
    for r in a.runs:
        assert abs(r.params["FUZ_SIGMA"]) < sigma_limit(r.params["FUZ_LAMBDA"])
        assert 0.2 <= r.params["FUZ_LAMBDA"] <= 3.0
    for s in a.skipped:
        assert abs(s.params["FUZ_SIGMA"]) >= sigma_limit(s.params["FUZ_LAMBDA"])


def test_grid_axes_accept_ranges_lists_and_any_table_parameter_by_name():
    assert parse_axis("FUZ_SIGMA=-0.15:0.15:3") == ("FUZ_SIGMA", (-0.15, 0.0, 0.15))
    assert parse_axis("ctl_ke_q=1,2.5") == ("CTL_KE_Q", (1.0, 2.5))
    assert parse_axis("lambda=0.3:2:2") == ("FUZ_LAMBDA", (0.3, 2.0))
    assert parse_axis("scale=0.25") == ("disturbance_scale", (0.25,))


def test_bad_options_exit_with_a_message_naming_the_problem(capsys):
    assert main(["--grid", "FUZ_SIGNA=0,0.1"]) == 2
    assert "unknown sweep parameter 'FUZ_SIGNA'" in capsys.readouterr().err
    assert main(["--grid", "sigma=0:1"]) == 2
    assert "START:STOP:COUNT" in capsys.readouterr().err
    assert main(["--random", "10", "--grid", "sigma=0"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["--grid", "sigma=0", "--set", "GUI_KX=-1"]) == 2
    assert "GUI_KX" in capsys.readouterr().err


def test_fixed_settings_are_checked_against_table_2_together_with_each_swept_value():
    # sigma 0.23 is outside (-c/6, c/6) at lambda 0.5 (0.2236) but inside at lambda 1 (0.2357)
    plan = plan_grid([parse_axis("FUZ_LAMBDA=0.5,1")], SweepSettings(base={"sigma": 0.23}))
    assert [r.run_id for r in plan.runs] == [1] and [s.run_id for s in plan.skipped] == [0]
    assert "FUZ_SIGMA" in plan.skipped[0].reason


def test_sweep_command_prints_its_results_table_and_draws_heatmaps_of_a_2d_grid(cluster, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from tools.sweep_plot import _layout

    script = Path(sys.executable).parent / "auv-sweep"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "tools.sweep"]
    done = subprocess.run([*cmd, "line", "--grid", "FUZ_SIGMA=0,0.15", "--grid", "FUZ_LAMBDA=0.5,1",
                           "--duration", "62", "--scheduler", cluster.scheduler_address, "--out", str(tmp_path),
                           "--no-progress"], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.split()[:3] == ["run_id", "FUZ_SIGMA", "FUZ_LAMBDA"])
    rows = [line.split() for line in lines[header + 1:header + 5]]
    assert [row[:3] for row in rows] == [["0", "0", "0.5"], ["1", "0", "1"], ["2", "0.15", "0.5"], ["3", "0.15", "1"]]
    table = pd.read_parquet(tmp_path / "results.parquet")
    assert _layout(table, plan_grid([parse_axis("FUZ_SIGMA=0,0.15"), parse_axis("FUZ_LAMBDA=0.5,1")],
                                    SweepSettings("line")))[0] == "heatmap"
    for figure in [*LINE_CRITERIA, "criteria", "criteria-curves"]:
        assert (tmp_path / f"{figure}.png").stat().st_size > 1000


def test_sweep_without_its_extra_says_what_to_install():
    import subprocess
    import sys

    code = ("import sys; sys.modules['pandas'] = None; from tools.sweep import main; "
            "raise SystemExit(main(['line', '--grid', 'FUZ_SIGMA=0,0.1']))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip() == ("auv-sweep: needs the sweep extra (pandas missing): pip install -e '.[sweep]' "
                                   "(python3 dev.py setup installs it)")
