"""rtctl sim step: PDGC's steady-state error within the issue's bounds, PID's gravity error, seeds."""

from __future__ import annotations

import json
import math

import pytest

from sim_helpers import experiment

LINEAR_MAX_M = 0.05e-3
ANGULAR_MAX_RAD = math.radians(0.005)


@pytest.fixture(scope="module")
def steps(tmp_path_factory):
    # nulls and per-leg leakage from the calibration procedure, as rtctl sim does by default
    ex = experiment(tmp_path_factory.mktemp("step"), ["pdgc", "pid"], dofs=range(6), calibration="run")
    return ex.step().summary


def test_pdgc_steady_state_error_within_bounds(steps) -> None:
    sse = steps["controllers"]["pdgc"]["steady_state_error"]
    for key, value in sse.items():
        bound = LINEAR_MAX_M if key.endswith("_m") else ANGULAR_MAX_RAD
        assert value <= bound, f"{key}: {value:.3g} > {bound:.3g}"
    assert steps["controllers"]["pdgc"]["faults"] == []


def test_pid_shows_the_gravity_error(steps) -> None:
    pdgc = steps["controllers"]["pdgc"]["steady_state_error"]
    pid = steps["controllers"]["pid"]["steady_state_error"]
    assert pid["heave_m"] >= 5.0 * pdgc["heave_m"]
    # and PID is worse on every DOF: nothing feeds its leakage under load but the error
    assert all(pid[k] > pdgc[k] for k in pid)
    assert steps["controllers"]["pid"]["faults"] == []


def test_same_seed_same_summary_other_seed_other(tmp_path) -> None:
    runs = []
    for seed in (3, 3, 4):
        ex = experiment(tmp_path, ["pdgc"], dofs=[2], seed=seed, hold_s=0.6, ss_window_s=(0.3, 0.6))
        runs.append(json.dumps(ex.step().summary, sort_keys=True))
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]
