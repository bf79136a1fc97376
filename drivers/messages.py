"""The bridge protocol's messages, independent of the transport (docs/bridge-protocol.md).

Mutable, slotted, reused from cycle to cycle (nothing allocates on the 1 ms path). Codes are raw
converter codes (see drivers/scaling.py); sequence numbers wrap at the transport's width (8 bits
on CAN, 16 on serial).
"""

from __future__ import annotations

from . import bridge_spec as spec

__all__ = ["Command", "Feedback", "StatusReport", "ConfigMessage", "PROTOCOL_VERSION", "PROTOCOL_VERSIONS",
           "FLAG_ESTOP", "STATUS_FLAG_MASK", "ENABLE", "PUMP_RUN", "DUMP_CLOSE", "CMD_FLAG_MASK", "POWER_INPUT_MASK",
           "POWER_OUT_PUMP_RUN", "POWER_OUT_DUMP_CLOSED", "uses_v2"]

PROTOCOL_VERSION = spec.PROTOCOL_VERSION
PROTOCOL_VERSIONS = spec.PROTOCOL_VERSIONS

ENABLE = 1 << spec.CMD_FLAGS["ENABLE"]        # command flags: bit 0 enables the valve amplifiers
PUMP_RUN = 1 << spec.CMD_FLAGS["PUMP_RUN"]    # v2: the pump contactor's coil
DUMP_CLOSE = 1 << spec.CMD_FLAGS["DUMP_CLOSE"]  # v2: the dump valve's solenoid (energised: closed)
CMD_FLAG_MASK = ENABLE | PUMP_RUN | DUMP_CLOSE
# the v2 power byte: the six inputs (rtctl.driver.PowerInput's bits), then the two outputs as driven
POWER_INPUT_MASK = sum(1 << b for n, b in spec.POWER_BITS.items() if not n.startswith("OUT_"))
POWER_OUT_PUMP_RUN = 1 << spec.POWER_BITS["OUT_PUMP_RUN"]
POWER_OUT_DUMP_CLOSED = 1 << spec.POWER_BITS["OUT_DUMP_CLOSED"]
# Feedback/status flags: bits 0-4 are rtctl.driver.Status; bit 7 is the e-stop input.
STATUS_FLAG_MASK = 0x1F
FLAG_ESTOP = 1 << spec.STATUS_FLAGS["ESTOP"]


class Command:
    """Host → bridge, every cycle: six D/A codes, the amplifier enable, a sequence number, and (v2)
    the power unit's two outputs: ``pump_run`` and ``dump_close`` (the dump valve's solenoid
    energised, i.e. the valve held closed)."""

    __slots__ = ("seq", "enable", "codes", "pump_run", "dump_close")

    def __init__(self, seq: int = 0, enable: bool = False, codes: list[int] | None = None, pump_run: bool = False,
                 dump_close: bool = False) -> None:
        self.seq = seq
        self.enable = enable
        self.codes = list(codes) if codes is not None else [0] * 6
        self.pump_run = pump_run
        self.dump_close = dump_close

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Command) and (self.seq, self.enable, self.codes, self.pump_run, self.dump_close) == (
            other.seq, other.enable, other.codes, other.pump_run, other.dump_close)

    def __repr__(self) -> str:
        return (f"Command(seq={self.seq}, enable={self.enable}, codes={self.codes}, pump_run={self.pump_run}, "
                f"dump_close={self.dump_close})")


def uses_v2(cmd: Command) -> bool:
    """The command asks for something only protocol v2 carries (a power-unit output)."""
    return bool(cmd.pump_run or cmd.dump_close)


class Feedback:
    """Bridge → host, in reply to each command (same ``seq``): six length and six pressure codes,
    status flags. ``pressures_seq`` is the seq of the cycle the pressure codes came from (on
    classic CAN each pressure group is sent every fourth cycle). ``version`` 2 adds the power unit:
    ``power`` (the inputs and outputs, spec.POWER_BITS), the supply pressure and oil temperature
    codes, and ``power_seq``, the seq they came from (on classic CAN every second cycle)."""

    __slots__ = ("seq", "flags", "length_codes", "pressure_codes", "pressures_seq", "version", "power",
                 "supply_code", "oil_code", "power_seq")

    def __init__(self, seq: int = 0, flags: int = 0, length_codes: list[int] | None = None,
                 pressure_codes: list[int] | None = None, pressures_seq: int = -1, version: int = 1,
                 power: int = 0, supply_code: int = 0, oil_code: int = 0, power_seq: int = -1) -> None:
        self.seq = seq
        self.flags = flags
        self.length_codes = list(length_codes) if length_codes is not None else [0] * 6
        self.pressure_codes = list(pressure_codes) if pressure_codes is not None else [0] * 6
        self.pressures_seq = pressures_seq
        self.version = version
        self.power = power
        self.supply_code = supply_code
        self.oil_code = oil_code
        self.power_seq = power_seq

    def _key(self) -> tuple:
        # a v1 feedback has no power unit: it equals a v2 one whose power fields are all zero
        v2 = (self.power, self.supply_code, self.oil_code) if self.version >= 2 else (0, 0, 0)
        return self.seq, self.flags, self.length_codes, self.pressure_codes, v2

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Feedback) and self._key() == other._key()

    def __repr__(self) -> str:
        v2 = (f", power={self.power:#x}, supply_code={self.supply_code}, oil_code={self.oil_code}"
              if self.version >= 2 else "")
        return (f"Feedback(seq={self.seq}, flags={self.flags:#x}, length_codes={self.length_codes}, "
                f"pressure_codes={self.pressure_codes}, version={self.version}{v2})")


class StatusReport:
    """Bridge → host heartbeat, every 10 ms on the bridge's own timer, and in reply to a config
    message. Counters wrap at their field width."""

    __slots__ = ("counter", "flags", "commands_received", "frame_errors", "watchdog_trips", "last_cmd_seq",
                 "watchdog_ms_x10", "version")
    FIELDS = __slots__

    def __init__(self, counter: int = 0, flags: int = 0, commands_received: int = 0, frame_errors: int = 0,
                 watchdog_trips: int = 0, last_cmd_seq: int = 0, watchdog_ms_x10: int = 0,
                 version: int = PROTOCOL_VERSION) -> None:
        self.counter = counter
        self.flags = flags
        self.commands_received = commands_received
        self.frame_errors = frame_errors
        self.watchdog_trips = watchdog_trips
        self.last_cmd_seq = last_cmd_seq
        self.watchdog_ms_x10 = watchdog_ms_x10
        self.version = version

    def as_tuple(self) -> tuple[int, ...]:
        return tuple(getattr(self, f) for f in self.FIELDS)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, StatusReport) and self.as_tuple() == other.as_tuple()

    def __repr__(self) -> str:
        return "StatusReport(" + ", ".join(f"{f}={getattr(self, f)}" for f in self.FIELDS) + ")"


class ConfigMessage:
    """Host → bridge at configure(): the hardware watchdog time and the protocol version; the
    bridge answers with a StatusReport echoing both."""

    __slots__ = ("watchdog_ms_x10", "version")

    def __init__(self, watchdog_ms_x10: int = 50, version: int = PROTOCOL_VERSION) -> None:
        self.watchdog_ms_x10 = watchdog_ms_x10
        self.version = version

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ConfigMessage) and (self.watchdog_ms_x10, self.version) == (
            other.watchdog_ms_x10, other.version)

    def __repr__(self) -> str:
        return f"ConfigMessage(watchdog_ms_x10={self.watchdog_ms_x10}, version={self.version})"
