"""``rtctl run`` refuses to engage a non-simulated backend without a valid calibration (issue 8, item 2)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

from rtctl import cli
from rtctl.calibration import Calibration, save_calibration


def _cal(tmp_path, **kw):
    base = dict(rig_id="paper-rig", created_utc=dt.datetime.now(dt.timezone.utc), valve_null_ma=np.zeros(6),
                valve_null_uncertainty_ma=np.full(6, 0.002), method="test", backend="sim",
                leakage_m3_per_s_pa=np.full(6, 1.1e-12))
    base.update(kw)
    return save_calibration(Calibration(**base), tmp_path / "cal.yaml")


@pytest.fixture
def can_rig(tmp_path):
    f = tmp_path / "rig.yaml"
    f.write_text("driver:\n  backend: can\n")
    return f


def test_run_refuses_can_backend_without_calibration(can_rig, tmp_path, capsys) -> None:
    rc = cli.main(["run", "--config", str(can_rig), "--duration", "0.1", "--out", str(tmp_path / "o"), "--no-plots"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "refusing to engage a non-simulated backend" in err and "--allow-uncalibrated" in err
    assert "Traceback" not in err


@pytest.mark.parametrize("kw, words", [
    ({"rig_id": "other-rig"}, "rig_id"),
    ({"created_utc": dt.datetime(2020, 1, 1, tzinfo=dt.timezone.utc)}, "older than the allowed"),
])
def test_run_refuses_an_invalid_calibration_even_when_allowed(can_rig, tmp_path, capsys, kw, words) -> None:
    cal = _cal(tmp_path, **kw)
    rc = cli.main(["run", "--config", str(can_rig), "--calibration", str(cal), "--allow-uncalibrated",
                   "--duration", "0.1", "--out", str(tmp_path / "o"), "--no-plots"])
    assert rc == 2
    assert words in capsys.readouterr().err


def test_run_refuses_a_malformed_calibration_on_the_simulator_too(tmp_path, capsys) -> None:
    bad = tmp_path / "cal.yaml"
    bad.write_text("schema_version: 1\nkind: rtctl-valve-null-calibration\n")
    rc = cli.main(["run", "--calibration", str(bad), "--duration", "0.1", "--out", str(tmp_path / "o"), "--no-plots"])
    assert rc == 2
    assert "missing field" in capsys.readouterr().err


def test_run_applies_the_calibrated_nulls_and_transducer_zeros(tmp_path) -> None:
    import io

    from rtctl import config
    from rtctl.calibration_run import ZeroCorrectedDriver
    from rtctl.build import build_executive

    offsets = np.array([1e-4, -2e-4, 0.0, 5e-5, 3e-4, -1e-4])
    nulls = np.array([0.1, -0.2, 0.3, -0.4, 0.5, -0.6])
    cal = _cal(tmp_path, valve_null_ma=nulls, length_offsets_m=offsets,
               length_offsets_uncertainty_m=np.full(6, 5e-6))
    ex, plant, note = build_executive(config.load(), calibration=str(cal), realtime=False,
                                      blackbox_dir=str(tmp_path / "bb"), log_stream=io.StringIO(), script=False)
    try:
        assert isinstance(ex.driver, ZeroCorrectedDriver) and "transducer zeros applied" in note
        np.testing.assert_array_equal(ex.controller.valve_null_ma, nulls)
        np.testing.assert_array_equal(ex.controller.leakage_m3_per_s_pa, np.full(6, 1.1e-12))  # identified, per leg
        raw = ex.driver._driver
        raw.open(), raw.configure(), raw.activate()
        got = ex.driver.read().lengths_m.copy()
        np.testing.assert_allclose(got, plant.measure().lengths_m - offsets, atol=2.5e-5)  # two noisy samples
        # a read without a new frame returns the last one as it was: the zeros are not taken off again
        raw.inject_stale_frames(3)
        for _ in range(3):
            m = ex.driver.read()
            assert not m.fresh
            np.testing.assert_array_equal(m.lengths_m, got)
    finally:
        ex.driver.close()
