"""The layers a reader sees in the tree hold in the code: `link/` holds wires and imports nothing
above it, the plant takes only the kernel of the autopilot, the autopilot never the plant, and
the kernel nothing but itself and `link` (every import statement, lazy ones included)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def imported_modules(path: Path) -> set[str]:
    modules = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            modules.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            modules.add(node.module)
    return modules


def offending(folder: str, forbidden: tuple[str, ...], allowed: tuple[str, ...] = ()) -> dict[str, set[str]]:
    found = {}
    for path in sorted((ROOT / folder).rglob("*.py")):
        bad = {m for m in imported_modules(path)
               if m.split(".")[0] in forbidden or any(m == f or m.startswith(f + ".") for f in forbidden)}
        bad = {m for m in bad if not any(m == a or m.startswith(a + ".") for a in allowed)}
        if bad:
            found[str(path.relative_to(ROOT))] = bad
    return found


@pytest.mark.parametrize(("folder", "forbidden", "allowed"), [
    ("link", ("autopilot", "plant", "tools"), ()),
    ("plant", ("autopilot", "tools"), ("autopilot.kernel", "tools.scenarios")),
    ("autopilot", ("plant", "tools"), ("tools.scenarios",)),
    ("autopilot/kernel", ("tools", "plant", "autopilot"), ("autopilot.kernel",)),
])
def test_each_layer_imports_only_what_is_below_it(folder, forbidden, allowed):
    assert offending(folder, forbidden, allowed) == {}


def test_only_the_process_commands_reach_the_paper_cases_by_name():
    """The one upward import: `auv-autopilot --scenario helix` and `auv-plant --scenario helix` take
    the paper's cases by name from tools/scenarios.py (a lazy import in each command's main);
    nothing else in autopilot/ or plant/ touches tools/."""
    users = {str(p.relative_to(ROOT)) for folder in ("autopilot", "plant") for p in (ROOT / folder).rglob("*.py")
             if any(m.startswith("tools") for m in imported_modules(p))}
    assert users == {"autopilot/process.py", "plant/process.py"}


def test_the_layer_check_sees_a_lazy_import(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from autopilot.record import COLUMNS\n    import plant.node\n")
    assert imported_modules(module) == {"autopilot.record", "plant.node"}
