"""Faults the simulated plant can be given while running (issue 3, item 4).

A :class:`Fault` is a small frozen record; build one with the class methods, which check their
arguments and name the bad one::

    Fault.sensor_stuck("length", 2)          # leg 2's length reading repeats its last code
    Fault.sensor_dropped("pressure", 0, "full")   # reads the top code ("zero": code 0)
    Fault.sensor_spiking("length", 1, amplitude=0.01, probability=0.05)
    Fault.valve_stuck_open(3, opening=1.0)   # spool held at +1 (fully open, extending)
    Fault.supply_loss(remaining_fraction=0.0)
    Fault.external_leak(4, coefficient_m3_per_s_pa=1e-10)
    Fault.payload_change(mass_factor=1.12, com_offset_m=(0, 0, 0))
    Fault.pump_trip()                        # the motor protection drops the pump contactor
    Fault.dump_stuck_closed()                # the dump valve does not open when de-energised
    Fault.oil_temperature(75.0)              # the oil is at 75 °C from now on (a failed cooler)
    Fault.supply_burst(1e-6)                 # a burst supply line: an orifice to tank, m³/(s·√Pa)

``HydraulicPlant.inject(fault)`` applies it from the current time on; ``clear_faults()`` removes
all of them (and restores the payload the plant was built with).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

__all__ = ["Fault", "FaultKind", "CHANNELS"]

FaultKind = Literal["sensor_stuck", "sensor_dropped", "sensor_spiking", "valve_stuck_open",
                    "supply_loss", "external_leak", "payload_change", "pump_trip", "dump_stuck_closed",
                    "oil_temperature", "supply_burst", "precharge_lost"]
CHANNELS = ("length", "pressure")


def _index(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 6:
        raise ValueError(f"fault {name}: expected an integer in [0, 5], got {value!r}")
    return value


def _number(name: str, value: float, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not lo <= value <= hi:
        raise ValueError(f"fault {name}: expected a finite number in [{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def _channel(channel: str) -> str:
    if channel not in CHANNELS:
        raise ValueError(f"fault channel: expected one of {', '.join(CHANNELS)}, got {channel!r}")
    return channel


@dataclass(frozen=True)
class Fault:
    """One injected fault. ``index``: leg, valve or sensor number 0–5 where the kind has one.

    ``value`` by kind: spike amplitude (m or Pa), spool opening (−1…1), remaining supply pressure
    fraction (0…1), leak coefficient (m³/(s·Pa)), payload mass factor; ``probability``: spikes per
    sample; ``level``: "zero" or "full" for a dropped sensor; ``com_offset_m``: true payload CoM
    minus nominal, body frame, for a payload change.
    """

    kind: FaultKind
    index: int = 0
    channel: str = "length"
    value: float = 0.0
    probability: float = 0.0
    level: str = "zero"
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def sensor_stuck(cls, channel: str, index: int) -> "Fault":
        return cls("sensor_stuck", _index("index", index), _channel(channel))

    @classmethod
    def sensor_dropped(cls, channel: str, index: int, level: str = "zero") -> "Fault":
        if level not in ("zero", "full"):
            raise ValueError(f"fault level: expected 'zero' or 'full', got {level!r}")
        return cls("sensor_dropped", _index("index", index), _channel(channel), level=level)

    @classmethod
    def sensor_spiking(cls, channel: str, index: int, amplitude: float, probability: float = 0.01) -> "Fault":
        return cls("sensor_spiking", _index("index", index), _channel(channel),
                   value=_number("amplitude", amplitude, -1e9, 1e9),
                   probability=_number("probability", probability, 0.0, 1.0))

    @classmethod
    def valve_stuck_open(cls, index: int, opening: float = 1.0) -> "Fault":
        return cls("valve_stuck_open", _index("index", index), value=_number("opening", opening, -1.0, 1.0))

    @classmethod
    def supply_loss(cls, remaining_fraction: float = 0.0) -> "Fault":
        return cls("supply_loss", value=_number("remaining_fraction", remaining_fraction, 0.0, 1.0))

    @classmethod
    def external_leak(cls, index: int, coefficient_m3_per_s_pa: float) -> "Fault":
        return cls("external_leak", _index("index", index),
                   value=_number("coefficient_m3_per_s_pa", coefficient_m3_per_s_pa, 0.0, 1e-6))

    @classmethod
    def payload_change(cls, mass_factor: float,
                       com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> "Fault":
        if len(com_offset_m) != 3:
            raise ValueError(f"fault com_offset_m: expected 3 values, got {len(com_offset_m)}")
        off = tuple(_number(f"com_offset_m[{i}]", v, -2.0, 2.0) for i, v in enumerate(com_offset_m))
        return cls("payload_change", value=_number("mass_factor", mass_factor, 0.1, 10.0),
                   com_offset_m=off)  # type: ignore[arg-type]

    @classmethod
    def pump_trip(cls) -> "Fault":
        return cls("pump_trip")

    @classmethod
    def dump_stuck_closed(cls) -> "Fault":
        return cls("dump_stuck_closed")

    @classmethod
    def oil_temperature(cls, temperature_c: float) -> "Fault":
        return cls("oil_temperature", value=_number("temperature_c", temperature_c, -40.0, 200.0))

    @classmethod
    def precharge_lost(cls, remaining_fraction: float = 0.02) -> "Fault":
        """The accumulator's nitrogen leaked out (a torn bladder, a leaking gas valve): its precharge
        is this fraction of the configured one. Inject it with the supply at or below the lowered
        precharge (the accumulator holding no oil), e.g. at the start of a depressurised rig."""
        return cls("precharge_lost", value=_number("remaining_fraction", remaining_fraction, 0.0, 1.0))

    @classmethod
    def supply_burst(cls, coefficient_m3_per_s_sqrt_pa: float) -> "Fault":
        return cls("supply_burst", value=_number("coefficient_m3_per_s_sqrt_pa", coefficient_m3_per_s_sqrt_pa, 0.0, 1e-3))
