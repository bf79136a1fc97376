"""CAN bus load of the per-cycle frame set, checked against frames built bit by bit."""

from __future__ import annotations

import random

import pytest

from drivers import can_protocol as cp
from drivers.can_busload import bus_load, classic_frame_bits, fd_frame_time_s
from drivers.messages import Command, Feedback, StatusReport


def _crc15(bits: list[int]) -> list[int]:
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return [(crc >> (14 - k)) & 1 for k in range(15)]


def _wire_bits(can_id: int, data: bytes) -> int:
    """Bit times of a classic 11-bit-id data frame on the wire, stuffed, interframe space included
    (ISO 11898-1: a stuff bit after five equal bits from SOF to the end of the CRC)."""
    head = [0] + [(can_id >> (10 - k)) & 1 for k in range(11)] + [0, 0, 0]   # SOF, id, RTR, IDE, r0
    head += [(len(data) >> (3 - k)) & 1 for k in range(4)]
    for byte in data:
        head += [(byte >> (7 - k)) & 1 for k in range(8)]
    head += _crc15(head)
    stuffed, run, last = 0, 0, None
    for b in head:
        if b == last:
            run += 1
        else:
            run, last = 1, b
        if run == 5:
            stuffed += 1
            last, run = 1 - b, 1   # the stuff bit starts a new run
    return len(head) + stuffed + 1 + 2 + 7 + 3   # CRC delimiter, ACK slot + delimiter, EOF, IFS


def test_worst_case_formula_bounds_real_frames() -> None:
    rng = random.Random(1)
    worst_seen = {n: 0 for n in range(9)}
    patterns = [b"\x00", b"\xff", b"\x0f", b"\xf0", b"\x78", b"\x3c", b"\x1e"]
    for n in range(9):
        for trial in range(400):
            data = bytes(rng.randrange(256) for _ in range(n)) if trial % 2 else rng.choice(patterns) * n
            bits = _wire_bits(rng.choice([0, 0x7FF, rng.randrange(0x800)]), data)
            assert bits <= classic_frame_bits(n)
            worst_seen[n] = max(worst_seen[n], bits)
        # the bound is not loose: real frames come within a few stuff bits of it
        assert worst_seen[n] >= classic_frame_bits(n) - 8
    assert classic_frame_bits(8) == 135 and classic_frame_bits(0) == 55   # the textbook numbers
    assert classic_frame_bits(8, extended=True) == 160


def _cycles(n_cycles: int, fd: bool) -> list[list[tuple[int, bytes]]]:
    """The frames the encoders emit in each of ``n_cycles`` 1 ms cycles (heartbeat every 10th)."""
    rng = random.Random(2)
    out = []
    for seq in range(n_cycles):
        cyc = cp.encode_command(Command(seq & 0xFF, True, [rng.randrange(4096) for _ in range(6)]), fd)
        cyc += cp.encode_feedback(Feedback(seq & 0xFF, 1, [rng.randrange(65536) for _ in range(6)],
                                           [rng.randrange(65536) for _ in range(6)]), fd)
        if seq % 10 == 0:
            cyc.append(cp.encode_status(StatusReport(seq // 10)))
        out.append(cyc)
    return out


def _frames_of_cycles(n_cycles: int, fd: bool) -> list[tuple[int, bytes]]:
    return [f for cyc in _cycles(n_cycles, fd) for f in cyc]


def test_classic_can_1mbit_carries_the_cycle_at_most_60_percent() -> None:
    n = 400   # a multiple of the 4-cycle pressure schedule and the 10-cycle heartbeat
    frames = _frames_of_cycles(n, fd=False)
    worst = sum(classic_frame_bits(len(d)) for _, d in frames) / (n * 1e-3) / 1e6
    real = sum(_wire_bits(i, d) for i, d in frames) / (n * 1e-3) / 1e6
    load = bus_load(bitrate=1e6, cycle_hz=1000.0)
    assert load.load == pytest.approx(worst, rel=1e-12)   # the schedule is what the encoders emit
    assert real <= worst <= 0.60
    assert load.load == pytest.approx(0.566, abs=1e-3)
    # the busiest cycle (commands, feedback, a pressure frame and the heartbeat) still fits in 1 ms
    assert max(sum(classic_frame_bits(len(d)) for _, d in cyc) for cyc in _cycles(40, fd=False)) == 750


def test_fd_option_load_and_frame_time() -> None:
    frames = _frames_of_cycles(100, fd=True)
    assert {i for i, _ in frames} == {cp.CMD_FD_ID, cp.FB_FD_ID, cp.STATUS_ID}
    load = bus_load(fd=True, bitrate=1e6, data_bitrate=5e6)
    assert load.load < bus_load().load / 2
    # at equal rates an FD frame is a classic frame plus the FD control bits: never shorter
    assert fd_frame_time_s(8, 1e6, 1e6) * 1e6 >= classic_frame_bits(8)
    assert fd_frame_time_s(32, 1e6, 5e6) < fd_frame_time_s(32, 1e6, 2e6)
