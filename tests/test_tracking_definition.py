"""One loop and one tracking error (issue 23): ``rtctl sim`` runs the executive in virtual time, and
``rtctl run``'s summary, ``rtctl tracking`` on a recording (``rtctl serve``'s records) and the
experiments' traces give the same numbers from the same session (rtctl.tracking, docs/tracking.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rtctl import config, tracking
from rtctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
RMS_M, RMS_RAD = 0.5e-3, math.radians(0.02)   # issue 16's bounds, on the product's path
MAX_M, MAX_RAD = 1.5e-3, math.radians(0.06)


def _within(t: dict) -> list[str]:
    over = []
    for kind, lin, ang in (("rms", RMS_M, RMS_RAD), ("max", MAX_M, MAX_RAD)):
        for key, v in t[kind].items():
            if v is None or v > (lin if key.endswith("_m") else ang):
                over.append(f"{kind} {key} {v}")
    return over


def test_rtctl_sim_trajectory_runs_the_executive_within_the_bounds(tmp_path, capsys) -> None:
    """The smooth multi-axis CSV as a user runs it (``rtctl sim trajectory FILE``): through the
    executive (generator, limiters, supervisor), within the bounds against both references."""
    out = tmp_path / "o"
    assert main(["sim", "trajectory", str(ROOT / "docs" / "trajectories" / "smooth_multiaxis.csv"),
                 "--controller", "default", "--calibration", "truth", "--out", str(out), "--no-progress"]) == 0
    s = json.loads((out / "summary.json").read_text())
    c = s["controllers"]["default"]
    assert c["faults"] == []
    d = c["tracking_definition"]
    assert d["pose"] == tracking.BASIS_TRUE and d["cycles"] >= 7_900   # the 8 s CSV
    for ref in ("target", "generator"):
        assert not _within(d[ref]), (ref, _within(d[ref]))
    assert c["tracking"]["rms"] == d["target"]["rms"] and c["tracking"]["max"] == d["target"]["max"]
    assert "through the executive" in " ".join(s["notes"])
    assert "| surge |" in capsys.readouterr().out


def _virtual_session(tmp_path: Path):
    """``rtctl run``'s executive (build_executive: the script, a CSV source) on the embedded rig in
    virtual time, recorded, with the true pose of every cycle and what the experiments' runner
    records of each cycle."""
    from rtctl.build import build_executive
    from rtctl.commands.run import TruePoses
    from rtctl.executive.states import State

    csv = tmp_path / "ref.csv"
    t = np.arange(0.0, 3.01, 0.05)
    w = 0.5 * (1.0 - np.cos(2.0 * math.pi * t / 3.0))
    rows = [f"{a:.3f},{0.02 * x * math.sin(2.0 * a):.6f},{-0.015 * x * math.sin(3.0 * a):.6f},{0.01 * x:.6f},"
            f"{1.5 * x * math.sin(2.5 * a):.5f},{-1.0 * x:.5f},{0.8 * x * math.sin(1.5 * a):.5f}" for a, x in zip(t, w)]
    csv.write_text("t,surge,sway,heave,roll,pitch,yaw\n" + "\n".join(rows) + "\n")
    cfg = config.load()
    ex, plant, note = build_executive(cfg, realtime=False, trajectory=str(csv), blackbox_dir=str(tmp_path / "bb"),
                                      log_stream=open("/dev/null", "w"))
    ex.start()
    rec = ex.writer.start_recording(tmp_path / "run")
    dt = cfg.executive.period_s
    truth = TruePoses(plant, 40.0 / dt)
    sim = {"t": [], "pose": [], "target": [], "generator": []}
    k = 0
    while not ex.script.finished and k < 40_000:
        ex.step(k * dt)
        k += 1
        truth.take(ex.cycle)
        if ex.state is State.ENGAGED:
            sim["t"].append(ex.t_s - ex._source_t0)
            sim["pose"].append(plant.true_pose().copy())
            sim["target"].append(ex._raw_target.copy())
            sim["generator"].append(ex.reference.pose.copy())
    ex.writer.stop_recording()
    ex.shutdown()
    assert ex.script.outcome == "parked", ex.script.outcome
    return ex, rec, note, truth, {n: np.array(v) for n, v in sim.items()}


def test_run_serve_records_and_sim_give_the_same_tracking_error(tmp_path, capsys) -> None:
    from rtctl.commands.run import summarize

    ex, rec, note, truth, sim = _virtual_session(tmp_path)
    duration = ex.source.duration_s
    run_true = summarize(ex, rec, note, truth)["tracking"]          # rtctl run on the embedded rig
    run_fk = summarize(ex, rec, note)["tracking"]                   # rtctl run on a rig without truth
    mask = tracking.source_window(sim["t"], tracking.LEAVE_OUT_S, duration + 1e-6)
    exp = tracking.summarize(sim["pose"], sim["target"], sim["generator"], mask, tracking.BASIS_TRUE)  # rtctl sim
    assert run_true["pose"] == "true" and run_fk["pose"] == "fk"
    assert run_true["cycles"] == exp["cycles"] == round((duration - tracking.LEAVE_OUT_S) / 1e-3) + 1
    for ref in ("target", "generator"):
        for kind in ("rms", "max"):
            for key, v in exp[ref][kind].items():
                assert run_true[ref][kind][key] == pytest.approx(v, rel=1e-12, abs=1e-15), (ref, kind, key)
    # rtctl serve's records: the recording alone, read by `rtctl tracking`
    assert main(["tracking", str(rec), "--json", "--source-duration", f"{duration!r}"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(run_fk))
    # the FK and the true pose differ (the sensors' noise and quantisation), and the two references
    # agree on this smooth motion: the generator followed the source
    assert run_fk["target"]["rms"] != run_true["target"]["rms"]
    for key, v in run_true["target"]["max"].items():
        assert v < (MAX_M if key.endswith("_m") else MAX_RAD), key
        assert run_true["generator"]["max"][key] == pytest.approx(v, rel=0.05, abs=2e-6), key


def test_tracking_of_a_bad_recording_is_a_usage_error(tmp_path, capsys) -> None:
    bad = tmp_path / "x.parquet"
    bad.write_bytes(b"not parquet")
    assert main(["tracking", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "x.parquet" in err and "Traceback" not in err
    assert main(["tracking", str(bad), "--source-duration", "-1"]) == 2
    assert "--source-duration must be positive" in capsys.readouterr().err
