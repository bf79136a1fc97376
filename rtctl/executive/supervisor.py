"""The safety supervisor: every check of a cycle, once, in one place, whichever path the cycle
took (the fused ENGAGED kernel or the separate calls); fault arbitration; the machine state.

A cycle asks it three times, in this order:

1. :meth:`Supervisor.judge_frame` — the driver's read (a driver error, a stale link), the frame's
   plausibility and hard limits (the sense kernel's code), the e-stop input and the bridge status,
   and the power-up count;
2. :meth:`Supervisor.judge_envelope` — a target beyond the workspace, with
   ``control.motion.envelope_action: fault``;
3. :meth:`Supervisor.judge_command` — the following error, the ENGAGING/PARKING timeouts and a
   non-finite controller output.

The loop adds :meth:`Supervisor.judge_overruns` after the cycle. Only :meth:`Supervisor.goto`
changes ``ex.state``; :meth:`Supervisor.trip` latches a fault and starts the settle
(:class:`~rtctl.executive.settle.FaultSettle`). A new check goes in one of the ``judge_*``
methods (and, if it trips, a :class:`~rtctl.executive.states.Fault` of its own).
"""

from __future__ import annotations

from typing import Any

from rtctl.driver import Status

from .states import DUMP_FAULTS, SENSOR_FAULTS, TRANSITIONS, Fault, State

__all__ = ["BAD_STATUS", "Supervisor"]

_F_NONE = Fault.NONE   # enum members read through their class cost ~0.1 µs each on the 1 ms path
_S_ENGAGED, _S_FAULT, _S_POWER_UP, _S_IDLE = State.ENGAGED, State.FAULT, State.POWER_UP, State.IDLE
#: The bridge status bits that stop the rig (BRIDGE fault).
BAD_STATUS = _BAD_STATUS = int(Status.BRIDGE_WATCHDOG | Status.BRIDGE_FAULT | Status.SUPPLY_LOW | Status.SENSOR_FAULT)


