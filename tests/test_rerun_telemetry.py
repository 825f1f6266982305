"""Telemetry to Rerun: the autopilot's and the plant's recordings of one run, each written by
its own RerunTelemetry, merged with `rerun rrd merge` and read back with rerun's own tools."""

import importlib.util
import math
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

if importlib.util.find_spec("rerun") is None:
    pytest.skip("rerun-sdk is not installed (pip install rerun-sdk==0.41.0)",
                allow_module_level=True)

from autopilot.kernel.geometry import azimuth_elevation  # noqa: E402
from autopilot.kernel.vehicle import kinematics  # noqa: E402
from autopilot.path import Line, PathSequence  # noqa: E402
from autopilot.telemetry import los_vectors  # noqa: E402
from link.rerun_sink import APP_ID, new_recording_id  # noqa: E402
from link.wire import VehicleState
from plant.telemetry import body_quaternion  # noqa: E402
from tools.cases import helix_case  # noqa: E402
from tools.ports import free_tcp_port
from tools.recording import RerunTelemetry, expected_entities  # noqa: E402
from tools.rerun_tools import (  # noqa: E402
    cli_env,
    merge_rrd,
    rerun_cli,
    rrd_stats,
    summarize_rrd,
    verify_rrd,
)
from tools.run_case import main as auv_case  # noqa: E402
from tools.simulate import simulate  # noqa: E402

DURATION = 4.0
STEPS = round(DURATION / 0.02) + 1  # samples at t = 0, 0.02, ..., 4.0


