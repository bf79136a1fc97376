"""The hydraulic power unit and the safety chain in the executive (issue 24): pressure
sequencing, the dump valve, the interlocks, and the checks of faults the valves cannot stop.

Sequencing (states of :mod:`.states`)::

    POWER_UP ──► PRESSURISING: pump run; once its contactor's feedback is in and
                 power_unit.dump_close_delay_s has passed (an unloaded start), the dump valve
                 closes; IDLE once the supply reads power_unit.supply_ready_pa
    PARKING ──► DEPRESSURISING (power_unit.depressurise_after_park): pump off, dump valve open;
                 IDLE once the supply is below power_unit.depressurised_pa
    FAULT: the settle's end de-energises both (the energy is removed); RESET ──► PRESSURISING

ENGAGE is refused, with the reason, unless the supply is ready and the chain is closed
(:meth:`PowerUnit.engage_refusal`); with ``power_unit.dump_valve: driver`` a backend without
power-unit I/O is refused too.

Checks of every fresh frame (:meth:`PowerUnit.judge`), each a fault of its own: the gate and the
maintenance key while the valves drive the platform (GATE_OPEN, MAINTENANCE_KEY), the pump
contactor's feedback while the pump is commanded (PUMP_TRIP), the supply while driving
(SUPPLY_LOSS), the oil temperature (OVER_TEMPERATURE), and a leg that runs away from its valve
command (ACT_RUNAWAY, :func:`runaway_check`). The last three are :data:`~.states.DUMP_FAULTS`:
the valves cannot settle them, so the dump valve opens at once (:meth:`PowerUnit.dump`), also when
one is found while another fault's settle runs. How the platform came down is in
``came_down`` (the status, the ``came_down`` event).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from rtctl.driver import PowerInput

from .states import Fault, State

__all__ = ["PowerUnit", "runaway_check"]

_ESTOP, _GATE, _KEY, _PUMP, _FILTER, _TEMP = (int(PowerInput.ESTOP_LOOP_CLOSED), int(PowerInput.GATE_CLOSED),
                                             int(PowerInput.RUN_KEY), int(PowerInput.PUMP_RUNNING),
                                             int(PowerInput.FILTER_OK), int(PowerInput.OIL_TEMP_OK))
_S_ENGAGING, _S_ENGAGED, _S_PARKING, _S_FAULT = State.ENGAGING, State.ENGAGED, State.PARKING, State.FAULT
_S_PRESS, _S_DEPRESS, _S_IDLE = State.PRESSURISING, State.DEPRESSURISING, State.IDLE
_DRIVING = frozenset({State.ENGAGING, State.ENGAGED, State.PARKING})


@njit(cache=True)
def runaway_check(lengths, t_s, ring, ring_t, ring_u, k, n_win, u, vmax_per_u, margin, count, limit, vel, u_mean):
    """One frame of the runaway check; returns the first leg that ran away (or −1).

    ``ring`` (n_win, 6) / ``ring_t`` (n_win,) / ``ring_u`` (n_win, 6): the last n_win frames'
    lengths (m), times (s) and valve commands; ``k``: this frame's number (its slot is k % n_win).
    ``u``: the normalised valve commands (−1…1) the valves hold now; ``vmax_per_u``: the fastest leg
    speed per unit command (rated-flow law at twice the supply drop). A leg's mean speed v over the
    window is explained by the mean command ū over the same window when −margin ≤ v·sign(ū) ≤
    |ū|·vmax_per_u + margin (|v| ≤ margin at ū = 0): the same window for both, so that a leg still
    coasting while the controller already brakes it (the command reverses first) is no runaway.
    ``count`` (int, 6) counts the frames in a row a leg was not explained, and the check trips at
    ``limit``. ``vel``, ``u_mean``: the window's speeds and mean commands, out."""
    slot = k % n_win
    have = k >= n_win
    dt = t_s - ring_t[slot] if have else 0.0
    hit = -1
    for i in range(6):
        if have and dt > 0.0:
            v = (lengths[i] - ring[slot, i]) / dt
        else:
            v = 0.0
        vel[i] = v
        ring_u[slot, i] = u[i]
        s = 0.0
        for j in range(n_win):
            s += ring_u[j, i]
        ui = s / n_win
        u_mean[i] = ui
        if ui > 0.0:
            ok = -margin <= v <= ui * vmax_per_u + margin
        elif ui < 0.0:
            ok = ui * vmax_per_u - margin <= v <= margin
        else:
            ok = abs(v) <= margin
        if ok:
            count[i] = 0
        else:
            count[i] += 1
            if count[i] >= limit and hit < 0:
                hit = i
        ring[slot, i] = lengths[i]
    ring_t[slot] = t_s
    return hit


