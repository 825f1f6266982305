"""The main job: fly the paper's helix and print the path-following figures.

(Until the processes exist this is the in-process helix case.)
"""

from __future__ import annotations

import sys

from tools.run_case import main as run_case


def main(argv: list[str] | None = None) -> int:
    return run_case(["helix", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
