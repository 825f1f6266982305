"""Vehicle modes and how each MAVLink identity encodes them (docs/mavlink-clients.md R1.4, R3).

The autopilot has one set of modes (`Mode`); what each one does, and its rules, is its class in
`autopilot.modes.flight` (`MODE_CLASSES`), with the paths the hold modes fly in
`autopilot.modes.paths`. On the wire they are announced and decoded in the
layout of the identity chosen at start-up (`Identity`), never guessed from the numbers (R3.2):

* ``ardusub`` (default): HEARTBEAT.autopilot = MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = the
  ArduSub mode number. Native for MAVProxy (``mode auto`` works); MAVSDK cannot start a mission
  under it (use MAV_CMD_MISSION_START).
* ``generic``: HEARTBEAT.autopilot = MAV_AUTOPILOT_GENERIC, custom_mode in the PX4 layout
  ``main << 16 | sub << 24``. Native for MAVSDK (``start_mission``, ``hold``); MAVProxy's
  ``mode auto`` lands on POSCTL there, which is POSHOLD here (use ``long MISSION_START``).

| Mode     | ArduSub number | PX4 layout (main, sub) sent | also decoded from (generic) |
| -------- | -------------- | --------------------------- | --------------------------- |
| MANUAL   | 19             | MANUAL (1, 0)               |                             |
| STABILIZE| 0              | STABILIZED (7, 0)           |                             |
| ALT_HOLD | 2              | ALTCTL (2, 0)               |                             |
| AUTO     | 3              | AUTO.MISSION (4, 4)         |                             |
| GUIDED   | 4              | OFFBOARD (6, 0)             |                             |
| SURFACE  | 9              | AUTO.LAND (4, 6)            |                             |
| POSHOLD  | 16             | AUTO.LOITER "Hold" (4, 3)   | POSCTL (3, any sub)         |

POSHOLD is announced as AUTO.LOITER so that MAVSDK shows HOLD and its ``hold()`` /
pre-arm DO_SET_MODE(1, 4, 3) lands on a real mode (R2.4); PX4's POSCTL also decodes to POSHOLD.
Every other number (ArduSub ACRO, CIRCLE, ...; PX4 ACRO, AUTO.RTL, AUTO.TAKEOFF, ...) is refused.
"""

from __future__ import annotations

import enum
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class Mode(enum.Enum):
    """What the control loop does; the behaviour of each is `autopilot.modes.flight.MODE_CLASSES`."""

    MANUAL = "MANUAL"
    STABILIZE = "STABILIZE"
    ALT_HOLD = "ALT_HOLD"
    AUTO = "AUTO"
    GUIDED = "GUIDED"
    SURFACE = "SURFACE"
    POSHOLD = "POSHOLD"


class Identity(enum.Enum):
    """Which autopilot the vehicle announces in HEARTBEAT.autopilot (R1.4, R3.3)."""

    ARDUSUB = "ardusub"
    GENERIC = "generic"

    @property
    def autopilot(self) -> int:
        """HEARTBEAT.autopilot value (MAV_AUTOPILOT)."""
        if self is Identity.ARDUSUB:
            return mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        return mavlink.MAV_AUTOPILOT_GENERIC

    @property
    def home_is_item0(self) -> bool:
        """True when mission item 0 is the home position and is never flown (ArduPilot)."""
        return self is Identity.ARDUSUB


ARDUSUB_NUMBERS: dict[Mode, int] = {
    Mode.STABILIZE: 0,
    Mode.ALT_HOLD: 2,
    Mode.AUTO: 3,
    Mode.GUIDED: 4,
    Mode.SURFACE: 9,
    Mode.POSHOLD: 16,
    Mode.MANUAL: 19,
}
_ARDUSUB_BY_NUMBER = {number: mode for mode, number in ARDUSUB_NUMBERS.items()}

PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 6, 7
PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_LAND = 3, 4, 6

