"""Host side of the bridge protocol, common to the CAN and serial transports.

A :class:`BridgeDriver` is a :class:`rtctl.driver.Driver` (the contract's policy lives there); it
adds what both bridges share: scaling codes ↔ SI, the command sequence, matching each feedback to
the command it answers, the start-up handshake, the bridge heartbeat, and mapping wire errors to
the contract's health counters. A transport subclass supplies four small hooks:
``_link_open``, ``_link_close``, ``_link_send(msg)`` and ``_link_poll(timeout_s)`` (which feeds
received frames to :meth:`_on_frame_error`, :meth:`_on_status` and returns a completed
:class:`Feedback` or None).

Exchange (docs/bridge-protocol.md): each ``write()`` sends one command with a new sequence number;
the bridge answers it with one feedback set of the same sequence number; the next ``read()`` waits
(at most the read budget) for that answer. Without writes (INACTIVE, or a loop that does not write
while its valves are off) each read repeats the last command (null and disabled before the first
write) as a poll, and sends the next poll as soon as it has its answer, or gives up on it, so
that the answer is waiting when the next read comes (only a read with nothing outstanding, the
first, must get a whole round trip within the budget).

Protocol version (``driver.protocol_version``): asked for in the config handshake, which the bridge
must confirm. Under v2 the driver has ``power_io``: the pump-run and dump-close outputs go in every
command (a change is sent at once, as disabling the valves is), and every measurement carries the
power byte's inputs, the supply pressure and the oil temperature of the newest feedback that had
them (every second cycle on classic CAN). Under v1 it has none (NaN, no inputs).

Start-up (``configure``): the config handshake, then a link probe (``driver.link_probe_exchanges``
round trips, one per period) whose figures are in ``link`` and against which the read budget is
checked (:meth:`BridgeDriver._probe_link`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from rtctl.driver import Driver, DriverInitError, DriverOperationError, ErrorKind, Measurement, Status

from .messages import (FLAG_ESTOP, POWER_INPUT_MASK, POWER_OUT_DUMP_CLOSED, POWER_OUT_PUMP_RUN, STATUS_FLAG_MASK,
                       Command, ConfigMessage, Feedback, StatusReport)
from .scaling import Scaling
from .wire import FrameDecodeError

__all__ = ["BridgeDriver", "ERROR_KINDS"]

# how a malformed frame is counted: anything garbled is a CRC error; unknown ids are ignored
ERROR_KINDS = {"crc": ErrorKind.CRC, "framing": ErrorKind.CRC, "length": ErrorKind.CRC, "value": ErrorKind.CRC,
               "incomplete": ErrorKind.FRAME_LOST, "bus": ErrorKind.BUS}


class BridgeDriver(Driver):
    """Base of the CAN and serial bridge drivers. ``config``: a RigConfig (``driver``, ``valve``,
    ``sensors`` sections). ``seq_modulo``: the transport's sequence-number range."""

    transport = "bridge"
    seq_modulo = 256

    def __init__(self, config, *, clock: Callable[[], float] = time.monotonic) -> None:
        dc = config.driver
        super().__init__(read_budget_s=dc.read_budget_ms * 1e-3, error_limit=dc.error_limit, clock=clock)
        self.config = config
        self.scaling = Scaling.from_config(config)
        self.watchdog_ms = dc.hardware_watchdog_ms
        self.reply_timeout_s = dc.reply_timeout_ms * 1e-3
        self.configured_budget_s = self.read_budget_s
        self.probe_exchanges = dc.link_probe_exchanges
        self.budget_policy = dc.read_budget_policy
        self.period_s = config.executive.period_s
        self.version = int(dc.protocol_version)
        self.power_io = self.version >= 2     # the contract's: v2 carries the power unit's I/O
        self.link: dict[str, float | int | str] = {}   # the start-up probe's figures (see _probe_link)
        self.warnings: list[str] = []
        self._cmd = Command(0, False, [self.scaling.null_code] * 6)
        self._enable = False
        self._seq = 0
        self._awaiting = -1          # seq of the command whose answer the next read waits for
        self._timed_out = -1         # seq a read gave up on: its answer, if it comes, is late
        self._last_fb_seq = -1
        self._sent_at = 0.0
        self.bridge_status = StatusReport()
        self.status_time_s = -1.0    # host clock of the newest heartbeat
        self.rtt_s = 0.0             # command sent → its feedback received, newest
        self.foreign_frames = 0      # unknown ids (other nodes on the bus): ignored
        self.duplicates = 0
        self.stale_replies = 0       # answers to commands superseded before a read
        self.last_error = ""
        self._linked = False
        self._polling = False        # reads without writes (IDLE): each read sends the next poll
        self._fb = Feedback()
        self._fb_time = 0.0

    # ---- hooks for transports -------------------------------------------------------------
    def _link_open(self) -> None:
        raise NotImplementedError

    def _link_close(self) -> None:
        raise NotImplementedError

    def _link_send(self, msg: Command | ConfigMessage) -> None:
        raise NotImplementedError

    def _link_poll(self, timeout_s: float) -> Feedback | None:
        """Wait up to ``timeout_s`` for frames; return a completed feedback as soon as one is."""
        raise NotImplementedError

    # ---- called by transports -------------------------------------------------------------
    def _on_frame_error(self, kind: str, message: str) -> None:
        if kind == "id":
            self.foreign_frames += 1
            return
        self.last_error = message
        self._count_error(ERROR_KINDS.get(kind, ErrorKind.BUS))

    def _on_protocol_error(self, exc: FrameDecodeError) -> None:
        self._on_frame_error(exc.kind, str(exc))

    def _on_status(self, status: StatusReport) -> None:
        self.status_time_s = self.clock()

    # ---- lifecycle hooks ------------------------------------------------------------------
    def _do_open(self) -> None:
        self._link_open()
        self._linked = True

    def _do_configure(self) -> None:
        """Send the watchdog time; the bridge must echo it in a heartbeat within the reply timeout."""
        want = int(round(self.watchdog_ms * 10))
        self.status_time_s = -1.0
        t_end = self.clock() + self.reply_timeout_s
        next_send = 0.0
        while True:
            now = self.clock()
            if now >= next_send:
                self._link_send(ConfigMessage(want, self.version))
                next_send = now + 0.05
            self._link_poll(min(0.01, max(t_end - now, 0.0)))
            st = self.bridge_status
            if self.status_time_s >= 0 and st.watchdog_ms_x10 == want and st.version == self.version:
                self._exchange_null()    # and the first command round trip, off the cyclic path
                if self.probe_exchanges > 0:
                    self._probe_link()
                return
            if self.clock() >= t_end:
                seen = ("no heartbeat" if self.status_time_s < 0 else
                        f"heartbeat with watchdog {st.watchdog_ms_x10 / 10:g} ms, version "
                        f"{st.version or 'not confirmed (a bridge of protocol v1 sends no CONFIG_ACK)'}")
                raise DriverInitError(f"{self.transport} bridge did not confirm the config (watchdog "
                                      f"{want / 10:g} ms, version {self.version}, driver.protocol_version) within "
                                      f"{self.reply_timeout_s * 1e3:g} ms: {seen}")

    def _probe_link(self) -> None:
        """Measure the link's round trip at start-up and check the read budget against it.

        ``driver.link_probe_exchanges`` null, disabled commands go out one per period (as the loop
        sends them), after a tenth as many that are not counted (the link, the bridge and this
        process settle: first-call costs, caches, wake-ups). The budget must cover the 99th
        percentile round trip, the worst case of a read that sends its own poll. If it does not:
        ``driver.read_budget_policy`` ``refuse`` raises :class:`DriverInitError`; ``raise`` raises
        the budget to 1.25 x that percentile (0.01 ms steps), at most 90 % of the period (a budget
        already above that is kept), with a
        warning (``warnings``). The figures are in ``link`` (µs; budgets in ms).
        """
        n, warm = self.probe_exchanges, max(1, self.probe_exchanges // 10)
        rtt = np.empty(n)
        t_next = self.clock()
        for i in range(warm + n):
            self._send_cmd()
            if not self._wait_answer(self.reply_timeout_s):
                raise DriverInitError(f"{self.transport} bridge did not answer command {i + 1} of the link probe "
                                      f"within {self.reply_timeout_s * 1e3:g} ms (driver.reply_timeout_ms)")
            if i >= warm:
                rtt[i - warm] = self.rtt_s
            t_next += self.period_s
            self._pause(t_next - self.clock())
        p50, p99 = (float(x) for x in np.percentile(rtt, [50.0, 99.0]))
        budget, cap = self.read_budget_s, 0.9 * self.period_s
        self.link = {"exchanges": n, "rtt_p50_us": round(p50 * 1e6, 1), "rtt_p99_us": round(p99 * 1e6, 1),
                     "rtt_max_us": round(float(rtt.max()) * 1e6, 1),
                     "over_budget_fraction": round(float(np.mean(rtt > budget)), 4),
                     "configured_budget_ms": round(budget * 1e3, 3), "read_budget_ms": round(budget * 1e3, 3),
                     "budget_policy": self.budget_policy}
        if p99 <= budget:
            return
        seen = (f"the {self.transport} link's measured round trip is p50 {p50 * 1e6:.0f} µs, p99 {p99 * 1e6:.0f} µs, "
                f"max {rtt.max() * 1e6:.0f} µs over {n} exchanges")
        if self.budget_policy == "refuse":
            raise DriverInitError(f"driver.read_budget_ms: {budget * 1e3:g} ms is below what the link needs: {seen}; "
                                  "raise the budget, fix the link, or set driver.read_budget_policy: raise")
        raised = max(budget, min(math.ceil(round(1.25 * p99 * 1e5, 6)) / 1e5, cap))
        self.read_budget_s = raised
        self.link["read_budget_ms"] = round(raised * 1e3, 3)
        short = "" if p99 <= raised else (f"; even that is below the p99 round trip: "
                                          f"{np.mean(rtt > raised) * 100:.1f} % of the probe's answers took longer")
        self.warnings.append(f"driver.read_budget_ms raised from {budget * 1e3:g} to {raised * 1e3:g} ms "
                             f"(driver.read_budget_policy: raise; at most 90 % of the period): {seen}{short}")

    def _pause(self, dt_s: float) -> None:
        """Sleep ``dt_s`` (start-up pacing only; a test on a virtual clock replaces it)."""
        if dt_s > 0.0:
            time.sleep(dt_s)

    def _do_activate(self) -> None:
        self._exchange_null()

    def _exchange_null(self) -> None:
        """One null, disabled command must be answered within the reply timeout."""
        self._enable = False
        self._cmd.codes[:] = [self.scaling.null_code] * 6
        self._send_cmd()
        t_end = self.clock() + self.reply_timeout_s
        while self.clock() < t_end:
            if self._wait_answer(min(0.01, t_end - self.clock())):
                return
        raise DriverInitError(f"{self.transport} bridge did not answer a command within "
                              f"{self.reply_timeout_s * 1e3:g} ms")

    def _do_deactivate(self) -> None:
        self._awaiting = -1

    def _do_close(self) -> None:
        self._linked = False
        self._link_close()

    # ---- cyclic hooks ---------------------------------------------------------------------
    def _do_read(self, out: Measurement, timeout_s: float) -> bool:
        if self._awaiting < 0:
            self._polling = True    # nothing outstanding: poll by repeating the last command
            self._send_cmd()
        if not self._wait_answer(timeout_s):
            self._timed_out = self._awaiting
            self._awaiting = -1     # given up: a write, or the poll below, sends the next command
            if self._polling:
                # the next poll goes out now, a period ahead of the next read, as after an answer: a
                # poll sent only at the next read would leave its answer just the read budget, and a
                # link whose round trip is near the budget would then stay late once it was late
                self._send_cmd()
            return False
        if self._polling:
            self._send_cmd()        # no writes: the next poll goes out now, its answer waits for the next read
        fb = self._fb
        s = self.scaling
        lc, pc = fb.length_codes, fb.pressure_codes
        lengths, pressures = out.lengths_m, out.load_pressures_pa
        for k in range(6):
            lengths[k] = s.code_to_length(lc[k], k)
            pressures[k] = s.code_to_pressure(pc[k], k)
        out.time_s = self._fb_time
        out.seq = fb.seq
        out.status = Status(fb.flags & STATUS_FLAG_MASK)
        out.estop = bool(fb.flags & FLAG_ESTOP)
        if self.power_io and fb.power_seq >= 0:
            out.supply_pressure_pa = s.code_to_supply(fb.supply_code)
            out.oil_temperature_c = s.code_to_oil(fb.oil_code)
            out.power_inputs = fb.power & POWER_INPUT_MASK
        return True

    def _wait_answer(self, timeout_s: float) -> bool:
        """Poll until the answer to ``_awaiting`` arrives (True) or ``timeout_s`` runs out."""
        t_end = self.clock() + timeout_s
        while True:
            fb = self._link_poll(max(t_end - self.clock(), 0.0))
            if fb is not None:
                now = self.clock()
                if fb.seq == self._awaiting:
                    # sample time: the bridge samples on receipt of the command, so the command's send
                    # time (regular, the loop's) dates it; the arrival time would bunch after a stall
                    self._fb, self._fb_time = fb, self._sent_at
                    self.rtt_s = now - self._sent_at
                    self._awaiting = -1
                    self._last_fb_seq = fb.seq
                    return True
                if fb.seq == self._last_fb_seq:
                    self.duplicates += 1
                elif fb.seq == self._timed_out:
                    self._timed_out = -1
                    self.last_error = f"late answer to command {fb.seq}"
                    self._count_error(ErrorKind.LATE)
                else:
                    self.stale_replies += 1
            elif self.clock() >= t_end:
                return False

    def _do_write(self, currents_ma: np.ndarray) -> None:
        self._polling = False
        s = self.scaling
        codes = self._cmd.codes
        try:
            for k in range(6):
                codes[k] = s.current_to_code(float(currents_ma[k]), k)
        except ValueError as exc:
            codes[:] = [s.null_code] * 6
            self._enable = False
            self._send_cmd()
            self.last_error = f"{exc}; valves nulled and disabled"
            raise DriverOperationError(self.last_error) from exc
        self._send_cmd()

    def _do_enable_valves(self, on: bool) -> None:
        self._enable = on
        if not on and self._linked:
            self._send_cmd()        # disabling takes effect now, not at the next write

    def _do_power_outputs(self, pump_run: bool, dump_closed: bool) -> None:
        self._cmd.pump_run, self._cmd.dump_close = pump_run, dump_closed
        if self._linked:
            self._send_cmd()        # at once, not at the next write (as disabling the valves)

    def _send_cmd(self) -> None:
        self._seq = (self._seq + 1) % self.seq_modulo
        cmd = self._cmd
        cmd.seq, cmd.enable = self._seq, self._enable
        self._sent_at = self.clock()
        self._awaiting = self._seq
        self._link_send(cmd)

    @property
    def dump_opened_by_rig(self) -> bool:
        """v2: the feedback's power byte has the dump valve open (its solenoid de-energised) while
        the host commands it closed: the bridge's watchdog or shutdown path dropped it."""
        return (self.power_io and self._fb.power_seq >= 0 and self.dump_closed
                and not self._fb.power & POWER_OUT_DUMP_CLOSED)

    # ---- reporting ------------------------------------------------------------------------
    def _power_stats(self) -> dict[str, bool]:
        """v2: the power unit's outputs as the bridge reports it drives them (after its watchdog or
        shutdown both are off: pump stopped, dump valve open)."""
        if not self.power_io or self._fb.power_seq < 0:
            return {}
        p = self._fb.power
        return {"bridge_pump_run": bool(p & POWER_OUT_PUMP_RUN), "bridge_dump_closed": bool(p & POWER_OUT_DUMP_CLOSED)}

    def stats(self) -> dict[str, float | int | str]:
        """Health counters, bridge heartbeat and link figures, for status output and logs."""
        st = self.bridge_status
        age = self.clock() - self.status_time_s if self.status_time_s >= 0 else -1.0
        return {**self.health.as_dict(), "foreign_frames": self.foreign_frames, "duplicates": self.duplicates,
                "stale_replies": self.stale_replies, "rtt_us": round(self.rtt_s * 1e6, 1),
                "read_budget_ms": round(self.read_budget_s * 1e3, 3),
                "bridge_commands_received": st.commands_received, "bridge_frame_errors": st.frame_errors,
                "bridge_watchdog_trips": st.watchdog_trips, "bridge_flags": st.flags,
                "protocol_version": self.version, **self._power_stats(),
                "heartbeat_age_s": round(age, 4), "last_error": self.last_error}

