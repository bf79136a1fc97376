"""Servovalve null (zero-bias) calibration by flow balance on the held platform.

Pure: explicit time in, arrays in and out; no clock, no I/O. The same object runs inside the
executive's 1 kHz loop (as the setpoint source plus an observer of each cycle) and offline against
the simulated plant (``rtctl.commands.calibrate``, the tests).

Method
------
The platform is held by the position controller (PDGC) at a sequence of poses: the hold pose plus
the offsets ``calibration.load_poses_m_rad``, reached by S-curve moves. At each pose, after
``settle_s``, every cycle's command and measurement are integrated over ``measure_s``. What is
measured is not the controller's state but the oil: by continuity (eq. 10) every m³ that the valve
passes into a leg either leaks across the piston, moves the piston, or compresses the oil::

    ∫ q_valve dt = C·∫ p_L dt + A·Δl + (V_t / 4E)·Δp_L

and by the orifice law (eq. 9), with the spool at x_v = (i − ν)/I_N near null,
q_valve = K_q(p_L)·(i − ν), K_q(p_L) = (Q_N / I_N)·√((p_s − p_r − sign·p_L)/Δp_N). So over any
window, for each leg,

    y ≡ ∫ K_q(p_L)·i dt − A·Δl − (V_t/4E)·Δp_L  =  ν·∫ K_q(p_L) dt + C·∫ p_L dt,

linear in the two unknowns of the leg: its null ν (mA) and its total leakage C = C_te + K_c
(m³/(s·Pa)). Why this is right for a leaky, loaded actuator:

* At a steady hold the current is *not* the null: a loaded leg leaks C·p_L (≈ 3.5·10⁻⁶ m³/s at
  the default 3.5 MPa), and the valve must stay open by ≈ 0.14 mA to replace it. Taking "the
  current at zero velocity" as the null would be wrong by that much, seven times the tolerance.
  The balance takes the leakage out under the *measured* load pressure of every cycle.
* The leakage coefficient itself scatters from leg to leg (±10 % or more), which alone is worth
  ±0.014 mA. Holding poses that load each leg differently (yaw ±0.2 rad changes the alternate legs'
  loads by ∓26 %) makes the two columns of the regression independent, so C is identified per leg
  instead of assumed; the configured C enters only as a prior (relative 1-σ
  ``leakage_prior_uncertainty``), which keeps a single-pose run well posed and says honestly, in
  the uncertainty, how much the leakage model is trusted.
* It does not depend on the loop being at a perfect steady state, on its gains, or on the null the
  controller currently uses: piston motion and oil compression inside the window are accounted for
  exactly (A·Δl, V_t/4E·Δp_L), so limit cycles from friction, sensor and D/A quantisation do no
  harm. Those are averaged, not assumed away.
* The D/A has steps of 2·I_N/2ⁿ (0.0195 mA at 12 bit, the size of the tolerance). A triangle
  dither of ``dither_dac_lsb`` steps amplitude at ``dither_hz`` (each leg a sixth of a period apart,
  so the platform hardly moves) is added to the command: with the command spread uniformly over
  whole steps, the mean of the quantised current equals the mean of the command, so the balance
  can use the commanded current and still resolve far below one step.
* The flow gain switches with the sign of the spool opening. The gain used is the one for an opening
  in the direction of the load pressure, which is the direction the leakage makes the hold take; it
  is right while the hold opening (≈ C·p_L/K_q) exceeds the dither and noise, and when p_L is
  small the two gains are equal anyway.

The windows are cut into blocks of ``block_s``; one regression row per block. The noise variance
comes from the residuals; with the prior on C this gives the covariance of (ν, C), and the
reported uncertainty is expanded, k = 2 (about 95 %).

Safety: a leg further than ``window_m`` from its reference length, a non-finite input, or the
procedure running past ``max_duration_s`` aborts (``aborted``, ``abort_reason``); the executive
then settles the platform. The calibrator never commands anything outside ± rated current.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rtctl.config import ConfigError, RigConfig
from rtctl.model import kernels
from rtctl.trajectory import Reference, SCurveMove, Trajectory

__all__ = [
    "NullCalibrator", "NullEstimate", "NullCalibrationError", "SensorZeroEstimator", "SensorZero",
    "flow_gain_into", "Phase",
]

N_LEGS = 6
# Reference leg lengths are tabulated on this grid and interpolated linearly (error < 1 µm).
_GRID_S = 5e-3


class NullCalibrationError(RuntimeError):
    """The calibration did not produce a usable result (aborted, unfinished, too uncertain)."""


class Phase:
    """Names of the schedule's phases (``NullCalibrator.phase``)."""

    MOVE = "move"
    SETTLE = "settle"
    MEASURE = "measure"
    RETURN = "return"
    DONE = "done"
    ABORTED = "aborted"


