"""The one parameter table of the autopilot, and the `Gains` and `VehicleConfig` it produces.

Every tunable of guidance (eqs 4-18), the fuzzy controllers (eqs 24-32) and the control law
(eqs 20-26), and every mission limit and failsafe, is declared once here with its default,
range, unit and meaning. The same table, in this order, feeds MAVLink PARAM_* messages (the
param_index is the row), the command line, persistence and the README's parameter list
(`python -m tools.paramdoc`). The paper gives no gains; the defaults are a set known to
converge on both of the paper's cases (an independent implementation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, TypeVar

import numpy as np


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: MAVLink id (<= 16 chars), Gains field, default, range, unit, meaning;
    `integer`: only whole numbers (an enumeration or a count)."""

    name: str
    field: str
    default: float
    minimum: float
    maximum: float
    unit: str
    meaning: str
    integer: bool = False

    def check(self, value: float) -> None:
        """Raise ValueError naming the parameter if `value` is not finite or out of range
        (each of a numpy array of values, one per vehicle of a batch: the first refused is named)."""
        for one in np.ravel(value):
            self._check_one(float(one))

    def _check_one(self, value: float) -> None:
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: value {value!r} is not finite")
        if not self.minimum <= value <= self.maximum:
            raise ValueError(
                f"{self.name}: {value:g} outside [{self.minimum:g}, {self.maximum:g}] {self.unit}"
            )
        if self.integer and value != int(value):
            raise ValueError(f"{self.name}: {value!r} is not a whole number ({self.meaning})")


_Q = math.pi / 4

