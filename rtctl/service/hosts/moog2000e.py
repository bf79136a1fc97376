"""The Moog 6DOF2000E host interface (docs/host-moog.md): 32-byte commands, 40-byte responses,
big-endian, 60 Hz UDP. Facts as public host code uses them (ericloewe/MCIS ``MOOG6DOF2000E.h``).

Axes: the ICD's frame is x forward, y right, z down (aerospace); rtctl's is x forward, y left, z up.
So surge = x, lateral = −y, heave = ``moog_neutral_heave_m`` − z, roll = roll, pitch = −pitch,
yaw = −yaw (a half turn about x). LENGTH mode: six actuator extensions from the shortest leg
(``geometry`` length_min), m, legs in rtctl's order.

The rules both Moog interfaces share are :class:`~.moog.MoogAdapter`'s (ENGAGE only in IDLE with
every DOF at neutral, START with a raised heave, the command mode chosen in IDLE, COMM latched by a
stream that stopped); DISABLE until restart and INHIBIT until RESET are this interface's own. The
executive's rules apply after them.
"""

from __future__ import annotations

import math
import struct
from typing import Any

from .base import DatagramError
from .command import DOF, LENGTH, MDA, HostCommand, HostStatus
from .moog import MoogAdapter, frame_from_moog, frame_to_moog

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
_MODE_WORDS = {"DOF_MODE": DOF, "LENGTH_MODE": LENGTH, "MDA_MODE": MDA}


def from_moog(v: tuple[float, ...], neutral_heave_m: float) -> tuple[float, ...]:
    """(roll, pitch, heave, surge, yaw, lateral) of the ICD → rtctl's (x, y, z, roll, pitch, yaw)."""
    roll, pitch, heave, surge, yaw, lateral = v
    return frame_from_moog(surge, lateral, heave, roll, pitch, yaw, neutral_heave_m)


def to_moog(p: tuple[float, ...], neutral_heave_m: float) -> tuple[float, ...]:
    """rtctl's (x, y, z, roll, pitch, yaw) → the ICD's (roll, pitch, heave, surge, yaw, lateral)."""
    m = frame_to_moog(p, neutral_heave_m)
    return (m["roll"], m["pitch"], m["heave"], m["surge"], m["yaw"], m["lateral"])


class Moog2000EAdapter(MoogAdapter):
    """The 6DOF2000E command word state machine and its response."""

    name = "moog-2000e"
    DROP_REASONS = ("non_finite",)
    COMM_BIT = FAULT["COMM"]

    def __init__(self, cfg: Any, geometry: Any = None) -> None:
        super().__init__(cfg, geometry)
        self.disabled = False      # DISABLE: until the daemon restarts (the ICD: a power cycle)

    def from_icd(self, values: tuple[float, ...]) -> tuple[float, ...]:
        return from_moog(values, self.neutral_heave_m)

    def to_icd(self, pose: tuple[float, ...]) -> tuple[float, ...]:
        return to_moog(pose, self.neutral_heave_m)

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
        self.count(name)
        v = tuple(values)
        st = status.state
        if self.disabled:
            return HostCommand(self.mode)       # DISABLED: every word ignored until a restart
        if name == "DISABLE":
            self.disabled = True
            return HostCommand(self.mode, park=st in ("ENGAGING", "ENGAGED"))
        if name == "RESET":
            return self.reset_word(status)
        if name == "INHIBIT":
            self.inhibited = True
            return HostCommand(self.mode, park=st in ("ENGAGING", "ENGAGED"))
        if name in _MODE_WORDS:
            self.set_mode(name, _MODE_WORDS[name], status)
            return HostCommand(self.mode)
        if name in ("LOW_LIM_ENABLE", "LOW_LIM_DISABLE"):
            return HostCommand(self.mode)       # not supported (docs/host-moog.md): ignored, counted
        if name == "PARK":
            return self.park_word(now_s, status)
        if name in ("ENGAGE", "START"):
            return self.engage_word(name, v, now_s, status)
        return self.position(v, now_s)          # NEW_POSITION

    def rejected(self, reason: str) -> None:
        self.latched |= FAULT["CMD_RANGE_ERR"]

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

    def encode_status(self, status: HostStatus) -> bytes:
        dio = 0x80 if "ESTOP" in status.faults else 0
        if status.state in ("IDLE", "POWER_UP") and status.settled:
            dio |= 0x01   # BASE_AT_HOME
        if status.state in ("ENGAGING", "ENGAGED", "PARKING"):
            dio |= 0x40   # AMP_ENABLE_CMD: the valves are driven
        return RESPONSE.pack(self.fault_word(status.faults), dio, self.state_code(status), *self.feedback(status), 0)

    def counters(self) -> dict[str, Any]:
        return {**super().counters(), "disabled": self.disabled}
