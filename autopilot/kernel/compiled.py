"""The compiler of the pure maths: every equation the control step and the plant step evaluate
(guidance, fuzzy surfaces, the law, eqs 1-2 and RK4) is one plain Python function of floats,
decorated with `compiled`, which numba turns into machine code on its first call.

Why: a control step is some 300 floating-point operations and 30 trigonometric calls; the
interpreter spends about 20 times that on dispatch, which held the control step, the batch of
vehicles and the lockstep speed back (docs/benchmarks.md). Compiled, the same source is the only
implementation, for one vehicle and for a batch (a compiled loop over the vehicles calling the
very same function), so a batch vehicle is bit-identical to that vehicle flown alone.

- `cache=True`: the machine code is kept in `__pycache__` beside each module and reused by every
  later process (the first run on a machine compiles, a few seconds; later ones load it).
- `nogil=True`: a compiled call releases the GIL, so the Rerun sender thread runs meanwhile.
- The error model is Python's: a float division by zero raises ZeroDivisionError, as the
  interpreted source would.
- `NUMBA_DISABLE_JIT=1` in the environment runs the same source interpreted (for a debugger);
  every result is the same, only slower.

The compiled functions take and return floats, tuples of floats and numpy float arrays; the
objects around them (gains, paths, states on the wire) are unpacked at their call sites.
"""

from __future__ import annotations

from numba import njit

compiled = njit(cache=True, nogil=True)
