"""The compiler of the pure maths: every equation the control step and the plant step evaluate
(guidance, fuzzy surfaces, the law, eqs 1-2 and RK4) is one plain Python function of floats,
decorated with `compiled`, which numba turns into machine code on its first call.

Why: a control step is some 300 floating-point operations and 40 transcendental calls; the
interpreter spends about 20 times that on dispatch, which held the control step, the batch of
vehicles and the lockstep speed back (docs/benchmarks.md). Compiled, the same source is the only
implementation, for one vehicle and for a batch (a compiled loop over the vehicles calling the
very same function), so a batch vehicle is bit-identical to that vehicle flown alone.

- The machine code is cached on disk and reused by every later process: the first run on a
  machine compiles (some seconds), later ones load it (0.1-0.5 s; the processes do that before
  their loop starts, `warm_up` in autopilot/process.py and plant/process.py).
- numba checks a cached function against its own source file only, not against the compiled
  functions it calls in other files, so an edit of `guidance.py` would leave `law.py`'s cached
  step stale. The cache therefore lives in a folder named by a digest of every source file that
  holds a compiled function (`KERNEL_PACKAGES`): `.numba-cache/<digest>/` at the top of the
  checkout, or under $AUV_KERNEL_CACHE when that is set, or in the temporary folder when neither
  can be written (numba's own $NUMBA_CACHE_DIR is set to that folder, for this process and the
  ones it starts). Any edit starts a fresh folder; when one starts, the folders of older sources
  not written for a day are removed (`prune`).
- `nogil=True`: a compiled call releases the GIL, so the Rerun sender thread runs meanwhile.
- `compiled_inline` is the same compiler for the functions that take arrays (a vehicle's row of
  the control law's table, its state) and are called once per vehicle: numba merges them into
  their caller, and the merged code is optimised as one. A call that passes an array counts a
  reference to it up and down, each an atomic instruction; numba drops those counts in merged
  code where one array is passed, not where several are and the body branches and loops. So
  the control law takes one table (`autopilot.law`) rather than an array each for the gains,
  surface, model and memory: a batch step spent 17 % of its time on the counts, now 7 %
  (docs/benchmarks.md, "The compiled maths").
- The error model is Python's: a float division by zero raises ZeroDivisionError, as the
  interpreted source would.
- `NUMBA_DISABLE_JIT=1` in the environment runs the same source interpreted (for a debugger);
  every result is the same, only slower.

The compiled functions take and return floats, tuples of floats and numpy float arrays; the
objects around them (gains, paths, states on the wire) are unpacked at their call sites.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: The packages whose modules may hold compiled functions (those that use the decorator).
KERNEL_PACKAGES = ("autopilot", "plant")
DECORATOR = "@compiled"


def kernel_digest(root: Path = ROOT) -> str:
    """A digest of the source of every module of KERNEL_PACKAGES that uses the decorator."""
    digest = hashlib.sha256()
    for package in KERNEL_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            text = path.read_bytes()
            if DECORATOR.encode() in text:
                digest.update(path.relative_to(root).as_posix().encode() + b"\0" + text + b"\0")
    return digest.hexdigest()[:16]


def cache_dir(root: Path = ROOT) -> Path:
    """Where the machine code of this source is kept (see the module docstring): the first of
    $AUV_KERNEL_CACHE, `.numba-cache` at the top of the checkout (or beside the installed packages)
    and the system's temporary folder that can be written (an installation may be read-only)."""
    digest = kernel_digest(root)
    bases = [os.environ.get("AUV_KERNEL_CACHE") or root / ".numba-cache",
             Path(tempfile.gettempdir()) / f"auv-autopilot-numba-{os.getuid() if hasattr(os, 'getuid') else 0}"]
    for base in bases:
        folder = Path(base) / digest
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            continue
        if os.access(folder, os.W_OK):
            return folder
    return Path(bases[-1]) / digest  # numba then says it cannot cache, and compiles in each process


def prune(current: Path, max_age_s: float = 86400.0) -> None:
    """Remove the cache folders beside `current` not written for `max_age_s` (older sources' code)."""
    if not current.parent.is_dir():
        return
    for folder in current.parent.iterdir():
        if folder != current and folder.is_dir() and time.time() - folder.stat().st_mtime > max_age_s:
            shutil.rmtree(folder, ignore_errors=True)


CACHE_DIR = cache_dir()
if CACHE_DIR.is_dir() and not any(CACHE_DIR.iterdir()):  # a new source: older ones' folders may go
    prune(CACHE_DIR)
os.environ["NUMBA_CACHE_DIR"] = str(CACHE_DIR)  # read by numba when it is first imported, below

from numba import config, njit  # noqa: E402

config.CACHE_DIR = str(CACHE_DIR)  # in case numba was imported before this module

compiled = njit(cache=True, nogil=True)
compiled_inline = njit(cache=True, nogil=True, inline="always")  # see the module docstring