class Supervisor:
    """The checks, the fault state and the state transitions of one executive ``ex``.

    ``fault``/``fault_cause``: the latched fault (``Fault.NONE`` when none); ``fault_log``: every
    fault seen (time s, name, cause), also those while already faulted; ``t_state_s``: when the
    present state was entered (loop time, s); ``sensors_trusted``: this cycle's frame was fresh and
    passed every check; ``last_frame_fault``/``last_frame_cause``: this cycle's frame verdict (a
    RESET is refused while it holds).
    """

    def __init__(self, ex: Any, config: Any) -> None:
        sf, exc = config.safety, config.executive
        self.ex = ex
        self.fault = Fault.NONE
        self.fault_cause = ""
        self.fault_log: list[tuple[float, str, str]] = []
        self.t_state_s = 0.0
        self.sensors_trusted = False
        self.last_frame_fault = Fault.NONE
        self.last_frame_cause = ""
        self.stale_count = 0
        self.good_frames = 0
        self.follow_max_m = sf.following_error_max_m
        # A cycle after a gap this long judges no following error: its frame answers the command
        # sent before the gap, so it measured the legs then, against a reference of now; at the
        # fastest leg speed the gap alone makes an error at the limit. The next frame is judged.
        self.gap_explains_s = sf.following_error_max_m / sf.leg_velocity_max_mps
        self.frame_gap_s = 0.0   # this cycle's time since the previous one (the loop sets it), s
        self.stale_max = sf.stale_frames_max
        self.overrun_limit = exc.overrun_fault_count
        self._powerup_frames, self._powerup_timeout_s = exc.powerup_frames, exc.powerup_timeout_s
        self._engage_timeout_s, self._park_timeout_s = exc.engage_timeout_s, exc.park_timeout_s

    # ------------------------------------------------------------------ state and faults
    def goto(self, new: State, cause: str) -> None:
        """The one place the machine state changes (``TRANSITIONS`` says which changes exist)."""
        ex = self.ex
        old = ex.state
        if new not in TRANSITIONS[old]:
            raise AssertionError(f"transition {old.name} -> {new.name} is not allowed")  # a bug, not input
        ex.state = new
        self.t_state_s = ex.t_s
        ex._event("state", old=old.name, new=new.name, cause=cause)

    def trip(self, fault: Fault, cause: str) -> None:
        """Enter FAULT (latched). Black box first, then the state, then the settle; each isolated.
        While already faulted the fault is logged, and a sensor fault moves a closed-loop settle
        (which steers by the lengths it says are wrong) to open loop."""
        ex = self.ex
        t_s = ex.t_s
        if ex.state is State.FAULT:
            self.fault_log.append((t_s, fault.name, cause))
            ex._event("fault_while_faulted", level="warning", fault=fault.name, cause=cause)
            if fault in DUMP_FAULTS:
                ex.power.dump(fault, cause)   # the settle cannot stop it: remove the energy
            elif fault in SENSOR_FAULTS and ex.settle.closed_loop:
                ex.settle.sensors_failed(fault, t_s)
            return
        self.fault, self.fault_cause = fault, cause
        self.fault_log.append((t_s, fault.name, cause))
        meta = {"fault": fault.name, "cause": cause, "t_s": t_s, "state": ex.state.name, "cycle": ex.cycle}
        ex.stop_source()
        ex._run_handlers((("black box", lambda: ex._blackbox(ex.ring.head, meta)),
                          ("state", lambda: self.goto(State.FAULT, f"{fault.name}: {cause}")),
                          ("event", lambda: ex._event("fault", level="error", fault=fault.name, cause=cause,
                                                      during=meta["state"], t_monotonic_s=ex._monotonic(t_s))),
                          ("settle", lambda: ex.settle.begin(fault, t_s, sensors_trusted=self.sensors_trusted))))

    def clear(self) -> None:
        """The latched fault is cleared (RESET): the caller leaves FAULT."""
        self.fault, self.fault_cause = Fault.NONE, ""

    def reset_blocker(self) -> str:
        """Why a RESET cannot leave FAULT now ("" when it can)."""
        ex = self.ex
        if not ex.settle.done:
            return "the fault settle is still running"
        if ex.driver.health.faulted:
            return f"the driver is faulted ({ex.driver.fault_reason})"
        if self.last_frame_fault is not _F_NONE:
            return f"the cause is still present: {self.last_frame_fault.name}: {self.last_frame_cause}"
        return ""

    # ------------------------------------------------------------------ the checks
    def judge_frame(self, m: Any, read_fault: Fault, read_cause: str, sense_code: int, frame_dt_s: float,
                    t_s: float) -> None:
        """This cycle's frame: ``m`` the driver's measurement (None: no frame), ``read_fault`` a
        failed read, ``sense_code`` the sense kernel's result on a fresh frame (0: plausible),
        ``frame_dt_s`` the time since the previous good frame (for the message)."""
        fresh = m is not None and m.fresh
        fault, cause = read_fault, read_cause
        if fault is _F_NONE:
            if fresh:
                self.stale_count = 0
                if sense_code:
                    fault, cause = self.ex.frame_fault(sense_code, frame_dt_s)
            else:
                self.stale_count += 1
                if self.stale_count > self.stale_max:
                    fault = Fault.STALE_FRAMES
                    cause = f"{self.stale_count} consecutive reads without a fresh frame (safety.stale_frames_max)"
        self.sensors_trusted = trusted = fault is _F_NONE and fresh
        if fault is _F_NONE and m is not None:   # e-stop, bridge: the sensors are still good
            if m.estop:
                fault, cause = Fault.ESTOP, "e-stop input active"
            elif int(m.status) & _BAD_STATUS:
                fault, cause = Fault.BRIDGE, f"bridge status {Status(int(m.status) & _BAD_STATUS)!r}"
        st = self.ex.state
        # the power unit and the safety chain (its runaway check needs trusted lengths; a fault it
        # finds while another fault's settle runs escalates the settle to the dump valve)
        if fresh and read_fault is _F_NONE and st is not _S_POWER_UP:
            pf, pcause = self.ex.power.judge(m, st, t_s, trusted or fault is Fault.HARD_LIMIT)
            if pf is not _F_NONE and (fault is _F_NONE or (st is _S_FAULT and pf in DUMP_FAULTS)):
                fault, cause = pf, pcause
        if st is _S_FAULT and fault is _F_NONE:
            fault, cause = self.ex.power.judge_dump(t_s)
        pch = self.ex.pressure_check
        if pch.enabled:
            if trusted and (st is State.ENGAGED or st is State.ENGAGING or st is State.PARKING):
                r = pch.check(self.ex.A, self.ex.B, self.ex.pose, self.ex.meas_pressures, m.time_s, st is State.ENGAGED)
                if r and fault is _F_NONE:
                    fault, cause = pch.describe(r, self.ex.meas_pressures)
                    self.sensors_trusted = trusted = False
            elif pch.k:
                pch.reset()
        self.last_frame_fault, self.last_frame_cause = fault, cause
        if st is _S_POWER_UP:
            # a plausible frame counts; a read that brought no frame (late) neither counts nor breaks
            # the run (more than safety.stale_frames_max of them in a row is a frame fault); a frame
            # fault starts it again: a link that is sometimes late must not keep a good rig here
            if trusted:
                self.good_frames += 1
            elif fresh or fault is not _F_NONE:
                self.good_frames = 0
            if self.good_frames >= self._powerup_frames:
                self.ex.power.after_power_up(f"{self.good_frames} plausible frames")
            elif t_s > self._powerup_timeout_s:
                self.trip(Fault.POWER_UP, f"no {self._powerup_frames} consecutive plausible frames within "
                          f"{self._powerup_timeout_s:g} s (last: {fault.name} {cause})")
        elif fault is not _F_NONE:
            if st is not _S_FAULT:
                self.trip(fault, cause)
            elif fault in SENSOR_FAULTS and self.ex.settle.closed_loop or fault in DUMP_FAULTS \
                    or fault is Fault.DUMP_VALVE:
                self.trip(fault, cause)   # logged; the settle goes on open loop, or the dump valve opens

    def judge_envelope(self, hit: str) -> bool:
        """``hit``: the message of a target beyond the workspace this cycle, with
        ``envelope_action: fault`` ("" when none). True when it tripped ENVELOPE."""
        if hit and self.ex.state is _S_ENGAGED:
            self.trip(Fault.ENVELOPE, hit)
            return True
        return False

    def judge_command(self, st: State, err_m: float, out_ok: bool, t_s: float) -> None:
        """The command of a cycle that began in state ``st``: ``err_m`` its following error (< 0:
        nothing to judge: the settle's own command, a move that ended this cycle), ``out_ok`` the
        controller's output finite. On a fresh, plausible frame only: against a stale one the
        commanded legs run away from lengths that are no longer measured, and the fault is the
        link's (STALE_FRAMES, after ``safety.stale_frames_max`` reads), not a following error.
        Nor on the first cycle after a stall of the loop longer than ``gap_explains_s``."""
        ex = self.ex
        if not out_ok:
            ex.currents_ma[:] = ex.valve_null_ma
            self.trip(Fault.CONTROLLER, "controller returned a non-finite current")
            return
        if st is _S_FAULT or err_m < 0.0:
            return
        if err_m > self.follow_max_m and self.sensors_trusted and self.frame_gap_s <= self.gap_explains_s:
            self.trip(Fault.FOLLOWING_ERROR, f"following error {err_m * 1e3:.2f} mm above "
                      f"safety.following_error_max_m = {self.follow_max_m * 1e3:g} mm")
            return
        if (st is State.ENGAGING or st is State.PARKING) and ex.state is st:
            limit_s = self._engage_timeout_s if st is State.ENGAGING else self._park_timeout_s
            if t_s - self.t_state_s > limit_s:
                self.trip(Fault.TIMEOUT, f"{st.name} took longer than {limit_s:g} s")

    def controller_failed(self, exc: BaseException) -> None:
        """The controller raised: a fault, not a crash of the loop."""
        self.trip(Fault.CONTROLLER, f"controller raised {type(exc).__name__}: {exc}")

    def judge_overruns(self, consecutive: int) -> None:
        """``consecutive`` overruns in a row (counted by the loop) fault at ``executive.overrun_fault_count``."""
        if consecutive >= self.overrun_limit and self.ex.state is not _S_FAULT:
            self.trip(Fault.OVERRUN, f"{consecutive} consecutive overruns "
                      f"(executive.overrun_fault_count = {self.overrun_limit})")

