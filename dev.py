#!/usr/bin/env python3
"""Set up and run the project with nothing but Python.

    python3 dev.py demo   # set up, then fly the main job end to end
    python3 dev.py test   # set up, then lint and run the whole test suite

Set-up creates `.venv/` beside this file and installs the project (editable) with its test
and sweep extras; it is repeated only when pyproject.toml changes. Extra arguments after the command are
passed on (`python3 dev.py test -k helix`, `python3 dev.py demo --realtime`).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PYTHON = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".installed"


def run(*cmd: str | os.PathLike) -> int:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    return subprocess.call([str(c) for c in cmd], cwd=ROOT)


def setup() -> None:
    """Create the virtual environment and install the project when pyproject.toml changed."""
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text() == digest and PYTHON.exists():
        return
    if not PYTHON.exists():
        print(f"creating {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    steps = [
        (PYTHON, "-m", "pip", "install", "--quiet", "--upgrade", "pip"),
        (PYTHON, "-m", "pip", "install", "--quiet", "-e", ".[test,sweep]"),
        # MAVProxy is a test client only; without --no-deps it pulls 1 GB of GUI packages.
        (PYTHON, "-m", "pip", "install", "--quiet", "--no-deps", "MAVProxy"),
    ]
    for step in steps:
        if run(*step) != 0:
            sys.exit(f"dev.py: set-up step failed: {' '.join(map(str, step))}")
    STAMP.write_text(digest)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("demo", "test", "setup"):
        print(__doc__)
        return 2
    command, rest = argv[0], argv[1:]
    setup()
    if command == "setup":
        return 0
    if command == "test":
        if run(PYTHON, "-m", "ruff", "check", ".") != 0:
            return 1
        return run(PYTHON, "-m", "pytest", *rest)
    return run(PYTHON, "-m", "tools.demo", *rest)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
