"""Runs a valve null calibration over the driver contract: engage, calibrate, park.

This is the session behind ``rtctl calibrate``. It drives any backend of :mod:`rtctl.driver`
(the in-process simulated rig, the CAN or serial bridge) through one loop per control period:
read → (transducer zero) → controller (PDGC) → calibrator dither → write. Phases:

1. ``zero``     (only with ``calibration.reference_lengths_m``, the surveyed leg lengths of the
   position the platform rests at, e.g. on its reference stops): valves still disabled, the
   transducers are averaged over ``calibration.sensor_zero_s``; offset = mean − surveyed.
2. ``engage``   S-curve from the measured start pose to the hold pose under the configured
   velocity/acceleration limits.
3. ``calibrate`` :class:`rtctl.control.null_calibration.NullCalibrator` (its own schedule).
4. ``park``     S-curve back to the start pose with the calibrated nulls; valves disabled.

Any fault — a driver error, an e-stop, the calibrator's window or time bound, a non-converging
forward kinematics — aborts to a controlled park from where the platform is (a settle), and the
session reports the reason. ``realtime=True`` paces the loop on absolute deadlines (for bridges
that run on their own clock); otherwise the loop runs as fast as the backend answers (the
simulated driver advances one period per read), so simulated seconds cost far less than real ones.
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rtctl.calibration import Calibration
from rtctl.config import ConfigError, RigConfig
from rtctl.control import make_controller
from rtctl.control.limits import ReferenceSamples
from rtctl.control.null_calibration import (
    NullCalibrationError,
    NullCalibrator,
    NullEstimate,
    SensorZero,
    SensorZeroEstimator,
)
from rtctl.driver import Driver, DriverError
from rtctl.executive.setpoints import SampledSource
from rtctl.model import Platform
from rtctl.trajectory import Reference, SCurveMove, Trajectory

__all__ = ["CalibrationSession", "SessionResult", "METHOD", "CalibrationSource", "CalibrationProbe",
           "calibrate_in_executive", "ZeroCorrectedDriver"]

METHOD = "flow balance at held poses (rtctl.control.null_calibration), PDGC hold, triangle dither"


@dataclass
class SessionResult:
    """What a session produced. ``ok`` is True only with a usable calibration."""

    ok: bool
    reason: str = ""
    estimate: NullEstimate | None = None
    sensor_zero: SensorZero | None = None
    calibration: Calibration | None = None
    calibration_time_s: float = 0.0   # time spent in the calibrate phase (driver time)
    total_time_s: float = 0.0         # the whole session, driver time
    failed_monotonic_s: float | None = None   # time.monotonic() at the abort, if it aborted (for reports)
    events: list[str] = field(default_factory=list)


class CalibrationSession:
    """One calibration run on ``driver`` (opened here if it is closed; closed at the end).

    ``previous_null_ma`` is what the controller uses while holding (the result does not depend
    on it, but a good guess keeps the hold closer to its reference). ``progress(phase, fraction,
    running_nulls_ma)`` is called about ``progress_hz`` times a second of driver time.
    """

    def __init__(self, config: RigConfig, driver: Driver, *, backend: str = "sim",
                 previous_null_ma: np.ndarray | None = None, realtime: bool = False,
                 progress: Callable[[str, float, np.ndarray], None] | None = None,
                 progress_hz: float = 1.0, period_s: float | None = None,
                 now: Callable[[], _dt.datetime] | None = None) -> None:
        self.config = config
        self.driver = driver
        self.backend = backend
        self.realtime = realtime
        self.period_s = period_s if period_s is not None else config.executive.period_s
        self.progress = progress
        self.progress_hz = progress_hz
        # PDGC's valve-drop model from the measured load pressures (True) or from its own F/A
        self.use_measured_pressure = True
        self._now = now or (lambda: _dt.datetime.now(_dt.timezone.utc))
        self.platform = Platform(config)
        self.controller = make_controller(config, "pdgc", self.platform, previous_null_ma)
        self.calibrator = NullCalibrator(config)
        self.events: list[str] = []
        self._ref = Reference()
        self._cmd = np.zeros(6)
        self._prev_cmd = np.zeros(6)
        self._t0 = 0.0
        self._last_time = 0.0
        self._next_progress = 0.0

    # ---- the loop ----------------------------------------------------------------------------
    def _read(self):
        m = self.driver.read()
        if m.estop:
            raise _Abort("e-stop input is active")
        if not m.fresh:
            return None
        return m

    def _pace(self, deadline: float) -> float:
        if self.realtime:
            now = time.monotonic()
            if deadline > now:
                time.sleep(deadline - now)
            return max(deadline + self.period_s, time.monotonic() - 0.5 * self.period_s)
        return deadline

    def _follow(self, traj: Trajectory, phase: str, *, observe: bool = False,
                until_s: float | None = None) -> float:
        """Track ``traj`` (its t = 0 now) until it ends; returns the driver time spent."""
        n = int(math.ceil((until_s if until_s is not None else traj.duration_s) / self.period_s)) + 1
        times = np.arange(n) * self.period_s
        q, v, a = traj.sample_many(times)
        start, deadline, k = None, time.monotonic(), 0
        self._next_progress = 0.0
        cal = self.calibrator
        while k < n:
            deadline = self._pace(deadline)
            m = self._read()
            if m is None:
                continue  # the driver counts missing frames; its bucket faults if they persist
            if start is None:
                start = m.time_s
            t = m.time_s - start
            self._last_time = m.time_s
            k = min(int(round(t / self.period_s)), n - 1)
            if observe:
                cal.observe(t, m.lengths_m, m.load_pressures_pa, self._prev_cmd)
                if cal.aborted:
                    raise _Abort(cal.abort_reason)
                if cal.done:
                    return t
            self._ref.pose, self._ref.velocity, self._ref.acceleration = q[k], v[k], a[k]
            # the controller sees one continuous clock across phases (its filters use dt)
            out = self.controller.update(m.time_s - self._t0, m.lengths_m, self._ref, self._controller_pressures(m))
            if self.controller.terms.fk_status != 0:
                raise _Abort(f"forward kinematics failed at t = {t:.3f} s of {phase} (status "
                             f"{self.controller.terms.fk_status})")
            self._cmd[:] = out
            if observe:
                cal.add_dither_into(t, self._cmd)
            self.driver.write(self._cmd)
            self._prev_cmd[:] = self._cmd
            self._report(phase, t, t / max(times[-1], 1e-9))
            if k >= n - 1:
                return t
        return float(times[-1])

    def _controller_pressures(self, m) -> np.ndarray | None:
        """Measured load pressures for the controller's valve-drop model, if configured to use them."""
        return m.load_pressures_pa if self.use_measured_pressure else None

    def _report(self, phase: str, t_s: float, fraction: float) -> None:
        """Call the progress callback about ``progress_hz`` times per second of driver time."""
        if self.progress is None:
            return
        if t_s < self._next_progress and fraction < 1.0:
            return
        self._next_progress = t_s + 1.0 / self.progress_hz
        if phase == "calibrate":
            fraction = self.calibrator.progress()
        self.progress(phase, min(fraction, 1.0), self.calibrator.running_null_ma())

    def _measured_pose(self) -> np.ndarray:
        for _ in range(100):
            m = self._read()
            if m is not None:
                self._t0 = m.time_s
                fk = self.platform.forward_kinematics(m.lengths_m)
                if not fk.converged:
                    raise _Abort(f"forward kinematics of the start position failed: {fk.message}")
                return fk.pose
        raise _Abort("no fresh measurement from the backend in 100 reads")

    def _move_time(self, start: np.ndarray, end: np.ndarray) -> float:
        lim = self.config.control.limits
        return SCurveMove(start, end, max_velocity=(0.5 * lim.linear_velocity_mps, 0.5 * lim.angular_velocity_radps),
                          max_acceleration=(0.5 * lim.linear_acceleration_mps2,
                                            0.5 * lim.angular_acceleration_radps2)).move_s

    def run(self) -> SessionResult:
        """Engage, calibrate, park. Never raises for rig trouble: the result says what happened."""
        d = self.driver
        res = SessionResult(ok=False, events=self.events)
        start_pose = None
        try:
            from rtctl.driver import DriverState

            self._warm_up()
            if d.state is DriverState.CLOSED:
                d.open()
            if d.state is DriverState.UNCONFIGURED:
                d.configure()
            if d.state is DriverState.INACTIVE:
                d.activate()
            if self.config.calibration.reference_lengths_m is not None:
                res.sensor_zero = self._zero()
            start_pose = self._measured_pose()
            self._log(f"start pose {np.round(start_pose, 4).tolist()}")
            d.enable_valves(True)
            self.controller.reset(start_pose)
            hold = self.calibrator.hold_pose
            t_move = self._move_time(start_pose, hold)
            self._log(f"engage to the hold pose in {t_move:.2f} s")
            self._follow(SCurveMove(start_pose, hold, move_s=t_move, hold_after_s=0.5), "engage")
            self._log(f"calibrate: {len(self.calibrator.poses)} load poses, schedule {self.calibrator.duration_s:.1f} s")
            res.calibration_time_s = self._follow(self.calibrator.trajectory, "calibrate", observe=True,
                                                  until_s=self.config.calibration.max_duration_s)
            res.estimate = self.calibrator.estimate()
            self.controller.valve_null_ma[:] = res.estimate.valve_null_ma
            self._park(start_pose)
            worst = float(np.max(res.estimate.valve_null_uncertainty_ma))
            limit = self.config.calibration.max_uncertainty_ma
            if worst > limit:
                leg = int(np.argmax(res.estimate.valve_null_uncertainty_ma))
                res.reason = (f"valve {leg}: null uncertainty {worst:.4f} mA exceeds calibration.max_uncertainty_ma "
                              f"= {limit:g} mA (lengthen calibration.measure_s or add load poses)")
                return res
            res.calibration = self._calibration(res.estimate, res.sensor_zero)
            res.ok = True
            return res
        except (_Abort, DriverError, NullCalibrationError) as exc:
            res.failed_monotonic_s = time.monotonic()
            res.reason = str(exc)
            self._log(f"abort: {exc}")
            self.calibrator.abort(str(exc))
            self._settle(start_pose)
            return res
        finally:
            res.total_time_s = self._last_time - self._t0
            try:
                d.enable_valves(False)
                d.close()
            except DriverError as exc:  # closing is best effort; the bridge watchdog nulls the valves
                self._log(f"close failed: {exc}")

    def _warm_up(self) -> None:
        """Run the loop's compiled code (the controller's kernels, FK, the trajectory sampling) once
        before the driver starts: numba compiles it or loads its cache at the first call, which
        would otherwise stall the first cycles of the engage while the rig runs on. The
        controller is reset afterwards (``run`` resets it again at the start pose)."""
        hold = self.calibrator.hold_pose
        lengths = self.platform.inverse_kinematics(hold)
        self.platform.forward_kinematics(lengths)
        self.controller.update(0.0, lengths, Reference(hold.copy(), np.zeros(6), np.zeros(6)), np.zeros(6))
        self.controller.reset(hold)
        SCurveMove(hold, hold, move_s=1.0, hold_after_s=0.1).sample_many(np.array([0.0, 0.5]))

    def _zero(self) -> SensorZero:
        """Average the transducers over ``sensor_zero_s`` at the start, valves disabled: the
        platform must rest at the surveyed position (on its stops), so that nothing moves it."""
        est = SensorZeroEstimator(self.config)
        n = max(2, int(round(self.config.calibration.sensor_zero_s / self.period_s)))
        deadline = time.monotonic()
        for _ in range(20 * n):
            if est.samples >= n:
                break
            deadline = self._pace(deadline)
            m = self._read()
            if m is not None:
                est.observe(m.lengths_m)
        z = est.result()
        self._log(f"transducer zeros over {z.samples} samples: {np.round(z.length_offsets_m * 1e6, 1).tolist()} µm")
        return z

    def _park(self, pose: np.ndarray) -> None:
        here = self.controller.pose_estimate
        self._log("park")
        self._follow(SCurveMove(here, pose, move_s=self._move_time(here, pose), hold_after_s=0.3), "park")

    def _settle(self, pose: np.ndarray | None) -> None:
        """After an abort: park from wherever the platform is, if the backend still answers."""
        if pose is None:
            return
        try:
            if self.driver.state.name == "ACTIVE" and not self.driver.health.faulted:
                self._park(pose)
        except (_Abort, DriverError) as exc:
            self._log(f"settle failed ({exc}); valves disabled")

    def _calibration(self, est: NullEstimate, zero: SensorZero | None) -> Calibration:
        return _make_calibration(self.config, est, zero, self.backend, self._now())

    def _log(self, text: str) -> None:
        self.events.append(text)


