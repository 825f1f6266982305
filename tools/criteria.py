"""Per-vehicle figures of a `BatchRun`: the line case's response criteria and the helix's steady
figures, one per vehicle, by the definitions of `tools.metrics`.

The line criteria are not re-implemented: each vehicle's columns are wrapped in a `Run` and
passed to `tools.metrics.line_criteria` (drop and recovery time of `tools.metrics.response`).
The helix figures follow `tools.metrics.steady_figures` on the signals a batch records: the
batch keeps the elevation error ups_P - ups, not ups and ups_P themselves, so its mean is
reported instead of the mean elevation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from tools.batch import BatchRun
from tools.metrics import LineCriteria, line_criteria
from tools.simulate import Run

#: Criteria of a line run, in LineCriteria order, with their units.
LINE_CRITERIA: dict[str, str] = {f.name: u for f, u in zip(fields(LineCriteria), ("m", "deg", "s", "deg", "s"))}


@dataclass(frozen=True)
class BatchSteady:
    """Path-following figures of one vehicle over the settled part (t >= t_from) of a batch run."""

    off_track_max: float
    off_track_rms: float
    speed_min: float
    speed_max: float
    elevation_error_mean_deg: float
    azimuth_error_max_deg: float


#: Steady figures of a helix run, in BatchSteady order, with their units.
STEADY_FIGURES: dict[str, str] = {
    f.name: u for f, u in zip(fields(BatchSteady), ("m", "m", "m/s", "m/s", "deg", "deg"))}


def vehicle_run(batch: BatchRun, i: int, case: str = "batch") -> Run:
    """Vehicle `i` of a batch as a `Run` holding the columns the batch records
    (t, off_track, elevation_error, azimuth_error, speed)."""
    return Run(case, {"t": batch.t, "off_track": batch.off_track[:, i],
                      "elevation_error": batch.elevation_error[:, i],
                      "azimuth_error": batch.azimuth_error[:, i], "speed": batch.speed[:, i]})


def batch_line_criteria(batch: BatchRun, t_event: float = 60.0) -> list[LineCriteria]:
    """Tables 8-9 criteria (tools.metrics.line_criteria) of every vehicle of a line batch whose
    disturbance vanishes at `t_event` [s]; a vehicle whose signals are not finite gets NaNs."""
    if not batch.t[-1] > t_event:
        raise ValueError(f"line criteria need a run longer than the disturbance ({t_event:g} s); "
                         f"this one ends at {batch.t[-1]:g} s: raise the duration")
    out = []
    for i in range(batch.off_track.shape[1]):
        run = vehicle_run(batch, i, "line")
        if all(np.all(np.isfinite(run[c])) for c in ("off_track", "elevation_error", "azimuth_error")):
            out.append(line_criteria(run, t_event))
        else:
            out.append(LineCriteria(*(math.nan,) * len(LINE_CRITERIA)))
    return out


def batch_steady(batch: BatchRun, t_from: float) -> list[BatchSteady]:
    """Steady figures of every vehicle over t >= `t_from` [s]: off-track max and rms [m],
    resultant speed min and max [m/s], mean elevation error and max |azimuth error| [deg]."""
    i = batch.t >= t_from - 1e-9
    if not np.any(i):
        raise ValueError(f"steady figures from {t_from:g} s need a run that long; this one ends at "
                         f"{batch.t[-1]:g} s: raise the duration or lower the settling time")
    off = batch.off_track[i]
    spd = batch.speed[i]
    ele = np.degrees(batch.elevation_error[i])
    azi = np.degrees(np.abs(batch.azimuth_error[i]))
    return [BatchSteady(float(off[:, k].max()), float(math.sqrt(np.mean(off[:, k] * off[:, k]))),
                        float(spd[:, k].min()), float(spd[:, k].max()), float(ele[:, k].mean()),
                        float(azi[:, k].max()))
            for k in range(off.shape[1])]