PARAM_TABLE: tuple[ParamSpec, ...] = (
    # guidance and control: the fields of Gains
    ParamSpec("GUI_KX", "k_x", 0.5, 0.0, 10.0, "1/s", "eq (9)-(10): along-track gain k_x"),
    ParamSpec("GUI_KCHI", "k_chi", _Q, 0.01, 1.57, "rad", "eq (11): max azimuth approach angle k_chi, < pi/2"),
    ParamSpec("GUI_KY", "k_y", 1.0, 0.01, 100.0, "-", "eq (11): cross-track gain k_y"),
    ParamSpec("GUI_DELTA_Y", "delta_y", 10.0, 0.1, 1000.0, "m", "eq (11): cross-track look-ahead Delta_y"),
    ParamSpec("GUI_KUPS", "k_ups", _Q, 0.01, 1.57, "rad", "eq (11): max elevation approach angle k_upsilon, < pi/2"),
    ParamSpec("GUI_KZ", "k_z", 1.0, 0.01, 100.0, "-", "eq (11): vertical-track gain k_z"),
    ParamSpec("GUI_DELTA_Z", "delta_z", 10.0, 0.1, 1000.0, "m", "eq (11): vertical look-ahead Delta_z"),
    ParamSpec("CTL_KTHETA", "k_theta", 1.0, 0.0, 100.0, "1/s", "eq (21): pitch error gain k_theta"),
    ParamSpec("CTL_KPSI", "k_psi", 1.0, 0.0, 100.0, "1/s", "eq (21): yaw error gain k_psi"),
    ParamSpec("CTL_KE_U", "k_e_u", 0.5, 0.0, 100.0, "s/m", "eq (25): surge error scaling k_eu"),
    ParamSpec("CTL_KE_Q", "k_e_q", 2.5, 0.0, 100.0, "s/rad", "eq (25): pitch-rate error scaling k_eq"),
    ParamSpec("CTL_KE_R", "k_e_r", 2.5, 0.0, 100.0, "s/rad", "eq (25): yaw-rate error scaling k_er"),
    ParamSpec("CTL_KED_U", "k_edot_u", 2.5, 0.0, 100.0, "s^2/m", "eq (25): surge error-rate scaling"),
    ParamSpec("CTL_KED_Q", "k_edot_q", 5.0, 0.0, 100.0, "s^2/rad", "eq (25): pitch-rate error-rate scaling"),
    ParamSpec("CTL_KED_R", "k_edot_r", 5.0, 0.0, 100.0, "s^2/rad", "eq (25): yaw-rate error-rate scaling"),
    ParamSpec("CTL_KF_U", "k_f_u", 0.6, 0.0, 100.0, "m/s^3", "eq (26): surge fuzzy output scaling k_fu"),
    ParamSpec("CTL_KF_Q", "k_f_q", 0.8, 0.0, 100.0, "rad/s^3", "eq (26): pitch fuzzy output scaling k_fq"),
    ParamSpec("CTL_KF_R", "k_f_r", 0.8, 0.0, 100.0, "rad/s^3", "eq (26): yaw fuzzy output scaling k_fr"),
    ParamSpec("FUZ_A", "a", 0.2, 0.0, 10.0, "-", "eq (27): common consequent slope a"),
    ParamSpec("FUZ_SIGMA", "sigma", 0.15, -0.5, 0.5, "-", "Table 2: asymmetry sigma, in (-c/6, c/6)"),
    ParamSpec("FUZ_LAMBDA", "lam", 0.5, 0.01, 100.0, "-", "eq (24)-(25): switching-line slope lambda"),
    ParamSpec("CTL_DERIV_T", "deriv_tau", 0.05, 0.0, 5.0, "s", "time constant of the filtered derivatives"),
    ParamSpec("NAV_SPEED", "speed", 4.5, 0.1, 10.0, "m/s", "desired resultant speed U_d"),
    ParamSpec("LIM_FLOW", "flow_max", 0.6, 0.1, 1.4, "rad",
              "limit on the attack and sideslip angles fed to eqs (16), (18): beyond 90 deg they command reverse"),
    ParamSpec("LIM_PITCH", "pitch_max", 0.698132, 0.1, 1.4, "rad",
              "desired pitch limit (not in the paper): eq (18) is singular as the sideslip nears 90 deg, and "
              "steeper, the Munk moment of eq (2) outgrows LIM_TAU_Q under the section-4 water"),
    ParamSpec("LIM_RATE", "rate_max", 0.6, 0.05, 3.0, "rad/s",
              "limit on the desired pitch and yaw rates q_d, r_d of eq (21) (not in the paper)"),
    ParamSpec("RCV_PITCH", "recovery_pitch", 1.047198, 0.2, 1.5, "rad",
              "pitch (either sign) beyond which any controlled mode recovers attitude first (autopilot/recovery.py)"),
    ParamSpec("LIM_TAU_U", "tau_u_max", 4000.0, 1.0, 1e5, "N", "surge force saturation, +- limit on tau_u"),
    ParamSpec("LIM_TAU_Q", "tau_q_max", 20000.0, 1.0, 1e6, "N m", "pitch moment saturation, +- limit on tau_q"),
    ParamSpec("LIM_TAU_R", "tau_r_max", 20000.0, 1.0, 1e6, "N m", "yaw moment saturation, +- limit on tau_r"),
    # mission limits and failsafes: the fields of VehicleConfig
    ParamSpec("MIS_MAX_DEPTH", "max_depth", 300.0, 1.0, 11000.0, "m",
              "deepest mission item accepted (R4.5: deeper items get INVALID_PARAM7)"),
    ParamSpec("MIS_MAX_RANGE", "max_range", 5000.0, 10.0, 200000.0, "m",
              "farthest mission item from home (R4.5: farther items get INVALID_PARAM5_X)"),
    ParamSpec("WP_RADIUS", "wp_radius", 2.0, 0.1, 100.0, "m",
              "waypoint acceptance radius when NAV_WAYPOINT param2 is 0 or NaN"),
    ParamSpec("FS_GCS_TIMEOUT", "gcs_timeout", 5.0, 0.5, 600.0, "s",
              "ground-station heartbeat lost after this long (once one was seen)"),
    ParamSpec("FS_GCS_ACTION", "gcs_action", 1.0, 0.0, 3.0, "-",
              "on ground-station loss: 0 warn, 1 hold depth, 2 surface, 3 disarm", integer=True),
    ParamSpec("FS_MAX_DEPTH", "fs_max_depth", 250.0, 1.0, 11000.0, "m", "deeper than this: surface"),
    ParamSpec("FS_MIN_ALT", "fs_min_altitude", 5.0, 0.0, 1000.0, "m",
              "closer than this to the seabed (SEABED_DEPTH): surface"),
    ParamSpec("SEABED_DEPTH", "seabed_depth", 0.0, 0.0, 11000.0, "m", "seabed depth for FS_MIN_ALT (0: unknown)"),
    ParamSpec("MIS_END_ACTION", "end_action", 0.0, 0.0, 2.0, "-",
              "after the last item: 0 loiter on the last helix, 1 hold depth, 2 surface", integer=True),
    ParamSpec("MIS_MAX_ELEV", "max_elevation", math.radians(20.0), 0.01, 1.4, "rad",
              "steepest mission leg (path elevation, eq 4; 0.35 = 20 deg, LIM_PITCH less the attack angle the "
              "section-4 water drives): steeper legs between items "
              "are refused at upload, a steeper first leg is flown as a spiral"),
    ParamSpec("MIS_SPIRAL_RAD", "spiral_radius", 60.0, 5.0, 1000.0, "m",
              "radius of the spiral that flies a first leg steeper than MIS_MAX_ELEV "
              "(the vehicle side-slips on circles under 40 m at 4.5 m/s)"),
)

