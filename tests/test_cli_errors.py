"""The commands as a user types them: a bad option or file is one line naming it, exit 2, before
any process starts; a process that stops is named with its log; nothing ends in a traceback."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tools.demo import mission_figures

ROOT = Path(__file__).resolve().parents[1]


def command(name: str, module: str) -> list[str]:
    """The installed console script (as a user runs it), or its module in this interpreter."""
    script = Path(sys.executable).parent / name
    return [str(script)] if script.exists() else [sys.executable, "-m", module]


def run(name: str, module: str, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*command(name, module), *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def first_error_line(result: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in result.stderr, result.stderr
    return result.stderr.strip().splitlines()[0]


@pytest.mark.parametrize(("args", "expected"), [
    (["--mission", "no/such.waypoints"], "auv-demo: --mission: cannot read mission file no/such.waypoints"),
    (["--speedup", "0"], "auv-demo: --speedup must be a positive number"),
    (["--param", "NAV_SPEED=abc"], "auv-demo: --param NAV_SPEED: 'abc' is not a number"),
    (["--param", "FUZ_SIGMA=0.3"], "auv-demo: --param FUZ_SIGMA=0.3: FUZ_SIGMA: 0.3 must lie in"),
    (["--home", "43,5"], "auv-demo: --home expects LAT,LON,ALT"),
])
def test_demo_refuses_bad_options_before_starting_anything(tmp_path: Path, args: list[str], expected: str) -> None:
    run_dir = tmp_path / "run"
    result = run("auv-demo", "tools.demo", "--no-rerun", "--run-dir", str(run_dir), *args)
    assert result.returncode == 2, result.stderr
    assert first_error_line(result).startswith(expected)
    assert not (run_dir / "hub.log").exists()  # no process was started


def test_demo_refuses_a_run_dir_it_cannot_create(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    result = run("auv-demo", "tools.demo", "--no-rerun", "--run-dir", str(blocker / "run"))
    assert result.returncode == 2
    assert first_error_line(result).startswith(f"auv-demo: --run-dir {blocker / 'run'}: cannot create it")


def test_demo_refuses_a_broken_mission_file_before_starting(tmp_path: Path) -> None:
    broken = tmp_path / "broken.waypoints"
    broken.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\n")
    result = run("auv-demo", "tools.demo", "--no-rerun", "--run-dir", str(tmp_path / "run"),
                 "--mission", str(broken))
    assert result.returncode == 2
    assert first_error_line(result) == f"auv-demo: --mission: {broken}:2: expected 12 columns, got 7"


def test_demo_names_a_process_that_stops_and_ends_without_a_traceback(tmp_path: Path) -> None:
    proc = subprocess.Popen([*command("auv-demo", "tools.demo"), "--no-rerun", "--run-dir", str(tmp_path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("started "), line
        pids = dict(part.rsplit(" (pid ", 1) for part in line.removeprefix("started ").strip().rstrip(")").split("), "))
        while not (line := proc.stdout.readline()).startswith("gcs: uploaded"):  # the vehicle is up
            assert line, "auv-demo ended before the upload"
        os.kill(int(pids["plant"]), signal.SIGKILL)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr + stdout
    assert stderr.splitlines()[0] == ("auv-demo: plant was killed by SIGKILL before the mission ended; "
                                      f"the end of {tmp_path / 'plant.log'}:")
    assert stderr.splitlines()[1].startswith("  ")  # its last log lines follow
    assert "wall time" in stdout  # the report still comes


def test_mission_figures_of_an_empty_or_header_only_csv(tmp_path: Path) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    header = tmp_path / "header.csv"
    header.write_text("t,x,y\n")
    assert mission_figures(empty) == ["no control steps were logged"]
    assert mission_figures(header) == ["no control steps were logged"]
    assert mission_figures(tmp_path / "missing.csv")[0].startswith("cannot read")


@pytest.mark.parametrize(("args", "expected"), [
    (["--duration", "-5"], "auv-case: --duration must be at least one control period"),
    (["--control-period", "0"], "auv-case: --control-period must be a positive number"),
    (["--sigma", "5"], "auv-case: --sigma FUZ_SIGMA: 5"),
])
def test_case_refuses_bad_options(tmp_path: Path, args: list[str], expected: str) -> None:
    result = run("auv-case", "tools.run_case", "helix", "--no-rerun", "--no-figures", "--out", str(tmp_path), *args)
    assert result.returncode == 2
    assert first_error_line(result).startswith(expected)


def test_case_refuses_an_out_dir_it_cannot_create(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = run("auv-case", "tools.run_case", "line", "--no-rerun", "--out", str(blocker / "out"))
    assert result.returncode == 2
    assert first_error_line(result).startswith(f"auv-case: --out {blocker / 'out'}: cannot create it")


@pytest.mark.parametrize(("module", "args", "expected"), [
    ("tools.flood", ["--mavlink", "udp:10.0.0.1:14551"], "tools.flood: 'udp:10.0.0.1:14551': only loopback"),
    ("tools.flood", ["--can", "ws://192.168.1.2:5000/"], "tools.flood: 'ws://192.168.1.2:5000/': only loopback"),
    ("tools.flood", ["--mavlink", "udp:127.0.0.1:9", "--count", "-1"], "tools.flood: --count must be >= 0"),
    ("tools.flood", ["--mavlink", "udp:127.0.0.1:9", "--only", "nonsense"], "tools.flood: unknown categories"),
    ("tools.flood", ["--count", "1"], "python -m tools.flood: one of the arguments --mavlink --can is required"),
    ("tools.flood_bench", ["--rate", "0"], "python -m tools.flood_bench: argument --rate: must be a finite number"),
])
def test_the_flood_tools_refuse_bad_options_in_one_line_before_sending(module: str, args: list[str],
                                                                       expected: str) -> None:
    result = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True, text=True,
                            timeout=60.0)
    assert result.returncode == 2, result.stderr
    assert first_error_line(result).startswith(expected)
    assert result.stdout == ""  # no report: nothing was sent