@pytest.fixture(scope="module", autouse=True)
def analytics_off():
    """rerun 0.41 keeps its analytics pipeline off when CI is set (re_analytics)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CI", "1")
        yield


@pytest.fixture(scope="module")
def two_process_run(tmp_path_factory, analytics_off):
    """A short helix logged as the two processes would: same recording id, two .rrd files,
    then merged. Flushes every 50 steps, so the last batch is a partial one."""
    folder = tmp_path_factory.mktemp("rerun")
    rid = new_recording_id()
    pilot = RerunTelemetry(recording_id=rid, role="autopilot", rrd_path=folder / "autopilot.rrd")
    truth = RerunTelemetry(recording_id=rid, role="plant", rrd_path=folder / "plant.rrd")
    pilot.log_blueprint()
    run = simulate(helix_case(), duration=DURATION, telemetry=(pilot, truth))
    pilot.log_path(helix_case().path, t=DURATION)  # unchanged path: not logged again
    pilot.event(DURATION, "failsafe: test", "WARN")
    truth.event(DURATION, "link fault: test", "ERROR")
    pilot.close()
    truth.close()
    merged = merge_rrd([folder / "autopilot.rrd", folder / "plant.rrd"], folder / "run.rrd")
    return {"rid": rid, "run": run, "merged": merged, "summary": summarize_rrd(merged)}


def test_both_processes_land_in_one_recording_with_the_launchers_id_and_one_blueprint(
        two_process_run):
    s = two_process_run["summary"]
    assert s.recordings == [(APP_ID, two_process_run["rid"])]
    assert s.blueprints == 1
    assert s.timelines == {"sim_time"}


def test_every_per_step_entity_has_one_sample_per_control_step(two_process_run):
    rows = two_process_run["summary"].rows
    for entity in expected_entities("inprocess"):
        assert rows.get(entity) == STEPS, entity


def test_path_mode_and_events_are_logged_once_per_change_not_per_step(two_process_run):
    rows = two_process_run["summary"].rows
    assert rows["world/path"] == 1
    assert rows["status/mode"] == 1
    assert rows["events/autopilot"] == 3  # mode AUTO, mission start, failsafe
    assert rows["events/plant"] == 1  # link fault
    expected = set(expected_entities("inprocess")) | {
        "world/path", "status/mode", "events/autopilot", "events/plant"}
    assert set(rows) == expected


def test_the_world_is_ned_and_the_hull_is_static(two_process_run):
    static = two_process_run["summary"].static
    assert {"world", "world/vehicle/body"} <= static


def test_rerun_cli_verifies_the_merged_file_and_its_stats_list_every_entity(two_process_run):
    merged = two_process_run["merged"]
    assert "verified" in verify_rrd(merged)
    stats = rrd_stats(merged)
    section = stats.split("Num chunks per entity")[1].split("\n\n")[0]
    listed = {line.split(":")[0].strip().lstrip("/") for line in section.splitlines()[2:]}
    s = two_process_run["summary"]
    assert set(s.rows) | s.static <= listed  # the rest is the blueprint store (view/..., viewport)


def _column(path, entity, component):
    """(sim_time [s], values) of one component of `entity`, sorted by time."""
    from rerun.chunk import RrdReader

    times, values = [], []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path != "/" + entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        times += [v.value / 1e9 for v in batch.column("sim_time")]
        values += [np.asarray(v.as_py(), dtype=float) for v in batch.column(component)]
    order = np.argsort(times)
    return np.asarray(times)[order], np.asarray(values)[order]


def test_logged_values_are_the_recorded_run_with_angles_in_degrees(two_process_run):
    run, merged = two_process_run["run"], two_process_run["merged"]
    t, azimuth = _column(merged, "errors/angle/azimuth", "Scalars:scalars")
    np.testing.assert_allclose(t, run["t"], atol=1e-9)
    np.testing.assert_allclose(azimuth[:, 0], np.degrees(run["azimuth_error"]), rtol=1e-12)
    _, cross = _column(merged, "errors/track/cross", "Scalars:scalars")
    np.testing.assert_allclose(cross[:, 0], run["y_e"], rtol=1e-12)
    _, position = _column(merged, "world/vehicle", "Transform3D:translation")
    truth = np.stack([run["x"], run["y"], run["z"]], axis=-1)
    np.testing.assert_allclose(position[:, 0, :], truth, rtol=1e-6)
    _, target = _column(merged, "world/target", "Points3D:positions")
    np.testing.assert_allclose(target[:, 0, :], np.stack([run["x_p"], run["y_p"], run["z_p"]], -1),
                               rtol=1e-6)


def _rotate(q, v):
    """Vector v rotated by the unit quaternion q = (x, y, z, w)."""
    u, w = np.asarray(q[:3]), q[3]
    return v + 2.0 * w * np.cross(u, v) + 2.0 * np.cross(u, np.cross(u, v))


def test_vehicle_orientation_turns_the_surge_axis_onto_the_eq1_velocity_direction():
    for theta, psi in ((0.0, 0.0), (0.3, -2.0), (-0.5, 3.0), (0.1, 0.75 * math.pi)):
        q = body_quaternion(theta, psi)
        moving = VehicleState(0, 0, 0, theta, psi, 1.0, 0, 0, 0, 0)
        np.testing.assert_allclose(_rotate(q, np.array([1.0, 0.0, 0.0])),
                                   kinematics(moving)[:3], atol=1e-12)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12


def test_los_arrow_points_along_the_desired_azimuth_and_elevation():
    for chi_d, ups_d in ((0.0, 0.0), (2.5, 0.2), (-1.0, -0.4)):
        v = los_vectors(chi_d, ups_d, 10.0)
        assert abs(np.linalg.norm(v) - 10.0) < 1e-12
        np.testing.assert_allclose(azimuth_elevation(*v), (chi_d, ups_d), atol=1e-12)


def test_a_new_path_is_logged_again_an_equal_one_is_not(tmp_path):
    first = PathSequence((Line((0.0, 0.0, 10.0), (100.0, 0.0, 10.0)),))
    second = PathSequence((Line((0.0, 0.0, 10.0), (0.0, 100.0, 20.0)),))
    tel = RerunTelemetry(role="autopilot", rrd_path=tmp_path / "a.rrd", threaded=False)
    assert tel.log_path(first) is True
    assert tel.log_path(PathSequence((Line((0.0, 0.0, 10.0), (100.0, 0.0, 10.0)),))) is False
    assert tel.log_path(second, t=1.0) is True
    tel.close()
    assert summarize_rrd(tmp_path / "a.rrd").rows["world/path"] == 2


def test_each_role_logs_only_its_side_and_only_the_autopilot_sends_the_blueprint(tmp_path):
    case = helix_case()
    state = case.initial
    plant = RerunTelemetry(role="plant", rrd_path=tmp_path / "p.rrd", threaded=False)
    with pytest.raises(ValueError, match="blueprint"):
        plant.log_blueprint()
    with pytest.raises(ValueError, match="autopilot"):
        plant.log_path(case.path)
    with pytest.raises(ValueError, match="autopilot"):
        plant.mode(0.0, "AUTO")
    plant.close()
    pilot = RerunTelemetry(role="autopilot", rrd_path=tmp_path / "a.rrd", threaded=False)
    from autopilot.control import Controller

    with pytest.raises(RuntimeError, match="log_path"):
        pilot.autopilot_step(0.0, Controller(case.path).step(state), 4.5, state)
    with pytest.raises(ValueError, match="level"):
        pilot.event(0.0, "x", "NOTICE")
    pilot.close()


def test_disabled_telemetry_needs_no_sink_and_writes_nothing(tmp_path):
    tel = RerunTelemetry(role="inprocess", enabled=False)
    case = helix_case()
    from autopilot.control import Controller

    out = Controller(case.path).step(case.initial)
    tel.log_blueprint()
    tel.log_path(case.path)
    tel.autopilot_step(0.0, out, 4.5, case.initial)
    tel.plant_step(0.0, case.initial, out.wrench, (0.0,) * 5)
    tel.event(0.0, "nothing")
    tel.close()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="rrd_path or connect_url"):
        RerunTelemetry(role="autopilot")


def test_logging_telemetry_does_not_change_the_in_process_run(tmp_path):
    tel = RerunTelemetry(role="inprocess", rrd_path=tmp_path / "r.rrd")
    logged = simulate(helix_case(), duration=2.0, telemetry=tel)
    tel.close()
    reference = simulate(helix_case(), duration=2.0)
    for name, values in reference.data.items():
        np.testing.assert_array_equal(logged[name], values, err_msg=name)


def test_a_logged_step_costs_the_caller_an_append_and_the_sending_happens_elsewhere(tmp_path):
    """1000 autopilot+plant steps: with the background sender every batch is built and sent on
    its thread, never on the caller's; with the batches sent inline, on the caller's. Both
    recordings hold every step."""
    case = helix_case()
    from autopilot.control import Controller
    from plant.plant import Plant

    ctl = Controller(case.path)
    plant = Plant(case.initial, profile=case.profile)
    samples = []
    for k in range(1000):
        s = plant.state
        samples.append((k * 0.02, s, ctl.step(s), plant.disturbance(k * 0.02)))
        plant.advance(samples[-1][2].wrench, 0.02)

    def sending_threads(threaded: bool, name: str) -> set[int]:
        tel = RerunTelemetry(role="inprocess", rrd_path=tmp_path / name, threaded=threaded)
        senders: set[int] = set()
        send_batch = tel.sink.send_batch

        def recorded_send_batch(*args, **kwargs):
            senders.add(threading.get_ident())
            return send_batch(*args, **kwargs)

        tel.sink.send_batch = recorded_send_batch
        tel.log_path(case.path)
        for t, s, out, tau_e in samples:
            tel.autopilot_step(t, out, 4.5, s)
            tel.plant_step(t, s, out.wrench, tau_e)
        tel.close()
        return senders

    caller = threading.get_ident()
    assert sending_threads(False, "inline.rrd") == {caller}
    threaded = sending_threads(True, "threaded.rrd")
    assert threaded and caller not in threaded
    for name in ("inline.rrd", "threaded.rrd"):
        assert summarize_rrd(tmp_path / name).rows["world/vehicle"] == 1000


def test_an_absent_viewer_costs_the_loop_nothing_and_the_file_beside_it_is_complete(tmp_path):
    url = f"rerun+http://127.0.0.1:{free_tcp_port()}/proxy"  # nobody listens there
    case = helix_case()
    from autopilot.control import Controller

    ctl = Controller(case.path)
    out = ctl.step(case.initial)
    t0 = time.perf_counter()
    tel = RerunTelemetry(role="inprocess", connect_url=url, rrd_path=tmp_path / "tee.rrd")
    tel.log_blueprint()
    tel.log_path(case.path)
    for k in range(500):
        tel.autopilot_step(k * 0.02, out, 4.5, case.initial)
    # attaching the gRPC sink did not wait for the absent viewer (rerun would give it 5 s)
    assert time.perf_counter() - t0 < 2.0
    t1 = time.perf_counter()
    tel.close(timeout=15.0)  # rerun gives an unreachable viewer 5 s, then drops its part
    assert time.perf_counter() - t1 < 12.0
    verify_rrd(tmp_path / "tee.rrd")  # the file beside it got everything
    assert summarize_rrd(tmp_path / "tee.rrd").rows["errors/track/off_track"] == 500


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_connect_url_streams_the_recording_to_a_rerun_listening_on_loopback(tmp_path):
    port = free_tcp_port()
    saved = tmp_path / "live.rrd"
    server = subprocess.Popen([rerun_cli(), "--bind", "127.0.0.1", "--port", str(port),
                               "--save", str(saved)], env=cli_env(),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        tel = RerunTelemetry(role="inprocess", connect_url=f"rerun+http://127.0.0.1:{port}/proxy")
        tel.log_blueprint()
        simulate(helix_case(), duration=1.0, telemetry=tel)
        tel.close()
        time.sleep(0.5)
    finally:
        server.send_signal(signal.SIGINT)
        server.wait(10)
    s = summarize_rrd(saved)
    assert s.recordings == [(APP_ID, tel.recording_id)]
    assert s.rows["world/vehicle"] == 51 and s.rows["world/path"] == 1


def test_auv_case_writes_a_recording_by_default_and_none_with_no_rerun(tmp_path, capsys):
    assert auv_case(["helix", "--duration", "1", "--out", str(tmp_path), "--no-figures"]) == 0
    s = summarize_rrd(tmp_path / "helix.rrd")
    assert s.blueprints == 1 and s.rows["errors/track/off_track"] == 51
    assert "rerun recording:" in capsys.readouterr().out
    other = tmp_path / "quiet"
    assert auv_case(["helix", "--duration", "1", "--out", str(other), "--no-figures",
                     "--no-rerun"]) == 0
    assert not list(other.glob("*.rrd"))


def test_a_corrupt_state_file_is_an_event_in_the_recording(tmp_path):
    """Issue 12: storage that cannot be used is said loudly, in Rerun as well as STATUSTEXT."""
    from autopilot.mavlink.vehicle import MavlinkVehicle

    state = tmp_path / "state"
    state.mkdir()
    (state / "params.json").write_text("[" * 200_000)
    vehicle = MavlinkVehicle(["udpin:127.0.0.1:0"], state_dir=state, home=(47.0, 8.0, 0.0))
    tel = RerunTelemetry(role="autopilot", rrd_path=tmp_path / "a.rrd", threaded=False)
    try:
        vehicle.telemetry = tel
    finally:
        vehicle.close()
        tel.close()
    assert summarize_rrd(tmp_path / "a.rrd").rows["events/autopilot"] == 1
    assert list(state.glob("params.json.corrupt-*"))


def test_a_loop_faster_than_the_batch_wall_time_sends_longer_batches_with_every_step(tmp_path):
    """flush_every is a floor: while the wall clock has not moved on by batch_wall since the last
    batch, steps are kept for the next one (a lockstep loop would otherwise pay a batch's fixed
    cost 40 times a second); max_batch bounds a batch; every step reaches the file."""
    case = helix_case()
    from autopilot.control import Controller

    ctl = Controller(case.path)
    now = [0.0]
    tel = RerunTelemetry(role="autopilot", rrd_path=tmp_path / "a.rrd", threaded=False, flush_every=10,
                         batch_wall=1.0, max_batch=60, clock=lambda: now[0])
    tel.log_path(case.path)
    state = case.initial
    for k in range(100):  # no wall time passes: a batch only when 60 steps are kept
        tel.autopilot_step(0.02 * k, ctl.step(state), 4.5, state)
    assert tel.batches == 1
    now[0] = 1.0  # a second later: the 40 kept steps are due at the next step
    for k in range(100, 110):
        tel.autopilot_step(0.02 * k, ctl.step(state), 4.5, state)
    assert tel.batches == 2
    tel.close()
    assert tel.batches == 3  # the last 9 steps, at close
    rows = summarize_rrd(tmp_path / "a.rrd").rows
    assert rows["errors/track/off_track"] == 110 and rows["world/target"] == 110


def test_batch_bounds_that_cannot_work_are_refused(tmp_path):
    with pytest.raises(ValueError, match="max_batch"):
        RerunTelemetry(role="plant", rrd_path=tmp_path / "p.rrd", flush_every=50, max_batch=10)
    with pytest.raises(ValueError, match="batch_wall"):
        RerunTelemetry(role="plant", rrd_path=tmp_path / "p.rrd", batch_wall=-1.0)


def test_each_process_side_on_its_own_sink_records_the_nodes_rows_and_only_its_entities(tmp_path):
    """As the processes build them: a role-agnostic sink each, the autopilot's side fed the rows
    its node builds (one per step), the plant's side its samples."""
    from autopilot.control import Controller
    from autopilot.record import step_row
    from autopilot.telemetry import AutopilotTelemetry
    from link.rerun_sink import RerunSink
    from plant.plant import Plant
    from plant.telemetry import PlantTelemetry

    case = helix_case()
    pilot = AutopilotTelemetry(RerunSink("autopilot", rrd_path=tmp_path / "a.rrd", threaded=False))
    truth = PlantTelemetry(RerunSink("plant", rrd_path=tmp_path / "p.rrd", threaded=False))
    ctl, plant = Controller(case.path), Plant(case.initial, profile=case.profile)
    pilot.log_path(case.path)
    for k in range(60):
        t, s = k * 0.02, plant.state
        out = ctl.step(s)
        pilot.record(step_row(t, s, out))
        truth.plant_step(t, s, out.wrench, plant.disturbance(t))
        plant.advance(out.wrench, 0.02)
    pilot.close()
    truth.close()
    flown, true = summarize_rrd(tmp_path / "a.rrd").rows, summarize_rrd(tmp_path / "p.rrd").rows
    assert flown["errors/track/off_track"] == flown["speed/U_d"] == 60 and "world/vehicle" not in flown
    assert true["world/vehicle"] == true["disturbance/tau_Eu"] == 60 and "world/target" not in true
