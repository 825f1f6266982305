"""The elementary functions the equations are written with, for one vehicle or for a batch.

Every equation of guidance, fuzzy surface and law is one plain function of its inputs through
arithmetic operators and the functions of an `Elementary` set passed as `xp`: `SCALAR` for floats
(the math module's functions, bound once), `ARRAY` for numpy arrays of shape (N,), one element
per vehicle. The caller chooses the set once (the controller and the plant from their `batch` /
`vehicles` argument); the two sets have the same names with the same meaning, so no equation
branches on the type of its inputs. The numpy module itself provides every name but `saturate`,
`count_below` and `pick`, so functions that need only the trigonometric ones, `abs`, `maximum` and
`where` also accept `xp=numpy`.
"""

from __future__ import annotations

import math
import operator
from bisect import bisect_left
from collections.abc import Callable
from typing import Any

import numpy as np

from autopilot.kernel.limits import saturate_float


class Elementary:
    """The names every set of elementary functions provides (see the module docstring); a set
    is a class used as a namespace (never instantiated), so that a call such as `xp.sin(x)`
    costs what `math.sin(x)` does.

    abs(x); clip(x, lo, hi): x clamped to [lo, hi]; maximum(a, b); where(condition, a, b): a where
    the condition holds, else b (both are evaluated); saturate(x, limit): x clamped to
    [-limit, limit], a non-finite x becomes 0; count_below(breakpoints, x): how many of the
    ascending breakpoints are < x (one column of breakpoints per vehicle in a batch);
    pick(values, k): values[k] (each vehicle's own row k in a batch)."""

    sin: Callable[..., Any]
    cos: Callable[..., Any]
    tanh: Callable[..., Any]
    exp: Callable[..., Any]
    sqrt: Callable[..., Any]
    asin: Callable[..., Any]
    atan2: Callable[..., Any]
    abs: Callable[..., Any]
    clip: Callable[..., Any]
    maximum: Callable[..., Any]
    where: Callable[..., Any]
    saturate: Callable[..., Any]
    count_below: Callable[..., Any]
    pick: Callable[..., Any]


def clip_float(x: float, lo: float, hi: float) -> float:
    """x clamped to [lo, hi] (a NaN passes through)."""
    return lo if x < lo else (hi if x > hi else x)


def where_float(condition: bool, a: float, b: float) -> float:
    """a if the condition holds, else b (numpy.where for floats)."""
    return a if condition else b


def saturate_array(value: np.ndarray, limit: float | np.ndarray) -> np.ndarray:
    """saturate_float (`autopilot.kernel.limits`) element-wise."""
    return np.where(np.isfinite(value), np.minimum(np.maximum(value, -limit), limit), 0.0)


def clip_array(x: np.ndarray, lo: float | np.ndarray, hi: float | np.ndarray) -> np.ndarray:
    """clip_float element-wise."""
    return np.minimum(np.maximum(x, lo), hi)


def count_below_array(breakpoints: np.ndarray, x: np.ndarray) -> np.ndarray:
    """For breakpoints of shape (K, N): per column, how many are < x[column]."""
    return (x[None, :] > breakpoints).sum(axis=0)


def pick_array(values: np.ndarray, k: np.ndarray) -> np.ndarray:
    """For values of shape (K, N): values[k[column], column] for each column (as one take of the
    flattened rows, about half the time of the equivalent values[k, arange(N)])."""
    n = k.shape[0]
    return np.ravel(values).take(k * n + np.arange(n))


class SCALAR(Elementary):
    """Floats: the math module's functions and plain-Python helpers."""

    sin, cos, tanh, exp, sqrt, asin, atan2 = math.sin, math.cos, math.tanh, math.exp, math.sqrt, math.asin, math.atan2
    abs, clip, maximum, where = abs, staticmethod(clip_float), max, staticmethod(where_float)
    saturate = staticmethod(saturate_float)
    count_below, pick = bisect_left, operator.getitem


class ARRAY(Elementary):
    """numpy arrays of shape (N,), one element per vehicle."""

    sin, cos, tanh, exp, sqrt, asin, atan2 = np.sin, np.cos, np.tanh, np.exp, np.sqrt, np.arcsin, np.arctan2
    abs, clip, maximum, where = np.abs, staticmethod(clip_array), np.maximum, np.where
    saturate = staticmethod(saturate_array)
    count_below, pick = staticmethod(count_below_array), staticmethod(pick_array)
