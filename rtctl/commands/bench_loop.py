"""``rtctl bench loop --duration S [--json]``: the full executive in real time on the simulated rig.

Reports wake lateness and compute time (p50, p99, p99.9, max in µs), control compute (the whole
cycle less the simulated plant's own step), overrun counts and whether the consecutive-overrun
fault tripped. The rig engages and runs the paper-like sequence, so the controller works as it does
in service.

With ``--record`` the run is recorded (Parquet, as ``rtctl record start``), and the telemetry
writer thread's CPU time per second of cycles and the recording's size per hour are reported:
compare the loop's lateness with and without it.

Then two baselines that tell the code's share of the compute from the machine's:
``control_compute_hot_us``, the same cycles stepped back to back in virtual time (no sleep: warm
caches, full clock; as many cycles from the start, so the same mix of states), and
``reference_workload_us``, a fixed compiled workload of about the same hot
cost timed back to back and once per period on the loop's schedule and real-time setup
(:mod:`rtctl.executive.reference_load`). ``machine_factor`` = scheduled / hot of that workload.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tempfile
from typing import Any

from rtctl import config as rconfig
from rtctl.cli import UsageError


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("loop", help="the executive's timing on the simulated rig in real time")
    p.add_argument("--duration", type=float, default=10.0, help="seconds to run (default 10)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--reference-duration", type=float, default=5.0,
                   help="seconds of the fixed reference workload on the loop's schedule (default 5; 0: skip)")
    p.add_argument("--record", action="store_true", help="record the run; report the writer's CPU and file size")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def hot_control_compute(cfg: Any, cycles: int) -> dict[str, Any]:
    """Control compute (µs) of the first ``cycles`` cycles of the same run (power-up, engage, the paper
    sequence) stepped back to back in virtual time under the loop's real-time setup: the same mix of
    states as the real-time run of as many cycles, on a warm CPU."""
    from rtctl.build import build_executive
    from rtctl.executive.timing import restore_realtime, setup_realtime_for

    e = cfg.executive
    with tempfile.TemporaryDirectory(prefix="rtctl-bench-") as tmp:
        ex, _, _ = build_executive(cfg, realtime=False, blackbox_dir=tmp, log_stream=io.StringIO())
        rt = None
        try:
            ex.start()
            rt = setup_realtime_for(e)
            for k in range(cycles):
                ex.step(k * e.period_s)
        finally:
            if rt is not None:
                restore_realtime(rt)
            ex.shutdown()
    out = ex.control_compute.summary()
    out["final_state"] = ex.state.name
    return out


def reference_workload(cfg: Any, duration_s: float) -> dict[str, Any]:
    """The fixed workload back to back and on the loop's schedule (µs per call), and their ratio."""
    from rtctl.executive.reference_load import ReferenceLoad
    from rtctl.model import Platform

    load = ReferenceLoad(cfg, Platform(cfg))
    hot = load.hot(5000).summary()
    sched, warnings = load.scheduled(cfg.executive, duration_s)
    s = sched.summary()
    return {"repeats": load.repeats, "hot": hot, "scheduled": s, "warnings": warnings,
            "machine_factor": {"p50": round(s["p50"] / hot["p50"], 2), "p99": round(s["p99"] / hot["p50"], 2)}}


def bench_loop(cfg: Any, duration_s: float, reference_s: float = 0.0, record: bool = False) -> dict[str, Any]:
    from pathlib import Path

    from rtctl.build import build_executive

    extra: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="rtctl-bench-") as tmp:
        ex, _, _ = build_executive(cfg, blackbox_dir=tmp, log_stream=io.StringIO())
        try:
            if record:
                ex.start()
                rec = ex.writer.start_recording(Path(tmp) / "bench")
            ex.run(duration_s=duration_s)
        finally:
            ex.shutdown()
        if record:
            recorded_s = max(ex.cycle * ex.period_s, 1e-9)
            extra["recording"] = {"writer_cpu_ms_per_s": round(ex.writer.cpu_s / recorded_s * 1e3, 2),
                                  "mb_per_hour": round(rec.stat().st_size / recorded_s * 3600 / 1e6, 1),
                                  "records_lost": ex.writer.records_lost}
    t = ex.timing_summary()
    if reference_s > 0:
        extra["control_compute_hot_us"] = hot_control_compute(cfg, t["cycles"])
        extra["reference_workload_us"] = reference_workload(cfg, reference_s)
    return {"duration_s": duration_s, "lateness_us": t["lateness_us"], "compute_us": t["compute_us"],
            "control_compute_us": t["control_compute_us"], "overruns": t["overruns"],
            "skipped_periods": t["skipped_periods"], "max_consecutive_overruns": t["max_consecutive_overruns"],
            "compute_overruns": t["compute_overruns"],
            "overrun_fault": t["overrun_fault"], "cycles": t["cycles"], "period_us": t["period_us"],
            "final_state": ex.state.name, "faults": [f"{tt:.3f} s {f}: {c}" for tt, f, c in ex.fault_log],
            "realtime_applied": ex.rt.applied if ex.rt else [], "warnings": list(ex.warnings), **extra}


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        raise UsageError(f"--duration must be positive seconds, got {args.duration!r}")
    if not args.reference_duration >= 0:
        raise UsageError(f"--reference-duration must be 0 or positive seconds, got {args.reference_duration!r}")
    cfg = rconfig.load(args.config)
    res = bench_loop(cfg, args.duration, args.reference_duration, args.record)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    for key in ("lateness_us", "compute_us", "control_compute_us"):
        h = res[key]
        print(f"{key:19s} p50 {h['p50']:8.1f}  p99 {h['p99']:8.1f}  p99.9 {h['p99.9']:8.1f}  max {h['max']:9.1f}")
    print(f"overruns {res['overruns']} ({res['compute_overruns']} by the control compute itself; skipped periods "
          f"{res['skipped_periods']}, longest run {res['max_consecutive_overruns']}, fault {res['overrun_fault']}); "
          f"state {res['final_state']}")
    if "recording" in res:
        r = res["recording"]
        print(f"recording: writer thread {r['writer_cpu_ms_per_s']:.2f} ms CPU per s, {r['mb_per_hour']:.0f} MB/h, "
              f"rows lost {r['records_lost']}")
    if "control_compute_hot_us" in res:
        h, ref = res["control_compute_hot_us"], res["reference_workload_us"]
        print(f"{'control_compute_hot':19s} p50 {h['p50']:8.1f}  p99 {h['p99']:8.1f}  (back to back, virtual time)")
        for k in ("hot", "scheduled"):
            r = ref[k]
            print(f"{'reference_' + k:19s} p50 {r['p50']:8.1f}  p99 {r['p99']:8.1f}  p99.9 {r['p99.9']:8.1f}  "
                  f"max {r['max']:9.1f}")
        m = ref["machine_factor"]
        print(f"machine factor (fixed workload, scheduled / hot p50): p50 {m['p50']:.2f}, p99 {m['p99']:.2f}")
    for w in res["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    return 0