def flow_gain_into(p_load_pa: np.ndarray, config: RigConfig, out: np.ndarray) -> np.ndarray:
    """K_q(p_L) in m³/s per mA, for a spool opening in the direction of p_L (eq. 9), into ``out``.

    K_q = (Q_N/I_N)·√(max(p_s − p_r − |p_L|, 0)/Δp_N): flow per mA of opening beyond the null.
    """
    v, h = config.valve, config.hydraulics
    drop = h.supply_pressure_pa - h.return_pressure_pa - np.abs(p_load_pa)
    np.maximum(drop, 0.0, out=out)
    np.sqrt(out / v.rated_drop_pa, out=out)
    out *= v.rated_flow_m3ps / v.rated_current_ma
    return out


@dataclass(frozen=True)
class NullEstimate:
    """The result of a null calibration; arrays per leg.

    ``valve_null_ma``: the current of zero valve flow. ``valve_null_uncertainty_ma``: expanded
    (k = 2). ``leakage_m3_per_s_pa``: the identified total leakage C_te + K_c, with its 1-σ
    ``leakage_sigma_m3_per_s_pa``. ``hold_current_ma``: the mean command at each pose (poses, 6);
    ``load_pressure_pa``: the mean load pressure there (poses, 6). ``blocks``: regression rows per leg.
    """

    valve_null_ma: np.ndarray
    valve_null_uncertainty_ma: np.ndarray
    leakage_m3_per_s_pa: np.ndarray
    leakage_sigma_m3_per_s_pa: np.ndarray
    hold_current_ma: np.ndarray
    load_pressure_pa: np.ndarray
    blocks: int
    duration_s: float


class _Schedule(Trajectory):
    """Consecutive S-curve moves; each holds its end pose until the next one starts."""

    def __init__(self, moves: list[SCurveMove], duration_s: float) -> None:
        self.moves = moves
        self.starts = np.array([m.t_start_s for m in moves])
        self.duration_s = duration_s

    def euler(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        seg = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.moves) - 1)
        q, qd, qdd = (np.empty((t.shape[0], 6)) for _ in range(3))
        for k, move in enumerate(self.moves):
            sel = seg == k
            if np.any(sel):
                q[sel], qd[sel], qdd[sel] = move.euler(t[sel])
        return q, qd, qdd


