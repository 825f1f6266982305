"""Path-following figures of a recorded run, with the response criteria of Tables 8 and 9.

The paper does not define "drop" or "recovery time"; this project fixes them as follows, for a
signal e(t) (off-track error [m], elevation error ups_P - ups and azimuth error chi_P - chi
[deg]) and a disturbance that vanishes at t_e:
- drop = max over t >= t_e of |e(t) - e(t_e)|: how far the signal is thrown when the
  disturbance disappears;
- recovery time = (last t >= t_e at which |e(t) - e(end)| > RECOVERY_BAND * drop) - t_e: how
  long until the signal stays within 5 % of the drop around its final value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tools.simulate import Run

RECOVERY_BAND = 0.05


@dataclass(frozen=True)
class Response:
    drop: float
    recovery_time: float


def response(t: np.ndarray, e: np.ndarray, t_event: float) -> Response:
    """Drop and recovery time of signal `e` after `t_event` [s] (module docstring)."""
    after = t >= t_event - 1e-9
    ts, es = t[after], e[after]
    drop = float(np.max(np.abs(es - es[0])))
    outside = np.nonzero(np.abs(es - es[-1]) > RECOVERY_BAND * drop)[0]
    recovery = float(ts[outside[-1]] - t_event) if outside.size and drop > 0 else 0.0
    return Response(drop, recovery)


@dataclass(frozen=True)
class LineCriteria:
    """The five rows of Tables 8 and 9 (m, deg, s)."""

    off_track_drop: float
    elevation_drop: float
    elevation_recovery: float
    azimuth_drop: float
    azimuth_recovery: float


def line_criteria(run: Run, t_event: float = 60.0) -> LineCriteria:
    """Tables 8-9 criteria of a line run whose disturbance vanishes at `t_event` [s]."""
    t = run["t"]
    off = response(t, run["off_track"], t_event)
    ele = response(t, np.degrees(run["elevation_error"]), t_event)
    azi = response(t, np.degrees(run["azimuth_error"]), t_event)
    return LineCriteria(off.drop, ele.drop, ele.recovery_time, azi.drop, azi.recovery_time)


@dataclass(frozen=True)
class SteadyFigures:
    """Path-following figures of one vehicle over the settled part of a run (t >= t_from [s]):
    off-track error max and rms [m], resultant speed min and max [m/s], mean elevation ups, mean
    path elevation ups_P and mean elevation error ups_P - ups, max |azimuth error| [deg]."""

    t_from: float
    off_track_max: float
    off_track_rms: float
    speed_min: float
    speed_max: float
    elevation_mean_deg: float
    path_elevation_deg: float
    elevation_error_mean_deg: float
    azimuth_error_max_deg: float


def steady_figures(run: Run, t_from: float) -> SteadyFigures:
    """Off-track error, resultant speed and elevation once settled (from `t_from` [s]) of a
    one-vehicle run, or of `run.vehicle(i)` of a batch (both record the columns used here)."""
    i = run["t"] >= t_from - 1e-9
    if not np.any(i):
        raise ValueError(f"steady figures from {t_from:g} s need a run that long; this one ends at "
                         f"{run['t'][-1]:g} s: raise the duration or lower the settling time")
    off = run["off_track"][i]
    return SteadyFigures(
        t_from,
        float(off.max()),
        float(math.sqrt(np.mean(off * off))),
        float(run["speed"][i].min()),
        float(run["speed"][i].max()),
        float(np.degrees(run["ups"][i]).mean()),
        float(np.degrees(run["ups_p"][i]).mean()),
        float(np.degrees(run["elevation_error"][i]).mean()),
        float(np.degrees(np.abs(run["azimuth_error"][i])).max()),
    )


def format_steady(f: SteadyFigures) -> str:
    return (f"after {f.t_from:.0f} s: off-track max {f.off_track_max:.4f} m "
            f"(rms {f.off_track_rms:.4f} m), speed {f.speed_min:.3f}..{f.speed_max:.3f} m/s, "
            f"elevation {f.elevation_mean_deg:.3f} deg (path {f.path_elevation_deg:.3f} deg), "
            f"|azimuth error| <= {f.azimuth_error_max_deg:.3f} deg")
