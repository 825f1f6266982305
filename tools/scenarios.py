"""The scenarios the processes' `--scenario` accepts by name: the paper's cases (tools/cases.py).
The processes take them from here, so the kernel (`autopilot.kernel.runtime.read_scenario`)
knows no case."""

from __future__ import annotations

from typing import Any


def built_in_scenarios() -> dict[str, Any]:
    """Name -> function returning the scenario of that paper case."""
    from tools.cases import CASES, case_to_scenario

    return {name: (lambda case=case: case_to_scenario(case())) for name, case in CASES.items()}