class NullCalibrator:
    """The null-finding procedure: a setpoint schedule, a dither, and a flow-balance observer.

    Time ``t_s`` starts at 0 with the platform engaged and holding ``calibration.hold_pose_m_rad``
    (the engage itself belongs to the executive). Per control cycle the caller:

    1. reads a measurement, and calls :meth:`observe` with it and the currents it wrote in the
       previous cycle (the currents that acted over the interval that just ended);
    2. asks :meth:`reference` (or samples :attr:`trajectory`) for the controller's reference;
    3. adds :meth:`add_dither_into` to the controller's currents and writes them.

    It stops observing when :attr:`phase` is DONE or ABORTED; :meth:`estimate` gives the result.
    ``observe`` allocates nothing.
    """

    def __init__(self, config: RigConfig) -> None:
        c = config.calibration
        self.config = config
        self.settings = c
        self.hold_pose = np.array(c.hold_pose_m_rad, dtype=float)
        self.poses = [self.hold_pose + np.array(p, dtype=float) for p in c.load_poses_m_rad]
        self._a, self._b = config.geometry.joints()
        self._check_poses()

        # Schedule: [move to pose k, settle, measure] for each k, then move back to the hold pose.
        moves, windows, t, prev = [], [], 0.0, self.hold_pose
        for pose in self.poses:
            moves.append(SCurveMove(prev, pose, t_start_s=t, move_s=c.move_time_s))
            t += c.move_time_s + c.settle_s
            windows.append((t, t + c.measure_s))
            t += c.measure_s
            prev = pose
        moves.append(SCurveMove(prev, self.hold_pose, t_start_s=t, move_s=c.move_time_s))
        t += c.move_time_s
        self.duration_s = t
        self.windows = windows
        self.trajectory: Trajectory = _Schedule(moves, t)
        self._check_limits()

        grid = np.arange(0.0, t + 2 * _GRID_S, _GRID_S)
        q, _, _ = self.trajectory.euler(grid)
        self._grid_lengths = np.empty((grid.size, N_LEGS))
        units, ra = np.empty((3, N_LEGS)), np.empty((3, N_LEGS))
        for i in range(grid.size):
            kernels.ik_into(self._a, self._b, q[i], self._grid_lengths[i], units, ra)

        h, v, s = config.hydraulics, config.valve, config.sensors
        self._area = h.piston_area_m2
        self._capacitance = h.total_volume_m3 / (4.0 * h.bulk_modulus_pa)
        self.leakage_prior = h.leakage_m3_per_s_pa + v.flow_pressure_coeff_m3_per_s_pa
        self._dac_lsb_ma = 2.0 * v.rated_current_ma / 2**s.dac_bits
        self._dither_ma = c.dither_dac_lsb * self._dac_lsb_ma
        self._rated_ma = v.rated_current_ma
        self._phase_offsets = np.arange(N_LEGS) / N_LEGS

        n_blocks = sum(int(math.ceil(c.measure_s / c.block_s)) + 1 for _ in self.poses)
        # per block row, per leg: y, ∫K_q dt, ∫p_L dt, ∫i dt, duration, pose index
        self._rows_y = np.zeros((n_blocks, N_LEGS))
        self._rows_q = np.zeros((n_blocks, N_LEGS))
        self._rows_p = np.zeros((n_blocks, N_LEGS))
        self._rows_i = np.zeros((n_blocks, N_LEGS))
        self._rows_dt = np.zeros(n_blocks)
        self._rows_pose = np.zeros(n_blocks, dtype=np.int64)
        self._n_rows = 0
        # the open block
        self._acc_qi = np.zeros(N_LEGS)
        self._acc_q = np.zeros(N_LEGS)
        self._acc_p = np.zeros(N_LEGS)
        self._acc_i = np.zeros(N_LEGS)
        self._l0 = np.zeros(N_LEGS)
        self._p0 = np.zeros(N_LEGS)
        self._block_t0 = -1.0
        self._block_window = -1
        # the previous sample (its values act until the next sample's time)
        self._prev_t = -1.0
        self._prev_kq = np.zeros(N_LEGS)
        self._prev_i = np.zeros(N_LEGS)
        self._prev_p = np.zeros(N_LEGS)
        self._prev_in_window = False
        self._kq = np.zeros(N_LEGS)
        self._ref = np.zeros(N_LEGS)
        self._err = np.zeros(N_LEGS)
        self.phase = Phase.MOVE
        self.pose_index = 0
        self.abort_reason = ""
        self.t_s = 0.0

    def _check_poses(self) -> None:
        g = self.config.geometry
        lengths, units, ra = np.empty(N_LEGS), np.empty((3, N_LEGS)), np.empty((3, N_LEGS))
        margin = self.config.calibration.window_m
        for k, pose in enumerate([self.hold_pose, *self.poses]):
            kernels.ik_into(self._a, self._b, pose, lengths, units, ra)
            bad = np.flatnonzero((lengths < g.length_min_m + margin) | (lengths > g.length_max_m - margin))
            if bad.size:
                key = "calibration.hold_pose_m_rad" if k == 0 else f"calibration.load_poses_m_rad[{k - 1}]"
                leg = int(bad[0])
                raise ConfigError(key, f"leg {leg} would be {lengths[leg]:.4f} m long, outside the stroke "
                                       f"[{g.length_min_m:g}, {g.length_max_m:g}] m less the window")

    def _check_limits(self) -> None:
        """The schedule must respect the reference limits every other reference does."""
        from rtctl.model import Platform

        from .limits import ReferenceLimitError, sample_and_check

        try:
            sample_and_check(self.trajectory, Platform(self.config), self.config.geometry,
                             self.config.control.limits, _GRID_S)
        except ReferenceLimitError as exc:
            raise ConfigError("calibration.move_time_s",
                              f"the calibration schedule breaks the reference limits: {exc}") from exc

    # ---- setpoints ---------------------------------------------------------------------------
    def reference(self, t_s: float) -> Reference:
        """The controller's reference at ``t_s`` (allocates; the loop may precompute from ``trajectory``)."""
        return self.trajectory.sample(t_s)

    def reference_lengths_into(self, t_s: float, out: np.ndarray) -> np.ndarray:
        """Leg lengths of the reference pose at ``t_s``, m, into ``out``."""
        x = min(max(t_s, 0.0), self.duration_s) / _GRID_S
        k = min(int(x), self._grid_lengths.shape[0] - 2)
        f = x - k
        np.multiply(self._grid_lengths[k], 1.0 - f, out=out)
        out += f * self._grid_lengths[k + 1]
        return out

    def add_dither_into(self, t_s: float, currents_ma: np.ndarray) -> np.ndarray:
        """Add the triangle dither (zero mean over each period) in place, then clip to ± rated."""
        if self._dither_ma > 0.0:
            x = t_s * self.settings.dither_hz + self._phase_offsets
            frac = x - np.floor(x)
            # triangle in [-1, 1]: -1 at frac 0, +1 at frac 0.5
            currents_ma += self._dither_ma * (1.0 - 4.0 * np.abs(frac - 0.5))
        np.clip(currents_ma, -self._rated_ma, self._rated_ma, out=currents_ma)
        return currents_ma

    # ---- observation -------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.phase == Phase.DONE

    @property
    def aborted(self) -> bool:
        return self.phase == Phase.ABORTED

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.ABORTED)

    def abort(self, reason: str) -> None:
        """Stop the procedure (a fault elsewhere, an operator request); the first reason is kept."""
        if not self.finished:
            self.phase = Phase.ABORTED
            self.abort_reason = reason

    def _phase_at(self, t_s: float) -> tuple[str, int, int]:
        """(phase, pose index, measure window index or -1) at ``t_s``."""
        c = self.settings
        for k, (t0, t1) in enumerate(self.windows):
            if t_s < t0 - c.settle_s:
                return Phase.MOVE, k, -1
            if t_s < t0:
                return Phase.SETTLE, k, -1
            if t_s < t1:
                return Phase.MEASURE, k, k
        if t_s < self.duration_s:
            return Phase.RETURN, len(self.poses) - 1, -1
        return Phase.DONE, len(self.poses) - 1, -1

    def observe(self, t_s: float, lengths_m: np.ndarray, load_pressures_pa: np.ndarray,
                applied_currents_ma: np.ndarray) -> str:
        """Take one cycle: the measurement at ``t_s`` and the currents applied since the last one.

        ``applied_currents_ma`` are the currents written in the previous cycle (dither included),
        i.e. those that acted over [previous t_s, t_s). Returns the phase after this sample.
        """
        if self.finished:
            return self.phase
        self.t_s = t_s
        if t_s > self.settings.max_duration_s:
            self.abort(f"time bound exceeded: {t_s:.3f} s > calibration.max_duration_s "
                       f"= {self.settings.max_duration_s:g} s")
            return self.phase
        # one sum per input: a NaN or an infinity anywhere makes it non-finite
        if not math.isfinite(float(lengths_m.sum()) + float(load_pressures_pa.sum()) * 1e-6
                             + float(applied_currents_ma.sum())):
            self.abort(f"non-finite measurement or command at t = {t_s:.3f} s")
            return self.phase
        self.reference_lengths_into(t_s, self._ref)
        np.subtract(lengths_m, self._ref, out=self._err)
        np.abs(self._err, out=self._err)
        worst = int(np.argmax(self._err))
        if self._err[worst] > self.settings.window_m:
            self.abort(f"leg {worst} left the window at t = {t_s:.3f} s: {self._err[worst] * 1e3:.3f} mm "
                       f"from its reference {self._ref[worst]:.4f} m (calibration.window_m = "
                       f"{self.settings.window_m * 1e3:g} mm)")
            return self.phase

        # The previous sample's current acted over [prev_t, t_s): add it to the open block.
        if self._prev_in_window and self._block_window >= 0:
            dt = t_s - self._prev_t
            self._acc_qi += self._prev_kq * applied_currents_ma * dt
            self._acc_q += self._prev_kq * dt
            self._acc_p += self._prev_p * dt
            self._acc_i += applied_currents_ma * dt

        phase, k, window = self._phase_at(t_s)
        self.phase, self.pose_index = phase, k
        if self._block_window >= 0 and (window != self._block_window
                                        or t_s - self._block_t0 >= self.settings.block_s - 1e-9):
            self._close_block(t_s, lengths_m, load_pressures_pa)
        # a block that closes here is followed at once by the next, so no interval is lost
        if window >= 0 and self._block_window < 0 and t_s < self.windows[window][1] - 0.5 * self.settings.block_s:
            self._open_block(t_s, window, lengths_m, load_pressures_pa)

        flow_gain_into(load_pressures_pa, self.config, self._kq)
        self._prev_t = t_s
        self._prev_kq[:] = self._kq
        self._prev_p[:] = load_pressures_pa
        self._prev_in_window = self._block_window >= 0
        return self.phase

    def _open_block(self, t_s: float, window: int, lengths_m: np.ndarray, p: np.ndarray) -> None:
        self._block_t0, self._block_window = t_s, window
        self._l0[:] = lengths_m
        self._p0[:] = p
        self._acc_qi[:] = 0.0
        self._acc_q[:] = 0.0
        self._acc_p[:] = 0.0
        self._acc_i[:] = 0.0

    def _close_block(self, t_s: float, lengths_m: np.ndarray, p: np.ndarray) -> None:
        r = self._n_rows
        if r < self._rows_y.shape[0] and t_s - self._block_t0 > 0.0:
            y = self._rows_y[r]
            np.subtract(lengths_m, self._l0, out=y)
            y *= -self._area
            y += self._acc_qi
            np.subtract(p, self._p0, out=self._err)
            self._err *= self._capacitance
            y -= self._err
            self._rows_q[r] = self._acc_q
            self._rows_p[r] = self._acc_p
            self._rows_i[r] = self._acc_i
            self._rows_dt[r] = t_s - self._block_t0
            self._rows_pose[r] = self._block_window
            self._n_rows = r + 1
        self._block_window = -1

    # ---- results -----------------------------------------------------------------------------
    def progress(self) -> float:
        """Fraction of the schedule done, 0…1."""
        return min(max(self.t_s / self.duration_s, 0.0), 1.0)

    def running_null_ma(self) -> np.ndarray:
        """Running null estimate per leg with the leakage at its prior (for progress displays)."""
        n = self._n_rows
        if n == 0:
            return np.full(N_LEGS, np.nan)
        y = self._rows_y[:n].sum(axis=0) - self.leakage_prior * self._rows_p[:n].sum(axis=0)
        return y / self._rows_q[:n].sum(axis=0)

    def estimate(self) -> NullEstimate:
        """Solve the regression per leg. Raises :class:`NullCalibrationError` when not DONE."""
        if self.aborted:
            raise NullCalibrationError(f"calibration aborted: {self.abort_reason}")
        if not self.done:
            raise NullCalibrationError(f"calibration not finished (phase {self.phase}, t = {self.t_s:.3f} s "
                                       f"of {self.duration_s:.3f} s)")
        n = self._n_rows
        if n < 3:
            raise NullCalibrationError(f"only {n} measurement blocks: lengthen calibration.measure_s")
        c0 = self.leakage_prior
        sigma_c = self.settings.leakage_prior_uncertainty * c0
        nulls, unc = np.empty(N_LEGS), np.empty(N_LEGS)
        leak, leak_sigma = np.empty(N_LEGS), np.empty(N_LEGS)
        for leg in range(N_LEGS):
            nulls[leg], unc[leg], leak[leg], leak_sigma[leg] = _solve_leg(
                self._rows_y[:n, leg], self._rows_q[:n, leg], self._rows_p[:n, leg], c0, sigma_c)
        poses = len(self.poses)
        hold_i, hold_p = np.zeros((poses, N_LEGS)), np.zeros((poses, N_LEGS))
        for k in range(poses):
            sel = self._rows_pose[:n] == k
            total = self._rows_dt[:n][sel].sum()
            if total > 0:
                hold_i[k] = self._rows_i[:n][sel].sum(axis=0) / total
                hold_p[k] = self._rows_p[:n][sel].sum(axis=0) / total
        return NullEstimate(nulls, unc, leak, leak_sigma, hold_i, hold_p, n, self.duration_s)


