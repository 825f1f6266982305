"""One process's whole Rerun recording for the tools: a `link.rerun_sink.RerunSink` with what
its role logs, the autopilot's (`autopilot.telemetry`), the plant's (`plant.telemetry`) or both
(role "inprocess": the in-process runner, `tools.simulate`, logs both sides in one recording).
The processes use the two sides directly; this is where they meet, above both."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from autopilot.control import ControlOutput
from autopilot.path import PathSequence
from autopilot.telemetry import AUTOPILOT_3D, AUTOPILOT_SERIES, AutopilotTelemetry
from link.rerun_sink import APP_ID, RerunSink
from link.wire import VehicleState, Wrench
from plant.telemetry import PLANT_3D, PLANT_SERIES, PlantTelemetry

ROLES = ("autopilot", "plant", "inprocess")


def expected_entities(role: str) -> tuple[str, ...]:
    """Entity paths that carry one temporal row per step for `role` ("inprocess": both)."""
    autopilot = (*AUTOPILOT_3D, *(s.entity for s in AUTOPILOT_SERIES))
    plant = (*PLANT_3D, *(s.entity for s in PLANT_SERIES))
    return {"autopilot": autopilot, "plant": plant, "inprocess": autopilot + plant}[role]


class RerunTelemetry:
    """A sink and the sides `role` logs (module docstring). The options are `RerunSink`'s;
    `drop_when_behind` defaults to True for a process's role and False for "inprocess" (an
    offline run keeps every sample). A side the role does not log refuses its calls."""

    def __init__(self, app_id: str = APP_ID, recording_id: str | None = None, role: str = "autopilot",
                 rrd_path: str | Path | None = None, connect_url: str | None = None, enabled: bool = True,
                 *, drop_when_behind: bool | None = None, **options: Any) -> None:
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        self.role = role
        self.sink = RerunSink(role, recording_id, rrd_path, connect_url, enabled, app_id=app_id,
                              drop_when_behind=role != "inprocess" if drop_when_behind is None else drop_when_behind,
                              **options)
        self.autopilot = AutopilotTelemetry(self.sink) if role != "plant" else None
        self.plant = PlantTelemetry(self.sink) if role != "autopilot" else None

    recording_id = property(lambda self: self.sink.recording_id)
    rrd_path = property(lambda self: self.sink.rrd_path)
    connect_url = property(lambda self: self.sink.connect_url)
    batches = property(lambda self: self.sink.batches)
    dropped_batches = property(lambda self: self.sink.dropped_batches)

    def _side(self, side: str) -> Any:
        logger = self.autopilot if side == "autopilot" else self.plant
        if logger is None:
            raise ValueError(f"a {self.role} RerunTelemetry does not log the {side}'s data")
        return logger

    def log_blueprint(self) -> None:
        if self.autopilot is None:
            raise ValueError("the autopilot sends the blueprint, not the plant (one blueprint per recording)")
        self.autopilot.log_blueprint()

    def log_path(self, path: PathSequence, samples_per_segment: int = 500, *, t: float = 0.0,
                 extent: float | None = None) -> bool:
        options = {} if extent is None else {"extent": extent}
        return self._side("autopilot").log_path(path, samples_per_segment, t=t, **options)

    def autopilot_step(self, t: float, output: ControlOutput, speed_d: float, state: VehicleState) -> None:
        self._side("autopilot").autopilot_step(t, output, speed_d, state)

    def record(self, row: tuple[float, ...]) -> None:
        self._side("autopilot").record(row)

    def mode(self, t: float, mode) -> None:
        self._side("autopilot").mode(t, mode)

    def plant_step(self, t: float, state: VehicleState, wrench: Wrench, disturbance: Sequence[float]) -> None:
        self._side("plant").plant_step(t, state, wrench, disturbance)

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        self.sink.event(t, text, level)

    def flush(self, timeout: float = 5.0) -> None:
        self.sink.flush(timeout)

    def close(self, timeout: float = 10.0) -> None:
        self.sink.close(timeout)

    def __enter__(self) -> RerunTelemetry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
