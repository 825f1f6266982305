"""Behaviour of the CAN contract (link/can/auv.dbc, link/can/contract.py, decoder.py, busload.py), without any bus."""

from __future__ import annotations

import math
import random
import struct

import can
import cantools
import pytest

from link.can import busload
from link.can import contract as cc
from link.can.contract import (
    ActuatorFrame,
    LockstepFrame,
    StateFrame,
    StatusFrame,
    encode_actuator,
    encode_lockstep,
    encode_state,
    encode_status,
)
from link.can.decoder import Decoder


def f32(value: float) -> float:
    """``value`` rounded to IEEE float32, the precision the contract promises."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


STATE = (1234.5678, -987.654321, 42.123456, 0.1234567, -3.0987654, 1.5, -0.25, 0.0625, 1e-7, -2.5e-3)


def feed_all(decoder: Decoder, messages: list[can.Message]) -> list[object]:
    """Frames ``decoder`` returns while fed ``messages`` (None results dropped)."""
    return [f for f in map(decoder.feed, messages) if f is not None]


# ------------------------------------------------------------------------ DBC contract


def test_dbc_loads_strictly_and_lists_every_frame_with_its_format() -> None:
    db = cantools.database.load_file(str(cc.DBC_PATH), strict=True)
    layout = {m.name: (m.frame_id, m.length, m.is_fd) for m in db.messages}
    assert layout == {
        "LockstepControl": (0x080, 8, False),
        "ActuatorCommand": (0x100, 32, True),
        "ActuatorCommandClassic": (0x101, 8, False),
        "NavigationState": (0x110, 64, True),
        "NavigationStateClassic": (0x111, 8, False),
        "AutopilotStatus": (0x701, 8, False),
        "PlantStatus": (0x702, 8, False),
    }
    assert not any(m.is_extended_frame for m in db.messages)


def test_every_physical_signal_has_a_unit_a_range_and_a_comment() -> None:
    for message in cc.database().messages:
        assert message.comment, message.name
        for signal in message.signals:
            assert signal.comment, f"{message.name}.{signal.name} has no comment"
            assert signal.minimum is not None and signal.maximum is not None
            if signal.is_float:
                assert signal.unit, f"{message.name}.{signal.name} has no unit"


def test_physical_values_are_float32_except_fd_sample_time_float64() -> None:
    for name in ("ActuatorCommand", "NavigationState"):
        message = cc.dbc_message(name)
        assert message.get_signal_by_name("t").length == 64
        for signal in message.signals:
            if signal.is_float and signal.name != "t":
                assert signal.length == 32
    for name in ("ActuatorCommandClassic", "NavigationStateClassic"):
        assert all(s.length == 32 for s in cc.dbc_message(name).signals if s.is_float)


def dbc_value_tables() -> dict[tuple[int, str], dict[str, int]]:
    """The VAL_ lines of the DBC file read as text (not through cantools): {(id, signal): {label: value}}."""
    tables = {}
    for line in cc.DBC_PATH.read_text().splitlines():
        if line.startswith("VAL_ "):
            _, frame, signal, *rest = line.rstrip(" ;").split(" ")
            pairs = zip(rest[0::2], rest[1::2])
            tables[int(frame), signal] = {label.strip('"'): int(value) for value, label in pairs}
    return tables


def test_the_enums_are_the_dbc_value_tables_value_by_value() -> None:
    tables = dbc_value_tables()
    expected = {
        cc.ActuatorFlags: [(0x100, "flags"), (0x101, "flags")],
        cc.NodeMode: [(0x701, "mode"), (0x702, "mode")],
        cc.Fault: [(0x701, "faults"), (0x702, "faults")],
        cc.LockstepCommand: [(0x080, "command")],
    }
    for enum_type, places in expected.items():
        for place in places:
            assert {m.name: m.value for m in enum_type} == tables[place], (enum_type, place)
    for place in [(0x701, "node_id"), (0x702, "node_id")]:
        assert {m.name.lower(): m.value for m in cc.NodeId} == tables[place]
    assert dict(cc.STATUS_MESSAGE) == {cc.NodeId.AUTOPILOT: "AutopilotStatus", cc.NodeId.PLANT: "PlantStatus"}


def test_values_no_node_sends_are_not_in_the_contract() -> None:
    """INIT, READY and STOPPED modes, the STEP_GAP and OVERRUN faults and the lockstep RESET were
    never sent: they left the DBC, and a status frame can carry only the modes a node reports."""
    assert [m.name for m in cc.NodeMode] == ["RUNNING", "FAULT"]
    assert not {"STEP_GAP", "OVERRUN"} & {m.name for m in cc.Fault}
    assert [m.name for m in cc.LockstepCommand] == ["READY", "END"]
    mode = cc.signal_limits("PlantStatus")["mode"]
    assert (mode.low, mode.high) == (min(cc.NodeMode), max(cc.NodeMode))
    with pytest.raises(ValueError, match="mode = 4 is outside"):
        encode_status("fd", cc.NodeId.PLANT, 4)


# -------------------------------------------------------------------------- encoding


def test_fd_profile_sends_one_fd_frame_per_snapshot_with_bit_rate_switch() -> None:
    (state,) = encode_state("fd", 1, 0.02, STATE)
    (command,) = encode_actuator("fd", 1, 0.02, 1.0, 2.0, 3.0)
    assert (state.arbitration_id, len(state.data), state.dlc) == (0x110, 64, 64)
    assert (command.arbitration_id, len(command.data), command.dlc) == (0x100, 32, 32)
    for msg in (state, command):
        assert msg.is_fd and msg.bitrate_switch and not msg.is_extended_id


def test_classic_profile_splits_snapshots_into_8_byte_parts_carrying_the_counter() -> None:
    counter = 0x12_345678
    state = encode_state("classic", counter, 0.02, STATE)
    command = encode_actuator("classic", counter, 0.02, 1.0, 2.0, 3.0, flags=1)
    assert len(state) == 12 and len(command) == 5
    for parts, name in ((state, "NavigationStateClassic"), (command, "ActuatorCommandClassic")):
        message = cc.dbc_message(name)
        for index, msg in enumerate(parts):
            assert not msg.is_fd and len(msg.data) == 8 and msg.arbitration_id == message.frame_id
            decoded = message.decode(msg.data, decode_choices=False)
            assert decoded["part"] == index
            assert decoded["counter_lo"] == counter & 0xFFFFFF
        assert message.decode(parts[0].data, decode_choices=False)["counter_hi"] == 0x12


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_encoding_a_non_finite_value_raises_value_error_naming_the_signal(bad: float) -> None:
    for profile in cc.CAN_PROFILES:
        with pytest.raises(ValueError, match=r"tau_q is .*non-finite"):
            encode_actuator(profile, 0, 0.0, 1.0, bad, 0.0)
        with pytest.raises(ValueError, match=r"\.t is"):
            encode_actuator(profile, 0, bad, 1.0, 1.0, 0.0)
        for index, name in enumerate(cc.STATE_FIELDS):
            values = list(STATE)
            values[index] = bad
            with pytest.raises(ValueError, match=rf"\.{name} is"):
                encode_state(profile, 0, 0.0, values)


def test_encoding_rejects_out_of_range_values_counters_and_wrong_value_counts() -> None:
    with pytest.raises(ValueError, match=r"tau_u = 2000000.0 N is outside the DBC range"):
        encode_actuator("fd", 0, 0.0, 2e6, 0.0, 0.0)
    with pytest.raises(ValueError, match="counter must be an int"):
        encode_state("fd", 2**32, 0.0, STATE)
    with pytest.raises(ValueError, match="counter must be an int"):
        encode_state("classic", -1, 0.0, STATE)
    with pytest.raises(ValueError, match="expected 10 values"):
        encode_state("fd", 0, 0.0, STATE[:9])
    with pytest.raises(ValueError, match="flags"):
        encode_actuator("fd", 0, 0.0, 0.0, 0.0, 0.0, flags=256)
    with pytest.raises(ValueError, match="profile must be one of"):
        encode_state("can2", 0, 0.0, STATE)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown node_id"):
        encode_status("fd", 9, 0)


# ------------------------------------------------------------------------ round trips


@pytest.mark.parametrize("profile", cc.CAN_PROFILES)
@pytest.mark.parametrize("counter", [0, 1, 0xFFFFFF, 0x1000000, 2**32 - 1])
def test_actuator_round_trip_is_exact_up_to_float32_and_keeps_the_counter(profile: cc.CanProfile, counter: int) -> None:
    t = 12345.678901
    frames = feed_all(Decoder(profile), encode_actuator(profile, counter, t, 123.456, -7.89, 1e-3, 5))
    t_sent = t if profile == "fd" else f32(t)
    assert frames == [ActuatorFrame(counter, t_sent, f32(123.456), f32(-7.89), f32(1e-3), 5)]


@pytest.mark.parametrize("profile", cc.CAN_PROFILES)
@pytest.mark.parametrize("counter", [0, 77, 0xFFFFFF, 0x1000000, 2**32 - 1])
def test_state_round_trip_is_exact_up_to_float32_and_keeps_the_counter(profile: cc.CanProfile, counter: int) -> None:
    t = 0.02 * 9999
    frames = feed_all(Decoder(profile), encode_state(profile, counter, t, STATE))
    t_sent = t if profile == "fd" else f32(t)
    assert frames == [StateFrame(counter, t_sent, tuple(map(f32, STATE)))]
    assert frames[0].as_dict()["psi"] == f32(STATE[4])  # type: ignore[attr-defined]


def test_both_profiles_deliver_identical_state_values() -> None:
    (fd,) = feed_all(Decoder("fd"), encode_state("fd", 3, 0.06, STATE))
    (classic,) = feed_all(Decoder("classic"), encode_state("classic", 3, 0.06, STATE))
    assert fd.values == classic.values  # type: ignore[attr-defined]


@pytest.mark.parametrize("profile", cc.CAN_PROFILES)
def test_status_and_lockstep_frames_round_trip_in_both_profiles(profile: cc.CanProfile) -> None:
    decoder = Decoder(profile)
    fault = int(cc.Fault.RX_TIMEOUT | cc.Fault.TX_FAILED)
    status = encode_status(profile, cc.NodeId.PLANT, cc.NodeMode.RUNNING, fault, 2**32 + 5)
    lockstep = encode_lockstep(profile, 41, cc.LockstepCommand.END, 0.02)
    assert feed_all(decoder, status + lockstep) == [
        StatusFrame(node_id=2, mode=2, faults=fault, rejected=5),
        LockstepFrame(step=41, command=2, period=pytest.approx(0.02, abs=1e-9)),
    ]
    assert not status[0].is_fd and not lockstep[0].is_fd


def test_a_repeated_snapshot_decodes_again_with_the_same_counter() -> None:
    decoder = Decoder("classic")
    parts = encode_state("classic", 9, 0.18, STATE)
    first, second = feed_all(decoder, parts), feed_all(decoder, parts)
    assert first == second and first[0].counter == 9  # type: ignore[attr-defined]


# ------------------------------------------------------------------------- rejections


def assert_rejected_once(decoder: Decoder, msg: can.Message, reason: str) -> None:
    """``msg`` yields no frame, is counted under ``reason`` and nothing else."""
    before = dict(decoder.rejected)
    assert decoder.feed(msg) is None
    assert decoder.last_rejection == reason
    assert decoder.last_rejection_detail
    before[reason] += 1
    assert decoder.rejected == before


def test_garbage_truncated_and_foreign_frames_are_rejected_and_counted() -> None:
    decoder = Decoder("fd")
    (good,) = encode_state("fd", 5, 0.1, STATE)

    def variant(**changes: object) -> can.Message:
        fields = dict(
            arbitration_id=good.arbitration_id,
            is_extended_id=False,
            is_fd=True,
            bitrate_switch=True,
            data=good.data,
        )
        fields.update(changes)
        return can.Message(**fields)  # type: ignore[arg-type]

    assert_rejected_once(decoder, variant(data=b"\xff" * 64), "non_finite")
    assert_rejected_once(decoder, variant(data=good.data[:48]), "length")
    assert_rejected_once(decoder, variant(data=good.data[:63]), "length")
    assert_rejected_once(decoder, variant(arbitration_id=0x123), "unknown_id")
    assert_rejected_once(decoder, variant(is_extended_id=True), "unknown_id")
    assert_rejected_once(decoder, variant(is_fd=False, bitrate_switch=False, data=good.data[:8]), "fd_flag")
    assert_rejected_once(decoder, encode_state("classic", 5, 0.1, STATE)[0], "wrong_profile")
    assert_rejected_once(decoder, variant(is_remote_frame=True, is_fd=False, data=b""), "not_data_frame")
    assert_rejected_once(decoder, variant(is_error_frame=True), "not_data_frame")
    assert decoder.rejected_total == 9
    assert decoder.feed(None) is None and decoder.rejected_total == 9  # a recv() timeout
    assert decoder.feed(good) == StateFrame(5, 0.1, tuple(map(f32, STATE)))


@pytest.mark.parametrize("pattern", [b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\x00\x00\x80\xff"])
def test_nan_and_inf_payload_bits_are_rejected_in_both_profiles(pattern: bytes) -> None:
    (fd,) = encode_state("fd", 1, 0.0, STATE)
    data = bytearray(fd.data)
    data[20:24] = pattern  # signal y (bits 160..191)
    fd.data = data
    assert_rejected_once(Decoder("fd"), fd, "non_finite")
    part = encode_state("classic", 1, 0.0, STATE)[3]  # part 3 = y
    data = bytearray(part.data)
    data[4:8] = pattern
    part.data = data
    assert_rejected_once(Decoder("classic"), part, "non_finite")


def test_out_of_range_payload_and_unknown_part_and_wrong_node_are_rejected() -> None:
    decoder = Decoder("classic")
    part = encode_actuator("classic", 1, 0.0, 0.0, 0.0, 0.0)[2]  # tau_u
    part.data = bytearray(part.data[:4]) + struct.pack("<f", 5e6)
    assert_rejected_once(decoder, part, "out_of_range")
    unknown = encode_state("classic", 1, 0.0, STATE)[0]
    unknown.data = bytearray([12]) + unknown.data[1:]
    assert_rejected_once(decoder, unknown, "decode_error")
    (status,) = encode_status("classic", cc.NodeId.PLANT, cc.NodeMode.RUNNING)
    status.arbitration_id = cc.frame_id("AutopilotStatus")  # says autopilot, carries node 2
    assert_rejected_once(decoder, status, "inconsistent")


def test_classic_parts_of_different_counters_are_never_combined() -> None:
    decoder = Decoder("classic")
    old = encode_state("classic", 100, 2.0, STATE)
    new = encode_state("classic", 101, 2.02, [v + 1 for v in STATE])
    assert feed_all(decoder, old[:7]) == []
    frames = feed_all(decoder, new)
    assert decoder.rejected["mixed_counter"] == 1
    assert frames == [StateFrame(101, f32(2.02), tuple(f32(v + 1) for v in STATE))]
    interleaved = [m for pair in zip(old, new) for m in pair]
    assert feed_all(decoder, interleaved) == []
    assert decoder.rejected["mixed_counter"] == 1 + len(interleaved) - 1


def test_a_snapshot_missing_a_part_is_dropped_when_the_next_one_starts() -> None:
    decoder = Decoder("classic")
    k = encode_actuator("classic", 7, 0.14, 1.0, 2.0, 3.0)
    k1 = encode_actuator("classic", 8, 0.16, 4.0, 5.0, 6.0)
    frames = feed_all(decoder, k[:2] + k[3:] + k1)  # part 2 (tau_u) of step 7 lost
    assert [f.counter for f in frames] == [8]  # type: ignore[attr-defined]
    assert decoder.rejected["mixed_counter"] == 1


def test_a_restarted_snapshot_replaces_its_pending_parts() -> None:
    decoder = Decoder("classic")
    first = encode_state("classic", 4, 0.08, STATE)
    second = encode_state("classic", 4, 0.08, [0.5] * 10)  # same counter, other data
    frames = feed_all(decoder, first[:6] + second)
    assert decoder.rejected["duplicate_part"] == 1
    assert frames == [StateFrame(4, f32(0.08), (0.5,) * 10)]


def test_random_frames_never_raise_from_the_decoder() -> None:
    rng = random.Random(1234)
    ids = [m.frame_id for m in cc.database().messages] + [0x0, 0x7FF, 0x1FFFFFFF]
    for profile in cc.CAN_PROFILES:
        decoder = Decoder(profile)
        for _ in range(1500):
            is_fd = rng.random() < 0.5
            length = rng.choice([0, 1, 7, 8, 12, 32, 48, 64] if is_fd else range(9))
            msg = can.Message(
                arbitration_id=rng.choice(ids) & (0x1FFFFFFF if rng.random() < 0.1 else 0x7FF),
                is_extended_id=rng.random() < 0.1,
                is_fd=is_fd,
                data=rng.randbytes(length),
            )
            decoder.feed(msg)
        assert decoder.rejected_total > 1000
        assert decoder.rejected["unknown_id"] > 0 and decoder.rejected["length"] > 0


# ------------------------------------------------------------------------------ bus load


def test_frame_bit_counts_follow_the_documented_worst_case_formula() -> None:
    assert busload.frame_bits(8, fd=False) == busload.FrameBits(135, 0)
    assert busload.frame_bits(0, fd=False) == busload.FrameBits(34 + 8 + 13, 0)
    assert busload.frame_bits(8, fd=False, extended=True).nominal == 54 + 64 + 29 + 13
    assert busload.frame_bits(64, fd=True, brs=True) == busload.FrameBits(33, 679)
    assert busload.frame_bits(64, fd=True).nominal == 33 + 679
    assert busload.frame_bits(32, fd=True, brs=True) == busload.FrameBits(33, 359)
    with pytest.raises(ValueError, match="not a CAN FD frame length"):
        busload.frame_bits(33, fd=True)


def test_bus_load_at_1_mbit_per_s_and_50_hz() -> None:
    classic = busload.step_bus_load("classic", 50.0, 1_000_000)
    assert classic == pytest.approx(17 * 135e-6 * 50)
    fd_same_rate = busload.step_bus_load("fd", 50.0, 1_000_000)
    assert fd_same_rate == pytest.approx((33 + 679 + 33 + 359) * 1e-6 * 50)
    fd_brs = busload.step_bus_load("fd", 50.0, 1_000_000, 5_000_000)
    assert fd_brs == pytest.approx((33 + 33 + (679 + 359) / 5) * 1e-6 * 50)
    assert fd_brs < fd_same_rate < classic < 0.2


@pytest.mark.parametrize("profile", cc.CAN_PROFILES)
def test_clamped_forces_are_inside_the_dbc_range_and_always_encodable(profile) -> None:
    forces, changed = cc.clamp_actuator(profile, 12.5, math.nan, 1e7)
    assert forces == (12.5, 0.0, 1e6) and changed == ("tau_q", "tau_r")
    assert cc.clamp_actuator(profile, -1e7, math.inf, -3.0) == ((-1e6, 0.0, -3.0), ("tau_u", "tau_q"))
    assert cc.clamp_actuator(profile, 1.0, 2.0, 3.0) == ((1.0, 2.0, 3.0), ())
    with pytest.raises(ValueError, match="outside the DBC range"):
        cc.encode_actuator(profile, 7, 0.14, 0.0, 0.0, 1e7)  # the contract itself stays strict
    decoder = Decoder(profile)
    frame = None
    for msg in cc.encode_actuator(profile, 7, 0.14, *forces):
        frame = decoder.feed(msg)
    assert (frame.tau_u, frame.tau_q, frame.tau_r) == (12.5, 0.0, 1e6)
    assert cc.actuator_ranges(profile)["tau_r"] == (-1e6, 1e6)



def test_snapshots_encode_to_the_bytes_of_cantools_strict_encoding() -> None:
    """The snapshot path skips cantools' own strict re-check (issue 15: half the encoding time)
    because every value was checked against the DBC already: the bytes are those strict gives,
    and what strict refuses is still refused."""
    rng = random.Random(15)
    db = cantools.database.load_file(str(cc.DBC_PATH), strict=True)
    state, command = db.get_message_by_name("NavigationState"), db.get_message_by_name("ActuatorCommand")

    def within(message, name: str) -> float:
        signal = message.get_signal_by_name(name)
        return rng.uniform(signal.minimum, signal.maximum)

    for _ in range(50):
        counter, t = rng.randrange(0, 2**32), within(state, "t")
        values = [within(state, n) for n in cc.STATE_FIELDS]
        forces = [within(command, n) for n in cc.ACTUATOR_FIELDS]
        flags = rng.randrange(0, 8)
        (state_frame,) = cc.encode_state("fd", counter, t, values)
        (command_frame,) = cc.encode_actuator("fd", counter, t, *forces, flags=flags)
        assert bytes(state_frame.data) == state.encode(
            {"counter": counter, "t": t, **dict(zip(cc.STATE_FIELDS, values))}, padding=False, strict=True)
        assert bytes(command_frame.data) == command.encode(
            {"counter": counter, "t": t, **dict(zip(cc.ACTUATOR_FIELDS, forces)), "flags": flags},
            padding=False, strict=True)
    beyond = command.get_signal_by_name("tau_u").maximum * 1.01
    with pytest.raises(ValueError, match="outside the DBC range"):
        cc.encode_actuator("fd", 1, 0.0, beyond, 0.0, 0.0)


def test_classic_parts_encode_to_the_bytes_of_cantools_strict_encoding() -> None:
    """Classic parts skip cantools' scaling too (all their signals have scale 1, offset 0; the part
    index is given as a number, not as its VAL_ label): each part's bytes are those strict gives."""
    counter, t = 0x12_345678, 12.5
    sent = {
        "NavigationStateClassic": (encode_state("classic", counter, t, STATE), dict(zip(cc.STATE_FIELDS, STATE))),
        "ActuatorCommandClassic": (encode_actuator("classic", counter, t, 1.0, -2.0, 3.0, flags=5),
                                   {"tau_u": 1.0, "tau_q": -2.0, "tau_r": 3.0, "flags": 5}),
    }
    for name, (parts, values) in sent.items():
        message = cc.database().get_message_by_name(name)
        values = {**values, "t": t, "counter_hi": counter >> 24}
        assert len(parts) == len(cc.classic_parts(name))
        for index, (part, payload) in enumerate(zip(parts, cc.classic_parts(name))):
            signals = {"part": index, "counter_lo": counter & 0xFFFFFF, **{k: values[k] for k in payload}}
            assert bytes(part.data) == message.encode(signals, padding=False, strict=True), (name, index)
