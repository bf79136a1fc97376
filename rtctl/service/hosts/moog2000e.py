"""The Moog 6DOF2000E host interface (docs/host-moog.md): 32-byte commands, 40-byte responses,
big-endian, 60 Hz UDP. Facts as public host code uses them (ericloewe/MCIS ``MOOG6DOF2000E.h``).

Axes: the ICD's frame is x forward, y right, z down (aerospace); rtctl's is x forward, y left, z up.
So surge = x, lateral = −y, heave = ``moog_neutral_heave_m`` − z, roll = roll, pitch = −pitch,
yaw = −yaw (a half turn about x). LENGTH mode: six actuator extensions from the shortest leg
(``geometry`` length_min), m, legs in rtctl's order.

The ICD's rules that are the protocol's own live here (ENGAGE only in IDLE with every DOF at
neutral, START with a raised heave, DISABLE until restart, INHIBIT until RESET, the command mode
chosen in IDLE, COMM latched by a stream that stopped); the executive's rules apply after them.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from .base import DatagramError, HostAdapter
from .command import DOF, LENGTH, MDA, HostCommand, HostStatus

__all__ = ["Moog2000EAdapter", "MCW", "STATE", "FAULT", "FAULT_MAP", "to_moog", "from_moog", "COMMAND", "RESPONSE"]

COMMAND = struct.Struct(">I6fI")     # MCW, roll, pitch, heave, surge, yaw, lateral, spare
RESPONSE = struct.Struct(">III6fI")  # latched faults, discrete I/O, machine state, 6 feedback, spare

MCW = {"DISABLE": 220, "PARK": 210, "LOW_LIM_ENABLE": 200, "LOW_LIM_DISABLE": 190, "ENGAGE": 180, "START": 175,
       "LENGTH_MODE": 172, "DOF_MODE": 170, "RESET": 160, "INHIBIT": 150, "MDA_MODE": 140, "NEW_POSITION": 130}
_MCW_NAME = {v: k for k, v in MCW.items()}
STATE = {"POWER_UP": 0x0, "IDLE": 0x1, "STANDBY": 0x2, "ENGAGED": 0x3, "PARKING": 0x7, "FAULT1": 0x8,
         "FAULT2": 0x9, "FAULT3": 0xA, "DISABLED": 0xB, "INHIBITED": 0xC}
MODE_BITS = {LENGTH: 0x00, DOF: 0x20, MDA: 0x40}
FEEDBACK_LENGTHS = 0x80   # machine state bit 7: the feedback is actuator extensions (LENGTH mode)
FAULT = {"ESTOP": 0x8000, "SNUBBER": 0x4000, "ACT_RUNAWAY": 0x2000, "BATTERY": 0x1000, "LOW_IDLE_RATE": 0x0800,
         "MOTOR_THERMAL": 0x0400, "CMD_RANGE_ERR": 0x0200, "INVALID_FRAME": 0x0100, "WATCHDOG": 0x0080,
         "LIMIT_SWITCH": 0x0040, "DRIVE_BUS": 0x0020, "AMPLIFIER": 0x0010, "COMM": 0x0008, "HOMING": 0x0004,
         "ENVELOPE": 0x0002, "TORQUE_MON": 0x0001}
#: The executive's faults (rtctl.executive.states.Fault) onto the ICD's fault bits (docs/host-moog.md).
FAULT_MAP = {"ESTOP": "ESTOP", "REQUESTED": "ESTOP", "HARD_LIMIT": "LIMIT_SWITCH",
             "FOLLOWING_ERROR": "ACT_RUNAWAY", "ENVELOPE": "ENVELOPE", "OVERRUN": "WATCHDOG",
             "STALE_FRAMES": "WATCHDOG", "TIMEOUT": "WATCHDOG", "DRIVER": "DRIVE_BUS", "BRIDGE": "DRIVE_BUS",
             "CONTROLLER": "AMPLIFIER", "SENSOR_RANGE": "HOMING", "SENSOR_RATE": "HOMING",
             "SENSOR_STUCK": "HOMING", "FK": "HOMING", "POWER_UP": "HOMING",
             # the power unit and the safety chain (issue 24): the chain is the e-stop loop, the
             # hydraulic supply the actuators' drive bus, the pump motor and the oil the thermal bit,
             # a load pressure the model refutes the torque (force) monitor
             "GATE_OPEN": "ESTOP", "MAINTENANCE_KEY": "ESTOP", "ACT_RUNAWAY": "ACT_RUNAWAY",
             "SUPPLY_LOSS": "DRIVE_BUS", "SUPPLY_NOT_READY": "DRIVE_BUS", "DUMP_VALVE": "DRIVE_BUS",
             "ACCUMULATOR": "DRIVE_BUS",
             "PUMP_TRIP": "MOTOR_THERMAL", "OVER_TEMPERATURE": "MOTOR_THERMAL", "SENSOR_PRESSURE": "TORQUE_MON"}
_STATE_MAP = {"POWER_UP": "POWER_UP", "IDLE": "IDLE", "ENGAGING": "STANDBY", "ENGAGED": "ENGAGED",
              "PARKING": "PARKING", "FAULT": "FAULT1",
              # not ready to ENGAGE until IDLE: pressurising reads as starting up, discharging as parking
              "PRESSURISING": "POWER_UP", "DEPRESSURISING": "PARKING"}
#: Neutral within this (m, rad) counts as "every DOF at 0" for ENGAGE (f32 rounding and host noise).
NEUTRAL_TOL = 1e-4
#: A repeated ENGAGE / START / PARK word (hosts send them until the state changes) is passed on at
#: most this often, s: the loop answers well within it.
REPEAT_S = 0.2


def from_moog(v: tuple[float, ...], neutral_heave_m: float) -> tuple[float, ...]:
    """(roll, pitch, heave, surge, yaw, lateral) of the ICD → rtctl's (x, y, z, roll, pitch, yaw)."""
    roll, pitch, heave, surge, yaw, lateral = v
    return (surge, -lateral, neutral_heave_m - heave, roll, -pitch, -yaw)


