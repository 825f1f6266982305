"""Per-vehicle figures of a batch `Run`: the line case's response criteria and the helix's steady
figures, one per vehicle, by the definitions of `tools.metrics`.

Nothing is re-implemented: each vehicle of the batch (`Run.vehicle`) is passed to
`tools.metrics.line_criteria` (drop and recovery time of `tools.metrics.response`) or
`tools.metrics.steady_figures`; a sweep reports the mean elevation error of the steady figures.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from tools.metrics import LineCriteria, SteadyFigures, line_criteria, steady_figures
from tools.simulate import Run

#: Criteria of a line run, in LineCriteria order, with their units.
LINE_CRITERIA: dict[str, str] = {f.name: u for f, u in zip(fields(LineCriteria), ("m", "deg", "s", "deg", "s"))}


#: Steady figures of a helix run a sweep reports (SteadyFigures fields), with their units.
STEADY_FIGURES: dict[str, str] = {"off_track_max": "m", "off_track_rms": "m", "speed_min": "m/s", "speed_max": "m/s",
                                  "elevation_error_mean_deg": "deg", "azimuth_error_max_deg": "deg"}


def batch_line_criteria(batch: Run, t_event: float = 60.0) -> list[LineCriteria]:
    """Tables 8-9 criteria (tools.metrics.line_criteria) of every vehicle of a line batch whose
    disturbance vanishes at `t_event` [s]; a vehicle whose signals are not finite gets NaNs."""
    if not batch["t"][-1] > t_event:
        raise ValueError(f"line criteria need a run longer than the disturbance ({t_event:g} s); "
                         f"this one ends at {batch['t'][-1]:g} s: raise the duration")
    out = []
    for i in range(batch.vehicles or 0):
        run = batch.vehicle(i)
        if all(np.all(np.isfinite(run[c])) for c in ("off_track", "elevation_error", "azimuth_error")):
            out.append(line_criteria(run, t_event))
        else:
            out.append(LineCriteria(*(math.nan,) * len(LINE_CRITERIA)))
    return out


def batch_steady(batch: Run, t_from: float) -> list[SteadyFigures]:
    """Steady figures (tools.metrics.steady_figures) of every vehicle over t >= `t_from` [s]."""
    return [steady_figures(batch.vehicle(k), t_from) for k in range(batch.vehicles or 0)]
