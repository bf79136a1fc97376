"""`rtctl model ...` and `rtctl demo`: SI/degree conversions at the edge, JSON, exit 2 on bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rtctl import config
from rtctl.cli import main
from rtctl.model import Platform


def _json(capsys, argv) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_ik_takes_degrees_and_matches_the_model(capsys) -> None:
    data = _json(capsys, ["model", "ik", "0.05", "-0.02", "0.1", "3", "-2", "10", "--json"])
    pose = np.array([0.05, -0.02, 0.1, math.radians(3), math.radians(-2), math.radians(10)])
    np.testing.assert_allclose(data["lengths_m"], Platform(config.load()).inverse_kinematics(pose), atol=1e-12)
    np.testing.assert_allclose(np.array(data["lengths_m"]) - 1.83, data["strokes_m"], atol=1e-12)


def test_fk_round_trip_through_the_cli(capsys) -> None:
    ik = _json(capsys, ["model", "ik", "0.1", "0", "-0.05", "0", "4", "-6", "--json"])
    fk = _json(capsys, ["model", "fk", *map(str, ik["lengths_m"]), "--guess", "0", "0", "0", "0", "0", "0", "--json"])
    np.testing.assert_allclose(fk["pose"], [0.1, 0, -0.05, 0, 4, -6], atol=1e-7)
    assert fk["status"] == "ok" and fk["residual_m"] <= 1e-10


def test_statics_pressures_are_force_over_area(capsys) -> None:
    data = _json(capsys, ["model", "statics", "0", "0", "0", "0", "0", "0", "--json"])
    area = config.load().hydraulics.piston_area_m2
    np.testing.assert_allclose(np.array(data["forces_n"]) / area, data["load_pressures_pa"], rtol=1e-12)
    assert all(f > 0 for f in data["forces_n"])  # the legs push up the weight


def test_workspace_extents_are_at_the_stroke_limit(capsys) -> None:
    data = _json(capsys, ["model", "workspace", "--json"])
    p = Platform(config.load())
    lo, hi = data["extents"]["heave"]
    assert p.in_stroke([0, 0, hi - 1e-6, 0, 0, 0]) and not p.in_stroke([0, 0, hi + 1e-5, 0, 0, 0])
    lo, hi = data["extents"]["roll"]
    assert p.in_stroke([0, 0, 0, math.radians(lo + 1e-4), 0, 0])
    assert not p.in_stroke([0, 0, 0, math.radians(lo - 1e-3), 0, 0])


@pytest.mark.parametrize(
    "argv, words",
    [
        (["model", "ik", "0", "0", "0.5", "0", "0", "0"], "leg 0 would be 2.288"),
        (["model", "ik", "0", "0"], "expected 6 values"),
        (["model", "ik", "0", "0", "0", "nan", "0", "0"], "roll is nan"),
        (["model", "fk", "1.83", "1.83", "1.83", "1.83", "1.83", "2.5"], "lengths[5] (leg 5) = 2.5 m is outside the stroke"),
        (["model", "fk", "1.83"], "expected 6 leg lengths"),
        (["model", "statics", "0", "0", "-0.6", "0", "0", "0"], "outside the stroke"),
        (["model", "workspace", "--around", "0", "0", "1", "0", "0", "0"], "--around"),
        (["model", "ik", "0", "0", "0", "0", "0", "0", "--config", "/nonexistent.yaml"], "cannot read config file"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, words) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err


def test_demo_reports_the_rig(capsys) -> None:
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "neutral height (upper above lower joint plane): 1.6388 m" in out
    assert "workspace" in out and "load pressure" in out
    report = _json(capsys, ["demo", "--json"])
    assert report["neutral_lengths_m"] == pytest.approx([1.83] * 6)
    assert 5.3e3 < report["poses"][0]["forces_n"][0] < 5.7e3


def test_bench_model_runs_and_fk_converges_in_two_iterations(capsys) -> None:
    """Not a timing test: the benchmark's own trajectory is solved, warm FK in ≤ 2 iterations."""
    report = _json(capsys, ["bench", "model", "--seconds", "0.05", "--repeats", "1", "--json"])
    rows = {r["name"]: r for r in report["rows"]}
    assert {"ik", "jacobian", "gravity_forces", "fk_warm", "fk_cold", "dynamics"} <= rows.keys()
    assert rows["fk_warm"]["failures"] == 0 and rows["fk_warm"]["iterations_max"] <= 2
    assert rows["fk_cold"]["failures"] == 0 and rows["fk_cold"]["residual_max_m"] <= 1e-10
    assert all(r["median_us"] > 0 and r["calls"] == 50 for r in rows.values())
    assert main(["bench", "model", "--seconds", "0"]) == 2