class PowerUnit:
    """The power unit's sequencing and checks for one executive ``ex`` (its driver, supervisor,
    settle, currents). ``enabled``: the driver has power-unit I/O; otherwise the sequencing steps
    are skipped and only :meth:`engage_refusal` speaks (with ``dump_valve: driver``)."""

    def __init__(self, ex: Any, config: Any) -> None:
        self.ex = ex
        pc = config.power_unit
        self.cfg = pc
        self.enabled = bool(getattr(ex.driver, "power_io", False))
        self.dump_required = pc.dump_valve == "driver"
        self.period_s = config.executive.period_s
        self.t0_s = 0.0                 # the present sequencing step's start (loop time)
        self.pump_since_s: float | None = None   # the pump commanded on since (loop time); None: off
        self.dumped = False             # the dump valve is open because of a fault (or after one)
        self.dump_since_s: float | None = None
        self.closed_since_s = 0.0       # the dump valve commanded closed since (loop time)
        self.came_down: list[str] = []  # how the platform came down, per fault (the record)
        self.filter_warned = False
        self.charge_from_s: float | None = None   # the precharge check: the supply passed check_from_pa (loop time)
        self.charge_armed: bool | None = None   # ... having started below it; None: no reading yet
        v, h = config.valve, config.hydraulics
        self._rated_ma = v.rated_current_ma
        self._vmax_per_u = v.rated_flow_m3ps * math.sqrt(2.0 * (h.supply_pressure_pa - h.return_pressure_pa)
                                                         / v.rated_drop_pa) / h.piston_area_m2
        self._n_win = max(2, int(round(pc.runaway_window_s / self.period_s)))
        self._ring = np.zeros((self._n_win, 6))
        self._ring_t = np.zeros(self._n_win)
        self._k = 0
        self._u = np.zeros(6)
        self._ring_u = np.zeros((self._n_win, 6))
        self._u_mean = np.zeros(6)
        self._count = np.zeros(6, dtype=np.int64)
        self._vel = np.zeros(6)
        self._limit = max(1, int(math.ceil(pc.runaway_time_s / self.period_s - 1e-9)))
        self.supply_pa = float("nan")
        self.oil_c = float("nan")
        self.inputs = 0
        runaway_check(np.zeros(6), 0.0, self._ring.copy(), self._ring_t.copy(), self._ring_u.copy(), 0, self._n_win,
                      self._u, 1.0, 1.0, self._count.copy(), self._limit, self._vel, self._u_mean)   # compile / cache

    # ------------------------------------------------------------------ outputs
    def _outputs(self, pump: bool, dump_closed: bool) -> None:
        ex = self.ex
        if pump and self.pump_since_s is None:
            self.pump_since_s = ex.t_s
        elif not pump:
            self.pump_since_s = None
        if not dump_closed and ex.driver.dump_closed:
            self.dump_since_s = ex.t_s
        if dump_closed and not ex.driver.dump_closed:
            self.closed_since_s = ex.t_s
        ex.driver.set_power_outputs(pump, dump_closed)

    def remove_energy(self, why: str) -> None:
        """Pump off, dump valve open (the end of a fault settle, a category-0 stop)."""
        if not self.enabled:
            return
        was = self.ex.driver.dump_closed
        self._outputs(False, False)
        if was:
            self.ex._event("dump_valve", action="open", why=why)

    def dump(self, fault: Fault, cause: str, valves_off: bool = False) -> None:
        """A fault the valves cannot settle: pump off and the dump valve open now. The settle goes on
        meanwhile (``valves_off`` False): while the blocking manifold closes (~0.2 s) the valves
        that still work bring their legs to rest smoothly, instead of a blocked platform ringing on
        its oil columns; ``valves_off`` (estop_action: disable, a category-0 stop): valves off too."""
        ex = self.ex
        self.dumped = True
        if valves_off and (ex.driver.valves_enabled or ex.settle.phase.name not in ("DONE", "NONE")):
            ex.settle.finish(remove_energy=False)
        if not self.enabled:
            how = (f"{fault.name}: no dump valve on this rig (power_unit.dump_valve: {self.cfg.dump_valve}); "
                   "the platform comes down as the fault allows")
        else:
            self._outputs(False, False)
            how = (f"{fault.name}: dump valve opened{', valves off' if valves_off else ''}; the legs come down on "
                   f"their descent regulators once the blocking manifold closes ({cause})")
        self.note_came_down(how)

    def note_came_down(self, how: str) -> None:
        self.came_down.append(how)
        self.ex._event("came_down", level="warning", how=how)

    # ------------------------------------------------------------------ sequencing
    def after_power_up(self, cause: str) -> None:
        """POWER_UP is over: PRESSURISING (with power-unit I/O) or straight to IDLE."""
        if self.enabled:
            self.begin_pressurise(cause)
        else:
            self.ex.supervisor.goto(_S_IDLE, cause)

    def begin_pressurise(self, cause: str) -> None:
        self.t0_s = self.ex.t_s
        self.dumped = False
        self.charge_from_s = None
        self.charge_armed = None   # decided on PRESSURISING's first reading (POWER_UP reads no supply)
        self._outputs(True, False)   # the pump starts unloaded: the dump valve still open
        self.ex.supervisor.goto(_S_PRESS, cause)

    def begin_depressurise(self, cause: str) -> None:
        self.t0_s = self.ex.t_s
        self._outputs(False, False)
        self.ex.supervisor.goto(_S_DEPRESS, cause)

    def sequence(self, t_s: float) -> None:
        """One cycle of PRESSURISING or DEPRESSURISING (on the newest readings)."""
        ex, pc = self.ex, self.cfg
        st = ex.state
        since = t_s - self.t0_s
        if st is _S_PRESS:
            pump_in = bool(self.inputs & _PUMP)
            if pump_in and not ex.driver.dump_closed and since >= pc.dump_close_delay_s:
                self._outputs(True, True)
            if self.charge_armed is None and math.isfinite(self.supply_pa):
                self.charge_armed = self.supply_pa < pc.accumulator_check_from_pa
            if self.charge_from_s is None and self.supply_pa >= pc.accumulator_check_from_pa:
                self.charge_from_s = t_s
            if ex.driver.dump_closed and pump_in and self.supply_pa >= pc.supply_ready_pa and \
                    t_s - self.closed_since_s >= pc.manifold_open_time_s - 1e-9:
                if self._charged_too_fast(t_s):
                    ex.supervisor.trip(Fault.ACCUMULATOR, self._charge_cause(t_s))
                else:
                    ex.supervisor.goto(_S_IDLE, f"supply ready: {self.supply_pa / 1e5:.1f} bar")
            elif since > pc.pressurise_timeout_s:
                ex.supervisor.trip(Fault.SUPPLY_NOT_READY,
                                   f"the supply reads {self.supply_pa / 1e5:.1f} bar after {since:.1f} s, below "
                                   f"power_unit.supply_ready_pa = {pc.supply_ready_pa / 1e5:g} bar "
                                   f"(power_unit.pressurise_timeout_s)")
        elif st is _S_DEPRESS:
            if self.supply_pa < pc.depressurised_pa:
                ex.supervisor.goto(_S_IDLE, f"depressurised: {self.supply_pa / 1e5:.1f} bar")
            elif self._dump_failed(t_s):
                ex.supervisor.trip(Fault.DUMP_VALVE, self._dump_failed_cause(t_s))
            elif since > pc.depressurise_timeout_s:
                ex.supervisor.trip(Fault.TIMEOUT, f"DEPRESSURISING took longer than {pc.depressurise_timeout_s:g} s "
                                   f"(the supply reads {self.supply_pa / 1e5:.1f} bar)")

    def _charged_too_fast(self, t_s: float) -> bool:
        """The charge from accumulator_check_from_pa to supply_ready_pa took less than
        accumulator_charge_min_s: the accumulator's gas took (almost) no oil."""
        pc = self.cfg
        return (pc.accumulator_charge_min_s > 0.0 and self.charge_armed and self.charge_from_s is not None
                and t_s - self.charge_from_s < pc.accumulator_charge_min_s)

    def _charge_cause(self, t_s: float) -> str:
        pc = self.cfg
        return (f"the supply rose from {pc.accumulator_check_from_pa / 1e5:g} to {self.supply_pa / 1e5:.1f} bar in "
                f"{t_s - self.charge_from_s:.2f} s, faster than power_unit.accumulator_charge_min_s = "
                f"{pc.accumulator_charge_min_s:g} s: the accumulator's gas precharge is low or lost, and the supply "
                "has no reserve for a settle; check and recharge its nitrogen before ENGAGE")

    def _dump_failed(self, t_s: float) -> bool:
        """The dump valve has been open for power_unit.depressurise_timeout_s / 10 (at least 1 s)
        and the supply is still above supply_low_pa: it did not open."""
        if self.dump_since_s is None or self.ex.driver.dump_closed:
            return False
        return t_s - self.dump_since_s > max(1.0, 0.1 * self.cfg.depressurise_timeout_s) and \
            self.supply_pa > self.cfg.supply_low_pa

    def _dump_failed_cause(self, t_s: float) -> str:
        return (f"the dump valve has been de-energised for {t_s - self.dump_since_s:.1f} s and the supply still "
                f"reads {self.supply_pa / 1e5:.1f} bar (above power_unit.supply_low_pa = "
                f"{self.cfg.supply_low_pa / 1e5:g} bar): it did not open; the accumulator holds its energy, the "
                "pump is off: bleed it by hand before work on the rig")

    @property
    def depressurised(self) -> bool:
        """The supply is below ``power_unit.depressurised_pa``, where DEPRESSURISING ends."""
        return self.supply_pa < self.cfg.depressurised_pa

    def after_park(self) -> None:
        """PARK reached the settled position: DEPRESSURISING, or IDLE."""
        ex = self.ex
        ex.valves_off()
        if self.enabled and self.cfg.depressurise_after_park:
            self.begin_depressurise("settled position reached")
        else:
            ex.supervisor.goto(_S_IDLE, "settled position reached")

    # ------------------------------------------------------------------ commands
    def supply_text(self) -> str:
        return (f"the supply reads {self.supply_pa / 1e5:.1f} bar, ready at power_unit.supply_ready_pa = "
                f"{self.cfg.supply_ready_pa / 1e5:g} bar")

    def engage_refusal(self) -> str:
        """Why ENGAGE cannot start now ("" when it can)."""
        ex, pc = self.ex, self.cfg
        if not self.enabled:
            if self.dump_required:
                return (f"ENGAGE refused: power_unit.dump_valve is 'driver' but the {ex.config.driver.backend} "
                        "backend has no power-unit I/O, so no dump valve can remove the energy of a fault the valves "
                        "cannot stop (a stuck-open valve); set power_unit.dump_valve: none if the rig has no dump valve")
            return ""
        i = self.inputs
        for bit, what in ((_ESTOP, "the e-stop loop is open"), (_GATE, "the gate interlock is open"),
                          (_KEY, "the maintenance key is not at RUN"), (_PUMP, "the pump is not running (pressurise first)"),
                          (_TEMP, "the oil over-temperature input is active")):
            if not i & bit:
                return f"ENGAGE refused: {what}"
        if not ex.driver.dump_closed:
            return "ENGAGE refused: the dump valve is open (pressurise first)"
        if not self.supply_pa >= pc.supply_ready_pa:
            return (f"ENGAGE refused: the supply reads {self.supply_pa / 1e5:.1f} bar, below "
                    f"power_unit.supply_ready_pa = {pc.supply_ready_pa / 1e5:g} bar (pressurise first)")
        if self.oil_c > pc.oil_temperature_max_c:
            return (f"ENGAGE refused: the oil is at {self.oil_c:.1f} °C, above power_unit.oil_temperature_max_c "
                    f"= {pc.oil_temperature_max_c:g} °C")
        return ""

    # ------------------------------------------------------------------ the checks
    def judge(self, m: Any, st: State, t_s: float, lengths_trusted: bool) -> tuple[Fault, str]:
        """The power unit's and the chain's checks of one fresh frame ``m`` in state ``st``;
        (Fault.NONE, "") when none trips. ``lengths_trusted``: the lengths passed their checks
        (the runaway check needs them)."""
        if not self.enabled:
            return Fault.NONE, ""
        pc = self.cfg
        ex = self.ex
        self.supply_pa, self.oil_c, i = m.supply_pressure_pa, m.oil_temperature_c, int(m.power_inputs)
        self.inputs = i
        fault = Fault.NONE
        cause = ""
        driving = st in _DRIVING
        if lengths_trusted:
            hit = self._runaway(m, t_s)
            if hit >= 0 and st is not _S_FAULT or hit >= 0 and ex.driver.dump_closed:
                fault, cause = Fault.ACT_RUNAWAY, self._runaway_cause(hit)
        if fault is not Fault.NONE:
            return fault, cause
        if st is _S_FAULT:
            return Fault.NONE, ""
        if not i & _ESTOP:
            return Fault.ESTOP, "e-stop loop open (power-unit input)"
        if driving and not i & _GATE:
            return Fault.GATE_OPEN, f"the gate interlock opened during {st.name}"
        if driving and not i & _KEY:
            return Fault.MAINTENANCE_KEY, f"the maintenance key left RUN during {st.name}"
        if self.pump_since_s is not None and not i & _PUMP and t_s - self.pump_since_s > pc.pump_feedback_time_s:
            return Fault.PUMP_TRIP, (f"the pump is commanded on and its contactor's feedback is missing "
                                     f"(power_unit.pump_feedback_time_s = {pc.pump_feedback_time_s:g} s)")
        hot = not i & _TEMP or self.oil_c > pc.oil_temperature_max_c
        if hot and (driving or self.pump_since_s is not None):
            return Fault.OVER_TEMPERATURE, (f"oil {self.oil_c:.1f} °C (power_unit.oil_temperature_max_c = "
                                            f"{pc.oil_temperature_max_c:g} °C), thermostat input "
                                            f"{'ok' if i & _TEMP else 'open'}")
        if driving and not self.supply_pa >= pc.supply_low_pa:
            return Fault.SUPPLY_LOSS, (f"the supply reads {self.supply_pa / 1e5:.1f} bar during {st.name}, below "
                                       f"power_unit.supply_low_pa = {pc.supply_low_pa / 1e5:g} bar")
        if not i & _FILTER and not self.filter_warned:
            self.filter_warned = True
            ex._event("power_unit_warning", level="warning", warning="the filter is clogged (FILTER_OK input open)")
        elif i & _FILTER:
            self.filter_warned = False
        return Fault.NONE, ""

    def judge_dump(self, t_s: float) -> tuple[Fault, str]:
        """In FAULT after a dump: the supply must have discharged (the dump valve opened)."""
        if self.enabled and self.dumped and self._dump_failed(t_s):
            self.dumped = False   # once
            return Fault.DUMP_VALVE, self._dump_failed_cause(t_s)
        return Fault.NONE, ""

    def _runaway(self, m: Any, t_s: float) -> int:
        ex = self.ex
        if ex.driver.valves_enabled:
            np.subtract(ex.currents_ma, ex.valve_null_ma, out=self._u)
            self._u *= 1.0 / self._rated_ma
            np.clip(self._u, -1.0, 1.0, out=self._u)
        else:
            self._u[:] = 0.0   # disabled amplifiers: the valves sit at their null
        hit = runaway_check(ex.meas_lengths, m.time_s, self._ring, self._ring_t, self._ring_u, self._k, self._n_win,
                            self._u, self._vmax_per_u, self.cfg.runaway_speed_margin_mps, self._count, self._limit,
                            self._vel, self._u_mean)
        self._k += 1
        return hit

    def _runaway_cause(self, leg: int) -> str:
        pc = self.cfg
        return (f"leg {leg} moves at {self._vel[leg] * 1e3:+.0f} mm/s, which its valve command "
                f"({self._u_mean[leg] * self._rated_ma:+.2f} mA off null over the window) does not explain, for "
                f"{self._limit * self.period_s:g} s (power_unit.runaway_speed_margin_mps = "
                f"{pc.runaway_speed_margin_mps:g} m/s, runaway_time_s = {pc.runaway_time_s:g} s)")

    def status(self) -> dict[str, Any]:
        """The power unit's view for reports and the service (off the loop)."""
        inp = PowerInput(self.inputs)
        return {"io": self.enabled, "dump_valve": self.cfg.dump_valve, "supply_pa": self.supply_pa,
                "oil_temperature_c": self.oil_c,
                "inputs": {b.name: bool(inp & b) for b in PowerInput if b is not PowerInput.NONE},
                "pump_run": bool(self.ex.driver.pump_run), "dump_closed": bool(self.ex.driver.dump_closed),
                "came_down": list(self.came_down)}
