"""Real clients' flows (tools/flows.py, tools/flow_clients.py): how a run is judged from its files, and MAVSDK and
MAVProxy flying the helix mission with the operator's pause between arming and starting."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

from tools.flow_clients import ClientReport
from tools.flows import (
    CLOCKS,
    RT_TARGET,
    FlowRun,
    PlantWatch,
    health_problems,
    main,
    progress_problems,
    run_flow,
    table,
    tumbles,
)

PLANT_HEADER = "t,x,y,z,theta,psi,u,v,w,q,r,tau_u,tau_q,tau_r,command_counter\n"
AUTOPILOT_HEADER = "t,item\n"  # health_problems reads only t from autopilot.csv


def plant_csv(run_dir: Path, rows: list[tuple[float, float]]) -> None:
    """plant.csv with (t, theta) rows, the other columns zero."""
    run_dir.mkdir(parents=True, exist_ok=True)
    lines = [f"{t},0,0,50,{theta},0,3,0,0,0,0,0,0,0,{k}" for k, (t, theta) in enumerate(rows)]
    (run_dir / "plant.csv").write_text(PLANT_HEADER + "\n".join(lines) + "\n")


def autopilot_csv(run_dir: Path, times: list[float]) -> None:
    (run_dir / "autopilot.csv").write_text(AUTOPILOT_HEADER + "\n".join(f"{t},2" for t in times) + "\n")


def healthy(run_dir: Path) -> None:
    plant_csv(run_dir, [(0.02 * k, 0.1) for k in range(100)])
    autopilot_csv(run_dir, [0.02 * k for k in range(100)])


# ------------------------------------------------------------------ judging a run's files
def test_a_healthy_run_has_no_health_problems(tmp_path):
    healthy(tmp_path)
    (tmp_path / "plant.log").write_text("13:00:00 plant INFO plant started\n")
    (tmp_path / "autopilot.log").write_text("13:00:00 autopilot INFO plant status RUNNING, faults: \n")
    assert health_problems(tmp_path) == []


def test_a_tumble_is_physics_not_a_problem_and_is_counted(tmp_path):
    """The section-4 water tumbles a vehicle left in MANUAL: a finite state the plant simulates."""
    plant_csv(tmp_path, [(0.0, 0.1), (0.02, math.radians(60)), (0.04, math.radians(86)), (0.06, math.radians(95)),
                         (0.08, math.radians(10)), (0.10, math.radians(-88)), (0.12, 2 * math.pi)])
    assert health_problems(tmp_path) == []
    assert tumbles(tmp_path) == 2  # two excursions past 85 deg; 2 pi is level again


def test_non_finite_pitch_in_the_plant_csv_is_reported(tmp_path):
    plant_csv(tmp_path, [(0.0, 0.1), (0.02, math.nan)])
    assert health_problems(tmp_path) == ["non-finite pitch at t=0.02 s (plant.csv)"]


def test_the_plant_refusing_a_state_in_its_log_is_a_plant_fault(tmp_path):
    healthy(tmp_path)
    (tmp_path / "plant.log").write_text(
        "13:44:47 plant ERROR vehicle state invalid at t=5.30 s: non-finite state; "
        "the plant holds its last valid state\n")
    assert health_problems(tmp_path) == ["plant fault: non-finite state at t=5.30 s (plant.log)"]


def test_a_plant_fault_reported_to_the_autopilot_is_a_problem(tmp_path):
    healthy(tmp_path)
    (tmp_path / "autopilot.log").write_text("13:44:47 autopilot WARNING plant status FAULT, faults: NON_FINITE\n")
    assert health_problems(tmp_path) == ["plant fault: status FAULT (NON_FINITE) (autopilot.log)"]


def test_a_plant_that_stopped_while_the_autopilot_went_on_is_a_problem(tmp_path):
    plant_csv(tmp_path, [(0.02 * k, 0.1) for k in range(100)])  # to t = 1.98 s
    autopilot_csv(tmp_path, [0.02 * k for k in range(200)])  # to t = 3.98 s
    assert health_problems(tmp_path) == ["plant stopped advancing at t=1.98 s (the autopilot ran to t=3.98 s)"]


def test_an_empty_plant_csv_is_a_problem(tmp_path):
    (tmp_path / "plant.csv").write_text("")
    assert health_problems(tmp_path) == ["plant wrote no state (plant.csv empty)"]


def test_the_plant_watch_finds_an_invalid_state_as_the_log_grows(tmp_path):
    log = tmp_path / "plant.log"
    watch = PlantWatch(log)
    assert watch() is None  # no log yet
    log.write_text("13:00:00 plant INFO plant started\n13:00:01 plant ERROR vehicle state inv")
    assert watch() is None  # half a line is not read
    with log.open("a") as f:
        f.write("alid at t=5.30 s: pitch 85.8 deg beyond +-85 deg; the plant holds its last valid state\n")
    assert watch() == "plant refused an invalid state (pitch 85.8 deg beyond +-85 deg)"


def test_progress_must_be_in_order_and_reach_the_target():
    assert progress_problems(ClientReport((0, 2, 3), complete=True), None) == []
    assert progress_problems(ClientReport((0, 2, 3)), 3) == []
    assert progress_problems(ClientReport((0, 3, 2)), 3) == ["items out of order: current went [0, 3, 2]"]
    assert progress_problems(ClientReport((0, 2)), 3) == ["item 3 never current (last current item 2)"]
    assert progress_problems(ClientReport((0, 2, 3)), None) == ["mission not completed (last current item 3)"]
    assert progress_problems(ClientReport((), error="timeout: 300 s wall"), 3) == [
        "timeout: 300 s wall", "item 3 never current (last current item None)"]


def test_client_reports_survive_the_child_process_json():
    report = ClientReport((0, 2, 3), True, None, ("mission complete",))
    assert ClientReport.from_json(report.to_json()) == report


def test_the_table_counts_passes_and_names_failure_reasons(tmp_path):
    runs = [FlowRun("mavsdk", "lockstep", 10.0, ClientReport((0, 2, 3, 4), True), (), tmp_path),
            FlowRun("mavsdk", "lockstep", 20.0, ClientReport((0,)), ("aborted: plant refused an invalid state",
                                                                     "plant fault: non-finite state (plant.log)"),
                    tmp_path, tumbles=1),
            FlowRun("mavproxy", "rt5", 30.0, ClientReport((0, 2, 3)), (), tmp_path, tumbles=2)]
    lines = table(runs).splitlines()
    assert [c.strip() for c in lines[0].split("|")[1:-1]] == [
        "flow", "clock", "passed/runs", "wall s (median)", "tumbles", "failure reasons"]
    assert len({len(line) for line in lines}) == 1  # columns aligned
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in lines[2:]]
    assert cells == [["mavsdk", "lockstep", "1/2", "15.0 (max 20.0)", "1", "aborted x1, plant fault x1"],
                     ["mavproxy", "rt5", "1/1", "30.0 (max 30.0)", "2", "-"]]


def test_the_command_refuses_unknown_flows_and_clocks(capsys):
    with pytest.raises(SystemExit):
        main(["--flows", "qgc"])
    with pytest.raises(SystemExit):
        main(["--clocks", "rt3"])
    assert "unknown clock 'rt3'" in capsys.readouterr().err


# ------------------------------------------------------------------ the real clients
HAVE_MAVSDK = importlib.util.find_spec("mavsdk") is not None
MAVSDK_SKIP = "mavsdk is not importable: install the test extras (pip install -e .[test])"
from tools.flow_clients import MAVPROXY  # noqa: E402

HAVE_MAVPROXY = Path(MAVPROXY).exists()
MAVPROXY_SKIP = "MAVProxy is installed by dev.py set-up (pip install --no-deps MAVProxy)"


def assert_passed(run: FlowRun) -> None:
    assert run.passed, f"{run.flow} {run.clock}: {'; '.join(run.reasons)}; items {list(run.report.currents)}; " \
                       f"vehicle said {list(run.report.texts)[-5:]}; files in {run.run_dir}"


#: the operator's flows, as the issue asks: the paper's section-4 disturbance, both clocks. The
#: vehicle tumbles in MANUAL while the operator waits after arming (physics); AUTO recovers it.
@pytest.mark.skipif(not HAVE_MAVSDK, reason=MAVSDK_SKIP)
def test_mavsdk_flow_in_lockstep_reaches_the_helix_in_the_papers_disturbance(tmp_path):
    """CI watches until the helix is current (the tumble while waiting and its recovery are
    behind); `python -m tools.flows` flies the whole mission, ten times."""
    run = run_flow("mavsdk", CLOCKS["lockstep"], tmp_path, target=RT_TARGET["mavsdk"], timeout=300.0)
    assert_passed(run)
    assert max(run.report.currents) >= RT_TARGET["mavsdk"]


@pytest.mark.skipif(not HAVE_MAVPROXY, reason=MAVPROXY_SKIP)
def test_mavproxy_flow_in_lockstep_reaches_the_helix_in_the_papers_disturbance(tmp_path):
    run = run_flow("mavproxy", CLOCKS["lockstep"], tmp_path, target=RT_TARGET["mavproxy"], timeout=300.0)
    assert_passed(run)
    assert RT_TARGET["mavproxy"] in run.report.currents  # MAVProxy printed "waypoint 3": the helix


# real time x5: short (the helix itself takes minutes there); they watch until the entry
# waypoint is reached and the helix is the current item, then judge the vehicle's health
@pytest.mark.skipif(not HAVE_MAVSDK, reason=MAVSDK_SKIP)
def test_mavsdk_flow_at_realtime_speedup_5_reaches_the_helix_in_the_papers_disturbance(tmp_path):
    run = run_flow("mavsdk", CLOCKS["rt5"], tmp_path, timeout=120.0)
    assert_passed(run)
    assert max(run.report.currents) >= RT_TARGET[run.flow]


@pytest.mark.skipif(not HAVE_MAVPROXY, reason=MAVPROXY_SKIP)
def test_mavproxy_flow_at_realtime_speedup_5_reaches_the_helix_in_the_papers_disturbance(tmp_path):
    run = run_flow("mavproxy", CLOCKS["rt5"], tmp_path, timeout=120.0)
    assert_passed(run)
    assert max(run.report.currents) >= RT_TARGET[run.flow]
