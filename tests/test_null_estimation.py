"""The online valve-null estimate (control.pdgc.null_estimation) on a simulated rig whose nulls
drift (sim.valve_null_drift_ma_per_s): the steady error stays within 0.05 mm while correcting, the
estimate follows the true drift, and a wrong estimate is bounded and rate-limited."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rtctl import config
from rtctl.control import make_controller
from rtctl.experiments.drift import DriftRun, hold_with_drift
from rtctl.model import Platform

DRIFT_MA = np.array([0.3, -0.3, 0.25, -0.2, 0.3, -0.25])   # over the run
RUN_S = 20.0
TAU_S = 2.0


def _Run(tmp_path: Path, mode: str, drift_ma: np.ndarray, **pdgc) -> DriftRun:
    """Hold for RUN_S on a plant whose nulls drift by ``drift_ma`` over the run, the controller's
    null estimation in ``mode`` (τ TAU_S, 0.05 mA/s unless ``pdgc`` says otherwise): the true pose
    error every cycle and the correction every 100 ms (the experiment of ``rtctl sim drift``,
    shortened: the drift 30 times faster than an oil-temperature drift)."""
    opts = {"null_estimation_time_constant_s": TAU_S, "null_estimation_rate_ma_per_s": 0.05, **pdgc}
    run = hold_with_drift(config.load(), mode, drift_ma, RUN_S, record_every=1, **opts)
    run.correction_ma = run.correction_ma[::100]
    return run


def _steady_error_m(tr: DriftRun) -> float:
    """Largest |true − reference| of the linear DOFs over the last 4 s."""
    return tr.steady_error(4.0)[0]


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


def test_rtctl_sim_drift_writes_its_table_and_refuses_bad_input(tmp_path, capsys) -> None:
    """``rtctl sim drift`` (the 10-minute run of docs/tracking.md, here 10 s): a table per mode
    and its JSON; a duration out of range, or its options on another experiment, exit 2 naming them."""
    import json

    from rtctl.cli import main

    out = tmp_path / "drift"
    assert main(["sim", "drift", "--duration", "10", "--drift-ma", "0.2", "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["modes"]) == {"off", "warn", "correct"} and summary["duration_s"] == 10.0
    for mode, r in summary["modes"].items():
        assert r["faults"] == [] and 0.0 < r["steady_error_m"] < 1e-3, (mode, r)
        np.testing.assert_allclose(r["true_drift_ma"], 0.2 * np.array([1.0, -1.0, 0.83, -0.67, 1.0, -0.83]),
                                   rtol=1e-9)
    assert not any(summary["modes"]["warn"]["correction_ma"]) and not any(summary["modes"]["off"]["estimate_ma"])
    assert (out / "table.md").read_text() in printed and "| correct |" in printed
    assert main(["sim", "drift", "--duration", "5", "--out", str(out)]) == 2
    assert "--duration must be within [10, 7200] s, got 5" in capsys.readouterr().err
    assert main(["sim", "step", "--drift-ma", "0.3", "--out", str(out)]) == 2
    assert "--drift-ma: only with 'drift'" in capsys.readouterr().err
