"""Scaling between the boards' codes and SI values, from the ``valve:``, ``sensors:`` and
``driver.scaling:`` sections of the config (docs/bridge-protocol.md, "Scaling").

The conventions are those of the boards (and of the simulated boards in sim_backend/sensors.py):

* D/A (valve current): bipolar, ``dac_bits`` over ± rated current; code 2^(bits−1) is 0 mA exactly,
  LSB = rated/2^(bits−1), codes clipped to [0, 2^bits − 1].
* A/D, leg length: unipolar over [length_min_m, length_max_m], LSB = range/2^bits.
* A/D, load pressure: bipolar over ± full scale, code 2^(bits−1) is 0 Pa, LSB = 2·FS/2^bits.
* A/D, supply pressure and oil temperature (protocol v2): unipolar over [0, supply_full_scale_pa]
  and [oil_temperature_min_c, oil_temperature_max_c], at the pressure A/D's width.

The wire carries 12-bit valve codes and 16-bit A/D codes, so wider converters are rejected.
Host-side corrections (``driver.scaling``: offsets and valve polarity) are applied only when
``corrections=True``; the bridge (and its emulator) works on raw codes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from rtctl.config import ConfigError

from . import bridge_spec as spec

__all__ = ["Scaling", "WIRE_DAC_BITS", "WIRE_ADC_BITS"]

WIRE_DAC_BITS = spec.WIRE_DAC_BITS   # width of a valve code on the wire
WIRE_ADC_BITS = spec.WIRE_ADC_BITS   # width of a length or pressure code on the wire


class Scaling:
    """Code ↔ SI conversions for the six valves, six lengths and six load pressures."""

    def __init__(self, *, rated_current_ma: float, dac_bits: int, length_min_m: float, length_max_m: float,
                 length_bits: int, pressure_full_scale_pa: float, pressure_bits: int,
                 length_offset_m: Sequence[float] = (0.0,) * 6, pressure_offset_pa: Sequence[float] = (0.0,) * 6,
                 valve_polarity: Sequence[int] = (1,) * 6, supply_full_scale_pa: float = 4e7,
                 oil_temperature_min_c: float = -20.0, oil_temperature_max_c: float = 130.0) -> None:
        self.dac_bits = int(dac_bits)
        self.dac_half = 1 << (self.dac_bits - 1)
        self.dac_top = (1 << self.dac_bits) - 1
        self.current_lsb_ma = rated_current_ma / self.dac_half
        self.length_min_m = float(length_min_m)
        self.length_bits = int(length_bits)
        self.length_top = (1 << self.length_bits) - 1
        self.length_lsb_m = (length_max_m - length_min_m) / (1 << self.length_bits)
        self.pressure_bits = int(pressure_bits)
        self.pressure_half = 1 << (self.pressure_bits - 1)
        self.pressure_top = (1 << self.pressure_bits) - 1
        self.pressure_lsb_pa = 2.0 * pressure_full_scale_pa / (1 << self.pressure_bits)
        self.length_offset_m = tuple(float(v) for v in length_offset_m)
        self.pressure_offset_pa = tuple(float(v) for v in pressure_offset_pa)
        self.valve_polarity = tuple(int(v) for v in valve_polarity)
        self.supply_lsb_pa = float(supply_full_scale_pa) / (1 << self.pressure_bits)
        self.oil_min_c = float(oil_temperature_min_c)
        self.oil_lsb_c = (float(oil_temperature_max_c) - self.oil_min_c) / (1 << self.pressure_bits)

    @classmethod
    def from_config(cls, cfg, *, corrections: bool = True) -> "Scaling":
        """From a RigConfig; ConfigError if a converter is wider than the wire carries."""
        s = cfg.sensors
        for key, bits, wire in (("sensors.dac_bits", s.dac_bits, WIRE_DAC_BITS),
                                ("sensors.length_adc_bits", s.length_adc_bits, WIRE_ADC_BITS),
                                ("sensors.pressure_adc_bits", s.pressure_adc_bits, WIRE_ADC_BITS)):
            if bits > wire:
                raise ConfigError(key, f"{bits} bits is wider than the bridge protocol carries (at most {wire})")
        sc = cfg.driver.scaling
        extra = dict(length_offset_m=sc.length_offset_m, pressure_offset_pa=sc.pressure_offset_pa,
                     valve_polarity=sc.valve_polarity) if corrections else {}
        return cls(rated_current_ma=cfg.valve.rated_current_ma, dac_bits=s.dac_bits,
                   length_min_m=s.length_min_m, length_max_m=s.length_max_m, length_bits=s.length_adc_bits,
                   pressure_full_scale_pa=s.pressure_full_scale_pa, pressure_bits=s.pressure_adc_bits,
                   supply_full_scale_pa=s.supply_full_scale_pa, oil_temperature_min_c=s.oil_temperature_min_c,
                   oil_temperature_max_c=s.oil_temperature_max_c, **extra)

    # ---- valve currents (host encodes, bridge decodes) ------------------------------------------
    @property
    def null_code(self) -> int:
        return self.dac_half

    def current_to_code(self, current_ma: float, leg: int = 0) -> int:
        """D/A code for a current in mA (polarity applied, rounded, clipped). ValueError if not finite."""
        x = current_ma * self.valve_polarity[leg]
        if not math.isfinite(x):
            raise ValueError(f"valve {leg}: current {current_ma!r} mA is not finite")
        code = math.floor(x / self.current_lsb_ma + 0.5) + self.dac_half
        return 0 if code < 0 else (self.dac_top if code > self.dac_top else code)

    def code_to_current(self, code: int) -> float:
        """The current in mA a D/A code puts out (bridge side: raw, no polarity)."""
        return (code - self.dac_half) * self.current_lsb_ma

    # ---- lengths and pressures (bridge encodes, host decodes) -----------------------------------
    def length_to_code(self, length_m: float) -> int:
        code = math.floor((length_m - self.length_min_m) / self.length_lsb_m + 0.5)
        return 0 if code < 0 else (self.length_top if code > self.length_top else code)

    def code_to_length(self, code: int, leg: int = 0) -> float:
        return self.length_min_m + code * self.length_lsb_m + self.length_offset_m[leg]

    def pressure_to_code(self, pressure_pa: float) -> int:
        code = math.floor(pressure_pa / self.pressure_lsb_pa + 0.5) + self.pressure_half
        return 0 if code < 0 else (self.pressure_top if code > self.pressure_top else code)

    def code_to_pressure(self, code: int, leg: int = 0) -> float:
        return (code - self.pressure_half) * self.pressure_lsb_pa + self.pressure_offset_pa[leg]

    # ---- the power unit's analog inputs (protocol v2; bridge encodes, host decodes) ---------------
    def _unipolar(self, x: float, lo: float, lsb: float) -> int:
        if not math.isfinite(x):
            return 0                      # no such input (NaN): code 0
        code = math.floor((x - lo) / lsb + 0.5)
        return 0 if code < 0 else (self.pressure_top if code > self.pressure_top else code)

    def supply_to_code(self, pressure_pa: float) -> int:
        return self._unipolar(pressure_pa, 0.0, self.supply_lsb_pa)

    def code_to_supply(self, code: int) -> float:
        return code * self.supply_lsb_pa

    def oil_to_code(self, temperature_c: float) -> int:
        return self._unipolar(temperature_c, self.oil_min_c, self.oil_lsb_c)

    def code_to_oil(self, code: int) -> float:
        return self.oil_min_c + code * self.oil_lsb_c
