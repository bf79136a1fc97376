"""The calibration file: round trip, and every refusal names its field (issue 8, item 2)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
import yaml

from rtctl import config
from rtctl.calibration import (
    Calibration,
    CalibrationError,
    calibration_for_run,
    load_calibration,
    parse_calibration,
    save_calibration,
)
from rtctl.config import ConfigError

NOW = dt.datetime(2026, 12, 13, 12, 0, 0, tzinfo=dt.timezone.utc)


@pytest.fixture(scope="module")
def cfg():
    return config.load()


def _cal(**kw) -> Calibration:
    base = dict(
        rig_id="paper-rig",
        created_utc=NOW - dt.timedelta(days=1),
        valve_null_ma=np.array([0.31, -0.52, 0.0, 0.79, -0.8, 0.12]),
        valve_null_uncertainty_ma=np.full(6, 0.01),
        method="flow balance",
        backend="sim",
        leakage_m3_per_s_pa=np.full(6, 1.1e-12),
    )
    base.update(kw)
    return Calibration(**base)


def _doc(**changes):
    d = _cal().to_dict()
    for k, v in changes.items():
        if v is _DELETE:
            del d[k]
        else:
            d[k] = v
    return d


_DELETE = object()


def test_round_trip(tmp_path, cfg) -> None:
    offsets = np.array([1e-4, -2e-5, 0.0, 3e-5, 5e-6, -7e-5])
    cal = _cal(length_offsets_m=offsets, length_offsets_uncertainty_m=np.full(6, 2e-6))
    p = save_calibration(cal, tmp_path / "cal.yaml")
    back = load_calibration(p, cfg, now=NOW)
    np.testing.assert_array_equal(back.valve_null_ma, cal.valve_null_ma)
    np.testing.assert_array_equal(back.valve_null_uncertainty_ma, cal.valve_null_uncertainty_ma)
    np.testing.assert_array_equal(back.leakage_m3_per_s_pa, cal.leakage_m3_per_s_pa)
    np.testing.assert_array_equal(back.length_offsets_m, offsets)
    assert back.created_utc == cal.created_utc
    assert back.age_s(NOW) == pytest.approx(86400.0)
    assert back.rig_id == "paper-rig" and back.method == "flow balance"
    measured = np.full(6, 1.83)
    np.testing.assert_allclose(back.correct_lengths(measured), measured - offsets)
    assert not (tmp_path / "cal.yaml.tmp").exists()


def test_optional_fields_may_be_null(cfg) -> None:
    cal = parse_calibration(_doc(leakage_m3_per_s_pa=None), cfg, now=NOW)
    assert cal.leakage_m3_per_s_pa is None and cal.length_offsets_m is None
    m = np.full(6, 1.5)
    np.testing.assert_array_equal(cal.correct_lengths(m), m)


def test_wrong_rig_id_is_refused(tmp_path, cfg) -> None:
    p = save_calibration(_cal(rig_id="other-rig"), tmp_path / "c.yaml")
    with pytest.raises(CalibrationError) as info:
        load_calibration(p, cfg, now=NOW)
    assert info.value.key == "rig_id"
    assert "other-rig" in str(info.value) and "paper-rig" in str(info.value) and str(p) in str(info.value)


def test_too_old_is_refused(tmp_path, cfg) -> None:
    old = _cal(created_utc=NOW - dt.timedelta(days=31))
    p = save_calibration(old, tmp_path / "c.yaml")
    with pytest.raises(CalibrationError) as info:
        load_calibration(p, cfg, now=NOW)  # default max age: config calibration.max_age_s = 30 days
    assert info.value.key == "created_utc"
    assert "calibration.max_age_s" in str(info.value) and "31.0 days" in str(info.value)
    # the same file is fine with a larger explicit limit, and refused with a smaller one
    assert load_calibration(p, cfg, now=NOW, max_age_s=40 * 86400).rig_id == "paper-rig"
    with pytest.raises(CalibrationError):
        load_calibration(save_calibration(_cal(), tmp_path / "d.yaml"), cfg, now=NOW, max_age_s=3600)


def test_max_age_comes_from_config(tmp_path) -> None:
    short = config.load_dict({"calibration": {"max_age_s": 3600}})
    p = save_calibration(_cal(created_utc=NOW - dt.timedelta(hours=2)), tmp_path / "c.yaml")
    with pytest.raises(CalibrationError, match="older than the allowed"):
        load_calibration(p, short, now=NOW)


@pytest.mark.parametrize(
    "changes, key, words",
    [
        ({"valve_null_ma": _DELETE}, "valve_null_ma", "missing field"),
        ({"valve_null_uncertainty_ma": _DELETE}, "valve_null_uncertainty_ma", "missing field"),
        ({"rig_id": _DELETE}, "rig_id", "missing field"),
        ({"bogus": 1}, "bogus", "unknown field"),
        ({"valve_null_ma": [0.1] * 5}, "valve_null_ma", "expected 6 values"),
        ({"valve_null_ma": "0.1"}, "valve_null_ma", "expected a list"),
        ({"valve_null_ma": None}, "valve_null_ma", "must not be null"),
        ({"valve_null_ma": [0.1, 0.1, float("nan"), 0.1, 0.1, 0.1]}, "valve_null_ma[2]", "finite"),
        ({"valve_null_ma": [0.1, 0.1, 0.1, "x", 0.1, 0.1]}, "valve_null_ma[3]", "expected a number"),
        ({"valve_null_ma": [0.1, 0.1, 0.1, 0.1, 0.1, 41.0]}, "valve_null_ma[5]", "[-40, 40] mA"),
        ({"valve_null_uncertainty_ma": [0.01, -0.01, 0.01, 0.01, 0.01, 0.01]},
         "valve_null_uncertainty_ma[1]", "out of range"),
        ({"leakage_m3_per_s_pa": [1e-12] * 5 + [-1e-12]}, "leakage_m3_per_s_pa[5]", "out of range"),
        ({"length_offsets_m": [0.0] * 6}, "length_offsets_uncertainty_m", "exactly when"),
        ({"schema_version": 2}, "schema_version", "not supported"),
        ({"kind": "something-else"}, "kind", "not a valve null calibration"),
        ({"created_utc": "yesterday"}, "created_utc", "ISO 8601"),
        ({"created_utc": "2026-12-12T12:00:00"}, "created_utc", "no time zone"),
        ({"created_utc": "2027-01-12T12:00:00Z"}, "created_utc", "in the future"),
        ({"method": 3}, "method", "expected a string"),
    ],
)
def test_malformed_field_is_named(cfg, changes, key, words) -> None:
    with pytest.raises(CalibrationError) as info:
        parse_calibration(_doc(**changes), cfg, now=NOW)
    assert info.value.key == key
    assert words in str(info.value)
    assert isinstance(info.value, ConfigError)  # the CLI turns it into exit 2 with one line


@pytest.mark.parametrize("text, words", [
    ("valve_null_ma: [1, 2\n", "not valid YAML at line"),
    ("- just\n- a list\n", "expected a mapping"),
])
def test_unreadable_file_is_refused(tmp_path, cfg, text, words) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(CalibrationError, match=words) as info:
        load_calibration(p, cfg, now=NOW)
    assert str(p) in str(info.value)


def test_missing_file_is_refused(tmp_path, cfg) -> None:
    with pytest.raises(CalibrationError, match="cannot read"):
        load_calibration(tmp_path / "none.yaml", cfg, now=NOW)


def test_unquoted_yaml_timestamp_is_accepted(tmp_path, cfg) -> None:
    text = yaml.safe_dump(_doc()).replace(f"'{_doc()['created_utc']}'", "2026-12-12T12:00:00Z")
    p = tmp_path / "c.yaml"
    p.write_text(text)
    assert load_calibration(p, cfg, now=NOW).age_s(NOW) == pytest.approx(86400.0)


def test_run_refuses_real_backend_without_calibration(cfg) -> None:
    with pytest.raises(CalibrationError, match="--allow-uncalibrated"):
        calibration_for_run(cfg, simulated=False)
    assert calibration_for_run(cfg, simulated=False, allow_uncalibrated=True) is None
    assert calibration_for_run(cfg, simulated=True) is None


def test_run_uses_configured_file_and_refuses_a_bad_one(tmp_path) -> None:
    good = save_calibration(_cal(created_utc=dt.datetime.now(dt.timezone.utc)), tmp_path / "good.yaml")
    cfg = config.load_dict({"control": {"calibration_file": str(good)}})
    cal = calibration_for_run(cfg, simulated=False)
    assert cal is not None and cal.valve_null_ma[3] == pytest.approx(0.79)
    bad = save_calibration(_cal(rig_id="other"), tmp_path / "bad.yaml")
    # an explicitly named file is checked even with --allow-uncalibrated and on the simulator
    for simulated, allow in ((False, True), (True, False)):
        with pytest.raises(CalibrationError, match="rig_id"):
            calibration_for_run(cfg, simulated=simulated, allow_uncalibrated=allow, path=bad)
