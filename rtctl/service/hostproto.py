"""The host pose stream's wire format (see docs/host-protocol.md). Pure: bytes in, values out.

Command datagram, 72 bytes, network byte order::

    magic  4s  b"RTCH"          version  B  1            command  B  1 ENGAGE, 2 PARK, 3 NEW_POSE
    flags  H   bits 0-1 mode (0 DOF, 1 LENGTH, 2 MDA), bit 2 freeze; the rest reserved (0, else refused)
    sequence I  +1 per datagram (wraps at 2**32)
    timestamp_us Q  the host's clock, µs (monotonic on the host)
    pose   6d  x, y, z in m; roll, pitch, yaw in rad (Z-Y-X Euler, as the paper's eq. 2); in LENGTH
               mode six leg lengths in m; in MDA mode six motion cues for the washout filter
    crc32  I   zlib/IEEE CRC-32 of the 68 bytes before it

Effects datagram (command 4 EFFECTS), 56 + 12·n bytes, network byte order: the command's first 20
bytes (magic, version, command, flags, sequence, timestamp_us), then::

    n B  sines (0-60, at most 10 per DOF)   reserved B (0)   fade_ms H   noise_cutoff_hz f
    noise_rms 6f  per DOF (x, y, z m; roll, pitch, yaw rad)
    n × (dof B, 3 bytes 0, amplitude f m|rad, frequency f Hz)
    crc32 I   of every byte before it

Reply datagram, 84 bytes, network byte order::

    magic 4s b"RTCR"  version B  state B  flags H (bit 0: the host stream is the active setpoint source;
    bit 1: holding, the next pose is overdue; see HostPoseSource; bit 2: envelope limited; bit 3: frozen)
    sequence I (last accepted host sequence)  reply_sequence I  timestamp_us Q (daemon monotonic µs)
    fault_bits I  dropped I (host datagrams dropped so far)  pose 6d (measured, m and rad)  crc32 I
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = [
    "VERSION", "CMD_ENGAGE", "CMD_PARK", "CMD_NEW_POSE", "COMMAND_NAMES", "STATE_CODES", "FAULT_BITS",
    "HostDatagram", "HostReply", "DatagramError", "encode_command", "decode_command", "encode_reply",
    "decode_reply", "fault_bits", "COMMAND_SIZE", "REPLY_SIZE", "seq_newer", "MODE_DOF", "MODE_LENGTH",
    "MODE_MDA", "FLAG_FREEZE", "CMD_EFFECTS", "encode_effects", "EFFECTS_MAX_SINES", "effects_size",
]

VERSION = 1
MAGIC_COMMAND = b"RTCH"
MAGIC_REPLY = b"RTCR"
CMD_ENGAGE, CMD_PARK, CMD_NEW_POSE, CMD_EFFECTS = 1, 2, 3, 4
COMMAND_NAMES = {CMD_ENGAGE: "engage", CMD_PARK: "park", CMD_NEW_POSE: "new_pose", CMD_EFFECTS: "effects"}
#: The command's flags: bits 0-1 the mode of the six values, bit 2 freeze (hold where it is while set).
MODE_DOF, MODE_LENGTH, MODE_MDA = 0, 1, 2
MODE_MASK = 0x0003
FLAG_FREEZE = 0x0004
_FLAGS_KNOWN = MODE_MASK | FLAG_FREEZE

_CMD = struct.Struct("!4sBBHIQ6d")
_HEAD = struct.Struct("!4sBBHIQ")
_FX = struct.Struct("!BBHf6f")
_FX_SINE = struct.Struct("!B3xff")
#: Sines an effects datagram may carry (ten per DOF).
EFFECTS_MAX_SINES = 60
_REPLY = struct.Struct("!4sBBHIIQII6d")
_CRC = struct.Struct("!I")
COMMAND_SIZE = _CMD.size + _CRC.size
REPLY_SIZE = _REPLY.size + _CRC.size

#: Machine state codes in the reply (unknown states: 255).
STATE_CODES = {"POWER_UP": 0, "IDLE": 1, "ENGAGING": 2, "ENGAGED": 3, "PARKING": 4, "FAULT": 5,
               "PRESSURISING": 6, "DEPRESSURISING": 7}
STATE_UNKNOWN = 255

#: Latched fault bits in the reply, by the executive's fault name (rtctl.executive.states.Fault).
#: The numbers are the wire format: never renumber, only add.
FAULT_BITS = {
    "ESTOP": 0, "OVERRUN": 1, "DRIVER": 2, "HARD_LIMIT": 3, "FOLLOWING_ERROR": 4, "SENSOR_RANGE": 5,
    "SENSOR_RATE": 6, "SENSOR_STUCK": 7, "FK": 8, "STALE_FRAMES": 9, "BRIDGE": 10, "TIMEOUT": 11,
    "CONTROLLER": 12, "REQUESTED": 13, "POWER_UP": 14, "ENVELOPE": 15, "GATE_OPEN": 16, "MAINTENANCE_KEY": 17,
    "PUMP_TRIP": 18, "SUPPLY_LOSS": 19, "OVER_TEMPERATURE": 20, "ACT_RUNAWAY": 21, "SUPPLY_NOT_READY": 22,
    "DUMP_VALVE": 23, "SENSOR_PRESSURE": 24, "ACCUMULATOR": 25,
}
FAULT_OTHER_BIT = 31


class DatagramError(ValueError):
    """A datagram that is not a valid message. ``reason`` is a counter name (``malformed``, ...)."""

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(message)


@dataclass(frozen=True)
class HostDatagram:
    """``effects`` (EFFECTS only): (sines as (dof, amplitude, Hz), noise_rms ×6, noise_cutoff_hz,
    fade_s); ``pose`` is then zeros."""

    command: int
    sequence: int
    timestamp_us: int
    pose: tuple[float, float, float, float, float, float]
    mode: int = MODE_DOF
    freeze: bool = False
    effects: tuple | None = None


@dataclass(frozen=True)
class HostReply:
    state: int
    flags: int
    sequence: int
    reply_sequence: int
    timestamp_us: int
    fault_bits: int
    dropped: int
    pose: tuple[float, float, float, float, float, float]


def _crc(data: bytes) -> bytes:
    return _CRC.pack(zlib.crc32(data) & 0xFFFFFFFF)


def encode_command(command: int, sequence: int, timestamp_us: int, pose: Sequence[float], mode: int = MODE_DOF,
                   freeze: bool = False) -> bytes:
    flags = (mode & MODE_MASK) | (FLAG_FREEZE if freeze else 0)
    body = _CMD.pack(MAGIC_COMMAND, VERSION, command, flags, sequence & 0xFFFFFFFF,
                     timestamp_us & 0xFFFFFFFFFFFFFFFF, *(float(v) for v in pose))
    return body + _crc(body)


def effects_size(n_sines: int) -> int:
    """The length of an EFFECTS datagram with ``n_sines`` sines, bytes."""
    return _HEAD.size + _FX.size + n_sines * _FX_SINE.size + _CRC.size


def encode_effects(sequence: int, timestamp_us: int, sines: Iterable[Sequence[float]] = (),
                   noise_rms: Sequence[float] = (0.0,) * 6, noise_cutoff_hz: float = 20.0, fade_s: float = 0.5,
                   freeze: bool = False) -> bytes:
    """An EFFECTS datagram: ``sines`` as (dof 0..5, amplitude m|rad, frequency Hz); no sines and no
    noise end the effects."""
    sines = list(sines)
    body = _HEAD.pack(MAGIC_COMMAND, VERSION, CMD_EFFECTS, FLAG_FREEZE if freeze else 0, sequence & 0xFFFFFFFF,
                      timestamp_us & 0xFFFFFFFFFFFFFFFF)
    body += _FX.pack(len(sines), 0, int(round(fade_s * 1000)), noise_cutoff_hz, *noise_rms)
    body += b"".join(_FX_SINE.pack(int(d), a, f) for d, a, f in sines)
    return body + _crc(body)


def _decode_effects(data: bytes) -> HostDatagram:
    if len(data) < effects_size(0):
        raise DatagramError("malformed", f"effects datagram of {len(data)} bytes, at least {effects_size(0)}")
    magic, version, command, flags, seq, ts = _HEAD.unpack_from(data)
    n, reserved, fade_ms, cutoff, *rms = _FX.unpack_from(data, _HEAD.size)
    if n > EFFECTS_MAX_SINES or len(data) != effects_size(n):
        raise DatagramError("malformed", f"effects datagram of {len(data)} bytes for {n} sines "
                                         f"(at most {EFFECTS_MAX_SINES}: {effects_size(n)} bytes)")
    body, crc = data[:-4], data[-4:]
    if _crc(body) != crc:
        raise DatagramError("bad_crc", "CRC-32 mismatch")
    if version != VERSION:
        raise DatagramError("malformed", f"protocol version {version}, expected {VERSION}")
    if flags & ~FLAG_FREEZE or reserved:
        raise DatagramError("malformed", f"effects flags 0x{flags:04x} / reserved {reserved}: only bit 2 (freeze)")
    sines = tuple(_FX_SINE.unpack_from(body, _HEAD.size + _FX.size + k * _FX_SINE.size) for k in range(n))
    for i, v in enumerate([cutoff, *rms, *(x for s in sines for x in s[1:])]):
        if not math.isfinite(v):
            raise DatagramError("non_finite", f"effects value {i} is {v!r}")
    return HostDatagram(command, seq, ts, (0.0,) * 6, MODE_DOF, bool(flags & FLAG_FREEZE),
                        (sines, tuple(rms), cutoff, fade_ms / 1000.0))


def decode_command(data: bytes) -> HostDatagram:
    """Parse and check a command datagram (or an EFFECTS one); :class:`DatagramError` names what is
    wrong."""
    if len(data) > 5 and data[:4] == MAGIC_COMMAND and data[5] == CMD_EFFECTS:
        return _decode_effects(data)
    if len(data) != COMMAND_SIZE:
        raise DatagramError("malformed", f"datagram of {len(data)} bytes, expected {COMMAND_SIZE}")
    body, crc = data[:-4], data[-4:]
    if _crc(body) != crc:
        raise DatagramError("bad_crc", "CRC-32 mismatch")
    magic, version, command, flags, seq, ts, *pose = _CMD.unpack(body)
    if magic != MAGIC_COMMAND:
        raise DatagramError("malformed", f"bad magic {magic!r}")
    if version != VERSION:
        raise DatagramError("malformed", f"protocol version {version}, expected {VERSION}")
    if command not in COMMAND_NAMES or command == CMD_EFFECTS:
        raise DatagramError("malformed", f"unknown command word {command}")
    if flags & ~_FLAGS_KNOWN:
        raise DatagramError("malformed", f"flags 0x{flags:04x}: bits 3-15 are reserved, must be 0")
    if flags & MODE_MASK == 3:
        raise DatagramError("malformed", "mode 3 in flags bits 0-1: 0 DOF, 1 LENGTH, 2 MDA")
    for i, v in enumerate(pose):
        if not math.isfinite(v):
            raise DatagramError("non_finite", f"pose[{i}] is {v!r}")
    return HostDatagram(command, seq, ts, tuple(pose), flags & MODE_MASK,  # type: ignore[arg-type]
                        bool(flags & FLAG_FREEZE))


def encode_reply(state: str, faults: Iterable[str], sequence: int, reply_sequence: int, timestamp_us: int,
                 dropped: int, pose: Sequence[float], flags: int = 0) -> bytes:
    body = _REPLY.pack(MAGIC_REPLY, VERSION, STATE_CODES.get(state, STATE_UNKNOWN), flags & 0xFFFF,
                       sequence & 0xFFFFFFFF, reply_sequence & 0xFFFFFFFF, timestamp_us & 0xFFFFFFFFFFFFFFFF,
                       fault_bits(faults), min(dropped, 0xFFFFFFFF), *(float(v) for v in pose))
    return body + _crc(body)


def decode_reply(data: bytes) -> HostReply:
    if len(data) != REPLY_SIZE:
        raise DatagramError("malformed", f"reply of {len(data)} bytes, expected {REPLY_SIZE}")
    body, crc = data[:-4], data[-4:]
    if _crc(body) != crc:
        raise DatagramError("bad_crc", "CRC-32 mismatch")
    magic, version, state, flags, seq, rseq, ts, bits, dropped, *pose = _REPLY.unpack(body)
    if magic != MAGIC_REPLY or version != VERSION:
        raise DatagramError("malformed", f"bad magic {magic!r} or version {version}")
    return HostReply(state, flags, seq, rseq, ts, bits, dropped, tuple(pose))  # type: ignore[arg-type]


def fault_bits(faults: Iterable[str]) -> int:
    """The reply's fault word: one bit per fault name of :data:`FAULT_BITS`, bit 31 for any other."""
    bits = 0
    for name in faults:
        bits |= 1 << FAULT_BITS.get(name, FAULT_OTHER_BIT)
    return bits


def seq_newer(seq: int, last: int) -> bool:
    """True if ``seq`` comes after ``last`` in 32-bit serial-number arithmetic (RFC 1982)."""
    d = (seq - last) & 0xFFFFFFFF
    return 0 < d < 0x80000000
