"""``rtctl bench loop --duration S [--json]``: the full executive in real time on the simulated rig.

Reports wake lateness and compute time (p50, p99, p99.9, max in µs), control compute (the whole
cycle less the simulated plant's own step), overrun counts and whether the consecutive-overrun
fault tripped. The rig engages and runs the paper-like sequence, so the controller works as it does
in service.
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
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def bench_loop(cfg: Any, duration_s: float) -> dict[str, Any]:
    from rtctl.commands.run import build_executive

    with tempfile.TemporaryDirectory(prefix="rtctl-bench-") as tmp:
        ex, _, _ = build_executive(cfg, blackbox_dir=tmp, log_stream=io.StringIO())
        try:
            ex.run(duration_s=duration_s)
        finally:
            ex.shutdown()
    t = ex.timing_summary()
    return {"duration_s": duration_s, "lateness_us": t["lateness_us"], "compute_us": t["compute_us"],
            "control_compute_us": t["control_compute_us"], "overruns": t["overruns"],
            "skipped_periods": t["skipped_periods"], "max_consecutive_overruns": t["max_consecutive_overruns"],
            "compute_overruns": t["compute_overruns"],
            "overrun_fault": t["overrun_fault"], "cycles": t["cycles"], "period_us": t["period_us"],
            "final_state": ex.state.name, "faults": [f"{tt:.3f} s {f}: {c}" for tt, f, c in ex.fault_log],
            "realtime_applied": ex.rt.applied if ex.rt else [], "warnings": list(ex.warnings)}


def run(args: argparse.Namespace) -> int:
    if not args.duration > 0:
        raise UsageError(f"--duration must be positive seconds, got {args.duration!r}")
    cfg = rconfig.load(args.config)
    res = bench_loop(cfg, args.duration)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    for key in ("lateness_us", "compute_us", "control_compute_us"):
        h = res[key]
        print(f"{key:19s} p50 {h['p50']:8.1f}  p99 {h['p99']:8.1f}  p99.9 {h['p99.9']:8.1f}  max {h['max']:9.1f}")
    print(f"overruns {res['overruns']} ({res['compute_overruns']} by the control compute itself; skipped periods "
          f"{res['skipped_periods']}, longest run {res['max_consecutive_overruns']}, fault {res['overrun_fault']}); "
          f"state {res['final_state']}")
    for w in res["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    return 0
