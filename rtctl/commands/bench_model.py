"""``rtctl bench model [--json] [--seconds S]``: call cost of the model kernels from Python.

Every call is timed on its own (``perf_counter_ns``, garbage collector off) along a 1 Hz sine of
0.1 m on surge, sway and heave and 5° on roll, pitch and yaw (phases spread so that every DOF moves),
sampled every 1 ms. FK warm-started starts from the previous step's solution, FK cold from pose 0.
Reports median and p99 in µs, with the targets of issue 2 item 8. Not a test: timing depends on the
machine and its load.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rtctl import config as rconfig
from rtctl.model import Platform
from rtctl.model import kernels as k

# (row, median target µs, p99 target µs) — issue 2 item 8; None: no target.
TARGETS = {
    "fk_warm": (5.0, 10.0),
    "fk_cold": (10.0, None),
    "ik+jacobian+gravity_forces": (5.0, None),
}


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="model kernels: IK, Jacobian, FK warm/cold, gravity forces, dynamics")
    p.add_argument("--seconds", type=float, default=2.0, help="length of the sine trajectory (default 2 s)")
    p.add_argument("--repeats", type=int, default=3, help="passes over the trajectory (default 3)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def sine_poses(seconds: float, dt_s: float = 1e-3) -> np.ndarray:
    """(n, 6) poses of the benchmark trajectory."""
    t = np.arange(0.0, seconds, dt_s)
    amp = np.array([0.1, 0.1, 0.1] + [math.radians(5.0)] * 3)
    phase = np.arange(6) * (2 * math.pi / 6)
    return amp * np.sin(2 * math.pi * 1.0 * t[:, None] + phase)


def _time(fn: Callable[[int], Any], n: int, repeats: int) -> tuple[np.ndarray, list[Any]]:
    """Per-call durations in µs of fn(i) for i in range(n), ``repeats`` times; and fn's results."""
    samples = np.empty(n * repeats)
    results: list[Any] = []
    clock = time.perf_counter_ns
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        for r in range(repeats):
            for i in range(n):
                t0 = clock()
                out = fn(i)
                samples[r * n + i] = clock() - t0
                results.append(out)
    finally:
        if was_enabled:
            gc.enable()
    return samples / 1e3, results


