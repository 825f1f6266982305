"""What the autopilot logs to Rerun (`link.rerun_sink`): the path, the virtual target, the LOS,
the track and angle errors, speeds, desired rates, flow angles, the commanded wrench, the fuzzy
signals and the mode; and the default layout (blueprint), which the autopilot sends (it is always
there, the plant may be a HIL bench). Each step's row is the node's record
(`autopilot.record.COLUMNS`). Lengths in metres, speeds in m/s, rates in rad/s, forces N,
moments N m; angles are plotted in degrees (human-readable output), everything else stays SI.

Entity tree (who logs it; rows per call)::

    world                        ViewCoordinates FRD (NED), static               both
    world/path                   LineStrips3D, one strip per segment            autopilot, once per path change
    world/target                 Points3D, virtual target p_P(w)                autopilot
    world/los                    Arrows3D from the vehicle along (chi_d, ups_d) autopilot
    world/vehicle                Transform3D, p and R_z(psi) R_y(theta)          plant
    world/vehicle/body           Ellipsoids3D hull, static                      plant
    world/trail                  Points3D, one per step (shown with history)    plant
    errors/track/off_track       |p - p_P| [m]                                  autopilot
    errors/track/along|cross|vertical   x_e, y_e, z_e of eq (6) [m]              autopilot
    errors/angle/azimuth         chi_P - chi [deg]                              autopilot
    errors/angle/elevation       ups_P - ups [deg]                              autopilot
    speed/U, speed/U_d           resultant speed and its desired value [m/s]     autopilot
    velocity/u|v|w               body speeds, ground truth [m/s]                plant
    velocity/u_d                 desired surge, eq (16) [m/s]                   autopilot
    rates/q|r                    pitch and yaw rates, ground truth [rad/s]      plant
    rates/q_d|r_d                desired rates, eq (21) [rad/s]                 autopilot
    flow/alpha, flow/beta        angle of attack, sideslip [deg]                autopilot
    control/tau_u|tau_q|tau_r/commanded   saturated law output [N, N m]         autopilot
    control/tau_u|tau_q|tau_r/applied     wrench the plant integrates [N, N m]  plant
    fuzzy/u|q|r/d                fuzzy input per channel (eq 24 signed distance, or the
                                 scaled error for the double-input controller) autopilot
    fuzzy/u|q|r/f                fuzzy output per channel (eq 32 / Table 4)     autopilot
    disturbance/tau_Eu|tau_Ev|tau_Ew|tau_Eq|tau_Er   tau_E(t) of section 4      plant
    status/mode                  StateChange, the vehicle mode                  autopilot
    events/<role>                TextLog: modes, mission items, failsafes, link faults
                                 (events/autopilot, events/plant, events/inprocess)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from autopilot.control import ControlOutput
from autopilot.kernel.geometry import rotate_zy
from autopilot.path import PathSequence
from autopilot.record import COLUMNS, record_row
from link.rerun_sink import TIMELINE, RerunSink, Series, wrench_series
from link.wire import VehicleState

#: Length of the LOS arrow drawn from the vehicle [m].
LOS_LENGTH = 10.0
#: How much of an endless segment (extended line, helix without a turn count) is drawn [m].
PATH_EXTENT = 2000.0
STREAM = "autopilot"
_INDEX = {name: i for i, name in enumerate(COLUMNS)}

#: Scalars the autopilot logs, from the columns of `autopilot.record.COLUMNS`.
AUTOPILOT_SERIES = (
    Series("errors/track/off_track", "off_track", "off-track |p - p_P| [m]"),
    Series("errors/track/along", "x_e", "along-track x_e [m]"),
    Series("errors/track/cross", "y_e", "cross-track y_e [m]"),
    Series("errors/track/vertical", "z_e", "vertical-track z_e [m]"),
    Series("errors/angle/azimuth", "azimuth_error", "azimuth error chi_P - chi [deg]", True),
    Series("errors/angle/elevation", "elevation_error", "elevation error ups_P - ups [deg]", True),
    Series("speed/U", "speed", "resultant speed U [m/s]"),
    Series("speed/U_d", "speed_d", "desired speed U_d [m/s]"),
    Series("velocity/u_d", "u_d", "desired surge u_d [m/s]"),
    Series("rates/q_d", "q_d", "desired pitch rate q_d [rad/s]"),
    Series("rates/r_d", "r_d", "desired yaw rate r_d [rad/s]"),
    *(Series(f"flow/{a}", a, f"{what} {a} [deg]", True) for a, what in (("alpha", "angle of attack"),
                                                                          ("beta", "sideslip"))),
    *wrench_series("commanded"),
    *(Series(f"fuzzy/{c}/{io}", f"{io}_{c}", f"{name} {what} {io}_{c}")
      for c, name in (("u", "surge"), ("q", "pitch"), ("r", "yaw")) for io, what in (("d", "input"), ("f", "output"))),
)

#: 3D entities the autopilot logs every step.
AUTOPILOT_3D = ("world/target", "world/los")


class _Pending(NamedTuple):
    """A step handed over by `autopilot_step`: its row is built on the sender thread."""

    t: float
    state: VehicleState
    output: ControlOutput
    path: PathSequence
    speed_d: float


def los_vectors(chi_d, ups_d, length: float = LOS_LENGTH):
    """Vector of `length` [m] along the desired azimuth chi_d and elevation ups_d [rad]:
    R_z(chi_d) R_y(ups_d) [length, 0, 0] (`autopilot.kernel.geometry.rotate_zy`, the rotation of
    eqs (5), (12); ups > 0 climbs). Floats or arrays -> (3,) or (n, 3)."""
    chi, ups = np.asarray(chi_d, dtype=float), np.asarray(ups_d, dtype=float)
    zero = np.zeros_like(chi)
    return np.stack(rotate_zy(chi, ups, (zero + length, zero, zero), xp=np), axis=-1)


def path_strips(path: PathSequence, samples_per_segment: int = 500,
                extent: float = PATH_EXTENT) -> list[np.ndarray]:
    """One (samples, 3) array of NED points per segment of `path`; an endless segment is drawn
    over `extent` metres of path length from its start."""
    if samples_per_segment < 2:
        raise ValueError(f"samples_per_segment must be >= 2, got {samples_per_segment}")
    strips = []
    for segment in path.segments:
        w_end = segment.w_end
        if not math.isfinite(w_end):
            speed = math.sqrt(sum(c * c for c in segment.derivative(0.0)))  # |p_P'(w)|, constant
            w_end = extent / speed
        w = np.linspace(0.0, w_end, samples_per_segment)
        strips.append(segment.points(w)[:3].T)
    return strips


class AutopilotTelemetry:
    """The autopilot's side of a recording on `sink` (module docstring). Call `record` /
    `autopilot_step` from the control-loop thread; log_path, event and mode may come from any
    thread (each row keeps the path it was computed on)."""

    def __init__(self, sink: RerunSink) -> None:
        self.sink = sink
        self._path: PathSequence | None = None
        if sink.active:
            sink.add_stream(STREAM, self._send_autopilot)
            sink.submit(self._log_static)

    def log_blueprint(self) -> None:
        """Send the default layout (3D view, grouped plots, event log)."""
        self.sink.submit(lambda: self.sink.rec.send_blueprint(default_blueprint(), make_active=True,
                                                              make_default=True), wait=5.0)

    def log_path(self, path: PathSequence, samples_per_segment: int = 500, *, t: float = 0.0,
                 extent: float = PATH_EXTENT) -> bool:
        """Use `path` from now on and draw it at time t [s] as line strips, one per segment;
        a path equal to the current one is not logged again. Returns True if logged."""
        if path == self._path:
            return False
        self._path = path
        if not self.sink.active:
            return False
        self.sink.submit(lambda: self._send_path(path, t, samples_per_segment, extent))
        return True

    def record(self, row: tuple[float, ...]) -> None:
        """One control step's record as the node built it (a row of `autopilot.record.COLUMNS`,
        on the path last given to `log_path`). Costs the caller one list append."""
        if self.sink.active:
            self._check_path("record")
            self.sink.append(STREAM, row)

    def autopilot_step(self, t: float, output: ControlOutput, speed_d: float, state: VehicleState) -> None:
        """One control step at t [s] of a runner that keeps no record: the sampled `state`, the
        `output` computed on it and the desired speed U_d [m/s]; the row is built on the sender
        thread. Costs the caller one list append."""
        if self.sink.active:
            self._check_path("autopilot_step")
            self.sink.append(STREAM, _Pending(t, state, output, self._path, speed_d))

    def mode(self, t: float, mode) -> None:
        """The vehicle entered `mode` (a name or an enum such as autopilot.modes.Mode) at t [s]:
        a state lane (`status/mode`) and an event."""
        if not self.sink.active:
            return
        name = getattr(mode, "name", None) or str(mode)
        self.sink.submit(lambda: self._send_mode(t, name))
        self.sink.event(t, f"mode {name}")

    def event(self, t: float, text: str, level: str = "INFO") -> None:
        self.sink.event(t, text, level)

    def close(self, timeout: float = 10.0) -> None:
        self.sink.close(timeout)

    def _check_path(self, call: str) -> None:
        if self._path is None:
            raise RuntimeError(f"call log_path(path) before {call}()")

    def _log_static(self) -> None:
        rr, rec = self.sink.rr, self.sink.rec
        rec.log("world/target", rr.Points3D.from_fields(colors=[(255, 60, 60)], radii=-6.0), static=True)
        rec.log("world/los", rr.Arrows3D.from_fields(colors=[(255, 200, 0)], radii=0.25), static=True)
        for s in AUTOPILOT_SERIES:
            rec.log(s.entity, rr.SeriesLines(names=s.label), static=True)

    def _send_path(self, path: PathSequence, t: float, samples: int, extent: float) -> None:
        rr = self.sink.rr
        strips = path_strips(path, samples, extent)
        self.sink.rec.send_columns(
            "world/path", indexes=[rr.TimeColumn(TIMELINE, duration=[t])],
            columns=rr.LineStrips3D.columns(strips=strips, colors=[(255, 90, 90)] * len(strips),
                                            radii=[-1.5] * len(strips)).partition([len(strips)]))

    def _send_mode(self, t: float, mode: str) -> None:
        rr = self.sink.rr
        self.sink.rec.send_columns("status/mode", indexes=[rr.TimeColumn(TIMELINE, duration=[t])],
                              columns=rr.StateChange.columns(state=[mode]))

    def _send_autopilot(self, rows: list[tuple]) -> None:
        data = np.array([record_row(*row) if type(row) is _Pending else row for row in rows], dtype=float)
        col = _INDEX
        columns = {name: data[:, i] for name, i in col.items()}
        position = data[:, [col["x"], col["y"], col["z"]]]
        vectors = {
            ("world/target", "Points3D:positions"): data[:, [col["x_p"], col["y_p"], col["z_p"]]],
            ("world/los", "Arrows3D:origins"): position,
            ("world/los", "Arrows3D:vectors"): los_vectors(columns["chi_d"], columns["ups_d"]),
        }
        self.sink.send_batch(STREAM, columns["t"], vectors, AUTOPILOT_SERIES, columns)


def default_blueprint():
    """The default layout: the NED 3D scene with the event log and mode lane on the left, the
    grouped time series on the right."""
    import rerun as rr
    import rerun.blueprint as rrb

    everything = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    whole_run = rrb.TimeAxis(view_range=rr.TimeRange(start=rrb.TimeRangeBoundary.infinite(),
                                                     end=rrb.TimeRangeBoundary.infinite()),
                             link="Independent")

    def plot(origin: str, name: str):
        return rrb.TimeSeriesView(origin=origin, name=name, axis_x=whole_run)

    scene = rrb.Spatial3DView(origin="world", name="3D (NED, depth down)",
                              overrides={"world/trail": rrb.VisibleTimeRanges([everything])})
    left = rrb.Vertical(
        scene,
        rrb.StateTimelineView(origin="status", name="mode"),
        rrb.TextLogView(origin="events", name="events"),
        row_shares=[6, 1, 2],
    )
    plots = rrb.Grid(
        plot("errors/track", "track errors [m]"),
        plot("errors/angle", "azimuth / elevation errors [deg]"),
        plot("speed", "resultant speed U vs U_d [m/s]"),
        plot("velocity", "body speeds u v w, u_d [m/s]"),
        plot("rates", "rates q r, q_d r_d [rad/s]"),
        plot("flow", "attack alpha, sideslip beta [deg]"),
        plot("control/tau_u", "tau_u [N]"),
        plot("control/tau_q", "tau_q [N m]"),
        plot("control/tau_r", "tau_r [N m]"),
        plot("fuzzy/u", "fuzzy surge d, f"),
        plot("fuzzy/q", "fuzzy pitch d, f"),
        plot("fuzzy/r", "fuzzy yaw d, f"),
        plot("disturbance", "disturbance tau_E [N, N m]"),
        grid_columns=3,
    )
    return rrb.Blueprint(rrb.Horizontal(left, plots, column_shares=[2, 3]),
                         rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         collapse_panels=True)
