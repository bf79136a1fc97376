"""Valve nulls that drift while the rig runs: ``rtctl sim drift``.

The simulated rig holds a pose while its six servovalve nulls drift linearly (as they do with the
oil temperature over a session: ``sim.valve_null_drift_ma_per_s``), with the controller's online
null estimate (``control.pdgc.null_estimation``) off, warning or correcting. What it reports, per
mode: the steady error of the true pose at the end, the estimate and the applied correction
against the true drift. The calibration the controller starts from holds the plant's true nulls at
the start, so the drift is all it does not know (plus the per-leg leakage scatter of the model).
Through the executive, in virtual time, like every ``rtctl sim`` experiment.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from rtctl.config import RigConfig
from rtctl.control import make_controller
from rtctl.model import Platform
from sim_backend.plant import HydraulicPlant

__all__ = ["DRIFT_PATTERN", "HOLD_POSE_M_RAD", "DriftRun", "hold_with_drift", "drift_table"]

#: The pose held (m, rad): off neutral, so that every leg carries a different load.
HOLD_POSE_M_RAD = (0.01, -0.01, 0.02, 0.0, 0.01, 0.0)
#: How far each valve's null drifts, as a fraction of the run's drift (signs and sizes differ per valve).
DRIFT_PATTERN = (1.0, -1.0, 0.83, -0.67, 1.0, -0.83)


@dataclass
class DriftRun:
    """One held run: ``times_s`` (every ``record_every`` cycles), the true pose error there (N, 6;
    m, rad), the applied null correction there (N, 6; mA), and at the end the estimate, the
    correction and the plant's true drift since the start (6; mA)."""

    mode: str
    times_s: np.ndarray
    error: np.ndarray
    correction_ma: np.ndarray
    estimate_ma: np.ndarray
    final_correction_ma: np.ndarray
    true_drift_ma: np.ndarray
    faults: list[str] = field(default_factory=list)

    def steady_error(self, window_s: float) -> tuple[float, float]:
        """Largest |true − held| over the last ``window_s`` s: (linear m, angular rad)."""
        late = self.times_s >= self.times_s[-1] - window_s
        e = np.abs(self.error[late])
        return float(e[:, :3].max()), float(e[:, 3:].max())


def _with_pdgc(config: RigConfig, **options: Any) -> RigConfig:
    pdgc = dataclasses.replace(config.control.pdgc, **options)
    return dataclasses.replace(config, control=dataclasses.replace(config.control, pdgc=pdgc))


class _Hold:
    """A setpoint source that holds one pose."""

    def __init__(self, pose: np.ndarray) -> None:
        self.pose = pose
        self.duration_s = 0.0

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        out[:] = self.pose
        return True

    def done(self, t_s: float) -> bool:
        return False


#: The move from the neutral pose to the held one, before the hold's time starts (s).
SETTLE_S = 1.0