def _make_calibration(config: RigConfig, est: NullEstimate, zero: SensorZero | None, backend: str,
                      stamp: _dt.datetime) -> Calibration:
    return Calibration(
        rig_id=config.rig_id, created_utc=stamp, valve_null_ma=est.valve_null_ma.copy(),
        valve_null_uncertainty_ma=est.valve_null_uncertainty_ma.copy(), method=METHOD, backend=backend,
        leakage_m3_per_s_pa=np.maximum(est.leakage_m3_per_s_pa, 0.0),
        length_offsets_m=None if zero is None else zero.length_offsets_m.copy(),
        length_offsets_uncertainty_m=None if zero is None else zero.length_offsets_uncertainty_m.copy())


class _Abort(Exception):
    """A reason to stop the calibration and settle."""


# ---- the same procedure as a mode of the executive's loop ---------------------------------------

class CalibrationSource(SampledSource):
    """Setpoint source for :class:`rtctl.executive.loop.Executive`: the calibrator's schedule.

    The executive samples it every ENGAGED cycle with the time since ENGAGED began; it is done
    once the calibrator has finished (DONE or ABORTED), and the executive's script then parks.
    """

    def __init__(self, calibrator: NullCalibrator, period_s: float) -> None:
        n = int(math.ceil(calibrator.settings.max_duration_s / period_s)) + 1
        times = np.arange(n) * period_s
        super().__init__(ReferenceSamples(times, *calibrator.trajectory.sample_many(times)), period_s, "calibration")
        self.calibrator = calibrator
        self.t_s = 0.0
        self.sampled = False   # set by sample(), consumed by the probe's write() of the same cycle

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        super().sample(t_s, out)
        self.t_s, self.sampled = t_s, True
        return True

    def done(self, t_s: float) -> bool:
        return self.calibrator.finished


