"""Time on the wire and bus load of the CAN contract's frames (worst-case bit stuffing)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import can

from link.can.contract import STATE_FIELDS, CanProfile, encode_actuator, encode_state


@dataclass(frozen=True)
class FrameBits:
    """Bits of one frame on the wire: ``nominal`` at the arbitration bit rate, ``data`` at
    the data bit rate (0 for classic frames and FD frames without bit rate switch)."""

    nominal: int
    data: int

    def seconds(self, nominal_bitrate: float, data_bitrate: float | None = None) -> float:
        """Time on the bus [s] at ``nominal_bitrate`` and ``data_bitrate`` [bit/s]."""
        return self.nominal / nominal_bitrate + self.data / (data_bitrate or nominal_bitrate)


def frame_bits(length: int, *, fd: bool, brs: bool = False, extended: bool = False) -> FrameBits:
    """Worst-case bits of a data frame with ``length`` data bytes, 3-bit intermission included.

    Classic (ISO 11898-1): stuffed region S = 34 + 8n bits (54 + 8n for 29-bit ids: SOF, id,
    RTR/SRR, IDE, r0/r1, DLC, data, CRC-15); worst-case stuffing floor((S - 1) / 4); then 13
    unstuffed bits (CRC delimiter, ACK, ACK delimiter, EOF 7, IFS 3). 8 bytes: 135 bits.

    FD: arbitration A = 17 bits (SOF, id 11, RRS, IDE, FDF, res, BRS; 36 with a 29-bit id),
    then ESI + DLC + data = 5 + 8n, with worst-case dynamic stuffing floor((A + 5 + 8n - 1)/4)
    of which floor((A - 1)/4) fall in the arbitration phase; then stuff count 4 + CRC
    (17 bits up to 16 bytes, 21 above) + fixed stuff bits (6 resp. 7) + CRC delimiter, all in
    the data phase; then ACK, ACK delimiter, EOF 7, IFS 3 = 12 bits at the nominal rate.
    With ``brs`` the data phase runs at the data bit rate, else everything is nominal.
    64 bytes: 33 nominal + 679 data bits.
    """
    if fd:
        if length not in (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64):
            raise ValueError(f"{length} bytes is not a CAN FD frame length")
        arbitration = 36 if extended else 17
        stuffed = arbitration + 5 + 8 * length
        stuff_total = (stuffed - 1) // 4
        stuff_arbitration = (arbitration - 1) // 4
        crc = 17 if length <= 16 else 21
        fixed_stuff = 6 if crc == 17 else 7
        nominal = arbitration + stuff_arbitration + 12
        data = 5 + 8 * length + (stuff_total - stuff_arbitration) + 4 + crc + fixed_stuff + 1
        return FrameBits(nominal, data) if brs else FrameBits(nominal + data, 0)
    if not 0 <= length <= 8:
        raise ValueError(f"{length} bytes is not a classic CAN frame length")
    stuffed = (54 if extended else 34) + 8 * length
    return FrameBits(stuffed + (stuffed - 1) // 4 + 13, 0)


def message_bits(msg: can.Message) -> FrameBits:
    """:func:`frame_bits` of a python-can message (its length, FD, BRS and id format)."""
    return frame_bits(
        len(msg.data),
        fd=bool(msg.is_fd),
        brs=bool(msg.is_fd and msg.bitrate_switch),
        extended=bool(msg.is_extended_id),
    )


def bus_load(
    messages: Iterable[can.Message],
    period: float,
    nominal_bitrate: float = 1_000_000,
    data_bitrate: float | None = None,
) -> float:
    """Fraction of bus time [0..] used by ``messages`` sent once every ``period`` seconds.

    ``data_bitrate`` None means the data phase runs at the nominal rate.
    """
    busy = sum(message_bits(m).seconds(nominal_bitrate, data_bitrate) for m in messages)
    return busy / period


def step_bus_load(
    profile: CanProfile,
    rate_hz: float = 50.0,
    nominal_bitrate: float = 1_000_000,
    data_bitrate: float | None = None,
) -> float:
    """Bus load of one NavigationState plus one ActuatorCommand per control step at
    ``rate_hz`` [Hz] (status frames at 1 Hz are negligible and not included)."""
    frames = encode_state(profile, 0, 0.0, [0.0] * len(STATE_FIELDS))
    frames += encode_actuator(profile, 0, 0.0, 0.0, 0.0, 0.0)
    return bus_load(frames, 1.0 / rate_hz, nominal_bitrate, data_bitrate)
