"""``rtctl bench descent [--workspace N] [--campaign N] [--config FILE] [--json]``: the passive
descent on the descent regulators after the dump valve opens, from N random workspace poses and N
poses of the fault campaign's motion, in virtual time (see sim_backend.descent_sweep)."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from rtctl import config as rconfig
from rtctl.cli import UsageError


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("descent", help="the passive descent after a dump from many poses: level, speed")
    p.add_argument("--workspace", type=int, default=100,
                   help="random poses over ±0.12 m, −0.08..0.12 m heave, ±9° (default 100)")
    p.add_argument("--campaign", type=int, default=60, help="poses of the fault campaign's motion (default 60)")
    p.add_argument("--seed", type=int, default=1, help="seed of the pose draws (default 1)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _campaign_poses(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    from rtctl.experiments.campaign.cases import MOTION_RAMP_S, motion

    duration_s = 10.0
    traj = motion(duration_s)
    t = rng.uniform(MOTION_RAMP_S, duration_s, n)
    return [np.array(row, dtype=float) for row in traj.euler(t)[0]] if n else []


def _report(name: str, s: dict) -> str:
    lines = [f"{name}: {s['level']} of {s['runs']} came down level; fastest leg after the brake "
             f"median {1e3 * s['speed_median_mps']:.1f}, max {1e3 * s['speed_max_mps']:.1f} mm/s "
             f"({s['over_limit']} over the {1e3 * s['limit_mps']:g} mm/s settle limit)"]
    for h in s["hung"]:
        p = h["pose"]
        lines.append(f"  hung from ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m, ({math.degrees(p[3]):+.1f}, "
                     f"{math.degrees(p[4]):+.1f}, {math.degrees(p[5]):+.1f})°: {1e3 * h['worst_speed_mps']:.0f} mm/s, "
                     f"{h['end_tilt_deg']:.1f}° at the end, down to {h['min_load_pressure_pa'] / 1e5:.0f} bar")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    for opt in ("workspace", "campaign"):
        if not 0 <= getattr(args, opt) <= 10000:
            raise UsageError(f"--{opt} must be in [0, 10000] poses, got {getattr(args, opt)!r}")
    if args.workspace + args.campaign == 0:
        raise UsageError("--workspace and --campaign are both 0: no pose to descend from")
    from sim_backend import descent_sweep as ds
    from sim_backend.plant import HydraulicPlant

    cfg = rconfig.load(args.config)
    limit = cfg.safety.settle_velocity_mps
    rng = np.random.default_rng(args.seed)
    sets = {"workspace": ds.workspace_poses(args.workspace, rng, HydraulicPlant(cfg)),
            "campaign": _campaign_poses(args.campaign, rng)}
    res = {name: ds.summary(ds.sweep(cfg, poses), limit) for name, poses in sets.items() if poses}
    res["descent_knee_pa"] = cfg.sim.power_unit.descent_knee_pa
    res["descent_flow_m3ps"] = cfg.sim.power_unit.descent_flow_m3ps
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        print(f"passive descent on the regulators ({1e6 * res['descent_flow_m3ps']:g} cm³/s, knee "
              f"{res['descent_knee_pa'] / 1e5:g} bar), 30 s from rest after the dump valve opens")
        for name in sets:
            if name in res:
                print(_report(name, res[name]))
    return 0