def bench_model(cfg, seconds: float = 2.0, repeats: int = 3) -> dict[str, Any]:
    platform = Platform(cfg)
    compile_s = k.warm_up()
    A, B, params = platform.A, platform.B, platform.params
    poses = sine_poses(seconds)
    n = len(poses)
    lengths_traj = np.array([platform.inverse_kinematics(p) for p in poses])
    lengths, units, ra = np.empty(6), np.empty((3, 6)), np.empty((3, 6))
    J, M, h, F, acc = np.empty((6, 6)), np.empty((6, 6)), np.empty(6), np.empty(6), np.empty(6)
    work = k.new_work()
    vel = np.array([0.06, -0.05, 0.04, 0.05, -0.04, 0.03])
    lmin, lmax = platform.length_min_m, platform.length_max_m
    tol, max_iter, max_cond = platform.fk_tolerance_m, platform.fk_max_iterations, platform.fk_max_condition
    warm = poses[0].copy()
    zero = np.zeros(6)
    out = np.empty(6)

    def fk_warm(i: int):
        # guess = the previous step's solution (warm holds it; fk_into updates it in place)
        return k.fk_into(A, B, lengths_traj[i], warm, lmin, lmax, tol, max_iter, max_cond, warm, work)

    def fk_cold(i: int):
        return k.fk_into(A, B, lengths_traj[i], zero, lmin, lmax, tol, max_iter, max_cond, out, work)

    def ik_jac_grav(i: int):
        k.ik_into(A, B, poses[i], lengths, units, ra)
        k.jacobian_into(units, ra, J)
        return k.gravity_forces_into(params, A, B, poses[i], F, work)

    cases: list[tuple[str, Callable[[int], Any]]] = [
        ("ik", lambda i: k.ik_into(A, B, poses[i], lengths, units, ra)),
        ("jacobian", lambda i: k.jacobian_into(units, ra, J)),
        ("gravity_forces", lambda i: k.gravity_forces_into(params, A, B, poses[i], F, work)),
        ("ik+jacobian+gravity_forces", ik_jac_grav),
        ("fk_warm", fk_warm),
        ("fk_cold", fk_cold),
        ("dynamics", lambda i: k.dynamics_into(params, A, B, poses[i], vel, M, h, J)),
        ("forward_dynamics", lambda i: k.forward_dynamics_into(params, A, B, poses[i], vel, F, acc, work)),
        ("Platform.forward_kinematics (warm)", lambda i: platform.forward_kinematics(lengths_traj[i], poses[i - 1])),
    ]
    clock_us, _ = _time(lambda i: None, n, repeats)
    rows = []
    for name, fn in cases:
        k.ik_into(A, B, poses[0], lengths, units, ra)
        warm[:] = poses[0]
        samples, results = _time(fn, n, repeats)
        row: dict[str, Any] = {"name": name, "median_us": float(np.median(samples)),
                               "p99_us": float(np.percentile(samples, 99)), "calls": int(samples.size)}
        if name.startswith("fk_"):
            its = np.array([r[0] for r in results])
            status = np.array([r[2] for r in results])
            row.update(iterations_mean=float(its.mean()), iterations_max=int(its.max()),
                       failures=int(np.count_nonzero(status != k.FK_OK)),
                       residual_max_m=float(max(r[1] for r in results)))
        if name in TARGETS:
            med, p99 = TARGETS[name]
            row["target_median_us"] = med
            row["target_p99_us"] = p99
            row["meets_target"] = bool(row["median_us"] <= med and (p99 is None or row["p99_us"] <= p99))
        rows.append(row)
    return {"trajectory": "1 Hz sine, 0.1 m surge/sway/heave, 5 deg roll/pitch/yaw, 1 ms steps",
            "fk_tolerance_m": tol, "compile_or_cache_load_s": compile_s,
            "timer_overhead_median_us": float(np.median(clock_us)), "rows": rows}


def format_table(report: dict[str, Any]) -> str:
    lines = [f"trajectory: {report['trajectory']}; FK tolerance {report['fk_tolerance_m']:g} m",
             f"kernel compile / cache load: {report['compile_or_cache_load_s']:.2f} s; "
             f"timer overhead {report['timer_overhead_median_us']:.2f} µs per call (included below)",
             "",
             f"{'call':38s} {'median µs':>10s} {'p99 µs':>9s}  {'target':>14s}  notes",
             "-" * 92]
    for r in report["rows"]:
        target = ""
        if "target_median_us" in r:
            target = f"≤{r['target_median_us']:g}" + (f" / ≤{r['target_p99_us']:g}" if r["target_p99_us"] else "")
            target += " ok" if r["meets_target"] else " MISS"
        notes = ""
        if "iterations_mean" in r:
            notes = (f"iterations mean {r['iterations_mean']:.2f} max {r['iterations_max']}, "
                     f"failures {r['failures']}")
        lines.append(f"{r['name']:38s} {r['median_us']:10.2f} {r['p99_us']:9.2f}  {target:>14s}  {notes}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rtctl.cli import UsageError

    if not 0.01 <= args.seconds <= 60:
        raise UsageError(f"--seconds {args.seconds:g}: allowed range [0.01, 60] s")
    if not 1 <= args.repeats <= 100:
        raise UsageError(f"--repeats {args.repeats}: allowed range [1, 100]")
    report = bench_model(rconfig.load(args.config), args.seconds, args.repeats)
    print(json.dumps(report, indent=2) if args.json else format_table(report))
    return 0
