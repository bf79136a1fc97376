"""The bridge emulator: a simulated plant in real time behind the bridge protocol, with the
bridge's own hardware watchdog (docs/bridge-protocol.md). ``rtctl bridge-sim`` runs it as a
separate process; tests may run it on a thread.

Each host command is answered at once: the plant is advanced to the present holding the previous
currents, the new command is applied, the A/D boards are sampled and one feedback set goes out with
the command's sequence number. Between commands the plant keeps running in real time, and a
heartbeat (status with counters) goes out every 10 ms. Before the host's first command the plant
stands still at its reset pose (the rig is powered up with its host), so that a daemon started a
while after the emulator finds the rig settled, not leaked down towards its end stops. With the
valves disabled the plant gets their true null (the blocking safety manifold, as in
sim_backend/driver.py): a disabled rig moves only by leakage.

Protocol versions (drivers/bridge_spec.py): protocol v1 from power-up; a CONFIG of a version in
PROTOCOL_VERSIONS switches to it, one of another is refused (BRIDGE_FAULT, outputs off and kept off
until a CONFIG is accepted). Under v2 the commands carry the power unit's outputs (pump run, dump
valve closed), which drive the plant's, and the feedback its inputs (sim_backend/safety_chain.py);
at v1 a command asking for them is refused as a frame error, and the plant's power unit is not the
bridge's (it stays as it was built: a rig whose pump and dump valve are wired elsewhere).

Watchdog: once the host has energised an output (the valves' enable, or under v2 the pump or the
dump valve), a gap of more than the watchdog time (from the config, or as the host's CONFIG message
sets it) between valid commands shuts down (:meth:`BridgeEmulator._shutdown`: amplifiers disabled,
pump off and dump valve open, currents nulled) and latches the BRIDGE_WATCHDOG flag. A command with
every output clear re-arms it; a later one energises them again.

Stalls of this process: a real bridge never stalls, but the emulator is a process on a shared (here
virtual) machine, and the whole machine can be frozen for tens of milliseconds (measured: both
vCPUs of this VM get no timer tick for 10-200 ms several times a second, while the host runs
something else). When a poll returns later than it asked to (by more than ``STALL_DISCOUNT_S``),
the emulated rig's clock skips the excess: the plant is not advanced over it and the watchdog does
not count it, exactly as if time had stood still for the rig too. The host's loop, frozen with it,
then resumes against the same rig state; a host that stops while the emulator runs (a killed
daemon, a silent bus) still trips the watchdog on time. ``stall_discount=False`` turns this off.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from drivers.messages import (FLAG_ESTOP, POWER_OUT_DUMP_CLOSED, POWER_OUT_PUMP_RUN, PROTOCOL_VERSIONS, Command,
                               ConfigMessage, Feedback, StatusReport, uses_v2)
from drivers.scaling import Scaling
from rtctl.driver import Status

from .bridge_links import BridgeLink
from .safety_chain import SafetyChain, analog_inputs

__all__ = ["BridgeEmulator", "STATUS_PERIOD_S"]

STATUS_PERIOD_S = 0.010
STALL_EVENT_S = 0.005    # a poll overslept by more than this is logged
STALL_DISCOUNT_S = 0.001  # a poll overslept by more than this: the rig's clock skips the excess
STALL_LOG_SIZE = 4096     # the newest stalls kept with their times


class BridgeEmulator:
    """``plant``: an object with ``step(currents_ma, dt_s)`` and ``measure()`` (HydraulicPlant).
    ``max_step_s`` caps one plant step. ``stall_discount``: this process's own stalls do not
    count as rig time (see the module docstring)."""

    def __init__(self, config, link: BridgeLink, plant, *, clock: Callable[[], float] = time.monotonic,
                 max_step_s: float = 0.05, stall_discount: bool = True) -> None:
        self.link = link
        self.plant = plant
        self.clock = clock
        self.max_step_s = max_step_s
        self.scaling = Scaling.from_config(config, corrections=False)
        self.watchdog_s = config.driver.hardware_watchdog_ms * 1e-3
        self.currents_ma = np.zeros(6)      # what the D/A puts out now
        self.enabled = False
        self.tripped = False
        self.faulted = False                # a CONFIG was refused: outputs off until one is accepted
        self.version = min(PROTOCOL_VERSIONS)   # protocol v1 until a CONFIG asks for another
        self.pump_run = False               # v2: the power unit's outputs as driven (de-energised)
        self.dump_closed = False
        self.chain = SafetyChain()          # the contacts a test sets (e-stop, gate, key, filter)
        self._power_plant = hasattr(plant, "set_power_outputs")
        self.extra_flags = Status.NONE      # flags a test wants to raise (SUPPLY_LOW, ...)
        self.commands = 0
        self.watchdog_trips = 0
        self.last_cmd_seq = 0
        self.events: list[tuple[float, str]] = []   # (run time s, what): for logs and tests
        self.max_stall_s = 0.0              # longest this process overslept a poll (machine load)
        self.stall_discount = stall_discount
        self.stalls = 0                     # polls overslept by more than STALL_DISCOUNT_S
        self.stalled_s = 0.0                # their total excess: rig time skipped
        # (start on ``clock``, length s) of the newest of them: with the default clock, CLOCK_MONOTONIC,
        # which other processes share, so that a test can ask whether a stall overlapped a host's fault
        self.stall_log: deque[tuple[float, float]] = deque(maxlen=STALL_LOG_SIZE)
        self.stop_event = threading.Event()
        self._armed = False
        self._last_cmd_t = 0.0
        self._plant_t = clock()
        self._next_status = self._plant_t
        self._t0 = self._plant_t
        self._status = StatusReport()
        self._fb = Feedback()
        # With the amplifiers disabled the plant gets its valves' true null (zero flow), as the
        # in-process simulated driver gives it: the rig's blocking safety manifold. At 0 mA instead,
        # a seeded null bias (up to 2 % of rated current) would drive the legs at ~10 mm/s off the
        # settled pose while the host warms up, and the executive would never find it settled.
        bias = getattr(getattr(plant, "truth", None), "valve_null_bias_ma", None)
        self._null = np.zeros(6) if bias is None else np.array(bias, dtype=float)

    @property
    def estop(self) -> bool:
        """The e-stop input: the loop is open (the ESTOP flag; under v2 also the power byte)."""
        return self.chain.estop

    @estop.setter
    def estop(self, on: bool) -> None:
        self.chain.estop = bool(on)

    # ---- the loop ---------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        """Serve until ``stop_event`` is set, ``duration_s`` has passed, or a crash fault fires."""
        t_end = None if duration_s is None else self.clock() + duration_s
        while not self.stop_event.is_set():
            now = self.clock()
            if t_end is not None and now >= t_end:
                break
            if self.link.fault.mode == "crash" and self.link.fault.active(now - self.link.t0):
                self._event("crash (injected): the bridge stops")
                raise BridgeCrash("injected crash")
            self.poll(self.next_timeout(now))

    def next_timeout(self, now: float, cap_s: float = STATUS_PERIOD_S) -> float:
        """How long the next poll may wait for input: until the heartbeat or the watchdog deadline is
        due (a bridge that only wakes on frames and timers costs little CPU)."""
        t = min(self._next_status, now + cap_s)
        if self._armed and not self.tripped:
            t = min(t, self._last_cmd_t + self.watchdog_s + 1e-4)
        return max(t - now, 0.0)

    def poll(self, timeout_s: float) -> None:
        """One pass: serve host messages arriving within ``timeout_s``, advance, watchdog, heartbeat."""
        t0 = self.clock()
        msgs = self.link.recv(timeout_s)
        overshoot = self.clock() - t0 - timeout_s    # this process was not scheduled: a real bridge never is late
        if overshoot > self.max_stall_s:
            self.max_stall_s = overshoot
        if overshoot > STALL_DISCOUNT_S:
            self.stalls += 1
            self.stalled_s += overshoot
            self.stall_log.append((t0 + timeout_s, overshoot))
            if self.stall_discount:
                self._skip(overshoot)
        if overshoot > STALL_EVENT_S:
            self._event(f"stalled {overshoot * 1e3:.1f} ms (this process was not scheduled)")
        for msg in msgs:
            if isinstance(msg, Command):
                self._on_command(msg)
            else:
                self._on_config(msg)
        now = self.clock()
        self._advance(now)
        if self._armed and not self.tripped and now - self._last_cmd_t > self.watchdog_s:
            self._trip(now)
        if now >= self._next_status:
            self._next_status = max(self._next_status + STATUS_PERIOD_S, now)
            self.link.send_status(self._status_report())

    def _skip(self, dt_s: float) -> None:
        """Rig time stands still for ``dt_s`` (this process was not running): the plant is not
        advanced over it and the watchdog does not count it."""
        self._plant_t += dt_s
        self._last_cmd_t += dt_s

    def _on_command(self, cmd: Command) -> None:
        if self.version < 2 and uses_v2(cmd):
            # a field this version reserves: the frame is invalid, as a reserved bit set is
            self.link.frame_errors += 1
            self._event(f"command {cmd.seq} refused: power-unit outputs in protocol v{self.version}")
            return
        now = self.clock()
        self._advance(now)
        # a command waiting here proves the host alive, however long this process was stalled (a
        # real bridge's timer never stalls; here the watchdog is checked only after the input drained)
        self._last_cmd_t = now
        if self.commands == 0:
            self.link.t0 = now               # the fault schedule counts from the host's first command
        self.commands += 1
        self.last_cmd_seq = cmd.seq
        if not (cmd.enable or cmd.pump_run or cmd.dump_close):
            if self.tripped:
                self._event("watchdog re-armed by a disabled command")
            self.tripped = False
            self._armed = False
        elif not self.tripped:
            self._armed = True
        ok = not self.tripped and not self.faulted
        self.enabled = cmd.enable and ok
        if self.enabled:
            s = self.scaling
            for k in range(6):
                self.currents_ma[k] = s.code_to_current(cmd.codes[k])
        else:
            self.currents_ma[:] = 0.0
        self._power_outputs(cmd.pump_run and ok, cmd.dump_close and ok)
        self._reply(cmd.seq)

    def _power_outputs(self, pump_run: bool, dump_closed: bool) -> None:
        """Drive the power unit's outputs (the plant's, under v2)."""
        self.pump_run, self.dump_closed = bool(pump_run), bool(dump_closed)
        if self.version >= 2 and self._power_plant:
            self.plant.set_power_outputs(self.pump_run, self.dump_closed)

    def _shutdown(self) -> None:
        """The one shutdown path (watchdog, refused config): the outputs first (amplifiers disabled,
        pump off, dump valve open), then the currents nulled."""
        self.enabled = False
        self._power_outputs(False, False)
        self.currents_ma[:] = 0.0

    def _on_config(self, msg: ConfigMessage) -> None:
        refused = msg.version not in PROTOCOL_VERSIONS
        if refused:
            self._event(f"config refused: protocol version {msg.version}, this bridge speaks "
                        f"{', '.join(map(str, PROTOCOL_VERSIONS))}")
            self.faulted = True
            self._shutdown()
        else:
            self.faulted = False
            self.watchdog_s = msg.watchdog_ms_x10 * 1e-4
            if msg.version < 2:
                self._power_outputs(False, False)   # a version without them cannot hold them
            self.version = msg.version
            if self.version >= 2:
                self._power_outputs(self.pump_run, self.dump_closed)   # the plant's outputs are now the bridge's
            self._event(f"config: watchdog {self.watchdog_s * 1e3:g} ms, protocol v{self.version}")
        self.link.send_config_reply(self._status_report(), refused)

    def _trip(self, now: float) -> None:
        self.tripped = True
        self._shutdown()
        self.watchdog_trips += 1
        self._event(f"watchdog: no command for {1e3 * (now - self._last_cmd_t):.1f} ms "
                    f"(limit {1e3 * self.watchdog_s:g} ms): valves nulled and disabled"
                    + (", pump off, dump valve open" if self.version >= 2 else ""))

    def _advance(self, now: float) -> None:
        dt = now - self._plant_t
        if dt <= 0.0:
            return
        if self.commands == 0:
            # the rig is powered up with the host: until its first command the plant rests where it
            # was reset (its valves would leak it off the settled pose while no host is there yet)
            self._plant_t = now
            return
        self._plant_t = now
        self.plant.step(self.currents_ma if self.enabled else self._null, min(dt, self.max_step_s))

    def _flags(self) -> int:
        f = int(self.extra_flags)
        if self.enabled:
            f |= Status.VALVES_ENABLED
        if self.tripped:
            f |= Status.BRIDGE_WATCHDOG
        if self.faulted:
            f |= Status.BRIDGE_FAULT
        if self.estop:
            f |= FLAG_ESTOP
        return f

    def _reply(self, seq: int) -> None:
        m = self.plant.measure()
        s = self.scaling
        fb = self._fb
        rail = 0
        for k in range(6):
            lc = fb.length_codes[k] = s.length_to_code(m.lengths_m[k])
            pc = fb.pressure_codes[k] = s.pressure_to_code(m.load_pressures_pa[k])
            if lc == 0 or lc == s.length_top or pc == 0 or pc == s.pressure_top:
                rail = Status.SENSOR_FAULT   # an input at a rail: open, shorted or out of range
        fb.seq, fb.flags = seq, self._flags() | rail
        fb.version = self.version
        if self.version >= 2:
            supply_pa, oil_c = analog_inputs(m)
            fb.power = (self.chain.inputs(self.plant, self.pump_run) | (POWER_OUT_PUMP_RUN if self.pump_run else 0)
                        | (POWER_OUT_DUMP_CLOSED if self.dump_closed else 0))
            fb.supply_code, fb.oil_code = s.supply_to_code(supply_pa), s.oil_to_code(oil_c)
        self.link.send_feedback(fb)

    def _status_report(self) -> StatusReport:
        st = self._status
        st.counter = (st.counter + 1) & 0xFFFF
        st.flags = self._flags()
        st.commands_received = self.commands
        st.frame_errors = self.link.frame_errors
        st.watchdog_trips = self.watchdog_trips
        st.last_cmd_seq = self.last_cmd_seq
        st.watchdog_ms_x10 = int(round(self.watchdog_s * 1e4))
        st.version = self.version
        return st

    def _event(self, what: str) -> None:
        self.events.append((round(self.clock() - self._t0, 4), what))


class BridgeCrash(RuntimeError):
    """The injected crash fault: the emulator stops serving."""
