"""Configuration: defaults load, overrides merge key by key, every bad input names its key."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rtctl import config
from rtctl.config import ConfigError


def test_default_is_table1() -> None:
    cfg = config.load()
    assert cfg.geometry.neutral_leg_length_m == pytest.approx(1.830)
    assert cfg.platform.mass_kg == pytest.approx(2940.0)
    assert cfg.platform.inertia_kgm2 == pytest.approx((217.37, 217.37, 266.75))


def test_override_merges_key_by_key(tmp_path) -> None:
    f = tmp_path / "rig.yaml"
    f.write_text("valve:\n  rated_current_ma: 50\n")
    cfg = config.load(f)
    assert cfg.valve.rated_current_ma == 50.0
    assert cfg.valve.rated_drop_pa == config.load().valve.rated_drop_pa  # sibling kept


@pytest.mark.parametrize(
    "override, key, words",
    [
        ({"valve": {"rated_current_ma": -1}}, "valve.rated_current_ma", "[0.1, 1000]"),
        ({"valve": {"bogus": 1}}, "valve.bogus", "unknown key"),
        ({"valve": {"rated_current_ma": "forty"}}, "valve.rated_current_ma", "expected a number"),
        ({"valve": {"rated_current_ma": float("nan")}}, "valve.rated_current_ma", "finite"),
        ({"sensors": {"dac_bits": 12.5}}, "sensors.dac_bits", "integer"),
        ({"sim": {"valve_null_bias_ma": [1, 2]}}, "sim.valve_null_bias_ma", "expected 6 values"),
        ({"control": {"controller": "lqr"}}, "control.controller", "not one of"),
        ({"control": {"pdgc": {"velocity_feedforward": "yes"}}}, "control.pdgc.velocity_feedforward", "true or false"),
        ({"geometry": {"neutral_leg_length_m": 0.5}}, "geometry.neutral_leg_length_m", "cannot form six legs"),
        ({"geometry": {"upper_joints_m": [[0.5, 0, 0]] * 6, "lower_joints_m": [[1.0, 0, -1.7]] * 6}},
         "geometry.upper_joints_m", "coincide"),
        ({"geometry": {"upper_joints_m": [[0, 0, 0]] * 6, "lower_joints_m": [[1, 0, -1]] * 6}},
         "geometry.upper_joints_m[0]", "outside the stroke"),
        ({"geometry": {"upper_joints_m": [[0, 0]] * 6, "lower_joints_m": [[1, 0, -1]] * 6}},
         "geometry.upper_joints_m", "[x, y, z]"),
        ({"geometry": {"upper_joints_m": [[0, 0, 0]] * 6}}, "geometry.upper_joints_m", "or neither"),
        ({"hydraulics": {"breakaway_friction_n": 100}}, "hydraulics.breakaway_friction_n", "coulomb"),
        ({"sim": {"settled_stroke_m": -0.5}}, "sim.settled_stroke_m", "outside the stroke"),
        ({"platform": {"inertia_kgm2": [1, 1, 5]}}, "platform.inertia_kgm2", "triangle"),
        ({"geometry": "flat"}, "geometry", "expected a mapping"),
    ],
)
def test_bad_values_name_their_key(override, key, words) -> None:
    with pytest.raises(ConfigError) as info:
        config.load_dict(override)
    assert info.value.key == key
    assert words in str(info.value)
    assert str(info.value).startswith(key)


def test_missing_key_is_named(monkeypatch) -> None:
    data = config.default_dict()
    del data["valve"]["damping_ratio"]
    monkeypatch.setattr(config, "default_dict", lambda: data)
    with pytest.raises(ConfigError, match=r"^valve.damping_ratio: missing key"):
        config.load_dict(None)


def test_surveyed_joints_replace_table1() -> None:
    a, b = config.load().geometry.joints()
    cfg = config.load_dict({"geometry": {"upper_joints_m": a.T.tolist(), "lower_joints_m": b.T.tolist()}})
    a2, b2 = cfg.geometry.joints()
    assert (a2 == a).all() and (b2 == b).all()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rtctl.cli", *args], capture_output=True, text=True)


def test_check_config_cli(tmp_path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("rig_id: test-rig\n")
    r = _cli("check-config", str(good))
    assert r.returncode == 0 and "OK" in r.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("valve:\n  rated_current_ma: 0\n")
    r = _cli("check-config", str(bad))
    assert r.returncode == 2
    assert "valve.rated_current_ma" in r.stderr and "Traceback" not in r.stderr
    broken = tmp_path / "broken.yaml"
    broken.write_text("valve: [unclosed\n")
    r = _cli("check-config", str(broken))
    assert r.returncode == 2 and "not valid YAML" in r.stderr and "Traceback" not in r.stderr
    r = _cli("check-config", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "cannot read" in r.stderr


def test_check_config_json(tmp_path, capsys) -> None:
    from rtctl.cli import main

    good = tmp_path / "good.yaml"
    good.write_text("rig_id: test-rig\ndriver:\n  backend: can\n")
    assert main(["check-config", str(good), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"ok": True, "file": str(good), "rig_id": "test-rig",
                                                   "backend": "can"}
    bad = tmp_path / "bad.yaml"
    bad.write_text("valve:\n  rated_current_ma: 0\n")
    assert main(["check-config", str(bad), "--json"]) == 2
    out = capsys.readouterr()
    doc = json.loads(out.out)
    assert doc["ok"] is False and doc["key"] == "valve.rated_current_ma" and doc["file"] == str(bad)
    assert "out of range; allowed range [0.1, 1000] mA" in doc["error"] and out.err == ""
