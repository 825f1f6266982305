"""What the plant logs to Rerun (`link.rerun_sink`): the true pose (vehicle transform, its hull,
the trail), body speeds and rates, the wrench it applies and the section-4 disturbance tau_E(t),
as the entity tree of `autopilot.telemetry` lists them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from link.rerun_sink import RerunSink, Series, wrench_series
from link.wire import VehicleState, Wrench

#: Hull drawn for the vehicle: half length, half beam, half height [m].
HULL_HALF_SIZES = (2.5, 0.5, 0.5)
STREAM = "plant"

#: The fields of one plant step in the recording, in order: time, the true state, the applied
#: wrench, tau_E.
PLANT_STEP_FIELDS = (
    "t", "x", "y", "z", "theta", "psi", "u", "v", "w", "q", "r",
    "tau_u", "tau_q", "tau_r", "tau_Eu", "tau_Ev", "tau_Ew", "tau_Eq", "tau_Er",
)

#: Scalars the plant logs, from PLANT_STEP_FIELDS.
PLANT_SERIES = (
    *(Series(f"velocity/{c}", c, f"{name} {c} [m/s]") for c, name in (("u", "surge"), ("v", "sway"), ("w", "heave"))),
    Series("rates/q", "q", "pitch rate q [rad/s]"),
    Series("rates/r", "r", "yaw rate r [rad/s]"),
    *wrench_series("applied"),
    *(Series(f"disturbance/tau_E{c}", f"tau_E{c}", f"tau_E{c} [{unit}]")
      for c, unit in (("u", "N"), ("v", "N"), ("w", "N"), ("q", "N m"), ("r", "N m"))),
)

#: 3D entities the plant logs every step.
PLANT_3D = ("world/vehicle", "world/trail")


def body_quaternion(theta, psi):
    """Rotation body -> NED of the 5-DOF vehicle (no roll), R = R_z(psi) R_y(theta), as the
    quaternion (x, y, z, w) = (-s_psi s_th, c_psi s_th, s_psi c_th, c_psi c_th) of the half
    angles; theta, psi [rad], floats or numpy arrays (then an (n, 4) array)."""
    th, ps = np.asarray(theta, dtype=float) * 0.5, np.asarray(psi, dtype=float) * 0.5
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    return np.stack((-sp * st, cp * st, sp * ct, cp * ct), axis=-1)


class PlantTelemetry:
    """The plant's side of a recording on `sink` (module docstring); `plant_step` from the loop."""

    def __init__(self, sink: RerunSink) -> None:
        self.sink = sink
        if sink.active:
            sink.add_stream(STREAM, self._send_plant)
            sink.submit(self._log_static)

    def plant_step(self, t: float, state: VehicleState, wrench: Wrench, disturbance: Sequence[float]) -> None:
        """One plant sample at t [s]: true `state`, the `wrench` being applied and the
        disturbance tau_E(t) = (tau_Eu, tau_Ev, tau_Ew, tau_Eq, tau_Er) [N, N m]."""
        if self.sink.active:
            self.sink.append(STREAM, (t, *state, *wrench, *disturbance))

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        self.sink.event(t, text, level)

    def close(self, timeout: float = 10.0) -> None:
        self.sink.close(timeout)

    def _log_static(self) -> None:
        rr, rec = self.sink.rr, self.sink.rec
        rec.log("world/vehicle/body", rr.Ellipsoids3D(half_sizes=[HULL_HALF_SIZES], colors=[(240, 240, 240)],
                                                      fill_mode=rr.components.FillMode.Solid), static=True)
        rec.log("world/vehicle", rr.TransformAxes3D(8.0), static=True)
        rec.log("world/trail", rr.Points3D.from_fields(colors=[(80, 160, 255)], radii=-1.5), static=True)
        for s in PLANT_SERIES:
            rec.log(s.entity, rr.SeriesLines(names=s.label), static=True)

    def _send_plant(self, rows: list[tuple]) -> None:
        data = np.array(rows, dtype=float)
        columns = {name: data[:, i] for i, name in enumerate(PLANT_STEP_FIELDS)}
        position = data[:, 1:4]
        vectors = {
            ("world/vehicle", "Transform3D:translation"): position,
            ("world/vehicle", "Transform3D:quaternion"):
                body_quaternion(columns["theta"], columns["psi"]),
            ("world/trail", "Points3D:positions"): position,
        }
        self.sink.send_batch(STREAM, columns["t"], vectors, PLANT_SERIES, columns)

