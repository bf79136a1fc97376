"""The soak benchmark's machinery, for 12 s: the report has every figure, the figures are plausible
(a daemon's RSS and heap, a handful of descriptors, every reader answered, recordings made and read
back), descriptors do not grow while a poller opens a connection ten times a second, and the
growth fit finds a slope that is there and none that is not."""

from __future__ import annotations

import numpy as np

from rtctl.experiments.soak import growth, soak


def test_growth_fit_tells_a_leak_from_noise() -> None:
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 600.0, 5.0)
    flat = 500e6 + rng.normal(0.0, 2e5, t.size)
    assert not growth(t, flat, 2**20, 0.2)["growing"]
    leak = flat + 4e3 * t              # 4 kB/s: 1.9 MB over the fitted 480 s
    g = growth(t, leak, 2**20, 0.2)
    assert g["growing"] and abs(g["slope_per_s"] - 4e3) < 400 and g["samples"] == t[t >= 120.0].size


def test_a_short_soak_reports_plausible_figures(tmp_path) -> None:
    r = soak(12.0, "sim", tmp_path, sample_s=0.5, record_every_s=4.0, record_s=1.5)
    assert r["exit_code"] == 0 and not r["problems"], r["problems"]
    assert r["samples"] >= 15
    rss, heap, fds = r["rss_mib"], r["heap_blocks"], r["fds"]
    assert 30.0 < rss["first"] < 4096.0 and rss["max"] >= rss["first"]
    assert 1e4 < heap["first"] < 1e8 and heap["samples"] >= 5   # the 1 Hz probe over the fitted second half
    assert 4 <= fds["first"] < 200
    # up to 120 short status connections in 12 s (10 and 42 in 20 s measured at a load average of 25 on 2
    # cores: the daemon's service threads wait for the real-time loop), at least twice the 4
    # descriptors allowed below, and no descriptor left behind
    assert r["readers"]["status-poller"]["calls"] >= 8
    assert not fds["growing"] and fds["max"] - fds["first"] <= 4, fds
    assert all(v["errors"] == 0 for v in r["readers"].values()), r["readers"]
    assert r["recordings"] >= 2 and r["recordings_read"] >= 1 and r["rows_read"] >= 1000
    assert r["control_socket"]["clients"] >= r["readers"]["status-poller"]["calls"]
    assert r["host_stream"]["accepted"] >= 600
    assert isinstance(r["overruns"], int) and r["lateness_us"]["count"] >= 9000
    assert isinstance(r["faults"], list) and r["state"] in ("ENGAGED", "FAULT")
