"""CI jitter check (issue 5 item 7): the executive's wake lateness against cyclictest, same machine,
same job, at the same time on the other CPU. p99 lateness ≤ 2 × cyclictest's p99 + 50 µs, and no consecutive-overrun
fault over a 12 s run (12 000 wake-ups each). Needs root and cyclictest (the Makefile's test target
installs rt-tests when it runs as root); otherwise skipped with the reason."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

DURATION_S = 12
#: cyclictest runs this much longer (s): the loop's process starts (imports, kernels) before it runs
STARTUP_S = 6


def cyclictest_percentiles(out: str) -> dict[str, float]:
    """p50/p99/p99.9/max in µs from cyclictest's histogram output (``-h``); overflows count as max."""
    counts: dict[int, int] = {}
    overflow, max_us = 0, 0.0
    for line in out.splitlines():
        if line.startswith("# Histogram Overflows:"):
            overflow = sum(int(x) for x in line.split(":", 1)[1].split())
        elif line.startswith("# Max Latencies:"):
            max_us = max(float(x) for x in line.split(":", 1)[1].split())
        elif line[:1].isdigit():
            parts = line.split()
            counts[int(parts[0])] = sum(int(x) for x in parts[1:])
    if not counts:
        raise ValueError(f"no histogram in cyclictest output: {out[:300]!r}")
    bins = np.array(sorted(counts))
    cum = np.cumsum([counts[b] for b in bins])
    total = cum[-1] + overflow

    def pct(q: float) -> float:
        rank = q / 100.0 * total - 1e-9
        i = int(np.searchsorted(cum, rank))
        return float(bins[i]) if i < bins.size else max_us

    return {"p50": pct(50), "p99": pct(99), "p99.9": pct(99.9), "max": max_us, "samples": int(total)}


def test_cyclictest_parser_on_a_known_histogram() -> None:
    out = "\n".join(["# /dev/cpu_dma_latency set to 0us"] + [f"{i:06d} {c:06d}" for i, c in
                     [(0, 0), (1, 900), (2, 90), (3, 9), (4, 0)]] +
                    ["# Total: 000001000", "# Max Latencies: 00042", "# Histogram Overflows: 00001"])
    p = cyclictest_percentiles(out)
    assert p["p50"] == 1 and p["p99"] == 2 and p["p99.9"] == 3 and p["max"] == 42 and p["samples"] == 1000


@pytest.mark.skipif(os.geteuid() != 0, reason="the jitter check needs root (SCHED_FIFO for both loops)")
@pytest.mark.skipif(shutil.which("cyclictest") is None,
                    reason="cyclictest not installed (the Makefile installs rt-tests when run as root with apt)")
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2 or not {0, 1} <= os.sched_getaffinity(0),
                    reason="the jitter check runs the loop and cyclictest side by side on CPUs 0 and 1")
def test_executive_lateness_against_cyclictest(tmp_path) -> None:
    # Both at the same time, each on a CPU of its own (the loop on 0, cyclictest on 1), so that the
    # baseline sees the machine the loop sees: measured one after the other, a VM host that got
    # busier in between failed the check (421 µs against a 254 µs bound from a quieter minute).
    cfg = tmp_path / "loop.yaml"
    cfg.write_text("executive:\n  cpu_affinity: [0]\n")
    ct = subprocess.Popen(["cyclictest", "-m", "-p", "80", "-a", "1", "-i", "1000", "-D", str(DURATION_S + STARTUP_S),
                           "-q", "-h", "20000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ex = subprocess.run([sys.executable, "-m", "rtctl.cli", "bench", "loop", "--duration", str(DURATION_S),
                             "--config", str(cfg), "--reference-duration", "0", "--json"],
                            capture_output=True, text=True, timeout=DURATION_S + 120)
    finally:
        ct_out, ct_err = ct.communicate(timeout=DURATION_S + STARTUP_S + 30)
    assert ct.returncode == 0, ct_err
    ref = cyclictest_percentiles(ct_out)
    assert ex.returncode == 0, ex.stderr
    res = json.loads(ex.stdout)
    late = res["lateness_us"]
    print(f"\njitter check over {DURATION_S} s: executive lateness {late}, compute {res['compute_us']}, "
          f"control compute {res['control_compute_us']} (hot {res.get('control_compute_hot_us')}), overruns "
          f"{res['overruns']}; cyclictest {ref}; reference workload {res.get('reference_workload_us')}")
    assert not res["overrun_fault"], f"consecutive-overrun fault: {res['faults']}"
    assert late["p99"] <= 2 * ref["p99"] + 50, (f"executive p99 lateness {late['p99']} µs > 2 x cyclictest "
                                                f"p99 {ref['p99']} µs + 50 µs")
