"""The simulated rig's safety chain and power-unit contacts, as every simulated backend reads them:
the in-process driver (sim_backend/driver.py), the bridge emulator (sim_backend/bridge_emulator.py)
and the firmware's analog front end (sim_backend/analog_frontend.py).

Four contacts are the test's to set (the e-stop loop, the gate interlock, the maintenance key, the
filter's switch); two come from the plant (the pump contactor's auxiliary contact, the tank
thermostat). The e-stop loop is hard-wired through the contactor's coil: while it is open the pump
cannot run, whatever its output says. A plant without a power unit (a test plant) has a contactor
that follows its output and oil that is never hot; its supply and oil read NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rtctl.driver import PowerInput

__all__ = ["SafetyChain", "chain_inputs", "analog_inputs"]

_ESTOP, _GATE, _KEY, _PUMP, _FILTER, _TEMP = (int(PowerInput.ESTOP_LOOP_CLOSED), int(PowerInput.GATE_CLOSED),
                                             int(PowerInput.RUN_KEY), int(PowerInput.PUMP_RUNNING),
                                             int(PowerInput.FILTER_OK), int(PowerInput.OIL_TEMP_OK))


@dataclass
class SafetyChain:
    """The contacts a test sets; :meth:`inputs` reads all six (PowerInput bits, set = healthy)."""

    estop: bool = False          # an e-stop is pressed: the loop is open
    gate_closed: bool = True
    run_key: bool = True
    filter_ok: bool = True

    def inputs(self, plant: Any, pump_out: bool) -> int:
        """The six inputs now (:func:`chain_inputs`)."""
        return chain_inputs(plant, pump_out, self.estop, self.gate_closed, self.run_key, self.filter_ok)

    def set(self, **contacts: bool) -> None:
        """Set contacts by name (estop, gate_closed, run_key, filter_ok); KeyError names a wrong one."""
        for k, v in contacts.items():
            if k not in ("estop", "gate_closed", "run_key", "filter_ok"):
                raise KeyError(f"no safety-chain contact {k!r}")
            setattr(self, k, bool(v))


def chain_inputs(plant: Any, pump_out: bool, estop: bool, gate_closed: bool, run_key: bool, filter_ok: bool) -> int:
    """The six inputs (PowerInput bits); ``pump_out``: the pump output as driven (a plant without
    a power unit has a contactor that follows it). Opens the plant's contactor coil while the e-stop
    loop is open."""
    if hasattr(plant, "estop_loop_open"):
        plant.estop_loop_open = bool(estop)
        pump, hot = plant.pump_contactor, not plant.oil_temperature_ok
    else:
        pump, hot = pump_out and not estop, False
    return ((0 if estop else _ESTOP) | (_GATE if gate_closed else 0) | (_KEY if run_key else 0)
            | (_PUMP if pump else 0) | (_FILTER if filter_ok else 0) | (0 if hot else _TEMP))


def analog_inputs(m: Any) -> tuple[float, float]:
    """(supply pressure Pa, oil temperature °C) of a plant measurement; NaN where it has none."""
    return float(getattr(m, "supply_pressure_pa", float("nan"))), float(getattr(m, "oil_temperature_c", float("nan")))
