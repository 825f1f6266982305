"""FlightState, sans-IO (autopilot/mavlink/flight.py): the one owner of armed, mode and mission
progress, without sockets or clocks (docs/mavlink-clients.md R2.4, R3, R6)."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from autopilot.mavlink.events import (
    ArmedChanged,
    CurrentItemSet,
    MissionStart,
    ModeChanged,
    Outbox,
    Refused,
)
from autopilot.mavlink.flight import DISARM_MODE, MISSION_END_MODE, FlightState
from autopilot.mavlink.telemetry import TelemetrySnapshot
from autopilot.mission import Mission, MissionItem, MissionStore
from autopilot.mission_protocol import ACTIVE, COMPLETE, NOT_STARTED, PAUSED, MissionProtocol
from autopilot.modes import Identity, Mode
from link.wire import VehicleState
from tests.support.home import HOME

READY = TelemetrySnapshot(0.0, VehicleState(*[0.0] * 10))
NOT_READY = dataclasses.replace(READY, prearm_ok=False, prearm_reason="depth sensor")
HEARTBEAT, MISSION_CURRENT = mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_MISSION_CURRENT


def waypoint(seq: int, north_e7: int) -> MissionItem:
    return MissionItem.from_mavlink(mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0.0, 2.0, 0.0, 0.0, 430_000_000 + north_e7, 50_000_000, -10.0, 0))


def mission(count: int) -> Mission:
    """Home (item 0) and `count` waypoints: items 1..count are flown under ardusub."""
    return Mission(tuple(waypoint(seq, 1000 * seq) for seq in range(count + 1)) if count else ())


def flight_state(identity: Identity = Identity.ARDUSUB, waypoints: int = 3) -> FlightState:
    missions = MissionProtocol(MissionStore(None), home=HOME, home_is_item0=identity.home_is_item0)
    missions.store.replace(mission(waypoints))
    missions.current = missions.mission.flown_seqs(identity.home_is_item0)[0] if waypoints else 0
    return FlightState(identity, missions, Outbox())


def test_arming_needs_the_loops_checks_unless_forced() -> None:
    flight = flight_state()
    for snapshot, reason in ((None, "no navigation data"), (NOT_READY, "depth sensor"),
                             (dataclasses.replace(READY, failsafe="gcs lost"), r"failsafe active \(gcs lost\)")):
        with pytest.raises(Refused, match=reason):
            flight.arm(snapshot)
        assert not flight.armed and flight.outbox.events == []
    flight.arm(NOT_READY, force=True)
    assert flight.armed and flight.outbox.events == [ArmedChanged(True)]
    assert HEARTBEAT in flight.outbox.urgent and (mavlink.MAV_SEVERITY_INFO, "armed") in flight.outbox.texts


def test_auto_under_ardusub_needs_arming_and_a_mission_and_starts_at_the_current_item() -> None:
    flight = flight_state()
    with pytest.raises(Refused, match="arm first"):
        flight.request_mode(Mode.AUTO)
    flight.arm(READY)
    flight.missions.set_current(2)
    flight.request_mode(Mode.AUTO)
    assert flight.mode is Mode.AUTO and flight.missions.progress == ACTIVE
    assert flight.outbox.take_events()[1:] == [ModeChanged(Mode.AUTO, Mode.MANUAL), MissionStart(2, 3)]
    empty = flight_state(waypoints=0)
    empty.arm(READY)
    with pytest.raises(Refused, match="no mission to fly"):
        empty.request_mode(Mode.AUTO)


def test_generic_identity_enters_auto_disarmed_and_flies_item_zero() -> None:
    flight = flight_state(Identity.GENERIC)
    flight.request_mode(Mode.AUTO)
    assert (flight.armed, flight.mode) == (False, Mode.AUTO)
    assert MissionStart(0, 3) in flight.outbox.events


def test_disarming_leaves_auto_and_clears_the_progress() -> None:
    flight = flight_state()
    flight.arm(READY)
    flight.start_mission(3, 0)
    flight.outbox.take_events()
    flight.disarm()
    assert (flight.armed, flight.mode) == (False, DISARM_MODE)
    assert (flight.missions.progress, flight.missions.current) == (NOT_STARTED, 1)
    assert flight.outbox.take_events() == [ArmedChanged(False), ModeChanged(DISARM_MODE, Mode.AUTO)]
    assert list(flight.outbox.urgent) == [HEARTBEAT, MISSION_CURRENT]


def test_leaving_auto_pauses_and_a_finished_mission_restarts_from_its_start() -> None:
    flight = flight_state()
    flight.arm(READY)
    flight.start_mission(2, 0)
    flight.request_mode(Mode.POSHOLD)
    assert flight.missions.progress == PAUSED and not flight.missions.in_mission_mode
    flight.request_mode(Mode.AUTO)
    flight.mission_finished()
    assert (flight.mode, flight.missions.progress) == (MISSION_END_MODE, COMPLETE)
    flight.outbox.take_events()
    flight.request_mode(Mode.AUTO)
    assert flight.outbox.events[-1] == MissionStart(1, 3)


def test_mission_start_and_jumps_outside_the_mission_are_refused() -> None:
    flight = flight_state()
    flight.arm(READY)
    with pytest.raises(Refused, match="not within the mission"):
        flight.start_mission(2, 9)
    home_only = flight_state()
    home_only.missions.store.replace(Mission((waypoint(0, 0),)))
    with pytest.raises(Refused, match="hold nothing to fly"):
        home_only.start_mission(0, 0)
    with pytest.raises(Refused, match="does not exist"):
        flight.jump_to(4)
    flight.jump_to(3, reset=True)
    assert flight.outbox.events[-1] == CurrentItemSet(3) and flight.missions.current == 3


def test_a_mission_replaced_in_auto_goes_to_the_end_mode_and_says_so() -> None:
    flight = flight_state()
    flight.arm(READY)
    flight.start_mission(1, 0)
    flight.missions.store.replace(mission(0))
    flight.mission_replaced()
    assert flight.mode is MISSION_END_MODE
    assert any("mission replaced in AUTO" in text for _, text in flight.outbox.texts)


# --------------------------------------------------------------------------- the invariants

Op = tuple[Any, ...]
OPS = st.one_of(
    st.tuples(st.just("arm"), st.booleans(), st.sampled_from([None, READY, NOT_READY])),
    st.tuples(st.just("disarm")),
    st.tuples(st.just("mode"), st.sampled_from(list(Mode))),
    st.tuples(st.just("start"), st.integers(0, 5), st.integers(0, 5)),
    st.tuples(st.just("jump"), st.integers(0, 5), st.booleans()),
    st.tuples(st.just("current"), st.integers(0, 5)),
    st.tuples(st.just("finished")),
    st.tuples(st.just("replace"), st.integers(0, 3)),
)


def apply(flight: FlightState, op: Op) -> None:
    kind, *args = op
    if kind == "arm":
        flight.arm(args[1], force=args[0])
    elif kind == "disarm":
        flight.disarm()
    elif kind == "mode":
        flight.request_mode(args[0])
    elif kind == "start":
        flight.start_mission(*args)
    elif kind == "jump":
        flight.jump_to(*args)
    elif kind == "current":
        flight.set_current_item(args[0])
    elif kind == "finished":
        flight.mission_finished()
    else:  # the mission protocol replaced the mission (an upload or a clear)
        flight.missions.store.replace(mission(args[0]))
        flight.mission_replaced()


def state_of(flight: FlightState) -> tuple[Any, ...]:
    return flight.armed, flight.mode, flight.missions.progress, flight.missions.current


def check_invariants(flight: FlightState, before: tuple[Any, ...], events: list[Any]) -> None:
    armed, mode = flight.armed, flight.mode
    if flight.identity is Identity.ARDUSUB:
        assert not (mode is Mode.AUTO and not armed), "AUTO reported while disarmed under ardusub"
    assert mode is not Mode.AUTO or flight.missions.has_flown_items(), "AUTO without a mission to fly"
    assert flight.missions.in_mission_mode == (mode is Mode.AUTO)
    assert flight.missions.progress != ACTIVE or mode is Mode.AUTO, "an active mission outside AUTO"
    # the events say exactly what changed, in order
    was_armed, was_mode = before[0], before[1]
    for event in events:
        if isinstance(event, ArmedChanged):
            assert event.armed != was_armed
            was_armed = event.armed
        elif isinstance(event, ModeChanged):
            assert event.previous is was_mode and event.mode is not was_mode
            was_mode = event.mode
    assert (was_armed, was_mode) == (armed, mode)
    if ModeChanged(Mode.AUTO, before[1]) in events:
        assert any(isinstance(e, MissionStart) for e in events), "AUTO entered without a MissionStart"


@settings(max_examples=80, deadline=None)
@given(identity=st.sampled_from(list(Identity)), ops=st.lists(OPS, max_size=25))
def test_any_sequence_of_requests_keeps_the_flight_invariants(identity: Identity, ops: list[Op]) -> None:
    """Arm (forced or not, ready or not), disarm, any mode, mission starts, jumps and the loop's
    mission events in any order: AUTO only with a mission (and armed under ardusub), never
    armed unforced while the loop's checks fail, a refusal changes nothing, and the events
    report every change of armed and mode."""
    flight = flight_state(identity)
    for op in ops:
        before = state_of(flight)
        try:
            apply(flight, op)
        except Refused:
            assert state_of(flight) == before, f"{op} was refused but changed the state"
            assert flight.outbox.events == []
            continue
        if op[0] == "arm" and not op[1] and op[2] is not READY:
            assert before[0], "armed without force while the loop's checks fail"
        check_invariants(flight, before, flight.outbox.take_events())