PARAMS_BY_NAME: dict[str, ParamSpec] = {p.name: p for p in PARAM_TABLE}
_DEFAULTS: dict[str, float] = {p.field: p.default for p in PARAM_TABLE}
_Config = TypeVar("_Config")


def _defaults_from_table(cls: type[_Config]) -> type[_Config]:
    """Give each field of `cls` declared without a default the default of its PARAM_TABLE row
    (applied under @dataclass: the table is the one place a default is written; a field with
    no row is a KeyError when the module loads)."""
    for name in cls.__annotations__:
        if name not in cls.__dict__:
            setattr(cls, name, _DEFAULTS[name])
    return cls


@dataclass(frozen=True)
@_defaults_from_table
class Gains:
    """Guidance and control gains; see PARAM_TABLE for the default, unit, range and meaning of
    each field."""

    k_x: float
    k_chi: float
    k_y: float
    delta_y: float
    k_ups: float
    k_z: float
    delta_z: float
    k_theta: float
    k_psi: float
    k_e_u: float
    k_e_q: float
    k_e_r: float
    k_edot_u: float
    k_edot_q: float
    k_edot_r: float
    k_f_u: float
    k_f_q: float
    k_f_r: float
    a: float
    sigma: float
    lam: float
    deriv_tau: float
    speed: float
    flow_max: float
    pitch_max: float
    rate_max: float
    recovery_pitch: float
    tau_u_max: float
    tau_q_max: float
    tau_r_max: float

    def __post_init__(self) -> None:
        check_gains(self)

    def with_params(self, **params: float) -> Gains:
        """A copy with MAVLink-named parameters changed (`GUI_KX=0.4`), range-checked; a name
        that is not a gain (unknown, or a mission limit of `VehicleConfig`) raises KeyError."""
        changes: dict[str, float] = {}
        for name, value in params.items():
            spec = GAINS_BY_NAME.get(name)
            if spec is None:
                raise KeyError(f"unknown parameter {name!r}" if name not in PARAMS_BY_NAME
                               else f"{name} is a mission limit, not a guidance or control gain")
            changes[spec.field] = float(value)
        return replace(self, **changes)


