"""``rtctl bench control [--cycles N] [--json]``: per-cycle cost of the controllers' update.

Drives each controller variant along a 1 Hz, 0.1 m / 5° sine (the model benchmark's motion), with
the measured lengths from IK of a pose lagging the reference by 1 ms and the static load
pressures, and reports median and p99 of one ``update`` call in µs, called from Python as the
executive calls it. The 1 kHz budget for the whole cycle's compute is 2 % of 1 ms = 20 µs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import numpy as np

from rtctl import config as rconfig
from rtctl.cli import UsageError

BUDGET_US = 20.0


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("control", help="controllers: per-cycle update cost (PDGC variants, PID)")
    p.add_argument("--cycles", type=int, default=20000, help="timed cycles per controller (default 20000)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def measure(cfg, cycles: int) -> dict[str, dict[str, float]]:
    """{variant: {median_us, p99_us}} of one update call."""
    from rtctl.control import make_controller
    from rtctl.experiments.runner import VARIANTS, variant_config
    from rtctl.model import Platform
    from rtctl.trajectory import Reference

    plat = Platform(cfg)
    t = np.arange(cycles + 1) * 1e-3
    amp = np.array([0.1, 0.1, 0.1, math.radians(5), math.radians(5), math.radians(5)])
    poses = np.sin(2 * math.pi * t)[:, None] * amp
    lengths = np.array([plat.inverse_kinematics(p) for p in poses])
    pressures = np.array([plat.gravity_forces(p) for p in poses]) / cfg.hydraulics.piston_area_m2
    vel = (2 * math.pi * np.cos(2 * math.pi * t))[:, None] * amp
    out: dict[str, dict[str, float]] = {}
    for variant in VARIANTS:
        kind, vcfg = variant_config(cfg, variant)
        if variant == "pdgc_payload":  # estimate on every cycle (its worst case): the gate always open
            vcfg = dataclasses.replace(vcfg, control=dataclasses.replace(
                vcfg.control, pdgc=dataclasses.replace(vcfg.control.pdgc, payload_speed_limit_mps=1.0)))
        ctrl = make_controller(vcfg, kind, platform=plat)
        refs = [Reference(poses[k + 1], vel[k + 1], np.zeros(6)) for k in range(cycles)]
        for k in range(200):  # compile / warm caches
            ctrl.update(t[k], lengths[k], refs[k], pressures[k])
        ctrl.reset(poses[0])
        dts = np.empty(cycles)
        clock = time.perf_counter_ns
        for k in range(cycles):
            t0 = clock()
            ctrl.update(t[k], lengths[k], refs[k], pressures[k])
            dts[k] = clock() - t0
        out[variant] = {"median_us": float(np.median(dts) / 1e3), "p99_us": float(np.percentile(dts, 99) / 1e3)}
    return out


def run(args: argparse.Namespace) -> int:
    if not 100 <= args.cycles <= 10_000_000:
        raise UsageError(f"--cycles must be in [100, 1e7], got {args.cycles!r}")
    res = measure(rconfig.load(args.config), args.cycles)
    if args.json:
        print(json.dumps({"budget_us": BUDGET_US, "controllers": res}, indent=2))
        return 0
    print(f"controller update, {args.cycles} cycles each (budget for the whole cycle: {BUDGET_US:g} µs)")
    print(f"{'variant':<18}{'median µs':>12}{'p99 µs':>10}")
    for name, r in res.items():
        print(f"{name:<18}{r['median_us']:>12.2f}{r['p99_us']:>10.2f}")
    return 0
