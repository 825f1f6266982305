"""``python -m tools.bench``: `auv-bench`."""

from tools.bench.cli import main

raise SystemExit(main())