def to_moog(p: tuple[float, ...], neutral_heave_m: float) -> tuple[float, ...]:
    """rtctl's (x, y, z, roll, pitch, yaw) → the ICD's (roll, pitch, heave, surge, yaw, lateral)."""
    x, y, z, roll, pitch, yaw = p
    return (roll, -pitch, neutral_heave_m - z, x, -yaw, -y)


class Moog2000EAdapter(HostAdapter):
    """The 6DOF2000E command word state machine and its response."""

    name = "moog-2000e"
    DROP_REASONS = ("non_finite",)

    def __init__(self, cfg: Any, geometry: Any = None) -> None:
        super().__init__(cfg, geometry)
        self.neutral_heave_m = float(cfg.moog_neutral_heave_m)
        self.mode = DOF
        self.latched = 0           # the protocol's own latched bits (COMM, CMD_RANGE_ERR, INVALID_FRAME)
        self.disabled = False      # DISABLE: until the daemon restarts (the ICD: a power cycle)
        self.inhibited = False     # INHIBIT: until RESET
        self._sent: dict[str, float] = {}
        self.words: dict[str, int] = {}

    @property
    def _lmin(self) -> float:
        g = self.geometry
        return g.neutral_leg_length_m + g.stroke_min_m

    def _neutral(self, values: tuple[float, ...], heave_free: bool) -> bool:
        if self.mode == LENGTH:
            g = self.geometry
            ext = g.neutral_leg_length_m - self._lmin
            return all(abs(v - ext) <= NEUTRAL_TOL for v in values)
        for i, v in enumerate(values):
            ref = self.neutral_heave_m if i == 2 else 0.0
            if i == 2 and heave_free:
                continue
            if abs(v - ref) > NEUTRAL_TOL:
                return False
        return True

    def _once(self, word: str, now_s: float) -> bool:
        last = self._sent.get(word)
        if last is not None and now_s - last < REPEAT_S:
            return False
        self._sent[word] = now_s
        return True

    def _target(self, values: tuple[float, ...]) -> tuple[float, ...]:
        if self.mode == LENGTH:
            lmin = self._lmin
            return tuple(lmin + v for v in values)
        if self.mode == MDA:
            return values
        return from_moog(values, self.neutral_heave_m)

    def decode(self, data: bytes, now_s: float, status: HostStatus) -> HostCommand:
        if len(data) != COMMAND.size:
            self.latched |= FAULT["INVALID_FRAME"]
            raise DatagramError("malformed", f"datagram of {len(data)} bytes, expected {COMMAND.size}")
        word, *values = COMMAND.unpack(data)[:7]
        name = _MCW_NAME.get(word)
        if name is None:
            self.latched |= FAULT["INVALID_FRAME"]
            raise DatagramError("malformed", f"unknown motion command word {word}")
        if not all(math.isfinite(v) for v in values):
            self.latched |= FAULT["CMD_RANGE_ERR"]
            raise DatagramError("non_finite", f"{name} with a value that is not finite")
        self.words[name] = self.words.get(name, 0) + 1
        v = tuple(values)
        st = status.state
        if self.disabled:
            return HostCommand(self.mode)       # DISABLED: every word ignored until a restart
        if name == "DISABLE":
            self.disabled = True
            return HostCommand(self.mode, park=st in ("ENGAGING", "ENGAGED"))
        if name == "RESET":
            self.latched = 0
            self.inhibited = False
            return HostCommand(self.mode, reset=st == "FAULT")
        if name == "INHIBIT":
            self.inhibited = True
            return HostCommand(self.mode, park=st in ("ENGAGING", "ENGAGED"))
        if name in ("DOF_MODE", "LENGTH_MODE", "MDA_MODE"):
            want = {"DOF_MODE": DOF, "LENGTH_MODE": LENGTH, "MDA_MODE": MDA}[name]
            if want != self.mode:
                if st not in ("IDLE", "POWER_UP"):
                    self.refuse(f"{name} is accepted only in IDLE (state {st})")
                else:
                    self.mode = want
            return HostCommand(self.mode)
        if name in ("LOW_LIM_ENABLE", "LOW_LIM_DISABLE"):
            return HostCommand(self.mode)       # not supported (docs/host-moog.md): ignored, counted
        if name == "PARK":
            if st in ("ENGAGING", "ENGAGED") and self._once("PARK", now_s):
                return HostCommand(self.mode, park=True)
            return HostCommand(self.mode)
        if name in ("ENGAGE", "START"):
            engage = False
            if st == "IDLE":
                if self.inhibited or self.latched & FAULT["COMM"]:
                    self.refuse(f"{name} refused: {'INHIBITED' if self.inhibited else 'COMM fault latched'}; "
                                "send RESET first")
                elif not self._neutral(v, heave_free=name == "START" and self.mode == DOF):
                    self.refuse(f"{name} refused: every DOF must be at neutral"
                                f"{' (START: heave may be raised)' if name == 'START' else ''}")
                elif name == "START" and self.mode == DOF and v[2] > self.neutral_heave_m + NEUTRAL_TOL:
                    self.refuse("START refused: the start heave must be at or above neutral (heave is down)")
                else:
                    engage = self._once("ENGAGE", now_s)
            # START: the start values (held by the host until ENGAGED) are the first target
            target = self._target(v) if name == "START" else None
            return HostCommand(self.mode, target, now_s, engage=engage)
        # NEW_POSITION
        if self.inhibited:
            return HostCommand(self.mode)
        return HostCommand(self.mode, self._target(v), now_s)

    def rejected(self, reason: str) -> None:
        self.latched |= FAULT["CMD_RANGE_ERR"]

    def stream_lost(self, engaged: bool) -> None:
        if engaged:
            self.latched |= FAULT["COMM"]

    def fault_word(self, faults: tuple[str, ...]) -> int:
        bits = self.latched
        for f in faults:
            bits |= FAULT[FAULT_MAP.get(f, "TORQUE_MON")]
        return bits

    def state_code(self, status: HostStatus) -> int:
        st = status.state
        if self.disabled and st in ("IDLE", "POWER_UP"):
            code = STATE["DISABLED"]
        elif self.inhibited and st in ("IDLE", "PARKING"):
            code = STATE["INHIBITED"]
        elif self.latched & FAULT["COMM"] and st in ("IDLE", "PARKING"):
            code = STATE["FAULT2"]   # a stopped stream: soft park, latched until RESET
        else:
            code = STATE[_STATE_MAP.get(st, "FAULT3")]
        return code | MODE_BITS[self.mode] | (FEEDBACK_LENGTHS if self.mode == LENGTH else 0)

    def feedback(self, status: HostStatus) -> tuple[float, ...]:
        if self.mode == LENGTH:
            lmin = self._lmin
            return tuple(l - lmin for l in status.legs)
        return to_moog(status.pose, self.neutral_heave_m)

    def encode_status(self, status: HostStatus) -> bytes:
        dio = 0x80 if "ESTOP" in status.faults else 0
        if status.state in ("IDLE", "POWER_UP") and status.settled:
            dio |= 0x01   # BASE_AT_HOME
        if status.state in ("ENGAGING", "ENGAGED", "PARKING"):
            dio |= 0x40   # AMP_ENABLE_CMD: the valves are driven
        return RESPONSE.pack(self.fault_word(status.faults), dio, self.state_code(status), *self.feedback(status), 0)

    def counters(self) -> dict[str, Any]:
        return {**super().counters(), "mode": self.mode, "words": dict(self.words), "disabled": self.disabled,
                "inhibited": self.inhibited, "latched_faults": self.latched}
