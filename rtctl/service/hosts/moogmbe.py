"""The Moog MB-E-6DOF host interface, as rtctl reads it (docs/host-moog.md, "MB-E-6DOF"): UDP,
every 32-bit word big-endian, a 16-byte header (length, sequence, checksum, message ID), command
messages 100 (DOF), 101 (LENGTH), 102 (MDA: not supported), the response message 200, an update
rate of up to 1000 Hz declared in each command, and special effects (buffet sines, white noise)
chained after the six values.

The public facts are those of open host code for these bases (the message IDs, the command words
NULL 0, ENGAGE 1, DISENGAGE 2, RESET 3, START 4, the machine states, the status-response and fault
words, the special-effect codes and their block sizes); what they leave open (the length field's
meaning, the checksum, units and signs, which fault bit an rtctl fault sets) is rtctl's reading,
marked unverified in the document. The Moog conventions both interfaces share are
:class:`~.moog.MoogAdapter`'s.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from typing import Any

from rtctl.service import hostproto as hp

from .base import DatagramError
from .command import DOF, LENGTH, MDA, MAX_SINES, Effects, HostCommand, HostStatus
from .moog import MoogAdapter, frame_from_moog, frame_to_moog

__all__ = ["MoogMBEAdapter", "HEADER", "CMD_BODY", "MSG", "MCW", "STATE", "FAULT", "FAULT_MAP", "SE",
           "SE_SIZES", "FEEDBACK", "MAX_RATE_HZ", "NOISE_CUTOFF_HZ", "encode_command", "decode_response"]

HEADER = struct.Struct(">4I")          # length (bytes after the header), sequence, checksum, message ID
CMD_BODY = struct.Struct(">II6f")      # motion command word, status response word, six values
U32 = struct.Struct(">I")
MSG = {"DOF": 100, "LENGTH": 101, "MDA": 102, "PLAYBACK": 103, "RESPONSE": 200}
_MSG_MODE = {100: DOF, 101: LENGTH, 102: MDA}
MCW = {"NULL": 0, "ENGAGE": 1, "DISENGAGE": 2, "RESET": 3, "START": 4, "DRAWBRIDGE_UP": 5,
       "DRAWBRIDGE_DOWN": 6, "DRAWBRIDGE_STOP": 7, "DOOR": 8}
_MCW_NAME = {v: k for k, v in MCW.items()}
STATE = {"POWER_UP": 0x0, "IDLE": 0x1, "STANDBY": 0x2, "ENGAGED": 0x3, "SETTLING": 0x4, "FAULT1": 0x8,
         "FAULT2": 0x9, "FAULT3": 0xA, "DISABLED": 0xB, "INHIBITED": 0xC, "FROZEN": 0xD}
_STATE_MAP = {"POWER_UP": "POWER_UP", "IDLE": "IDLE", "ENGAGING": "STANDBY", "ENGAGED": "ENGAGED",
              "PARKING": "SETTLING", "FAULT": "FAULT1", "PRESSURISING": "POWER_UP", "DEPRESSURISING": "SETTLING"}
#: Motion mode in the machine status word (bits 4–5).
MOTION_MODE = {DOF: 1, LENGTH: 2, MDA: 3}
#: Requested feedback (status response word bits 4–7); rtctl answers DOF and LENGTH.
FEEDBACK = {"DATA": 0x1, "ACC": 0x2, "DOF": 0x4, "LENGTH": 0x8}
#: Optional blocks of the response: a code, then six f32; 0 ends the list.
OPT_DONE, OPT_DOF, OPT_LENGTH = 0, 1, 2
#: (word, bit) of the three latched fault words.
FAULT = {"HOST_COMM": (0, 0), "SNUBBER": (0, 7), "CONTROLLER": (1, 2), "MOTION_DISABLE_SWITCH": (1, 3),
         "FOLLOWING_ERROR": (1, 4), "HOST_CMD_RANGE": (1, 6), "ESTOP": (1, 16), "DRIVE_COMM": (1, 24),
         "DRIVE_FAULT": (1, 25), "ACCELERATION": (2, 0), "VELOCITY": (2, 1), "ENVELOPE_EXTEND": (2, 3),
         "ENVELOPE_RETRACT": (2, 4)}
#: The executive's faults (rtctl.executive.states.Fault) onto the fault words (docs/host-moog.md).
FAULT_MAP = {"ESTOP": ("ESTOP",), "REQUESTED": ("ESTOP",), "GATE_OPEN": ("ESTOP",),
             "MAINTENANCE_KEY": ("MOTION_DISABLE_SWITCH",),
             "FOLLOWING_ERROR": ("FOLLOWING_ERROR",), "ACT_RUNAWAY": ("FOLLOWING_ERROR",),
             "DRIVER": ("DRIVE_COMM",), "BRIDGE": ("DRIVE_COMM",),
             "SUPPLY_LOSS": ("DRIVE_FAULT",), "SUPPLY_NOT_READY": ("DRIVE_FAULT",), "DUMP_VALVE": ("DRIVE_FAULT",),
             "ACCUMULATOR": ("DRIVE_FAULT",),
             "PUMP_TRIP": ("DRIVE_FAULT",), "OVER_TEMPERATURE": ("DRIVE_FAULT",),
             "ENVELOPE": ("ENVELOPE_EXTEND", "ENVELOPE_RETRACT"), "HARD_LIMIT": ("ENVELOPE_EXTEND", "ENVELOPE_RETRACT"),
             "CONTROLLER": ("CONTROLLER",), "OVERRUN": ("CONTROLLER",), "STALE_FRAMES": ("CONTROLLER",),
             "TIMEOUT": ("CONTROLLER",), "SENSOR_RANGE": ("CONTROLLER",), "SENSOR_RATE": ("CONTROLLER",),
             "SENSOR_STUCK": ("CONTROLLER",), "FK": ("CONTROLLER",), "POWER_UP": ("CONTROLLER",),
             "SENSOR_PRESSURE": ("CONTROLLER",)}
#: Special-effect codes and their block sizes after the code (bytes); 0 ends the chain.
SE = {"DONE": 0, "DOF": 1, "LENGTH": 2, "BUFFET": 3, "WHITE_NOISE": 4, "VEHICLE_CG": 5, "GROUND_SPEED": 6,
      "WHITE_NOISE_X": 7, "BUFFET_X": 8}
SE_SIZES = {1: 24, 2: 24, 3: 4 + 10 * 16, 4: 4 + 2 * 12, 5: 12, 6: 8, 7: 4 + 6 * 12, 8: 4 + 10 * 16}
#: The buffet's sines and the white noise's waves (what a host sends, used or not).
BUFFET_WAVES, NOISE_WAVES = 10, 2
#: The update rate a command may declare (Hz): rtctl's loop runs at 1 kHz.
MAX_RATE_HZ = 1000
#: The white noise's band (the MB-E block has no cut-off; rtctl's choice).
NOISE_CUTOFF_HZ = 20.0


def _mbe_order(p: tuple[float, ...], neutral_heave_m: float) -> tuple[float, ...]:
    m = frame_to_moog(p, neutral_heave_m)
    return (m["roll"], m["pitch"], m["yaw"], m["surge"], m["lateral"], m["heave"])


def encode_command(mcw: int, values: tuple[float, ...], sequence: int, rate_hz: int = 60, message: int = 100,
                   feedback: int = FEEDBACK["DOF"], effects: bytes = b"") -> bytes:
    """A host's command (for tests and ``rtctl bench hosts``): ``values`` in the message's order
    (DOF: roll, pitch, yaw, longitudinal, lateral, heave; LENGTH: six extensions); ``effects``:
    special-effect blocks (code + block each), the terminating 0 is added."""
    body = CMD_BODY.pack(mcw, (rate_hz << 16) | (feedback << 4), *values) + effects + U32.pack(SE["DONE"])
    return HEADER.pack(len(body), sequence, 0, message) + body


def decode_response(data: bytes) -> dict[str, Any]:
    """A response 200 into its fields (for tests and the bench): state, motion mode, rate, the
    discrete I/O, the three fault words and the feedback blocks by name."""
    length, seq, _, msg = HEADER.unpack_from(data)
    word, dio, f1, f2, f3 = struct.unpack_from(">5I", data, 16)
    out: dict[str, Any] = {"length": length, "sequence": seq, "message": msg, "state": word & 0xF,
                           "motion_mode": (word >> 4) & 0x3, "rate_hz": word >> 16, "dio": dio,
                           "faults": (f1, f2, f3)}
    off = 36
    while True:
        (code,) = U32.unpack_from(data, off)
        off += 4
        if code == OPT_DONE:
            break
        out[{OPT_DOF: "dof", OPT_LENGTH: "length"}[code]] = struct.unpack_from(">6f", data, off)
        off += 24
    return out


def _waves(data: bytes, off: int, what: str, most: int, fmt: str) -> list[tuple[float, ...]]:
    """The first n records (``fmt`` each) of a special-effect block that begins with u32 n."""
    (n,) = U32.unpack_from(data, off)
    if n > most:
        raise DatagramError("malformed", f"{what} with {n} waves (at most {most})")
    size = struct.calcsize(fmt)
    out = [struct.unpack_from(fmt, data, off + 4 + size * k) for k in range(n)]
    if not all(math.isfinite(v) for w in out for v in w):
        raise DatagramError("non_finite", f"{what} with a value that is not finite")
    return out


class MoogMBEAdapter(MoogAdapter):
    """The MB-E command words, message IDs, update rate, special effects and response."""

    name = "moog-mbe"
    DROP_REASONS = ("non_finite", "duplicate", "out_of_order")
    COMM_BIT = 1 << FAULT["HOST_COMM"][1]

    def __init__(self, cfg: Any, geometry: Any = None) -> None:
        super().__init__(cfg, geometry)
        self.latched3 = [0, 0, 0]     # the protocol's own bits per fault word (latched[0] is word 1)
        self.last_seq: int | None = None
        self._pending_seq = 0
        self.rate_hz = 0
        self.feedback_mode = FEEDBACK["DOF"]
        self._reply_seq = 0
        self._effects: Effects | None = None    # the overlay last handed on (a host repeats it every frame)
        self.effects_set = 0
        self.effects_ignored: dict[str, int] = {}

    def from_icd(self, values: tuple[float, ...]) -> tuple[float, ...]:
        roll, pitch, yaw, surge, lateral, heave = values
        return frame_from_moog(surge, lateral, heave, roll, pitch, yaw, self.neutral_heave_m)

    def to_icd(self, pose: tuple[float, ...]) -> tuple[float, ...]:
        return _mbe_order(pose, self.neutral_heave_m)

    @property
    def latched(self) -> int:      # the COMM bit, in word 1 (MoogAdapter's rules read it here)
        return self.latched3[0]

    @latched.setter
    def latched(self, v: int) -> None:
        if not hasattr(self, "latched3"):
            self.latched3 = [0, 0, 0]
        self.latched3[0] = v
        if v == 0:
            self.latched3[1] = self.latched3[2] = 0

    def _latch(self, name: str) -> None:
        w, b = FAULT[name]
        self.latched3[w] |= 1 << b

    def _effects_of(self, data: bytes, off: int) -> Effects | None:
        """The special-effect chain from ``off`` to its terminator: the buffet's sines and the white
        noise as one :class:`Effects` (None: the chain carries neither)."""
        sines: list[tuple[int, float, float]] = []
        noise = [0.0] * 6
        seen = False
        while True:
            if off + 4 > len(data):
                raise DatagramError("malformed", "special effects without their terminator (code 0)")
            (code,) = U32.unpack_from(data, off)
            off += 4
            if code == SE["DONE"]:
                break
            size = SE_SIZES.get(code)
            if size is None:
                raise DatagramError("malformed", f"unknown special-effect code {code}")
            if off + size > len(data):
                raise DatagramError("malformed", f"special effect {code}: {len(data) - off} bytes of {size}")
            if code == SE["BUFFET"]:
                seen = True
                for f, ax, ay, az in _waves(data, off, "buffet", BUFFET_WAVES, ">4f"):
                    # the ICD's X forward, Y right, Z down onto rtctl's x, y, z (a sign is a phase)
                    for dof, a in ((0, ax), (1, -ay), (2, -az)):
                        if a != 0.0:
                            sines.append((dof, float(a), float(f)))
            elif code == SE["WHITE_NOISE"]:
                seen = True
                for amps in _waves(data, off, "white noise", NOISE_WAVES, ">3f"):
                    if min(amps) < 0.0:
                        raise DatagramError("malformed", f"white noise amplitudes {amps} must be >= 0")
                    for dof, a in enumerate(amps):
                        noise[dof] = math.hypot(noise[dof], a)    # independent waves add in power
            else:
                name = next(k for k, v in SE.items() if v == code)
                self.effects_ignored[name] = self.effects_ignored.get(name, 0) + 1
            off += size
        if off != len(data):
            raise DatagramError("malformed", f"{len(data) - off} bytes after the special effects' terminator")
        per_dof = [sum(1 for s in sines if s[0] == d) for d in range(6)]
        if max(per_dof) > MAX_SINES:
            raise DatagramError("malformed", f"more than {MAX_SINES} sines on one axis")
        if not seen:
            return None
        return Effects(sines=tuple(sines), noise_rms=tuple(noise), noise_cutoff_hz=NOISE_CUTOFF_HZ)

    def decode(self, data: bytes, now_s: float, status: HostStatus) -> HostCommand:
        if len(data) < HEADER.size + CMD_BODY.size + 4:
            raise DatagramError("malformed", f"datagram of {len(data)} bytes, at least "
                                             f"{HEADER.size + CMD_BODY.size + 4}")
        length, seq, _checksum, msg = HEADER.unpack_from(data)
        if length not in (len(data) - HEADER.size, len(data)):
            raise DatagramError("malformed", f"length field {length} for a datagram of {len(data)} bytes")
        if msg not in _MSG_MODE:
            raise DatagramError("malformed", f"message ID {msg} is not a command rtctl takes (100 DOF, 101 LENGTH)")
        if self.last_seq is not None:
            if seq == self.last_seq:
                raise DatagramError("duplicate", f"sequence {seq}")
            if not hp.seq_newer(seq, self.last_seq):
                raise DatagramError("out_of_order", f"sequence {seq} after {self.last_seq}")
        word, srw, *values = CMD_BODY.unpack_from(data, HEADER.size)
        name = _MCW_NAME.get(word)
        if name is None:
            raise DatagramError("malformed", f"unknown motion command word {word}")
        rate = srw >> 16
        if not 1 <= rate <= MAX_RATE_HZ:
            raise DatagramError("malformed", f"update rate {rate} Hz outside 1..{MAX_RATE_HZ}")
        if not all(math.isfinite(v) for v in values):
            self._latch("HOST_CMD_RANGE")
            raise DatagramError("non_finite", f"{name} with a value that is not finite")
        fx = self._effects_of(data, HEADER.size + CMD_BODY.size)
        self._pending_seq = seq
        self.rate_hz, self.feedback_mode = rate, (srw >> 4) & 0xF
        self.count(name)
        want = _MSG_MODE[msg]
        if want == MDA:
            raise DatagramError("mda_refused", "MB-E MDA commands (message 102) are not supported")
        cmd = self._word(name, tuple(values), want, now_s, status)
        effects = fx or Effects()
        if effects != (self._effects or Effects()):
            return dataclasses.replace(cmd, effects=effects)
        return cmd

    def _word(self, name: str, v: tuple[float, ...], want: str, now_s: float, status: HostStatus) -> HostCommand:
        if name == "RESET":
            return self.reset_word(status)
        if name == "DISENGAGE":
            return self.park_word(now_s, status)
        if not self.set_mode(f"message {MSG[want]} ({want})", want, status):
            return HostCommand(self.mode)
        if name in ("ENGAGE", "START"):
            return self.engage_word(name, v, now_s, status)
        if name == "NULL":
            return self.position(v, now_s)
        return HostCommand(self.mode)          # drawbridge and door words: not supported, counted

    def accepted(self, cmd: HostCommand, now_s: float) -> None:
        self.last_seq = self._pending_seq
        if cmd.effects is not None:
            self._effects = cmd.effects
            self.effects_set += 1

    def rejected(self, reason: str) -> None:
        self._latch("HOST_CMD_RANGE")

    def stream_lost(self, engaged: bool) -> None:
        super().stream_lost(engaged)
        self.last_seq = None
        self._effects = None

    def fault_words(self, faults: tuple[str, ...]) -> list[int]:
        words = list(self.latched3)
        for f in faults:
            for bit in FAULT_MAP.get(f, ("CONTROLLER",)):
                w, b = FAULT[bit]
                words[w] |= 1 << b
        return words

    def state_code(self, status: HostStatus) -> int:
        st = status.state
        if self.latched3[0] & self.COMM_BIT and st in ("IDLE", "PARKING"):
            code = STATE["FAULT2"]   # a stopped stream: soft park, latched until RESET
        elif st == "ENGAGED" and status.frozen:
            code = STATE["FROZEN"]
        else:
            code = STATE[_STATE_MAP.get(st, "FAULT3")]
        fb = 1 if self.feedback_mode & FEEDBACK["DOF"] else 2 if self.feedback_mode & FEEDBACK["LENGTH"] else 0
        return code | (MOTION_MODE[self.mode] << 4) | (fb << 6) | (self.rate_hz << 16)

    def encode_status(self, status: HostStatus) -> bytes:
        dio = 0x4 if "ESTOP" in status.faults else 0              # e-stop input active
        if status.state in ("IDLE", "POWER_UP") and status.settled:
            dio |= 0x2                                            # base at home
        parts = [struct.pack(">5I", self.state_code(status), dio, *self.fault_words(status.faults))]
        if self.feedback_mode & FEEDBACK["DOF"]:
            parts.append(U32.pack(OPT_DOF) + struct.pack(">6f", *self.to_icd(status.pose)))
        if self.feedback_mode & FEEDBACK["LENGTH"]:
            lmin = self.lmin_m
            parts.append(U32.pack(OPT_LENGTH) + struct.pack(">6f", *(l - lmin for l in status.legs)))
        parts.append(U32.pack(OPT_DONE))
        body = b"".join(parts)
        self._reply_seq = (self._reply_seq + 1) & 0xFFFFFFFF
        return HEADER.pack(len(body), self._reply_seq, 0, MSG["RESPONSE"]) + body

    def counters(self) -> dict[str, Any]:
        return {**super().counters(), "rate_hz": self.rate_hz, "feedback_mode": self.feedback_mode,
                "effects_set": self.effects_set, "effects_ignored": dict(self.effects_ignored),
                "latched_words": list(self.latched3)}