class CalibrationProbe:
    """The executive's driver seen through the calibrator (every other attribute is the driver's).

    ``read()`` keeps the measurement (and, with ``calibration.reference_lengths_m``, averages the
    first fresh frames, before anything moves, for the transducer zeros); ``write()``, in a cycle
    in which the source was sampled, hands the calibrator that measurement with the currents of
    the previous write, adds the dither and writes. Elsewhere it passes the currents through.
    """

    def __init__(self, driver: Driver, source: CalibrationSource, zero: SensorZeroEstimator | None,
                 zero_samples: int, progress: Callable[[str, float, np.ndarray], None] | None = None) -> None:
        self._driver = driver
        self._progress = progress
        self._next_report = 0.0
        self._source = source
        self._zero = zero
        self._zero_samples = zero_samples
        self._lengths = np.zeros(6)
        self._pressures = np.zeros(6)
        self._fresh = False
        self._last = np.zeros(6)
        self._out = np.zeros(6)

    def __getattr__(self, name: str):
        return getattr(self._driver, name)

    def read(self):
        m = self._driver.read()
        self._fresh = bool(m.fresh)
        if self._fresh:
            self._lengths[:] = m.lengths_m
            self._pressures[:] = m.load_pressures_pa
            z = self._zero
            if z is not None and z.samples < self._zero_samples and not self._driver.valves_enabled:
                z.observe(m.lengths_m)
        return m

    def write(self, currents_ma: np.ndarray) -> None:
        src, cal = self._source, self._source.calibrator
        self._out[:] = currents_ma
        if src.sampled:
            src.sampled = False
            if self._fresh:
                cal.observe(src.t_s, self._lengths, self._pressures, self._last)
            if not cal.finished:
                cal.add_dither_into(src.t_s, self._out)
            if self._progress is not None and (src.t_s >= self._next_report or cal.finished):
                self._next_report = src.t_s + 1.0 if not cal.finished else math.inf
                self._progress("calibrate", cal.progress(), cal.running_null_ma())
        self._driver.write(self._out)
        self._last[:] = self._out


