"""Worst-case CAN bus load of the bridge protocol's per-cycle frame set (docs/bridge-protocol.md).

Classic CAN frame length with worst-case bit stuffing (Davis, Burns, Bril, Lukkien, "Controller
Area Network (CAN) schedulability analysis: refuted, revisited and revised", 2007): with ``g``
stuffable control bits (34 for 11-bit identifiers, 54 for 29-bit) and ``n`` data bytes, the frame
occupies ``g + 8n + 13 + floor((g + 8n − 1)/4)`` bit times, interframe space included.

CAN FD (ISO 11898-1:2015), conservative model: the arbitration phase (SOF … BRS, 17 bits with
11-bit ids, plus worst-case stuffing), the CRC delimiter, ACK, EOF and interframe space (13 bits)
at the nominal rate; ESI, DLC and data with worst-case dynamic stuffing, the stuff count and the
CRC-17/21 with their fixed stuff bits at the data rate.
"""

from __future__ import annotations

from dataclasses import dataclass

from . import can_protocol as cp

__all__ = ["classic_frame_bits", "fd_frame_time_s", "fd_length", "FrameLoad", "BusLoad", "bus_load"]

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def classic_frame_bits(n_bytes: int, extended: bool = False) -> int:
    """Worst-case bit times of a classic CAN data frame with ``n_bytes`` (0..8) of data."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {n_bytes}")
    g = 54 if extended else 34
    return g + 8 * n_bytes + 13 + (g + 8 * n_bytes - 1) // 4


def fd_length(n_bytes: int) -> int:
    """The CAN FD payload size (DLC step) that holds ``n_bytes``."""
    for n in FD_LENGTHS:
        if n >= n_bytes:
            return n
    raise ValueError(f"CAN FD carries at most 64 data bytes, not {n_bytes}")


def fd_frame_time_s(n_bytes: int, bitrate: float, data_bitrate: float) -> float:
    """Worst-case duration of a CAN FD frame (11-bit id, bit-rate switch) with ``n_bytes``."""
    n = fd_length(n_bytes)
    arb = 17 + (17 - 1) // 4 + 13
    dyn = 1 + 4 + 8 * n
    crc = 17 if n <= 16 else 21
    fixed = 1 + (4 + crc) // 4
    data = dyn + dyn // 4 + 4 + crc + fixed
    return arb / bitrate + data / data_bitrate


@dataclass(frozen=True)
class FrameLoad:
    name: str
    can_id: int
    n_bytes: int
    per_cycle: float     # frames per control cycle (average)
    time_s: float        # worst-case duration of one frame


@dataclass(frozen=True)
class BusLoad:
    frames: tuple[FrameLoad, ...]
    cycle_hz: float
    bitrate: float
    fd: bool

    @property
    def time_per_cycle_s(self) -> float:
        return sum(f.per_cycle * f.time_s for f in self.frames)

    @property
    def load(self) -> float:
        """Worst-case average bus load (fraction of the bus time)."""
        return self.time_per_cycle_s * self.cycle_hz

    def table(self) -> str:
        rows = [f"{'frame':10s} {'id':>5s} {'bytes':>5s} {'per cycle':>9s} {'µs worst':>9s}"]
        for f in self.frames:
            rows.append(f"{f.name:10s} 0x{f.can_id:03X} {f.n_bytes:5d} {f.per_cycle:9.3f} {f.time_s * 1e6:9.1f}")
        rows.append(f"worst-case load at {self.cycle_hz:g} Hz: {100 * self.load:.1f} %")
        return "\n".join(rows)


def bus_load(*, fd: bool = False, bitrate: float = 1e6, data_bitrate: float = 5e6, cycle_hz: float = 1000.0,
             status_period_s: float = cp.STATUS_PERIOD_S) -> BusLoad:
    """Worst-case load of the protocol's frames at ``cycle_hz`` control cycles per second."""
    status_rate = 1.0 / (status_period_s * cycle_hz)

    def t(n: int) -> float:
        return fd_frame_time_s(n, bitrate, data_bitrate) if fd else classic_frame_bits(n) / bitrate

    L = cp.FRAME_LENGTHS
    if fd:
        spec = [("CMD_FD", cp.CMD_FD_ID, 1.0), ("FB_FD", cp.FB_FD_ID, 1.0)]
    else:
        spec = [("CMD_V345", cp.CMD_V345_ID, 1.0), ("CMD_V012", cp.CMD_V012_ID, 1.0),
                ("FB_P012", cp.FB_P012_ID, 0.25), ("FB_P345", cp.FB_P345_ID, 0.25),
                ("FB_L345", cp.FB_L345_ID, 1.0), ("FB_L012", cp.FB_L012_ID, 1.0)]
    spec.append(("STATUS", cp.STATUS_ID, status_rate))
    frames = [FrameLoad(name, i, L[i], rate, t(L[i])) for name, i, rate in spec]
    return BusLoad(tuple(frames), cycle_hz, bitrate, fd)