@dataclass(frozen=True)
@_defaults_from_table
class VehicleConfig:
    """Mission limits and failsafes of this vehicle (not control gains, which live in `Gains`);
    see PARAM_TABLE for the default, unit, range and meaning of each field but `capacity`.

    max_depth [m] deepest item accepted (R4.5, INVALID_PARAM7); max_range [m] farthest item
    from home, horizontally (R4.5, INVALID_PARAM5_X: catches MAVProxy's 1e7-scaled local
    items, R9); wp_radius [m] acceptance radius of a NAV_WAYPOINT whose p2 is unset;
    capacity: most items a mission may hold (R4.5, NO_SPACE; not a parameter).
    Failsafes and the end of a mission (autopilot.brain): gcs_timeout [s] without a ground
    station HEARTBEAT (after one was seen) triggers gcs_action (FS_ACTIONS); fs_max_depth [m]
    deeper, or closer than fs_min_altitude [m] to a seabed at seabed_depth [m] (0: unknown),
    makes the vehicle surface; end_action (MIS_END_ACTION) says what follows the last item.
    max_elevation [rad]: steepest path elevation |ups_P| (eq 4) a mission leg may have
    (MIS_MAX_ELEV, docs/missions.md); spiral_radius [m]: radius of the spiral that flies a
    steep first leg within it (MIS_SPIRAL_RAD).
    """

    max_depth: float
    max_range: float
    wp_radius: float
    capacity: int = 1000
    gcs_timeout: float
    gcs_action: float
    fs_max_depth: float
    fs_min_altitude: float
    seabed_depth: float
    end_action: float
    max_elevation: float
    spiral_radius: float

    def __post_init__(self) -> None:
        for spec in VEHICLE_PARAMS:
            spec.check(getattr(self, spec.field))


#: FS_GCS_ACTION values: what losing the ground station does.
FS_ACTIONS = {0: "warn", 1: "hold depth", 2: "surface", 3: "disarm"}

_GAIN_FIELDS = frozenset(f.name for f in fields(Gains))
#: the rows of PARAM_TABLE that set `Gains` and those that set `VehicleConfig`, in table order
GAIN_PARAMS: tuple[ParamSpec, ...] = tuple(p for p in PARAM_TABLE if p.field in _GAIN_FIELDS)
VEHICLE_PARAMS: tuple[ParamSpec, ...] = tuple(p for p in PARAM_TABLE if p.field not in _GAIN_FIELDS)
GAINS_BY_NAME: dict[str, ParamSpec] = {p.name: p for p in GAIN_PARAMS}

#: the mission limits a vehicle has before any parameter is set
DEFAULT_CONFIG = VehicleConfig()


def sigma_limit(lam: float) -> float:
    """Table 2: sigma must lie in (-c/6, c/6) with c = (1 + lambda) / sqrt(1 + lambda^2)."""
    return (1.0 + lam) / (1.0 + lam * lam) ** 0.5 / 6.0


def check_gains(gains: Gains) -> None:
    """Raise ValueError with the parameter's name if any gain is non-finite, out of range,
    or if sigma is outside the open interval that Table 2 allows for the chosen lambda."""
    for spec in GAIN_PARAMS:
        spec.check(getattr(gains, spec.field))
    limit = sigma_limit(gains.lam)
    if isinstance(gains.sigma, np.ndarray) or isinstance(gains.lam, np.ndarray):
        if not np.all(np.abs(gains.sigma) < limit):
            raise ValueError("FUZ_SIGMA: some vehicles' sigma lie outside (-c/6, c/6) for their lambda (Table 2)")
    elif not -limit < gains.sigma < limit:
        raise ValueError(
            f"FUZ_SIGMA: {gains.sigma:g} must lie in (-{limit:.4f}, {limit:.4f}) for "
            f"FUZ_LAMBDA={gains.lam:g} (Table 2)"
        )


def gains_from_params(values: dict[str, Any], base: Gains | None = None) -> Gains:
    """Gains from a {MAVLink name: value} mapping; missing names keep `base` (default Gains())."""
    return (base or Gains()).with_params(**values)
