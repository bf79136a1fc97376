"""The online valve-null estimate (control.pdgc.null_estimation) on a simulated rig whose nulls
drift (sim.valve_null_drift_ma_per_s): the steady error stays within 0.05 mm while correcting, the
estimate follows the true drift, and a wrong estimate is bounded and rate-limited."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rtctl import config
from rtctl.control import make_controller
from rtctl.experiments.runner import write_truth_calibration
from rtctl.model import Platform
from rtctl.trajectory import Reference
from sim_backend.plant import HydraulicPlant

HOLD_POSE = [0.01, -0.01, 0.02, 0.0, 0.01, 0.0]
DRIFT_MA = np.array([0.3, -0.3, 0.25, -0.2, 0.3, -0.25])   # over the run
RUN_S = 20.0
TAU_S = 2.0


class _Run:
    """Hold HOLD_POSE for RUN_S on a plant whose nulls drift by ``drift_ma`` over the run, the
    controller's null estimation in ``mode``: the true pose error (N, 6) and the controller's
    correction every 100 ms (mA)."""

    def __init__(self, tmp_path: Path, mode: str, drift_ma: np.ndarray, **pdgc) -> None:
        opts = {"null_estimation": mode, "null_estimation_time_constant_s": TAU_S,
                "null_estimation_rate_ma_per_s": 0.05, **pdgc}
        cfg = config.load_dict({"control": {"pdgc": opts}})
        plant_cfg = config.load_dict({"sim": {"valve_null_drift_ma_per_s": (drift_ma / RUN_S).tolist()}})
        plant = HydraulicPlant(plant_cfg, seed=3)
        null = write_truth_calibration(plant, cfg, tmp_path / f"cal-{mode}.yaml")
        ctrl = make_controller(cfg, valve_null_ma=null)
        pose = np.array(HOLD_POSE)
        plant.reset(pose)
        ctrl.reset(pose_guess=pose)
        ref = Reference(pose.copy(), np.zeros(6), np.zeros(6))
        dt = cfg.executive.period_s
        n = int(round(RUN_S / dt))
        self.times_s = np.arange(n) * dt
        self.error = np.zeros((n, 6))
        self.correction_ma = []
        for k in range(n):
            m = plant.measure()
            out = ctrl.update(float(self.times_s[k]), m.lengths_m, ref, m.load_pressures_pa)
            self.error[k] = plant.truth.pose - pose
            plant.step(out, dt)
            if k % 100 == 0:
                self.correction_ma.append(ctrl.null_correction_ma)
        self.correction_ma = np.array(self.correction_ma)
        self.estimate_ma = ctrl.null_estimate_ma
        self.final_correction_ma = ctrl.null_correction_ma
        self.true_drift_ma = plant.truth.valve_null_bias_ma - null


def _steady_error_m(tr: _Run) -> float:
    """Largest |true − reference| of the linear DOFs over the last 4 s."""
    late = tr.times_s >= tr.times_s[-1] - 4.0
    return float(np.max(np.abs(tr.error[late, :3])))


@pytest.fixture(scope="module")
def warn_baseline(tmp_path_factory) -> np.ndarray:
    """The estimate with no drift at all: what the model leaves unexplained on this rig from the
    start (the per-leg leakage scatter the truth calibration does not know), relative to which the
    drift is measured."""
    return _Run(tmp_path_factory.mktemp("base"), "warn", np.zeros(6)).estimate_ma


def test_correcting_keeps_the_steady_error_within_50_um_and_off_does_not(tmp_path, warn_baseline) -> None:
    off = _Run(tmp_path, "off", DRIFT_MA)
    on = _Run(tmp_path, "correct", DRIFT_MA)
    np.testing.assert_allclose(on.true_drift_ma, DRIFT_MA, rtol=1e-9)   # the plant did drift
    e_off, e_on = _steady_error_m(off), _steady_error_m(on)
    assert e_off > 0.05e-3, e_off      # the drift matters (the bound below can fail)
    assert e_on <= 0.05e-3, e_on
    # the correction applied is the drift plus what the model missed from the start; it follows the
    # ramp a time constant behind (a first-order lag of a ramp: rate x tau)
    lagged = DRIFT_MA * (1.0 - TAU_S / RUN_S)
    np.testing.assert_allclose(on.final_correction_ma - warn_baseline, lagged, atol=0.03)


def test_warn_estimates_without_acting(tmp_path, warn_baseline) -> None:
    """The estimate follows the drift a time constant behind (10 % here) and, for a null that moved
    toward less extension, scaled by the valve's gain on that side of its null against the side the
    position term's flow is on: sqrt((p_s - p_L)/(p_s + p_L)) = 0.85 at the static load. Within
    70-100 % of the drift, with its sign, on every valve; nothing applied."""
    run = _Run(tmp_path, "warn", DRIFT_MA)
    assert not run.correction_ma.any()
    ratio = (run.estimate_ma - warn_baseline) / DRIFT_MA
    assert np.all(ratio >= 0.7) and np.all(ratio <= 1.0), ratio


def test_a_wrong_estimate_is_bounded_and_rate_limited(tmp_path) -> None:
    """A null that drifts 3 mA (far past null_estimation_max_ma = 0.4 here) gets at most 0.4 mA of
    correction, and never faster than the rate limit: the correction at the end is the clamp, and a
    run that ends before the rate could reach it holds at most rate x time."""
    big = np.sign(DRIFT_MA) * 3.0
    run = _Run(tmp_path, "correct", big, null_estimation_max_ma=0.4)
    assert np.all(np.abs(run.correction_ma) <= 0.4 + 1e-12)
    np.testing.assert_allclose(np.abs(run.final_correction_ma), 0.4, atol=1e-9)
    run = _Run(tmp_path, "correct", big, null_estimation_max_ma=5.0, null_estimation_rate_ma_per_s=0.01)
    per_100ms = np.abs(np.diff(run.correction_ma, axis=0))
    assert per_100ms.max() <= 0.01 * 0.1 + 1e-12, per_100ms.max()
    assert per_100ms.max() >= 0.5 * 0.01 * 0.1  # it did run at the limit (the bound above can fail)


def test_the_estimation_is_off_by_default() -> None:
    assert config.load().control.pdgc.null_estimation == "off"


def test_executive_reports_the_drift_warning() -> None:
    from rtctl.executive.loop import Executive
    from sim_backend.driver import SimDriver

    cfg = config.load_dict({"control": {"pdgc": {"null_estimation": "warn", "null_drift_warning_ma": 0.1}}})
    ctrl = make_controller(cfg)
    ex = Executive(cfg, SimDriver(cfg, seed=0), ctrl, Platform(cfg))
    assert ex.status()["null_drift"]["warning"] == ""
    import rtctl.control.kernels as ck

    ctrl._state[ck.S_NULL_LP + 2] = -0.15   # the estimate of valve 2, as the kernel leaves it
    st = ex.status()
    assert "valve 2 null has drifted -0.150 mA" in st["null_drift"]["warning"]
    assert st["null_drift"]["warning"] in st["warnings"]
    off = config.load()
    ex_off = Executive(off, SimDriver(off, seed=0), make_controller(off), Platform(off))
    assert ex_off.status()["null_drift"] is None


@pytest.mark.parametrize("key, value, words", [
    ("null_estimation", "on", "null_estimation"),
    ("null_estimation_max_ma", -1.0, "null_estimation_max_ma"),
])
def test_bad_null_estimation_config_names_the_key(key, value, words) -> None:
    with pytest.raises(config.ConfigError, match=words):
        config.load_dict({"control": {"pdgc": {key: value}}})
