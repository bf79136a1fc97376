"""The gravity term equals the static pressure the plant needs; bad references and files exit 2."""

from __future__ import annotations

import json
import math

import numpy as np

from rtctl import config
from rtctl.calibration import load_calibration
from rtctl.cli import main
from rtctl.control import PDGC
from rtctl.trajectory import Reference
from sim_backend.plant import HydraulicPlant


def test_gravity_term_equals_the_plant_static_pressure() -> None:
    """Hold a tilted pose until the plant settles: its true load pressures (from its own continuity
    and rigid-body integration) equal PDGC's modelled F/A."""
    cfg = config.load()
    plant = HydraulicPlant(cfg, seed=5)
    plant.reset(np.zeros(6))
    target = np.array([0.03, -0.02, 0.05, math.radians(3), math.radians(-2), math.radians(4)])
    ctrl = PDGC(cfg, valve_null_ma=plant.truth.valve_null_bias_ma)
    ctrl.reset(np.zeros(6))
    n = 3000
    for k in range(n):
        s = min(k / 1000.0, 1.0)
        blend = s * s * (3 - 2 * s)  # smooth move over 1 s, then hold
        m = plant.measure()
        out = ctrl.update(k * 1e-3, m.lengths_m, Reference(pose=blend * target), m.load_pressures_pa)
        plant.step(out, 1e-3)
    truth = plant.truth
    assert np.max(np.abs(truth.velocity)) < 1e-3
    model_pa = ctrl.terms.force_n / cfg.hydraulics.piston_area_m2
    np.testing.assert_allclose(model_pa, truth.load_pressures_pa, rtol=0.01)
    # and it is a real load: far from zero and different per leg at this pose
    assert np.min(model_pa) > 1e6 and np.ptp(model_pa) > 1e5


def test_reference_outside_workspace_is_refused(tmp_path, capsys) -> None:
    f = tmp_path / "far.csv"
    f.write_text("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n2,0,0,0.5,0,0,0\n")
    assert main(["sim", "trajectory", str(f), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "heave" in err and "outside the workspace" in err and "t = " in err
    assert "Traceback" not in err


def test_bad_trajectory_file_and_usage(tmp_path, capsys) -> None:
    f = tmp_path / "bad.csv"
    f.write_text("t,surge\n0,0\n")
    assert main(["sim", "trajectory", str(f), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    assert "expected t, surge" in capsys.readouterr().err
    assert main(["sim", "step", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "only with it" in capsys.readouterr().err
    assert main(["sim", "step", "--seed", "-1", "--out", str(tmp_path / "o")]) == 2
    assert "--seed must be a non-negative" in capsys.readouterr().err


def test_trajectory_run_writes_every_output(tmp_path, capsys) -> None:
    f = tmp_path / "ref.csv"
    f.write_text("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n0.5,0,0,0.01,0.5,0,0\n1.0,0,0,0.01,0.5,0,0\n")
    out = tmp_path / "o"
    assert main(["sim", "trajectory", str(f), "--controller", "both", "--out", str(out), "--no-progress"]) == 0
    for name in ("traces.csv", "summary.json", "table.md", "trajectory_response.png", "trajectory_error.png",
                 "calibration.yaml"):
        assert (out / name).stat().st_size > 100, name
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["controllers"]) == {"pdgc", "pid"}
    # the nulls came from the calibration procedure on the simulated rig (the default), close to the truth
    assert "calibration procedure" in summary["notes"][0]
    cal = load_calibration(out / "calibration.yaml", config.load())
    truth = HydraulicPlant(config.load(), seed=0).truth.valve_null_bias_ma
    np.testing.assert_allclose(cal.valve_null_ma, truth, atol=0.01)  # half a D/A step
    t = summary["controllers"]["pdgc"]["tracking"]
    assert set(t["rms"]) == {"surge_m", "sway_m", "heave_m", "roll_rad", "pitch_rad", "yaw_rad"}
    assert t["max"]["heave_m"] < 2e-3 and summary["controllers"]["pdgc"]["faults"] == []
    assert "| heave |" in capsys.readouterr().out
