"""The real-time executive's loop: one cycle every period on absolute deadlines, the order of a
cycle, overrun accounting and the telemetry of every cycle. What a cycle decides lives elsewhere:

- :mod:`.supervisor` — every check, fault arbitration, the machine state;
- :mod:`.settle` — the fault settle's sub-machine;
- :mod:`.commands` — the operator's commands (engage, park, reset, ...);
- :mod:`.legmoves` — the leg-space moves of engage, park and the settle;
- :mod:`rtctl.control.motion` — the pose-space motion generator between the setpoint source and the limiters;
- :mod:`.build` — the composition root (config → backend → controller → source → executive).

One cycle (``step``): commands → driver read → sense (plausibility, hard limits, FK) → supervisor
(frame, envelope) → command (setpoint source, motion generator, limiters, controller, or the
settle) → supervisor (following error, timeouts, output) → driver write → ring row. On the fast
path one compiled kernel runs sense and the ENGAGED command; the supervisor judges its results the
same way.

``run`` drives ``step`` in real time on the calling thread (after the real-time setup); tests call
``step`` directly with a virtual clock, so the logic is the same at any speed. The loop thread
never logs, never writes a file and takes no lock: events go through a bounded queue
(:class:`~rtctl.executive.telemetry.EventLog`), slow work to :class:`TelemetryWriter`'s thread.
"""

from __future__ import annotations

import math
import threading
from operator import attrgetter
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np

from rtctl.control.motion import MotionBounds, MotionGenerator
from rtctl.driver import Driver, DriverError
from rtctl.jit import bound
from rtctl.model import kernels as mk
from rtctl.trajectory import Reference

from . import cycle as kc
from .commands import Commands, Request
from .latest import LatestState, latest_write
from .legmoves import LegMoves
from .limits import Limiter
from .power import PowerUnit
from .pressure_check import PressureCheck
from .safety import SensorChecks, open_loop_settle_current_ma
from .settle import FaultSettle
from .states import Fault, State
from .supervisor import BAD_STATUS as _BAD_STATUS
from .supervisor import Supervisor
from .telemetry import EventLog, Ring, TelemetryWriter
from .timing import Histogram, PeriodTimer, RtSetup, realtime_section, restore_realtime, setup_realtime_for

__all__ = ["Executive", "Request"]

# Enum members read through their class cost ~0.1 µs each (the enum metaclass's attribute lookup),
# about 2 µs a cycle on the 1 kHz path: ``step`` and ``_command`` compare against these aliases.
_F_NONE = Fault.NONE
_S_ENGAGED = State.ENGAGED
_S_IDLE = State.IDLE
_S_ENGAGING = State.ENGAGING
_S_FAULT = State.FAULT
_S_PARKING = State.PARKING
_S_PRESS, _S_DEPRESS = State.PRESSURISING, State.DEPRESSURISING
_NO_LINK: dict[str, Any] = {}   # drivers without a link probe (simulated)

# The internal script (engage once settled, park once the source is done) decides nothing that is
# time-critical: polled every 10th cycle it costs ~0.2 µs a cycle instead of ~2 µs.
_SCRIPT_POLL_CYCLES = 10
#: The longest step (s) the limiters take after an overrun (the motion generator takes up to 100 periods).
_MAX_STEP_S = 0.1


class _LazyView(Mapping):
    """A mapping computed when read (by a service thread), never on the loop: ``_d()`` builds it."""

    def __init__(self, ex: "Executive") -> None:
        self._ex = ex

    def _d(self) -> dict[str, Any]:
        raise NotImplementedError

    def __getitem__(self, key: str) -> Any:
        return self._d()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d())

    def __len__(self) -> int:
        return len(self._d())


class _TimingView(_LazyView):
    """Timing percentiles computed when read, never on the loop."""

    def _d(self) -> dict[str, Any]:
        return self._ex.timing_summary()


class _PowerView(_LazyView):
    """The power unit's status computed when read, never on the loop; a reading the backend does
    not have (NaN) is None, so that the status stays valid JSON."""

    def _d(self) -> dict[str, Any]:
        d = self._ex.power.status()
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