def hold_with_drift(config: RigConfig, mode: str, drift_ma: np.ndarray, duration_s: float, *, seed: int = 3,
                    record_every: int = 100,
                    progress: Callable[[int], None] | None = None, **pdgc: Any) -> DriftRun:
    """Hold :data:`HOLD_POSE_M_RAD` for ``duration_s`` on a plant of ``seed`` whose nulls drift by
    ``drift_ma`` (6, mA) over the run, with ``control.pdgc.null_estimation = mode`` and the
    ``pdgc`` options given. The controller starts from the plant's true nulls at power-up, as a
    fresh calibration gives them. Through the executive in virtual time
    (:class:`rtctl.experiments.runner.VirtualSession`): power-up, ENGAGE, the held pose as the
    setpoint source (through the motion generator), :data:`SETTLE_S` to get there, then the run."""
    from .runner import VirtualSession

    cfg = _with_pdgc(config, null_estimation=mode, **pdgc)
    drift_ma = np.asarray(drift_ma, dtype=float)
    # the scripted drift alone (the oil temperature's own null shift, sim.power_unit.valve_null_ma_per_k,
    # is off here: the table compares the estimate with exactly this drift)
    sim = dataclasses.replace(config.sim, valve_null_drift_ma_per_s=tuple((drift_ma / duration_s).tolist()),
                              power_unit=dataclasses.replace(config.sim.power_unit, valve_null_ma_per_k=0.0))
    plant = HydraulicPlant(dataclasses.replace(config, sim=sim), seed=seed)
    plant.reset()
    plant.set_null_drift(np.zeros(6))   # the drift starts with the hold (over the run, as scripted)
    null_at_start = np.array(plant.truth.valve_null_bias_ma, dtype=float)
    ctrl = make_controller(cfg, platform=Platform(cfg), valve_null_ma=null_at_start.copy())
    pose = np.array(HOLD_POSE_M_RAD)
    rig = VirtualSession(cfg, plant, ctrl, _Hold(pose))
    dt = cfg.executive.period_s
    n = int(round(duration_s / dt))
    rows = (n + record_every - 1) // record_every
    times, error, corr = np.full(rows, np.nan), np.full((rows, 6), np.nan), np.full((rows, 6), np.nan)
    faults: list[str] = []
    try:
        why = rig.engage(SETTLE_S)
        if why:
            faults.append(why)
            n = 0
        plant.set_null_drift(np.array(sim.valve_null_drift_ma_per_s))
        for k in range(n):
            rig.step()
            if not rig.engaged:
                faults.append(f"{k * dt:.3f} s: left ENGAGED for {rig.ex.state.name}")
                break
            if k % record_every == 0:
                r = k // record_every
                times[r], error[r], corr[r] = k * dt, plant.true_pose() - pose, ctrl.null_correction_ma
            if progress is not None and k % 1000 == 999:
                progress(1000)
    finally:
        rig.close()
    return DriftRun(mode, times, error, corr, np.array(ctrl.null_estimate_ma), np.array(ctrl.null_correction_ma),
                    np.array(plant.truth.valve_null_bias_ma) - null_at_start, faults + rig.faults())


def drift_table(config: RigConfig, duration_s: float = 600.0, drift_max_ma: float = 0.3, *, seed: int = 3,
                window_s: float = 60.0, modes: tuple[str, ...] = ("off", "warn", "correct"),
                progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    """The summary of ``rtctl sim drift``: each mode held for ``duration_s`` while the nulls drift
    by up to ``drift_max_ma`` (:data:`DRIFT_PATTERN`); steady error over the last ``window_s``."""
    drift = drift_max_ma * np.array(DRIFT_PATTERN)
    out: dict[str, Any] = {}
    for mode in modes:
        run = hold_with_drift(config, mode, drift, duration_s, seed=seed, record_every=10, progress=progress)
        lin, ang = run.steady_error(window_s)
        out[mode] = {"steady_error_m": lin, "steady_error_rad": ang, "faults": run.faults,
                     "estimate_ma": run.estimate_ma.tolist(), "correction_ma": run.final_correction_ma.tolist(),
                     "true_drift_ma": run.true_drift_ma.tolist(),
                     "max_correction_step_ma_per_s": float(np.abs(np.diff(run.correction_ma, axis=0)).max()
                                                           / (run.times_s[1] - run.times_s[0]))
                     if run.times_s.size > 1 else 0.0}
    p = config.control.pdgc
    return {"experiment": "drift", "seed": seed, "duration_s": duration_s, "window_s": window_s,
            "drift_ma": drift.tolist(), "hold_pose_m_rad": list(HOLD_POSE_M_RAD),
            "null_estimation": {"time_constant_s": p.null_estimation_time_constant_s,
                                "max_ma": p.null_estimation_max_ma, "rate_ma_per_s": p.null_estimation_rate_ma_per_s},
            "modes": out}
