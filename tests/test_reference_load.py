"""The fixed reference workload of ``rtctl bench loop``: the same work on every call (so that its
scheduled/hot ratio measures the machine, not the input), and one call per period on the timer."""

from __future__ import annotations

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np

from rtctl import config
from rtctl.cli import main
from rtctl.executive.reference_load import ReferenceLoad
from rtctl.model import Platform


class _VirtualClock:
    def __init__(self, cost_s: float) -> None:
        self.t, self.cost_s, self.calls = 50.0, cost_s, 0

    def __call__(self) -> float:
        self.calls += 1
        self.t += self.cost_s  # every reading of the clock "costs" a little time, like the work
        return self.t

    def sleep(self, s: float) -> None:
        self.t += max(s, 0.0)


def _quiet_cfg():
    return config.load_dict({"executive": {"rt_priority": 0, "lock_memory": False, "freeze_gc": False,
                                           "timer_slack_ns": 0, "cpu_latency_us": None, "spin_margin_s": 0.0}})


def test_the_workload_lands_on_its_pose_and_repeats_exactly() -> None:
    cfg = _quiet_cfg()
    platform = Platform(cfg)
    load = ReferenceLoad(cfg, platform, repeats=4)
    # FK of the lengths of a known pose, cold from neutral, gives that pose back (a round trip)
    assert np.allclose(platform.inverse_kinematics(load.pose), load.lengths, atol=1e-9)
    assert not np.allclose(load.pose, load.guess, atol=1e-3)  # and it really had to iterate
    # the guess is not overwritten: every call starts from neutral and does the same iterations
    assert np.array_equal(load.guess, np.array(cfg.executive.neutral_pose_m_rad))
    first = load.run_once()
    assert all(load.run_once() == first for _ in range(5))
    assert math.isclose(first, 4 * load.forces[0], rel_tol=1e-12)
    f = platform.inverse_dynamics(load.pose, load.vel, load.acc)
    assert np.allclose(load.forces, f, rtol=1e-9)


def test_scheduled_runs_once_per_period_for_the_duration() -> None:
    cfg = _quiet_cfg()
    load = ReferenceLoad(cfg, Platform(cfg), repeats=1)
    clock = _VirtualClock(2e-6)
    hist, warnings = load.scheduled(cfg.executive, 0.25, clock=clock, sleep=clock.sleep)
    assert warnings == []
    n = hist.count
    assert abs(n - 0.25 / cfg.executive.period_s) <= 2, n
    assert 1.0 <= hist.percentile(50) <= 3.0  # one 2 µs clock step between the two readings


def test_bench_loop_rejects_a_negative_reference_duration(capsys) -> None:
    assert main(["bench", "loop", "--duration", "1", "--reference-duration", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--reference-duration" in err and "-1" in err and "Traceback" not in err


def test_bench_loop_json_reports_both_baselines() -> None:
    out = io.StringIO()
    with redirect_stdout(out):
        assert main(["bench", "loop", "--duration", "0.6", "--reference-duration", "0.3", "--json"]) == 0
    res = json.loads(out.getvalue())
    hot, ref = res["control_compute_hot_us"], res["reference_workload_us"]
    assert hot["count"] == res["cycles"] and 0 < hot["p50"] <= hot["p99"]
    assert ref["scheduled"]["count"] > 200 and ref["hot"]["count"] == 5000
    assert ref["machine_factor"]["p50"] == round(ref["scheduled"]["p50"] / ref["hot"]["p50"], 2)
