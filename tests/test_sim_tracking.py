"""Tracking beyond the paper: the shipped default controller, PDGC with every feed-forward (inverse
dynamics, friction and payload estimation: the pdgc_ff variant, docs/tracking.md), on the paper's
sines, +12 % payload, a sweep to 3 Hz and generated multi-axis motions it was not tuned on; each
feed-forward term by itself. The tests run the ``default`` variant (the controller as the shipped
config sets it), so that a change of the defaults is judged by the same bounds."""

from __future__ import annotations

import math

import pytest

from sim_helpers import experiment

SINE_DB, SINE_RAD = 0.3, 0.05                 # every sine of `rtctl sim sine`
PAYLOAD_DB, PAYLOAD_RAD = 0.1, 0.05           # +12 % payload, change against nominal
RMS_M, RMS_RAD = 0.5e-3, math.radians(0.02)   # smooth multi-axis motions to 1.5 Hz
MAX_M, MAX_RAD = 1.5e-3, math.radians(0.06)


def test_the_defaults_are_every_feedforward() -> None:
    """The shipped config's PDGC options are the pdgc_ff variant's (the null estimate off)."""
    from rtctl import config
    from rtctl.experiments.runner import variant_config

    cfg = config.load()
    assert variant_config(cfg, "default")[1].control.pdgc == variant_config(cfg, "pdgc_ff")[1].control.pdgc
    assert cfg.control.pdgc.null_estimation == "off"


def test_default_controller_meets_every_sine_and_the_payload_change(tmp_path) -> None:
    ex = experiment(tmp_path, ["default"], dofs=range(6), sine_window_s=1.0, hold_s=2.0, ss_window_s=(1.5, 2.0))
    res = ex.robustness().summary["controllers"]["default"]
    assert res["faults"] == []
    for key, db in res["tracking"]["amplitude_db"].items():
        ph = res["tracking"]["phase_rad"][key]
        assert abs(db) <= SINE_DB and abs(ph) <= SINE_RAD, f"{key}: {db:+.3f} dB, {ph:+.4f} rad"
    r = res["robustness"]
    for key, ddb in r["amplitude_change_db"].items():
        dph = r["phase_change_rad"][key]
        assert abs(ddb) <= PAYLOAD_DB and abs(dph) <= PAYLOAD_RAD, f"{key} at 112 %: {ddb:+.3f} dB, {dph:+.4f} rad"


def test_friction_feedforward_by_itself_removes_the_phase_lag(tmp_path) -> None:
    """The unmodelled Coulomb friction is what lags the paper's PDGC (8 ms at 2 Hz sway, with or
    without inverse dynamics): fed forward alone it takes the 1 Hz yaw lag from ~0.05 rad to under
    a third of it."""
    ex = experiment(tmp_path, ["pdgc", "pdgc_friction"], dofs=[5], sine_window_s=1.0)
    res = ex.sine().summary["controllers"]
    plain = res["pdgc"]["tracking"]["phase_rad"]["yaw_rad"]
    fric = res["pdgc_friction"]["tracking"]["phase_rad"]["yaw_rad"]
    assert plain > 0.04, plain           # the lag the term is for (the check below can fail)
    assert abs(fric) < plain / 3.0, (plain, fric)


def test_sweep_to_3_hz_has_no_resonance_above_1_db(tmp_path) -> None:
    """The lowest oil-column modes (4.7 Hz) sit under sway and pitch: their response nearest them."""
    ex = experiment(tmp_path, ["default", "pdgc"], dofs=[1, 4], sine_window_s=1.0)
    res = ex.sweep([2.5, 3.0]).summary["controllers"]
    for key, r in res["default"]["sweep"].items():
        assert r["peak_db"] <= 1.0, (key, r)
    # the paper's PDGC rises above it there (what the bound is for)
    assert max(r["peak_db"] for r in res["pdgc"]["sweep"].values()) > 1.0


@pytest.mark.parametrize("shape, seed", [("sines", 7), ("moves", 11), ("chirp", 5)])
def test_default_controller_tracks_motions_it_was_not_tuned_on(tmp_path, shape, seed) -> None:
    ex = experiment(tmp_path, ["default"], dofs=range(6))
    res = ex.motion([shape], [seed]).summary["controllers"]["default"]
    assert res["faults"] == []
    for key, rms in res["tracking"]["rms"].items():
        mx = res["tracking"]["max"][key]
        lin = key.endswith("_m")
        assert rms <= (RMS_M if lin else RMS_RAD), f"{shape} {seed} {key} rms {rms:.3g}"
        assert mx <= (MAX_M if lin else MAX_RAD), f"{shape} {seed} {key} max {mx:.3g}"


def test_the_papers_pdgc_misses_the_motion_bounds(tmp_path) -> None:
    """The same bounds on the paper's PDGC fail on a multi-axis move sequence: they can fail."""
    ex = experiment(tmp_path, ["pdgc"], dofs=range(6))
    res = ex.motion(["moves"], [11]).summary["controllers"]["pdgc"]["tracking"]
    over = [k for k, v in res["max"].items() if v > (MAX_M if k.endswith("_m") else MAX_RAD)]
    over += [k for k, v in res["rms"].items() if v > (RMS_M if k.endswith("_m") else RMS_RAD)]
    assert over, res