def calibrate_in_executive(config: RigConfig, driver: Driver, *, backend: str = "sim", realtime: bool = False,
                           previous_null_ma: np.ndarray | None = None, log_stream=None,
                           blackbox_dir: str | None = None,
                           progress: Callable[[str, float, np.ndarray], None] | None = None,
                           now: Callable[[], _dt.datetime] | None = None) -> SessionResult:
    """The calibration as a setpoint mode of the executive: its engage, supervisor, park.

    The executive engages to ``executive.neutral_pose_m_rad`` (which must be the calibration's hold
    pose), plays the calibrator's schedule as its setpoint source with the probe on its driver,
    and parks. Any fault of the supervisor ends in its controlled settle. ``realtime=False`` steps
    the loop in virtual time (the in-process simulated rig), else :meth:`Executive.run`.
    """
    from rtctl.executive.loop import Executive
    from rtctl.executive.setpoints import Script

    cal_cfg = config.calibration
    if np.max(np.abs(np.array(cal_cfg.hold_pose_m_rad) - np.array(config.executive.neutral_pose_m_rad))) > 1e-9:
        raise ConfigError("calibration.hold_pose_m_rad",
                          "must equal executive.neutral_pose_m_rad to calibrate in the executive's loop")
    platform = Platform(config)
    controller = make_controller(config, "pdgc", platform, previous_null_ma)
    calibrator = NullCalibrator(config)
    source = CalibrationSource(calibrator, config.executive.period_s)
    zero = SensorZeroEstimator(config) if cal_cfg.reference_lengths_m is not None else None
    n_zero = max(2, int(round(cal_cfg.sensor_zero_s / config.executive.period_s)))
    probe = CalibrationProbe(driver, source, zero, n_zero, progress)
    ex = Executive(config, probe, controller, platform, source=source, log_stream=log_stream,
                   blackbox_dir=blackbox_dir)
    ex.script = Script()
    res = SessionResult(ok=False)
    bound_s = (cal_cfg.max_duration_s + config.executive.engage_timeout_s + config.executive.park_timeout_s
               + config.executive.powerup_timeout_s)
    try:
        ex.start()
        if realtime:
            ex.run(duration_s=bound_s, until=lambda e: e.script.finished)
        else:
            dt, k = config.executive.period_s, 0
            while not ex.script.finished and k * dt < bound_s:
                ex.step(k * dt)
                k += 1
        res.total_time_s = ex.t_s
    finally:
        ex.shutdown()
    res.events.append(f"executive: {ex.script.outcome or 'did not finish within ' + format(bound_s, 'g') + ' s'}")
    if not calibrator.finished:
        res.reason = f"the executive ended before the calibration finished ({ex.script.outcome or 'time bound'})"
        return res
    if calibrator.aborted:
        res.reason = calibrator.abort_reason
        return res
    if ex.script.outcome != "parked":
        res.reason = f"the platform did not park after the calibration ({ex.script.outcome})"
        return res
    res.estimate = calibrator.estimate()
    res.calibration_time_s = calibrator.t_s
    if zero is not None:
        res.sensor_zero = zero.result()
    worst = float(np.max(res.estimate.valve_null_uncertainty_ma))
    if worst > cal_cfg.max_uncertainty_ma:
        leg = int(np.argmax(res.estimate.valve_null_uncertainty_ma))
        res.reason = (f"valve {leg}: null uncertainty {worst:.4f} mA exceeds calibration.max_uncertainty_ma "
                      f"= {cal_cfg.max_uncertainty_ma:g} mA (lengthen calibration.measure_s or add load poses)")
        return res
    stamp = (now or (lambda: _dt.datetime.now(_dt.timezone.utc)))()
    res.calibration = _make_calibration(config, res.estimate, res.sensor_zero, backend, stamp)
    res.ok = True
    return res


class ZeroCorrectedDriver:
    """A driver whose length readings have the calibrated transducer zeros removed.

    Every attribute but ``read`` is the wrapped driver's. ``read()`` subtracts
    ``length_offsets_m`` (measured minus true, from the calibration file) in place from the
    driver's own measurement, so nothing allocates on the loop path.
    """

    def __init__(self, driver: Driver, length_offsets_m: np.ndarray) -> None:
        self._driver = driver
        self.length_offsets_m = np.array(length_offsets_m, dtype=float)

    def __getattr__(self, name: str):
        return getattr(self._driver, name)

    def read(self):
        m = self._driver.read()
        m.lengths_m -= self.length_offsets_m
        return m