def _solve_leg(y: np.ndarray, xq: np.ndarray, xp: np.ndarray, c0: float, sigma_c: float
               ) -> tuple[float, float, float, float]:
    """Weighted least squares y = ν·xq + C·xp with the prior C ~ N(c0, sigma_c²).

    Returns (ν, 2σ_ν, C, σ_C). Unknowns are scaled (ν in mA, C in units of c0) and the rows by
    the mean ∫K_q, so the 2×2 normal equations are well conditioned. The noise variance is the
    residual variance of the rows (at least one degree of freedom).
    """
    scale_c = c0 if c0 > 0 else 1e-12
    s = float(np.mean(xq))
    X = np.column_stack([xq / s, xp * scale_c / s])
    yy = y / s
    prior_c, prior_w = c0 / scale_c, (scale_c / sigma_c) ** 2
    # The noise variance from the residuals of the plain fit (a single pose makes it rank 1).
    theta, _, rank, _ = np.linalg.lstsq(X, yy, rcond=1e-10)
    resid = yy - X @ theta
    var = max(float(resid @ resid) / max(len(yy) - rank, 1), 1e-30)
    # The posterior of (ν, C) with the prior on C.
    N = X.T @ X / var + np.diag([0.0, prior_w])
    rhs = X.T @ yy / var + np.array([0.0, prior_w * prior_c])
    cov = np.linalg.inv(N)
    theta = cov @ rhs
    return (float(theta[0]), 2.0 * math.sqrt(cov[0, 0]), float(theta[1] * scale_c),
            math.sqrt(cov[1, 1]) * scale_c)


