"""Print the parameter table (`autopilot.params.PARAM_TABLE`, in the order a ground station lists it) as
Markdown rows, or refresh the table in README.md (`--readme`)."""

from __future__ import annotations

import sys
from pathlib import Path

from autopilot.params import PARAM_TABLE

HEADER = "| name | default | range | unit | meaning |"


def markdown_rows() -> list[str]:
    return [f"| `{p.name}` | {p.default:g} | {p.minimum:g} .. {p.maximum:g} | {p.unit} | {p.meaning} |"
            for p in PARAM_TABLE]


def refresh_readme(readme: Path) -> None:
    """Replace the rows under the parameter table header of `readme` with the current table."""
    lines = readme.read_text().splitlines()
    start = lines.index(HEADER) + 2
    end = start
    while end < len(lines) and lines[end].startswith("| `"):
        end += 1
    readme.write_text("\n".join(lines[:start] + markdown_rows() + lines[end:]) + "\n")


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args[:1] == ["--readme"]:
        refresh_readme(Path(args[1]) if len(args) > 1 else Path("README.md"))
    else:
        print("\n".join([HEADER, "| --- | --- | --- | --- | --- |", *markdown_rows()]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
