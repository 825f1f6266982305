"""Failsafes and watches: what goes wrong in flight, and the mode changes it asks the vehicle for.

Each failsafe *requests* a change through the vehicle (`vehicle.set_mode(mode, reason)`,
`vehicle.disarm(reason)`), which owns armed and mode, and says whether the vehicle granted a mode
change; the brain then flies the mode the vehicle is in (autopilot/brain.py). Failsafes use the
parameters of the one table (autopilot/params.py), are announced as the "failsafe" condition and
shown in HEARTBEAT as MAV_STATE_CRITICAL (docs/health.md):

- ground-station heartbeat lost for FS_GCS_TIMEOUT after one was seen -> FS_GCS_ACTION (warn,
  hold depth, surface, disarm); it clears when heartbeats are back;
- deeper than FS_MAX_DEPTH, or closer than FS_MIN_ALT to the seabed -> SURFACE;
- navigation state lost -> zero forces (autopilot/node.py, not here).

The watches say what the vehicle cannot do, without changing mode:

- attitude, the flight envelope (autopilot/recovery.py): in every mode a pitch beyond RCV_PITCH is
  the "attitude" condition; armed and in a controlled mode the brain flies the recovery law until
  the vehicle is level, calm and at speed;
- progress: a mission whose virtual target (eq 10) advances slower than PROGRESS_FRACTION of U_d
  over PROGRESS_WINDOW is the "mission" condition (WARNING).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.control import Controller
from autopilot.mavlink.vehicle import MavlinkVehicle
from autopilot.mission_plan import Leg
from autopilot.modes import Mode
from autopilot.params import FS_ACTIONS
from autopilot.recovery import AttitudeGuard
from link.wire import VehicleState

PROGRESS_WINDOW = 20.0  # s of flight over which mission progress is judged (watch_progress)
PROGRESS_FRACTION = 0.25  # of U_d: slower progress along the path is reported

#: the mode each FS_GCS_ACTION / depth failsafe action asks for ("warn" and "disarm" ask for none)
ACTION_MODES: dict[str, Mode] = {"hold depth": Mode.ALT_HOLD, "surface": Mode.SURFACE}

Condition = Callable[[str, int | None, str], None]  # (key, MAV_SEVERITY_* or None, text)


class Failsafes:
    """The failsafes and watches of one vehicle (module docstring). `condition` announces a
    health condition (`MissionBrain.condition`); `active` is the active failsafe's reason, shown in
    HEARTBEAT and SYS_STATUS ("" when none)."""

    def __init__(self, vehicle: MavlinkVehicle, condition: Condition) -> None:
        self.vehicle = vehicle
        self.condition = condition
        self.active = ""
        self.gcs_lost = False
        self.guard = AttitudeGuard()
        self.progress: tuple[float, float, Leg] | None = None  # (t, w, leg) at the window's start

    # ---------------------------------------------------------------- failsafes
    def check_gcs(self, now: float) -> bool:
        """Ground-station heartbeat lost (after one was seen): FS_GCS_ACTION after FS_GCS_TIMEOUT.
        True when the vehicle changed mode on it."""
        seen = self.vehicle.last_gcs_heartbeat
        if seen is None:
            return False
        cfg = self.vehicle.params.config()
        lost = now - seen > cfg.gcs_timeout
        if lost and not self.gcs_lost:
            self.gcs_lost = True
            action = FS_ACTIONS.get(int(cfg.gcs_action), "warn")
            return self.trigger(f"ground station lost for {cfg.gcs_timeout:g} s: {action}", action)
        if not lost and self.gcs_lost:
            self.gcs_lost = False
            self.clear("ground station back")
        return False

    def check_depth(self, state: VehicleState) -> bool:
        """Deeper than FS_MAX_DEPTH, or closer than FS_MIN_ALT to the seabed: surface. True when
        the vehicle changed mode on it."""
        cfg = self.vehicle.params.config()
        if state.z > cfg.fs_max_depth:
            reason = f"depth {state.z:.1f} m beyond FS_MAX_DEPTH {cfg.fs_max_depth:g} m"
        elif cfg.seabed_depth > 0.0 and cfg.seabed_depth - state.z < cfg.fs_min_altitude:
            reason = f"altitude {cfg.seabed_depth - state.z:.1f} m below FS_MIN_ALT {cfg.fs_min_altitude:g} m"
        else:
            if self.active.startswith(("depth", "altitude")):
                self.clear("depth back within the failsafe limits")
            return False
        if self.vehicle.mode is not Mode.SURFACE:
            return self.trigger(reason + ": surface", "surface")
        return False

    def trigger(self, text: str, action: str) -> bool:
        """Failsafe `text` is active: announce it and ask the vehicle for `action` (one of
        FS_ACTIONS). True when the vehicle granted a mode change."""
        self.active = text
        self.condition("failsafe", mavlink.MAV_SEVERITY_CRITICAL, f"failsafe: {text}")
        mode = ACTION_MODES.get(action)
        if mode is not None:
            return self.vehicle.set_mode(mode, text)
        if action == "disarm":
            self.vehicle.disarm(text)
        return False

    def clear(self, text: str) -> None:
        self.active = ""
        self.condition("failsafe", None, text)

    # ---------------------------------------------------------------- watches
    def watch_attitude(self, state: VehicleState, limit: float, speed_d: float, controlled: bool) -> bool:
        """The flight envelope (autopilot/recovery.py): True while the guard recovers attitude
        (beyond `limit`, RCV_PITCH, until level at `speed_d`). A tumble is announced in every mode;
        only controlled modes (armed, not MANUAL) fly the recovery law, then the mode resumes
        from where the vehicle is (`guard.left`)."""
        recovering = self.guard.update(state, limit, speed_d)
        mode = self.vehicle.mode.value
        if self.guard.entered:
            action = (f"recovering attitude, then {mode}" if controlled
                      else f"{mode if self.vehicle.armed else 'disarmed'}: no control")
            self.condition("attitude", mavlink.MAV_SEVERITY_CRITICAL,
                           f"attitude: pitch {math.degrees(state.theta):.0f} deg beyond RCV_PITCH "
                           f"{math.degrees(limit):.0f} deg, {action}")
        elif self.guard.left:
            self.condition("attitude", None, "attitude: level again" + (f", {mode} resumes" if controlled else ""))
        return recovering

    def watch_progress(self, t: float, leg: Leg, controller: Controller, speed_d: float) -> None:
        """Eq (10) holds the virtual target back for a vehicle that falls behind, so a vehicle that
        cannot make headway (a current stronger than it, no thrust left) would stall a mission
        without a word. Every PROGRESS_WINDOW of flight the target's speed along the path is
        compared with U_d (`speed_d`): under PROGRESS_FRACTION of it, the "mission" condition
        (WARNING) says so; it clears when the mission moves again."""
        cs = controller.state
        if self.progress is None or self.progress[2] is not leg:
            self.progress = (t, cs.w, leg)
            return
        t0, w0, _ = self.progress
        if t - t0 < PROGRESS_WINDOW:
            return
        self.progress = (t, cs.w, leg)
        tangent = controller.path.segments[cs.path_index].derivative(cs.w)
        rate = (cs.w - w0) * math.hypot(*tangent) / (t - t0)
        if rate < PROGRESS_FRACTION * speed_d:
            self.condition("mission", mavlink.MAV_SEVERITY_WARNING,
                           f"mission item {leg.seq}: advancing {rate:.2f} m/s along the path, less than "
                           f"{PROGRESS_FRACTION:.0%} of {speed_d:g} m/s: the vehicle cannot make headway")
        else:
            self.mission_moves(leg.seq)

    def mission_moves(self, seq: int | None) -> None:
        """The mission advances again (item `seq`), or ended (None): the "mission" condition clears."""
        if "mission" in self.vehicle.conditions:
            self.condition("mission", None, "mission progressing again" if seq is not None else "mission ended")