@dataclass(frozen=True)
class SensorZero:
    """Length-transducer offsets (measured minus surveyed, m) and their expanded uncertainty (k = 2)."""

    length_offsets_m: np.ndarray
    length_offsets_uncertainty_m: np.ndarray
    samples: int


class SensorZeroEstimator:
    """Averages the measured leg lengths at a surveyed position (``calibration.reference_lengths_m``).

    Call :meth:`observe` each cycle while the platform rests there (settled, valves at null), then
    :meth:`result`. The uncertainty combines the standard error of the mean with the transducer's
    quantisation (a step q contributes q/√12, which averaging does not remove without dither).
    """

    def __init__(self, config: RigConfig) -> None:
        ref = config.calibration.reference_lengths_m
        if ref is None:
            raise ConfigError("calibration.reference_lengths_m", "no surveyed leg lengths: transducer zeros cannot be measured")
        self.reference_lengths_m = np.array(ref, dtype=float)
        s = config.sensors
        self._lsb_m = (s.length_max_m - s.length_min_m) / 2**s.length_adc_bits
        self._sum = np.zeros(N_LEGS)
        self._sumsq = np.zeros(N_LEGS)
        self._shift = None
        self.samples = 0

    def observe(self, lengths_m: np.ndarray) -> None:
        if self._shift is None:
            self._shift = np.array(lengths_m, dtype=float)  # shifted sums: no cancellation
        d = lengths_m - self._shift
        self._sum += d
        self._sumsq += d * d
        self.samples += 1

    def result(self) -> SensorZero:
        n = self.samples
        if n < 2:
            raise NullCalibrationError("transducer zeros: fewer than two samples at the reference position")
        mean_d = self._sum / n
        var = np.maximum(self._sumsq / n - mean_d**2, 0.0) * n / (n - 1)
        mean = self._shift + mean_d
        u = 2.0 * np.sqrt(var / n + self._lsb_m**2 / 12.0)
        return SensorZero(mean - self.reference_lengths_m, u, n)
