"""In-process simulated backend: the driver contract over a simulated hydraulic plant.

The plant is stepped by the driver: each ``read()`` first advances the plant, holding the currents
of the last ``write()``, then samples it. With ``realtime=True`` the step is the time elapsed on the
driver's clock since the previous read (the embedded simulated rig of ``rtctl run``; a skipped
period simply becomes a longer step); otherwise every read advances exactly ``period_s``
(deterministic, for tests and faster-than-real-time runs).

With the amplifiers disabled the plant gets its valves' true null (zero flow): this models the
rig's blocking safety manifold, so a disabled platform moves only by leakage, not by the unknown
null bias.

Wire-level faults a bridge could show are injected here (``inject_stale_frames``, ``estop``,
``status``), and so are the safety chain's contacts (``estop``, ``gate_closed``, ``run_key``,
``filter_ok``); sensor, valve and power-unit faults belong to the plant. The e-stop loop is
hard-wired through the pump contactor's coil: while it is open the pump cannot run, whatever the
pump output says (the dump valve stays under the executive's control, per ``estop_action``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from rtctl.driver import Driver, DriverState, Measurement, Status

from .safety_chain import chain_inputs

__all__ = ["SimDriver", "PlantLike"]


class PlantLike(Protocol):
    """What the driver needs of a plant (``sim_backend.plant.HydraulicPlant`` has it)."""

    def reset(self, pose: Any = None) -> None: ...
    def step(self, currents_ma: np.ndarray, dt_s: float) -> None: ...
    def measure(self) -> Any: ...


class SimDriver(Driver):
    """The simulated rig behind the driver contract.

    Like every backend it reads its settings from the rig ``config``: the read budget
    (``driver.read_budget_ms``), the error bucket (``driver.error_limit``) and the step of a
    non-real-time read (``executive.period_s``). ``plant``: a plant object, or None to build
    ``HydraulicPlant(config, seed)`` (at rest at its settled pose). ``max_step_s`` caps a real-time
    step (after a pause of the caller, the plant is not asked to integrate seconds in one call).
    ``last_step_s`` (the base class's): wall time the plant itself took in the last read (its step
    and its sampling of the A/D channels, work a real rig's hardware does), so that it counts
    neither as a late frame nor as control compute.
    """

    def __init__(self, config: Any, plant: PlantLike | None = None, *, seed: int = 0, realtime: bool = False,
                 max_step_s: float = 0.02, clock: Callable[[], float] = time.monotonic) -> None:
        dc = config.driver
        super().__init__(read_budget_s=dc.read_budget_ms * 1e-3, error_limit=dc.error_limit, clock=clock)
        self.config = config
        if plant is None:
            from sim_backend.plant import HydraulicPlant

            plant = HydraulicPlant(config, seed=seed)
        self.plant = plant
        self.seed = seed
        self.period_s = float(config.executive.period_s)
        self.realtime = realtime
        self.max_step_s = float(max_step_s)
        # the base class's: a real-time read covers at most max_step_s of rig time, a virtual one a period
        self.rig_max_step_s = self.max_step_s if realtime else self.period_s
        self.estop = False
        self.gate_closed = True
        self.run_key = True
        self.filter_ok = True
        self.status = Status.NONE
        self.steps = 0
        self._stale = 0
        self._seq = 0
        self._last_read: float | None = None
        self._command = np.zeros(6)
        self._zero = np.zeros(6)
        # a plant with a power unit (HydraulicPlant) gives the backend its power-unit I/O
        self._power = hasattr(plant, "set_power_outputs")
        self.power_io = self._power

    @property
    def status(self) -> Status:
        """Bridge status flags the simulated bridge reports (set them to inject a bridge fault)."""
        return self._status

    @status.setter
    def status(self, value: Status) -> None:
        self._status = Status(value)
        self._status_off = self._status
        self._status_on = self._status | Status.VALVES_ENABLED

    def inject_stale_frames(self, n: int) -> None:
        """The next ``n`` reads get no fresh frame (a silent bridge)."""
        self._stale = int(n)

    # ---- hooks ------------------------------------------------------------------------------
    def _do_configure(self) -> None:
        self._command[:] = 0.0
        if self._power:   # the outputs start de-energised: pump off, dump valve open
            self.plant.set_power_outputs(False, False)
        self._last_read = None
        truth = getattr(self.plant, "truth", None)
        bias = getattr(truth, "valve_null_bias_ma", None)
        self._zero[:] = 0.0 if bias is None else bias

    def read(self) -> Measurement:
        if self.state is DriverState.FAULTED:
            self._advance()   # the rig goes on moving while its link is dead (the read then raises)
        return super().read()

    def _advance(self) -> float:
        """Step the plant by this read's time; returns the perf_counter time the step began."""
        plant = self.plant
        now = self.clock()
        if self.realtime:
            dt = 0.0 if self._last_read is None else min(max(now - self._last_read, 0.0), self.max_step_s)
        else:
            dt = self.period_s
        self._last_read = now
        t0 = time.perf_counter()
        if dt > 0.0:
            plant.step(self._command if self.valves_enabled else self._zero, dt)
            self.steps += 1
        return t0

    def _do_read(self, out: Measurement, timeout_s: float) -> bool:
        plant = self.plant
        t0 = self._advance()
        if self._stale > 0:
            self._stale -= 1
            self.last_step_s = time.perf_counter() - t0
            return False
        m = plant.measure()
        self.last_step_s = time.perf_counter() - t0  # the plant's work is not a late frame
        out.lengths_m[:] = m.lengths_m
        out.load_pressures_pa[:] = m.load_pressures_pa
        out.time_s = float(m.time_s)
        self._seq = (self._seq + 1) & 0xFFFF
        out.seq = self._seq
        out.status = self._status_on if self.valves_enabled else self._status_off
        out.estop = bool(self.estop)
        if self._power:
            out.supply_pressure_pa = m.supply_pressure_pa
            out.oil_temperature_c = m.oil_temperature_c
            out.power_inputs = chain_inputs(plant, self.pump_run, self.estop, self.gate_closed, self.run_key,
                                            self.filter_ok)
        return True

    def _do_power_outputs(self, pump_run: bool, dump_closed: bool) -> None:
        if self._power:
            self.plant.set_power_outputs(pump_run, dump_closed)

    def _do_write(self, currents_ma: np.ndarray) -> None:
        self._command[:] = currents_ma

    def _do_enable_valves(self, on: bool) -> None:
        if not on:
            self._command[:] = 0.0