class Executive:
    """The control executive over a driver, a controller and a platform model.

    ``controller``: ``update(t_s, lengths_m, reference, load_pressures_pa, pose_m_rad) -> currents_ma``
    (``pose_m_rad``: this cycle's FK of the lengths, or None; its ``valve_null_ma`` and ``terms`` are
    used when present). ``source``: a setpoint source with
    ``sample(t_s, out_pose) -> bool`` and ``done(t_s) -> bool`` (time from the start of ENGAGED).
    ``link``: the service's loop link (``poll_commands``, ``beat``, ``publish_status``) or None.
    ``clock``: monotonic seconds, and ``sleep``, used by ``run`` only (tests inject virtual ones);
    ``step`` receives its time. ``fast_path``: with a :class:`~rtctl.control.pdgc.PDGC` controller,
    run each ordinary ENGAGED cycle (fresh plausible frame, no e-stop or bridge fault) as one compiled
    call (:func:`rtctl.executive.cycle.engaged_pdgc`); False: always the separate calls (same numbers).
    ``source_derivatives``: NOT the product's path, for ``rtctl sim decompose`` only: in ENGAGED the
    controller is fed the source's own velocity and acceleration (``source.derivatives(t_s, vel,
    acc)``, a :class:`~rtctl.executive.setpoints.SampledSource`'s samples) in place of the pose
    limiter's, which difference the generated pose (the separate calls, not the fused one).
    """

    def __init__(self, config: Any, driver: Driver, controller: Any, platform: Any, *, source: Any = None,
                 link: Any = None, clock: Callable[[], float] = time.perf_counter,
                 blackbox_dir: str | None = None, log_stream: Any = None,
                 sleep: Callable[[float], None] = time.sleep, fast_path: bool = True,
                 source_derivatives: bool = False) -> None:
        ex, sf, g = config.executive, config.safety, config.geometry
        self.config = config
        self.driver = driver
        self.controller = controller
        self.platform = platform
        self.source = source
        self.link = link
        self.clock = clock
        self.sleep = sleep
        self.period_s = ex.period_s
        self.state = State.POWER_UP   # written by the supervisor only (Supervisor.goto)
        self.warnings: list[str] = []
        self.handler_errors: list[str] = []
        self.cycle = 0
        self.t_s = 0.0
        self.settled = False
        self.script: Any = None
        self.finished = threading.Event()
        self.stop_requested = threading.Event()
        self._requests: deque[Request] = deque()

        # Geometry, kinematics and the per-cycle vectors, preallocated for the compiled kernels: the
        # attributes below are views of three packed arrays (kc.G_*, kc.V_*, kc.P_* layouts), so a
        # kernel call passes a few arrays rather than twenty.
        self._geo = np.zeros((kc.N_GEO, 6))
        self._vec = np.zeros((kc.N_VEC, 6))
        self._prm = np.zeros(kc.N_PRM)
        geo, vec = self._geo, self._vec
        self.A, self.B = geo[kc.G_A:kc.G_A + 3], geo[kc.G_B:kc.G_B + 3]
        self.A[:], self.B[:] = platform.A, platform.B
        self._lmin, self._lmax = g.length_min_m, g.length_max_m
        self._fk_tol, self._fk_iter, self._fk_cond = config.fk.tolerance_m, config.fk.max_iterations, \
            config.fk.max_condition_number
        # FK accepts what the hard-limit check accepts: the stroke plus the end cushions' overtravel
        over = config.safety.hard_limit_overtravel_m
        self._fk_lmin, self._fk_lmax = self._lmin - over, self._lmax + over
        self._prm[0:5] = (self._fk_lmin, self._fk_lmax, self._fk_tol, self._fk_iter, self._fk_cond)  # kc ``fkp``
        self._work = mk.new_work()
        self._scr = np.zeros(kc.TRACK_SCRATCH)
        self._zero6 = np.zeros(6)
        self.pose = vec[kc.V_POSE]              # FK of the measured lengths
        self.meas_lengths, self.meas_pressures = vec[kc.V_MEAS], vec[kc.V_PRESS]
        self.currents_ma = vec[kc.V_CUR]
        self.neutral_pose = np.array(ex.neutral_pose_m_rad, dtype=float)
        self.neutral_lengths = platform.inverse_kinematics(self.neutral_pose)
        self.park_lengths = vec[kc.V_PARK]
        self.park_lengths[:] = g.neutral_leg_length_m + ex.park_stroke_m
        self.park_pose = vec[kc.V_HOME]
        self.park_pose[:] = self._fk_or_raise(self.park_lengths, "executive.park_stroke_m")

        # limits
        lim = config.control.limits
        margin = max(lim.stroke_margin_m, sf.soft_stroke_margin_m)
        pose_lim = np.array(sf.pose_limit_m_rad, dtype=float)
        self.pose_limiter = Limiter(-pose_lim, pose_lim,
                                    np.array([lim.linear_velocity_mps] * 3 + [lim.angular_velocity_radps] * 3),
                                    np.array([lim.linear_acceleration_mps2] * 3 + [lim.angular_acceleration_radps2] * 3))
        self.leg_limiter = Limiter(np.full(6, self._lmin + margin), np.full(6, self._lmax - margin),
                                   np.full(6, sf.leg_velocity_max_mps), np.full(6, sf.leg_acceleration_max_mps2))
        self._prm[kc.P_DT], self._prm[kc.P_SOFT_LO], self._prm[kc.P_SOFT_HI] = \
            self.period_s, self._lmin + margin, self._lmax - margin
        self._prm[kc.P_SETTLED_TOL] = ex.settled_tolerance_m
        self._prm[kc.P_SPACING] = self.period_s
        self.leg_target = vec[kc.V_LEG_TARGET]
        self.leg_target[:] = self.park_lengths
        self.legs = LegMoves(config, self.leg_limiter, self.leg_target, self.period_s, geo, vec, self._prm,
                             self._fk_pose)
        self.pose_target = vec[kc.V_POSE_TARGET]
        self._ref = vec[kc.V_REF:kc.V_REF + 3]   # pose, velocity, acceleration
        self.reference = Reference(self._ref[0], self._ref[1], self._ref[2])
        self.max_current_ma = sf.max_current_ma
        self._settled_tol = ex.settled_tolerance_m
        self.checks = SensorChecks(config, self.period_s)
        if self.checks.warning:
            self.warnings.append(self.checks.warning)
        self.retract_ma = open_loop_settle_current_ma(config)
        null = getattr(controller, "valve_null_ma", None)
        self.valve_null_ma = vec[kc.V_NULL]
        self.valve_null_ma[:] = 0.0 if null is None else np.asarray(null, dtype=float)
        self._source_t0 = 0.0
        self._source_active = False
        self._source_derivatives = bool(source_derivatives)
        self._fused = self._fused_controller_arrays(controller) if fast_path and not source_derivatives else None
        # the hot kernels, bound to this executive's own arrays by start() (_bind_hot_path, rtctl.jit.bound)
        self._k_engaged, self._k_record = kc.engaged_pdgc, kc.record_packed
        # the pose-space motion generator between the setpoint source and the limiters (None: off)
        self.motion = MotionGenerator(platform.A, platform.B, self.period_s, MotionBounds.from_config(config)) \
            if config.control.motion.enabled else None
        self._raw_target = vec[kc.V_SOURCE_TARGET]   # the source's target of the cycle (recorded)
        self._raw_target[:] = math.nan               # none before the source first runs
        self._envelope_faults = config.control.motion.envelope_action == "fault"
        self._envelope_hit = ""   # a target beyond the workspace this cycle, with envelope_action: fault

        # timing and telemetry
        self._hist_bins = np.zeros((3, 20001), dtype=np.int64)
        self._hist_stats = np.zeros((3, 3))
        self.lateness, self.compute, self.control_compute = (   # control: less the simulated plant's own step
            Histogram(20000, self._hist_bins[k], self._hist_stats[k]) for k in range(3))
        self.overruns = 0
        self.skipped_periods = 0
        self.compute_overruns = 0   # overruns whose own control compute exceeded the period
        self._last_control_us = 0.0
        self.consecutive_overruns = 0
        self.max_consecutive_overruns = 0
        tel = config.telemetry
        self.ring = Ring(int(math.ceil(tel.ring_s / self.period_s)))
        self._bb_rows = int(math.ceil(tel.blackbox_s / self.period_s))
        self._bb_pending: tuple[int, dict[str, Any]] | None = None  # a fault's black box waiting for a free bank
        self.blackboxes_skipped = 0
        self.events = EventLog(tel.event_queue_size)
        self.writer = TelemetryWriter(self.ring, self.events, blackbox_dir or tel.blackbox_dir,
                                      json_output=tel.log_json, stream=log_stream,
                                      rows_per_group=max(1, round(1.0 / self.period_s)),  # 1 s row groups
                                      max_file_bytes=int(tel.max_file_mb * 1e6), max_files=tel.max_files)
        # the newest cycle for the host interfaces (every cycle, lock-free: rtctl.executive.latest)
        self.latest = LatestState()
        self._k_latest = latest_write
        self.rt: RtSetup | None = None
        self.t0_monotonic_s = float("nan")   # time.monotonic() at loop time 0 (set by run)
        self.meas_time_s = 0.0   # the newest fresh frame's sample time (driver clock, s)
        self._t_loop_s = 0.0     # the loop time of the last cycle (s)
        self.paused_s = 0.0      # loop time the in-process rig stood still for (s; see step)
        self._shut = False
        self._started = False
        # what a cycle decides: the checks and the state, the fault settle, the operator's commands
        self.supervisor = Supervisor(self, config)
        self.settle = FaultSettle(self)
        self.commands = Commands(self)
        self.power = PowerUnit(self, config)
        self._power_view = _PowerView(self)   # read by the service threads (status snapshot)
        self.pressure_check = PressureCheck(config, self.period_s)

    # ------------------------------------------------------------------ the supervisor's, read here
    fault = property(attrgetter("supervisor.fault"), doc="the latched fault (Fault.NONE: none)")
    fault_cause = property(attrgetter("supervisor.fault_cause"), doc="the latched fault's message")
    fault_log = property(attrgetter("supervisor.fault_log"), doc="every fault seen: (time s, name, cause)")
    t_state_s = property(attrgetter("supervisor.t_state_s"), doc="when the present state was entered (s)")
    good_frames = property(attrgetter("supervisor.good_frames"), doc="plausible frames counted in POWER_UP")

    def trip(self, fault: Fault, cause: str) -> None:
        """Enter FAULT (latched) with ``cause``; see :meth:`Supervisor.trip`."""
        self.supervisor.trip(fault, cause)

    def stop_source(self) -> None:
        """The setpoint source is no longer sampled (a park or a fault); its recorded target is NaN
        from this cycle (the fused path may have sampled it already when the cycle trips)."""
        self._source_active = False
        self._raw_target[:] = math.nan

    # ------------------------------------------------------------------ setup and shutdown
    def _fk_status(self, lengths: np.ndarray, out: np.ndarray) -> int:
        """``out`` = FK(``lengths``) from pose 0 (set-up and the start of a move, not every cycle); the FK status."""
        _, _, status = mk.fk_into(self.A, self.B, lengths, np.zeros(6), self._fk_lmin, self._fk_lmax, self._fk_tol,
                                  self._fk_iter, self._fk_cond, out, self._work)
        return status

    def _fk_or_raise(self, lengths: np.ndarray, key: str) -> np.ndarray:
        out = np.zeros(6)
        status = self._fk_status(lengths, out)
        if status != mk.FK_OK:
            from rtctl.config import ConfigError
            raise ConfigError(key, f"no pose has every leg at {lengths[0]:.4f} m ({mk.FK_STATUS_NAMES[status]})")
        return out

    def _fk_pose(self, lengths: np.ndarray, out: np.ndarray) -> bool:
        """:meth:`_fk_status`, True when it converged."""
        return self._fk_status(lengths, out) == mk.FK_OK

    def start(self) -> None:
        """Bring the driver up, compile/warm every kernel, start the writer thread: ready to run."""
        if self._started:
            return
        self.writer.start()
        # the kernels first: a bridge's frames (heartbeats) would queue up while they compile, and the
        # loop's first reads would wade through them late
        self._warm_up()
        self._bind_hot_path()
        self.driver.open()
        ex = self.config.executive
        with realtime_section(ex.rt_priority, ex.cpu_affinity):   # a link probe measures what the loop will see
            self.driver.configure()
        self.driver.activate()
        self.driver.enable_valves(False)
        self.warnings.extend(getattr(self.driver, "warnings", ()))   # e.g. a read budget the link could not meet
        self._started = True
        self._event("ready", cycle=0, warnings=list(self.warnings))

    def _bind_hot_path(self) -> None:
        """The per-cycle calls on this executive's own arrays (owned, never rebound): the kernels
        without the dispatcher's type resolution (:func:`rtctl.jit.bound`), the driver reading
        straight into the measurement rows, the generator bound to the source's target row."""
        ch = self.checks
        if self._fused is not None:
            self._k_engaged = bound(kc.engaged_pdgc, self._geo, self._vec, self._prm, 0.0, ch.lim, ch.state,
                                    ch.counts, self.pose_limiter.buf, self.leg_limiter.buf, self._scr, self._work,
                                    1.0, 1.0, 0.0, *self._fused)
        self._k_record = bound(kc.record_packed, self.ring.data, 0, 0.0, 0, 0, 0, 0.0, 0.0, 0.0, True, self._vec,
                               self.leg_limiter.buf, self._prm, self._hist_bins, self._hist_stats)
        self._k_latest = bound(latest_write, self.latest.buf, self.latest.seq, self._vec, 0, 0.0, 0.0, 0, 0, True)
        self.driver.measure_into(self.meas_lengths, self.meas_pressures)
        if self.motion is not None:
            self.motion.bind(self._raw_target, self.meas_pressures, self.pose_target)

    def _warm_up(self) -> None:
        """Run every compiled kernel once (numba compiles or loads its cache) before the loop starts."""
        ref = Reference(self.neutral_pose.copy(), np.zeros(6), np.zeros(6))
        self.controller.update(0.0, self.neutral_lengths.copy(), ref, np.zeros(6))
        if hasattr(self.controller, "reset"):
            self.controller.reset()
        z = np.zeros(6)
        pl = Limiter(-np.ones(6), np.ones(6), np.ones(6), np.ones(6))
        ll = Limiter(np.zeros(6), np.full(6, 9.0), np.ones(6), np.ones(6))
        ll.reset(self.neutral_lengths)
        geo, vec, prm = self._geo.copy(), self._vec.copy(), self._prm.copy()  # the state is left alone
        vec[kc.V_MEAS] = self.neutral_lengths
        ch = self.checks
        kc.sense_packed(geo, vec, prm, 0.0, ch.lim, ch.state.copy(), ch.counts.copy(), self._work)
        kc.track_packed(geo, vec, prm, pl.buf, ll.buf, self._scr.copy(), self._work)
        kc.legs_packed(geo, vec, prm, ll.buf, self._work)
        prm[kc.P_PATH:kc.P_PATH + 4] = (1.0, 0.0, self.neutral_lengths[0], 0.1)   # the pose-space path's kernel
        vec[kc.V_PATH_P0] = self.neutral_pose
        kc.legs_packed(geo, vec, prm, ll.buf, self._work)
        kc.path_leg_rate(self.A, self.B, vec[kc.V_PATH_P0], vec[kc.V_PATH_DP], vec[kc.V_PATH_S0], vec[kc.V_PATH_S1],
                         vec[kc.V_PATH_S2], geo[kc.G_UNITS:kc.G_UNITS + 3], geo[kc.G_RA:kc.G_RA + 3])
        kc.brake_packed(geo, vec, prm, ll.buf, 0.1, 0.4, self._work)
        if self._fused is not None:  # on copies of the controller's arrays: its state is left alone
            kc.engaged_pdgc(geo, vec, prm, 0.0, ch.lim, ch.state.copy(), ch.counts.copy(), pl.buf, ll.buf,
                            self._scr.copy(), self._work, 1.0, 1.0, 0.0, *(a.copy() for a in self._fused))
        kc.clip_finite(self.currents_ma, 1.0, np.zeros(6))
        latest_write(np.zeros_like(self.latest.buf), np.zeros(1, dtype=np.int64), vec, 0, 0.0, 0.0, 0, 0, True)
        self.pressure_check.warm_up(self.A, self.B, self.neutral_pose)
        kc.max_abs_diff(z, z)
        kc.settled_on(z, z, 0.0)
        pl.at_rest_on(z)
        ch.check(self.neutral_lengths, 0.0, z, z)
        ch.reset()
        kc.record_packed(np.zeros((1, self.ring.width)), 0, 0.0, 0, 0, 0, 0.0, 0.0, 0.0, True, vec, ll.buf, prm,
                         self._hist_bins.copy(), self._hist_stats.copy())
        if self.motion is not None:  # a throw-away generator: one jump, one followed knot, a stop
            mg = MotionGenerator(self.platform.A, self.platform.B, self.period_s, self.motion.bounds)
            mg.reset(self.neutral_pose)
            mg.cycle(self.neutral_pose + 1e-3, self.meas_pressures, self.period_s)
            mg.cycle(self.neutral_pose + 1.001e-3, self.meas_pressures, 2 * self.period_s)
            mg.cycle(None, self.meas_pressures, 3 * self.period_s)
            mg.stop()
            mg.cycle(None, self.meas_pressures, 4 * self.period_s)

    def request(self, name: str, **args: Any) -> Request:
        """Queue a command for the loop (engage, park, reset, estop, fault, record); see ``Request``."""
        r = Request(name, args)
        self._requests.append(r)
        return r

    def shutdown(self) -> None:
        """Valves off, driver down, telemetry flushed. Runs once; each handler isolated."""
        if self._shut:
            return
        self._shut = True
        self._run_handlers((("valves off", lambda: self.driver.enable_valves(False)),
                            ("pending black box", self._flush_pending_blackbox),
                            ("driver deactivate", self.driver.deactivate),
                            ("driver close", self.driver.close),
                            ("event", lambda: self._event("shutdown", state=self.state.name)),
                            ("telemetry", self.writer.stop)))

    def _flush_pending_blackbox(self) -> None:
        if self._bb_pending is not None:
            self.writer.flush()  # writes and releases the bank it holds
            end, meta = self._bb_pending
            self._bb_pending = None
            self._blackbox(end, meta)

    def _run_handlers(self, handlers: tuple[tuple[str, Callable[[], Any]], ...]) -> None:
        for name, fn in handlers:
            try:
                fn()
            except Exception as exc:  # noqa: BLE001 - one failing handler must not skip the others
                self.handler_errors.append(f"{name}: {type(exc).__name__}: {exc}")

    # ------------------------------------------------------------------ events and state
    def _event(self, name: str, **fields: Any) -> None:
        self.events.push(name, self.t_s, **fields)

    def _monotonic(self, t_s: float) -> float | None:
        """Loop time ``t_s`` on CLOCK_MONOTONIC (shared by every process of the host: a stall watcher's
        stalls can be matched to it); None in virtual time."""
        t = self.t0_monotonic_s + t_s + self.paused_s
        return None if math.isnan(t) else t

    def _blackbox(self, end: int, meta: dict[str, Any]) -> None:
        """Hand the ring rows up to absolute row ``end`` to the writer (no copy: the ring switches
        banks). While the writer still holds the other bank, wait for it (``step`` retries each
        cycle); a newer fault never displaces a waiting one."""
        frozen = self.ring.freeze()
        if frozen is not None:
            self.writer.blackbox(frozen, end, self._bb_rows, meta)
        elif self._bb_pending is None:
            self._bb_pending = (end, meta)
        else:
            self.blackboxes_skipped += 1

    @staticmethod
    def _fused_controller_arrays(controller: Any) -> tuple[np.ndarray, ...] | None:
        """PDGC's kernel arrays for the fused ENGAGED cycle; None for any other controller (or a
        PDGC subclass with its own ``update``), which then runs through its ``update``."""
        from rtctl.control.pdgc import PDGC

        if isinstance(controller, PDGC) and type(controller).update is PDGC.update:
            return controller.kernel_arrays()
        return None

    # ------------------------------------------------------------------ one cycle
    def step(self, t_s: float, lateness_s: float = 0.0) -> None:
        """One control cycle at loop time ``t_s`` (s since the loop started). The executive's own
        time ``self.t_s`` (its events, sources, generator, limiters, timeouts) is the loop time less
        ``paused_s``, the time a rig simulated in this process stood still with it
        (``Driver.rig_max_step_s``; 0 for any other rig); the ring's rows keep the loop time."""
        t_start = self.clock()
        # the limiters step by the time since the last cycle: a period, or more after an overrun.
        # Stepping one period while the source and its motion generator went on by two would leave
        # the reference behind, braking and accelerating after it: an acceleration that flips each
        # cycle, which the inverse-dynamics feed-forward turns into valve chatter.
        since = t_s - self._t_loop_s if self.cycle else self.period_s
        self._t_loop_s = t_s
        # a rig simulated in this process stood still while the process did (a VM freeze): the
        # executive's time follows the rig's, so that the reference does not run ahead of it
        rig_step_s = self.driver.rig_max_step_s
        if since > rig_step_s + 1e-6:   # not the rounding of k·period - (k-1)·period
            self.paused_s += since - rig_step_s
            self._event("rig_paused", stood_s=round(since - rig_step_s, 6), paused_s=round(self.paused_s, 6))
            since = rig_step_s
        t_s -= self.paused_s
        step_s, last_s = min(max(since, self.period_s), _MAX_STEP_S), self._prm[kc.P_DT]
        self._prm[kc.P_DT] = step_s
        self._prm[kc.P_SPACING] = 0.5 * (step_s + last_s)
        self.t_s = t_s
        self.supervisor.frame_gap_s = since
        # 1. commands
        apply = self.commands.apply
        q = self._requests
        while q:
            apply(q.popleft())
        if self.link is not None:
            for cmd in self.link.poll_commands():
                apply(cmd)
        if self.script is not None and self.cycle % _SCRIPT_POLL_CYCLES == 0:
            self.script.poll(self)
        if self._bb_pending is not None and self.ring.can_freeze():
            end, meta = self._bb_pending
            self._bb_pending = None
            self._blackbox(end, meta)

        # 2. read
        read_fault, read_cause = _F_NONE, ""
        m = None
        try:
            m = self.driver.read()
        except DriverError as exc:
            read_fault, read_cause = Fault.DRIVER, str(exc)
        fresh = m is not None and m.fresh
        if m is not None and m.lengths_m is not self.meas_lengths:   # a driver that reads into its own arrays
            self.meas_lengths[:] = m.lengths_m
            self.meas_pressures[:] = m.load_pressures_pa
        # 3. sense: plausibility, hard limits, FK (one kernel); on the fast path with the ENGAGED command
        fused = False   # this cycle's command already computed by the fused kernel
        r, frame_dt = 0, 0.0
        if fresh:
            self.meas_time_s = m.time_s   # the sample time the controller differentiates on
            self._prm[kc.P_SAMPLE_T] = m.time_s
            ch = self.checks
            frame_dt = m.time_s - ch.state[0]  # for the message only (sense updates the state)
            fa = self._fused
            # not on a cycle the supervisor will stop for the e-stop or the bridge's status: the
            # settle commands that cycle, not the tracking kernel
            if fa is not None and self.state is _S_ENGAGED and not m.estop and not int(m.status) & _BAD_STATUS:
                self._sample_source(t_s)
                r, self.settled, err, fk_status, out_ok = self._k_engaged(
                    self._geo, self._vec, self._prm, m.time_s, ch.lim, ch.state, ch.counts,
                    self.pose_limiter.buf, self.leg_limiter.buf, self._scr, self._work, self.supervisor.follow_max_m,
                    self.max_current_ma, t_s, *fa)
                fused = r == 0
            else:
                r, self.settled = kc.sense_packed(self._geo, self._vec, self._prm, m.time_s, ch.lim, ch.state,
                                                  ch.counts, self._work)
        else:
            self.settled = kc.settled_on(self.meas_lengths, self.park_lengths, self._settled_tol)

        # 4. the supervisor: the frame, the envelope
        sup = self.supervisor
        sup.judge_frame(m, read_fault, read_cause, r, frame_dt, t_s)
        if fused and self.state is _S_FAULT:
            fused = False   # the settle commands this cycle, not the tracking kernel
        if self._envelope_hit:
            hit, self._envelope_hit = self._envelope_hit, ""
            if sup.judge_envelope(hit):
                fused = False   # the settle commands this cycle, not the tracking kernel
        # 5. the command, and the supervisor's verdict on it
        st = self.state
        if fused:
            self.controller.terms.fk_status = fk_status
        elif st is _S_FAULT:
            err, out_ok = -1.0, True
            if self.settle.command(t_s):
                out_ok = self._run_controller()
        elif st is _S_ENGAGED or st is _S_ENGAGING or st is _S_PARKING:
            err, out_ok = self._command(t_s, st)
        elif st is _S_PRESS or st is _S_DEPRESS:
            self.currents_ma[:] = 0.0
            err, out_ok = -1.0, True
            self.power.sequence(t_s)
        else:
            self.currents_ma[:] = 0.0
            err, out_ok = -1.0, True
        sup.judge_command(st, err, out_ok, t_s)
        # 6. output
        if self.driver.valves_enabled:
            try:
                self.driver.write(self.currents_ma)
            except DriverError as exc:
                sup.trip(Fault.DRIVER, f"write failed: {exc}")
        self._record(self._t_loop_s, lateness_s, fresh, t_start)   # rows on the loop's clock: the schedule as it ran
        lt = self.latest
        self._k_latest(lt.buf, lt.seq, self._vec, self.cycle, t_s, t_start, int(self.state), int(self.fault),
                       bool(self.settled))
        self.cycle += 1
        if self.link is not None:
            self.link.beat()
            if self.cycle % 50 == 0:
                self._publish()

    def frame_fault(self, r: int, dt: float) -> tuple[Fault, str]:
        """The fault and message of a non-zero ``cycle.sense`` result (only when a check trips)."""
        code, detail = divmod(int(r), 256)
        if code == kc.FK_CODE:
            return Fault.FK, f"forward kinematics failed: {mk.FK_STATUS_NAMES[detail]}"
        return self.checks.describe(r, self.meas_lengths, dt, self.currents_ma, self.meas_pressures)

    def _sample_source(self, t_s: float) -> None:
        """The setpoint source's pose target for this cycle (held where the pose is if it has none),
        shaped by the motion generator when there is one (which also brings a park to rest)."""
        mg = self.motion
        if mg is None:
            if self._source_active and not self.source.sample(t_s - self._source_t0, self.pose_target):
                self.pose_target[:] = self.pose_limiter.x
            self._raw_target[:] = self.pose_target
            return
        fed = self._source_active and self.source.sample(t_s - self._source_t0, self._raw_target)
        mg.cycle(self._raw_target if fed else None, self.meas_pressures, t_s, self.pose_target)
        if fed and self._envelope_faults and mg.last_limited and self.state is _S_ENGAGED:
            # judged by the supervisor (this cycle's, or the next one's when the source is sampled
            # after it): the limited target is what the limiters get meanwhile
            self._envelope_hit = self._envelope_cause()

    def _envelope_cause(self) -> str:
        """The message of an ENVELOPE trip: the target, in m and degrees, and the option (off the 1 ms
        path: the cycle it is built in ends the session)."""
        t = self._raw_target
        return (f"target ({t[0] * 1e3:.1f}, {t[1] * 1e3:.1f}, {t[2] * 1e3:.1f}) mm, ({math.degrees(t[3]):.2f}, "
                f"{math.degrees(t[4]):.2f}, {math.degrees(t[5]):.2f})° is beyond the reachable workspace "
                f"(control.motion.envelope_action = fault)")

    def _command(self, t_s: float, st: State) -> tuple[float, bool]:
        """The reference and the controller in ENGAGED, ENGAGING and PARKING: (following error m,
        or -1 when the move ended this cycle; output finite)."""
        if st is _S_ENGAGED or (st is _S_PARKING and self.commands.park_stopping):
            self._sample_source(t_s)
            _, _, err = kc.track_packed(self._geo, self._vec, self._prm, self.pose_limiter.buf, self.leg_limiter.buf,
                                        self._scr, self._work)
            if self._source_derivatives and self._source_active and st is _S_ENGAGED:
                self.source.derivatives(t_s - self._source_t0, self._ref[1], self._ref[2])
            if st is _S_PARKING and self.pose_limiter.at_rest_on(self.pose_target, 1e-9) and \
                    kc.max_abs_diff(self.leg_limiter.v, self._zero6) <= 1e-6 and \
                    (self.motion is None or self.motion.at_rest):
                self.commands.stopped_for_park()
        else:
            at_rest, down, err = self.legs.step(self._geo, self._vec, self._prm, self._work, self.settled)
            if at_rest and st is _S_ENGAGING:
                self.pose_limiter.reset(self.reference.pose)
                self.pose_target[:] = self.reference.pose
                if self.motion is not None:
                    self.motion.reset(self.reference.pose, t_s)
                self.legs.set_mode("track")
                self._source_t0 = t_s
                self._source_active = self.source is not None
                self.supervisor.goto(_S_ENGAGED, "neutral reached")
            elif down and st is _S_PARKING:
                self.power.after_park()
                return -1.0, True
        if err > self.supervisor.follow_max_m and self.supervisor.sensors_trusted:
            return err, True   # the supervisor trips: no controller step on a lost platform
        return err, self._run_controller()

    def _run_controller(self) -> bool:
        """The controller on this cycle's measurement and reference, clamped into ``currents_ma``;
        False when its output is not finite (a raising controller trips at once)."""
        try:
            # this cycle's FK (sense) when the frame was fresh and plausible: the controller need not solve it again
            out = self.controller.update(self.meas_time_s, self.meas_lengths, self.reference, self.meas_pressures,
                                         self.pose if self.supervisor.sensors_trusted else None)
        except Exception as exc:  # noqa: BLE001 - a controller bug is a fault, not a crash of the loop
            self.supervisor.controller_failed(exc)
            return True
        return kc.clip_finite(out, self.max_current_ma, self.currents_ma)

    def valves_off(self) -> None:
        """Valves to 0 mA and disabled, at the end of a park or a fault settle (the disable even
        when the write fails)."""
        self.currents_ma[:] = 0.0
        self.legs.clear_path()
        try:
            if self.driver.state.value == "active":
                self.driver.write(self.currents_ma)
        finally:
            self.driver.enable_valves(False)
            self._event("settled", open_loop=self.settle.open_loop)

    @property
    def settle_finished(self) -> bool:
        """False only while a fault settle still drives the valves (a mode that ends at a fault
        waits for this before the executive is shut down)."""
        return self.state is not _S_FAULT or self.settle.done

    def source_done(self) -> bool:
        """True once the setpoint source has run to its end (or there is none)."""
        if self.source is None or self.state is not _S_ENGAGED:
            return self.source is None
        return bool(self.source.done(self.t_s - self._source_t0))

    # ------------------------------------------------------------------ telemetry
    def _record(self, t_s: float, lateness_s: float, fresh: bool, t_start: float) -> None:
        """One ring row and the timing histograms (compute: from the start of ``step`` to here)."""
        plant_s = self.driver.last_step_s
        compute_us = (self.clock() - t_start) * 1e6
        self._last_control_us = compute_us - plant_s * 1e6
        ring = self.ring
        self._k_record(ring.data, ring.head, t_s, self.cycle, int(self.state), int(self.fault), lateness_s * 1e6,
                       compute_us, plant_s * 1e6, fresh, self._vec, self.leg_limiter.buf, self._prm,
                       self._hist_bins, self._hist_stats)
        ring.head += 1

    def timing_summary(self) -> dict[str, Any]:
        """Percentiles of wake lateness and compute (µs) and the overrun counts (off the loop)."""
        return {"lateness_us": self.lateness.summary(), "compute_us": self.compute.summary(),
                "control_compute_us": self.control_compute.summary(), "overruns": self.overruns,
                "skipped_periods": self.skipped_periods, "max_consecutive_overruns": self.max_consecutive_overruns,
                "compute_overruns": self.compute_overruns,
                "overrun_fault": any(f == Fault.OVERRUN.name for _, f, _ in self.fault_log),
                "period_us": self.period_s * 1e6, "cycles": self.cycle}

    def null_drift(self) -> dict[str, Any] | None:
        """The controller's online valve-null estimate (``control.pdgc.null_estimation``) and its
        warning, or None when it has none or the estimation is off (off the loop)."""
        pdgc = self.config.control.pdgc
        est = getattr(self.controller, "null_estimate_ma", None)
        if est is None or pdgc.null_estimation == "off":
            return None
        worst = int(np.argmax(np.abs(est)))
        warning = ""
        if abs(est[worst]) > pdgc.null_drift_warning_ma:
            warning = (f"valve {worst} null has drifted {est[worst]:+.3f} mA from the calibration "
                       f"(control.pdgc.null_drift_warning_ma = {pdgc.null_drift_warning_ma:g} mA): run rtctl calibrate")
        return {"mode": pdgc.null_estimation, "estimate_ma": [round(float(v), 4) for v in est],
                "correction_ma": [round(float(v), 4) for v in self.controller.null_correction_ma],
                "warning": warning}

    def status(self) -> dict[str, Any]:
        """A status dict for reports and the service (off the loop)."""
        drift = self.null_drift()
        return {"state": self.state.name, "fault": self.fault.name, "fault_cause": self.fault_cause,
                "faults": [f"{t:.3f} s {f}: {c}" for t, f, c in self.fault_log], "settled": self.settled,
                "pose": self.pose.tolist(), "cycle": self.cycle, "timing": self.timing_summary(),
                "health": {**self.driver.health.as_dict(), "events_dropped": self.events.dropped,
                           "records_lost": self.writer.records_lost},
                "link": dict(getattr(self.driver, "link", {})),
                "warnings": list(self.warnings) + ([drift["warning"]] if drift and drift["warning"] else []),
                "null_drift": drift, "handler_errors": list(self.handler_errors), "motion": self.motion_status(),
                "power_unit": self.power.status()}

    def _publish(self) -> None:
        try:
            from rtctl.service.loop_link import StatusSnapshot
        except ImportError:
            return
        self.link.publish_status(StatusSnapshot(
            state=self.state.name, settled=self.settled, faults=(self.fault.name,) if self.fault else (),
            fault_cause=self.fault_cause, pose=tuple(self.pose), cycle=self.cycle, uptime_s=self.t_s,
            timing=_TimingView(self), health=self.driver.health.as_dict(), warnings=tuple(self.warnings),
            recording=str(self.writer.recording) if self.writer.recording else None,
            setpoint_source=type(self.source).__name__ if self.source is not None else "",
            backend=self.config.driver.backend, link=getattr(self.driver, "link", _NO_LINK),
            motion=self.motion_status(), power_unit=self._power_view))

    def motion_status(self) -> dict[str, Any]:
        """The motion generator's counters: targets brought back into the envelope (and whether the
        newest one was), jumps, plans, plans ruckig refused; {} without a generator."""
        mg = self.motion
        if mg is None:
            return {}
        return {"envelope_limited": mg.envelope_limited, "limited_now": mg.last_limited, "jumps": mg.jumps,
                "replans": mg.replans, "errors": mg.errors}

    # ------------------------------------------------------------------ real time
    def run(self, duration_s: float | None = None, until: Callable[["Executive"], bool] | None = None) -> None:
        """Run in real time on the calling thread until ``duration_s``, ``until(self)`` or ``stop()``.

        The real-time setup applies to this thread; its failures become warnings (and events).
        """
        ex = self.config.executive
        self.start()
        self.rt = setup_realtime_for(ex)
        for w in self.rt.warnings:
            self.warnings.append(w)
            self._event("realtime_warning", level="warning", warning=w)
        self._event("realtime", applied=list(self.rt.applied))
        timer = PeriodTimer(self.period_s, ex.spin_margin_s, clock=self.clock, sleep=self.sleep)
        t0 = self.clock()
        self.t0_monotonic_s = time.monotonic()   # loop time 0 on CLOCK_MONOTONIC, shared by processes (reports)
        self._event("loop_clock", t0_monotonic_s=round(self.t0_monotonic_s, 6))   # lines events up with other processes
        timer.start(t0)
        try:
            while not self.stop_requested.is_set():
                late = timer.wait()
                now = self.clock()
                woke_late = timer.catch_up(now)   # the cycle's time within a period of now
                t = timer.next_s - t0
                self.step(t, late)
                self._count_overrun(woke_late + timer.advance(self.clock()))
                if duration_s is not None and now - t0 >= duration_s:
                    break
                if until is not None and until(self):
                    break
        finally:
            restore_realtime(self.rt)
            self.finished.set()

    def _count_overrun(self, missed: int) -> None:
        """After a cycle: ``missed`` periods were skipped because it ended past the next deadline
        (0: on time). Consecutive overruns (cycles, however many periods each skipped) fault at
        ``executive.overrun_fault_count``; an on-time cycle resets the count. With a driver whose
        rig pauses with the process (the in-process simulated rig: a finite
        ``Driver.rig_max_step_s``) only overruns of the cycle's own compute count towards the fault;
        late wake-ups are still counted and reported."""
        if not missed:
            self.consecutive_overruns = 0
            return
        self.overruns += 1
        self.skipped_periods += missed
        own = self._last_control_us > self.period_s * 1e6
        if own:
            self.compute_overruns += 1
        elif self.driver.rig_max_step_s != math.inf:
            # the in-process simulated rig stood still while the process was not scheduled (a VM
            # host freeze, say): counted, but no run of uncontrolled rig time
            self.consecutive_overruns = 0
            return
        self.consecutive_overruns += 1
        if self.consecutive_overruns > self.max_consecutive_overruns:
            self.max_consecutive_overruns = self.consecutive_overruns
        self.supervisor.judge_overruns(self.consecutive_overruns)

    def stop(self) -> None:
        self.stop_requested.set()
