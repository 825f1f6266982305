"""The process commands as a user runs them: auv-run, auv-plant, auv-autopilot, auv-hub and
auv-vehicle refuse bad input in one line naming the option (exit 2) before anything starts,
show every default in --help, accept the built-in scenario names, and stop without warnings."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.process import parser as autopilot_parser
from plant.process import parser as plant_parser
from tools.bench.cli import parser as bench_parser
from tools.cases import case_to_scenario, helix_case
from tools.demo import parser as demo_parser
from tools.gcs import parser as gcs_parser
from tools.hub import main as hub_main
from tools.launch import Fleet, node_args, start_hub
from tools.launch import parser as run_parser
from tools.paper_tables import parser as paper_parser
from tools.run_case import case_parser
from tools.sweep import parser as sweep_parser
from tools.vehicle import parser as vehicle_parser

ROOT = Path(__file__).resolve().parents[1]
MODULES = {"auv-run": "tools.launch", "auv-plant": "plant.process", "auv-autopilot": "autopilot.process",
           "auv-hub": "tools.hub", "auv-vehicle": "tools.vehicle"}


def command(name: str, *argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """`name argv...` as a user types it (the console script's module, from the repository)."""
    return subprocess.run([sys.executable, "-m", MODULES[name], *argv], capture_output=True, text=True,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=timeout)


def hub_parser() -> argparse.ArgumentParser:
    """auv-hub's parser, caught as its main() builds it (it has no parser() of its own)."""
    seen: list[argparse.ArgumentParser] = []
    original = argparse.ArgumentParser.parse_args

    def capture(self, args=None, namespace=None):
        seen.append(self)
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = capture
    try:
        with pytest.raises(SystemExit):
            hub_main([])
    finally:
        argparse.ArgumentParser.parse_args = original
    return seen[0]


PARSERS = {"auv-run": run_parser, "auv-plant": plant_parser, "auv-autopilot": autopilot_parser,
           "auv-vehicle": vehicle_parser, "auv-hub": hub_parser, "auv-case": case_parser, "auv-demo": demo_parser,
           "auv-gcs": gcs_parser, "auv-sweep": sweep_parser, "auv-paper": paper_parser, "auv-bench": bench_parser}


def test_every_console_script_has_its_parser_checked() -> None:
    import tomllib

    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(scripts) == set(PARSERS)


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_every_option_of_the_command_says_its_default_in_help(name: str) -> None:
    p = PARSERS[name]()
    assert p.prog == name  # the usage line names the command the user typed
    formatter = p._get_formatter()
    silent = [action.option_strings[0] for action in p._actions
              if action.option_strings and action.nargs != 0 and not action.required
              and (action.help is None or "default" not in formatter._expand_help(action))]  # None: no line
    assert silent == []


def test_help_output_of_auv_hub_names_auv_hub_and_shows_defaults() -> None:
    done = command("auv-hub", "--help")
    assert done.returncode == 0 and done.stdout.startswith("usage: auv-hub ")
    assert "default 54701" in done.stdout


@pytest.mark.parametrize(("name", "argv", "first_line"), [
    ("auv-run", ["--speedup", "0"], "auv-run: argument --speedup: must be a finite number > 0, got '0'"),
    ("auv-run", ["--speedup", "-3"], "auv-run: argument --speedup: must be a finite number > 0, got '-3'"),
    ("auv-run", ["--run-dir", "/proc/1/none"], "auv-run: --run-dir /proc/1/none: cannot create or write it"),
    ("auv-plant", ["--scenario", "helix", "--speedup", "0"], "auv-plant: argument --speedup: must be a finite"),
    ("auv-plant", ["--scenario", "helix", "--run-dir", "/proc/1/none"],
     "auv-plant: --run-dir /proc/1/none: cannot create or write it"),
    ("auv-autopilot", ["--speedup=-1"], "auv-autopilot: argument --speedup: must be a finite number > 0"),
    ("auv-autopilot", ["--run-dir", "/proc/1/none"], "auv-autopilot: --run-dir /proc/1/none: cannot create"),
    ("auv-autopilot", ["--param", "NAV_SPEED=abc"], "auv-autopilot: --param NAV_SPEED: 'abc' is not a number"),
    ("auv-plant", ["--scenario", "no-such.json"], "auv-plant: scenario file no-such.json does not exist (or "
                                                  "name a built-in scenario: helix, line)"),
])
def test_a_bad_option_is_one_line_naming_it_and_exit_2(name: str, argv: list[str], first_line: str) -> None:
    done = command(name, *argv)
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines()[0].startswith(first_line), done.stderr


def test_auv_plant_accepts_a_built_in_scenario_name(tmp_path) -> None:
    """`auv-plant --scenario helix` starts the paper's helix case's plant (no file of that name),
    and warns that a virtual bus reaches no other process; SIGTERM stops it cleanly."""
    proc = subprocess.Popen([sys.executable, "-m", "plant.process", "--scenario", "helix", "--no-rerun",
                             "--run-dir", str(tmp_path), "--can-interface", "virtual", "--can-channel", "x"],
                            stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"})
    lines: list[str] = []
    try:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if "period 0.020 s" in line:
                break
        proc.terminate()
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, lines
    assert any("water: SineProfile(mean=1.0" in line for line in lines)  # the helix case's section-4 water
    assert any("--can-interface virtual is a bus inside this process only" in line for line in lines)


def test_auv_run_names_a_child_that_died_with_the_end_of_its_log(tmp_path) -> None:
    done = command("auv-run", "helix", "--duration", "1", "--no-rerun", "--run-dir", str(tmp_path),
                   "--autopilot-arg=--param=NO_SUCH=1")
    assert done.returncode == 1
    lines = done.stderr.splitlines()
    assert lines[0] == f"auv-run: autopilot exited with code 2; the end of {tmp_path / 'autopilot.log'}:"
    assert "auv-autopilot: --param NO_SUCH: unknown parameter" in lines[-1]


def test_a_scenario_whose_plant_is_not_an_object_is_one_line_before_anything_starts(tmp_path) -> None:
    scenario = tmp_path / "bad.json"
    scenario.write_text('{"name": "bad", "plant": 3, "path": []}')
    for name, argv in (("auv-run", [str(scenario)]), ("auv-plant", ["--scenario", str(scenario)])):
        done = command(name, *argv, "--run-dir", str(tmp_path / name))
        assert done.returncode == 2
        assert done.stderr.splitlines()[0] == (f'{name}: scenario file {scenario}: "plant": must be an object '
                                               '(initial, disturbance, ...), got 3')
        assert not (tmp_path / name / "plant.log").exists()


def test_a_normal_stop_leaves_no_lost_link_warning_in_the_nodes_logs(tmp_path) -> None:
    """The launcher stops the nodes before their hub: no node sees its hub vanish."""


    scenario = tmp_path / "scenario.json"
    scenario.write_text(json.dumps({**case_to_scenario(helix_case()), "duration": None}))
    fleet = Fleet(tmp_path)
    args = argparse.Namespace(run_dir=tmp_path, log_level="INFO", lockstep=True, speedup=1.0, duration=None,
                              can_fd=True, no_rerun=True)
    try:
        url = start_hub(fleet)
        own_port = {"plant": [], "autopilot": ["--mavlink", "udpin:127.0.0.1:0"]}  # not the default 14551
        nodes = [fleet.start(name, node_args(f"{name}.process", scenario, args, url) + own_port[name])
                 for name in ("plant", "autopilot")]
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(" period " in c.log_path.read_text() for c in nodes):
            time.sleep(0.1)
    finally:
        fleet.stop()
    logs = {c.name: c.log_path.read_text() for c in fleet.children}
    assert all(" period " in logs[name] for name in ("plant", "autopilot")), logs
    assert [name for name, text in logs.items() if "lost (" in text] == []
    assert [c.proc.returncode for c in fleet.children] == [0, 0, 0]


def test_a_tlog_that_cannot_be_written_is_one_line_naming_the_option(tmp_path) -> None:
    done = command("auv-autopilot", "--run-dir", str(tmp_path), "--tlog", "/proc/1/none/x.tlog",
                   "--mavlink", "udpin:127.0.0.1:0", "--no-rerun")
    assert done.returncode == 2
    assert done.stderr.splitlines()[0].startswith("auv-autopilot: --tlog /proc/1/none/x.tlog: cannot write it")