PX4_LAYOUT: dict[Mode, tuple[int, int]] = {
    Mode.MANUAL: (PX4_MAIN_MANUAL, 0),
    Mode.STABILIZE: (PX4_MAIN_STABILIZED, 0),
    Mode.ALT_HOLD: (PX4_MAIN_ALTCTL, 0),
    Mode.AUTO: (PX4_MAIN_AUTO, PX4_SUB_MISSION),
    Mode.GUIDED: (PX4_MAIN_OFFBOARD, 0),
    Mode.SURFACE: (PX4_MAIN_AUTO, PX4_SUB_LAND),
    Mode.POSHOLD: (PX4_MAIN_AUTO, PX4_SUB_LOITER),
}
_PX4_MAIN_ONLY = {PX4_MAIN_MANUAL: Mode.MANUAL, PX4_MAIN_ALTCTL: Mode.ALT_HOLD,
                  PX4_MAIN_POSCTL: Mode.POSHOLD, PX4_MAIN_OFFBOARD: Mode.GUIDED,
                  PX4_MAIN_STABILIZED: Mode.STABILIZE}
_PX4_AUTO_SUB = {PX4_SUB_LOITER: Mode.POSHOLD, PX4_SUB_MISSION: Mode.AUTO,
                 PX4_SUB_LAND: Mode.SURFACE}


def custom_mode(identity: Identity, mode: Mode) -> int:
    """HEARTBEAT.custom_mode announcing `mode` under `identity` (R1.4)."""
    if identity is Identity.ARDUSUB:
        return ARDUSUB_NUMBERS[mode]
    main, sub = PX4_LAYOUT[mode]
    return main << 16 | sub << 24


def mode_from_custom(identity: Identity, value: int) -> Mode:
    """Decode a custom_mode (HEARTBEAT / SET_MODE layout) strictly in `identity`'s layout.

    Raises ValueError naming the number when it is not one of this vehicle's modes (R3.2).
    """
    if identity is Identity.ARDUSUB:
        try:
            return _ARDUSUB_BY_NUMBER[value]
        except KeyError:
            raise ValueError(f"ArduSub mode {value} is not supported by this vehicle") from None
    return _px4_mode((value >> 16) & 0xFF, (value >> 24) & 0xFF)


def _px4_mode(main: int, sub: int) -> Mode:
    if main == PX4_MAIN_AUTO:
        try:
            return _PX4_AUTO_SUB[sub]
        except KeyError:
            raise ValueError(f"PX4 mode AUTO sub-mode {sub} is not supported") from None
    try:
        return _PX4_MAIN_ONLY[main]
    except KeyError:
        raise ValueError(f"PX4 main mode {main} is not supported") from None


def whole_number(value: float, name: str) -> int:
    """A command param that carries a non-negative integer; ValueError naming it otherwise
    (R2.3: NaN or a fraction in a param that is used is a bad argument)."""
    if not math.isfinite(value) or value != int(value) or value < 0:
        raise ValueError(f"{name} = {value!r} must be a non-negative integer")
    return int(value)


def mode_from_do_set_mode(identity: Identity, param1: float, param2: float,
                          param3: float) -> Mode:
    """Decode MAV_CMD_DO_SET_MODE (176) params strictly in `identity`'s layout (R2.4, R3.2).

    param1 = base mode, must carry MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (other flags, such as
    SAFETY_ARMED from MAVSDK, are ignored: arming is COMPONENT_ARM_DISARM's job).
    ardusub: param2 = ArduSub number, param3 ignored. generic: param2 = PX4 main mode,
    param3 = sub-mode (NaN = 0, as MAVSDK leaves it unset for non-AUTO modes).
    Raises ValueError with the reason for DENIED.
    """
    base = whole_number(param1, "DO_SET_MODE param1 (base mode)")
    if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise ValueError("DO_SET_MODE param1 lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; "
                         "only custom modes are supported")
    main = whole_number(param2, "DO_SET_MODE param2 (custom mode)")
    if identity is Identity.ARDUSUB:
        return mode_from_custom(identity, main)
    sub = 0 if math.isnan(param3) else whole_number(param3, "DO_SET_MODE param3 (sub-mode)")
    return _px4_mode(main, sub)


def mode_from_set_mode(identity: Identity, base_mode: int, value: int) -> Mode:
    """Decode the SET_MODE message (R3.5) like DO_SET_MODE: custom flag required.

    MAVProxy's safetyon/safetyoff send base_mode = MAV_MODE_FLAG_DECODE_POSITION_SAFETY
    without the custom flag; this vehicle has no safety switch, so they are refused.
    """
    if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        raise ValueError(f"SET_MODE base_mode {base_mode} lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
                         " (no safety switch on this vehicle)")
    return mode_from_custom(identity, value)
