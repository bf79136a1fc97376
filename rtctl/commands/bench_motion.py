"""``rtctl bench motion [--cycles N] [--property-s S] [--json]``: the pose-space motion generator.

Three figures (docs/motion.md):

- **cost** of the generator per cycle (``feed`` + ``step`` as the executive calls them, µs median /
  p99) in the cases the loop meets: at rest; a source sampled every cycle within the bounds
  (followed, no plan); a 60 Hz host stream (a plan at each datagram); a catch-up that plans every
  cycle (the worst case: ruckig re-plans each cycle);
- **host-to-motion delay** at 60 Hz on the simulated rig in virtual time: a 20 mm heave step sent
  by a host through the real receiver, from its first datagram to the reference moving and to 1 mm
  of true motion, with the generator (the default) and without it (the 35 ms interpolation);
- **random host behaviour** (:mod:`rtctl.experiments.host_random`) for ``--property-s`` seconds of
  simulated motion: faults, worst reach error of the held targets, legs against their limits.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

from rtctl import config as rconfig
from rtctl.cli import UsageError


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("motion", help="motion generator: cost per cycle, host-to-motion delay, random hosts")
    p.add_argument("--cycles", type=int, default=20000, help="timed cycles per cost case (default 20000)")
    p.add_argument("--property-s", type=float, default=600.0,
                   help="seconds of simulated random host behaviour (default 600; 0: skip)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _percentiles(ns: np.ndarray) -> dict[str, float]:
    return {"median_us": float(np.median(ns) / 1e3), "p99_us": float(np.percentile(ns, 99) / 1e3)}


def cost(cfg: Any, cycles: int) -> dict[str, dict[str, float]]:
    """µs per cycle of the generator's one call as the executive makes it (``cycle``, bound to the
    caller's arrays: feed and step) in each case. The source writing its target is not timed."""
    from rtctl.control.motion import MotionBounds, MotionGenerator
    from rtctl.model import Platform

    pl = Platform(cfg)
    dt = cfg.executive.period_s
    pressures = np.full(6, 3.2e6)
    t = np.arange(cycles) * dt
    cases: dict[str, np.ndarray] = {}
    cases["rest"] = np.zeros((cycles, 6))
    smooth = np.zeros((cycles, 6))
    smooth[:, 0] = 0.02 * np.sin(2 * math.pi * 0.5 * t)
    smooth[:, 3] = math.radians(1) * np.sin(2 * math.pi * 0.7 * t)
    cases["followed, every cycle"] = smooth
    host = np.zeros((cycles, 6))
    host[:, 0] = 0.05 * np.sin(2 * math.pi * 0.8 * t)
    host[:, 5] = math.radians(3) * np.sin(2 * math.pi * 0.3 * t)
    k60 = (np.floor(t * 60.0) / 60.0 / dt).astype(int)
    cases["host 60 Hz"] = host[k60]
    fast = np.zeros((cycles, 6))
    fast[:, 0] = 0.05 * np.sin(2 * math.pi * 3.0 * t)   # beyond the jerk bound: chased every cycle
    fast[:, 3] = 0.05 * np.sin(2 * math.pi * 2.5 * t)
    cases["catch-up, a plan every cycle"] = fast
    out = {}
    clock = time.perf_counter_ns
    target, pose = np.zeros(6), np.zeros(6)
    for name, targets in cases.items():
        g = MotionGenerator(pl.A, pl.B, dt, MotionBounds.from_config(cfg))
        g.bind(target, pressures, pose)
        g.reset(targets[0], 0.0)
        for k in range(min(2000, cycles)):  # compile, warm caches, reach the steady case
            target[:] = targets[k]
            g.cycle(target, pressures, float(t[k]), pose)
        ns = np.empty(cycles)
        g.reset(targets[0], 0.0)
        for k in range(cycles):
            target[:] = targets[k]
            tk = float(t[k])
            t0 = clock()
            g.cycle(target, pressures, tk, pose)
            ns[k] = clock() - t0
        out[name] = {**_percentiles(ns[1000:]), "replans_per_s": g.replans / (cycles * dt)}
    return out


def host_delay(cfg_override: dict) -> dict[str, float]:
    """Delay from a 60 Hz host's step (20 mm heave) to the reference moving and to 1 mm of true
    motion, virtual time (the product's own delay, no scheduling)."""
    from rtctl.experiments.host_random import HostRig

    rig = HostRig(1, cfg_override)
    ex, plant, dt = rig.ex, rig.plant, rig.dt
    seq = [0]

    def cycle(pose=None) -> None:
        if pose is not None:
            seq[0] += 1
            rig.send(pose, seq[0], rig.t_s, rig.t_s)
        rig.cycle()

    try:
        rest = (0.0,) * 6
        step = (0.0, 0.0, 0.02, 0.0, 0.0, 0.0)
        if not rig.engage():
            return {"reference_moves_ms": math.nan, "one_mm_true_ms": math.nan, "faults": len(ex.fault_log)}
        for n in range(1000):   # the host streams zero for a second (~60 Hz: every 17 ms)
            cycle(rest if n % 17 == 0 else None)
        z0_ref, z0_true = float(ex.reference.pose[2]), float(plant.truth.pose[2])
        t_ref = t_1mm = math.nan
        for n in range(1500):
            cycle(step if n % 17 == 0 else None)
            if math.isnan(t_ref) and abs(ex.reference.pose[2] - z0_ref) > 1e-6:
                t_ref = n * dt
            if math.isnan(t_1mm) and abs(plant.truth.pose[2] - z0_true) >= 1e-3:
                t_1mm = n * dt
        return {"reference_moves_ms": t_ref * 1e3, "one_mm_true_ms": t_1mm * 1e3,
                "host_delay_ms": rig.poses.current_delay_s * 1e3, "faults": len(ex.fault_log)}
    finally:
        ex.shutdown()


def run(args: argparse.Namespace) -> int:
    if not 2000 <= args.cycles <= 10_000_000:
        raise UsageError(f"--cycles must be in [2000, 1e7], got {args.cycles!r}")
    if not 0.0 <= args.property_s <= 36000.0:
        raise UsageError(f"--property-s must be in [0, 36000] s, got {args.property_s!r}")
    base = rconfig.load(args.config)
    override = {} if args.config is None else _as_override(args.config)
    res: dict[str, Any] = {"cost": cost(base, args.cycles)}
    res["delay"] = {
        "generator, extrapolating (default)": host_delay(override),
        "generator, interpolating (adaptive delay)": host_delay(_merge(override, {"service": {"host": {
            "extrapolate": False}}})),
        "interpolation 35 ms, no generator": host_delay(_merge(override, {
            "control": {"motion": {"enabled": False}}, "service": {"host": {"interpolation_delay_s": 0.035}}})),
    }
    if args.property_s > 0:
        from rtctl.experiments.host_random import run_episode

        episodes, left, seed = [], args.property_s, 1
        wall0 = time.perf_counter()
        while left > 1e-9:
            d = min(100.0, left)
            episodes.append(run_episode(seed, d, override).as_dict())
            left -= d
            seed += 1
        res["property"] = {
            "simulated_s": args.property_s, "wall_s": time.perf_counter() - wall0, "episodes": len(episodes),
            "faults": sum(len(e["faults"]) for e in episodes), "misses": sum(len(e["misses"]) for e in episodes),
            "held_targets": sum(e["checked_holds"] for e in episodes),
            "outside_envelope": sum(e["limited_holds"] for e in episodes),
            "worst_reach_mm": max(e["reach_m"] for e in episodes) * 1e3,
            "worst_reach_deg": math.degrees(max(e["reach_rad"] for e in episodes)),
            "cmd_leg_v_max_mps": max(e["cmd_v_max_mps"] for e in episodes),
            "true_leg_v_max_mps": max(e["true_v_max_mps"] for e in episodes),
            "true_leg_a_max_mps2": max(e["true_a_max_mps2"] for e in episodes),
            "true_leg_range_m": [min(e["true_leg_min_m"] for e in episodes), max(e["true_leg_max_m"] for e in episodes)],
            "datagrams": sum(e["counts"].get("datagrams", 0) for e in episodes),
            "teleports": sum(e["counts"].get("teleports", 0) for e in episodes),
        }
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print("motion generator, one call per cycle (feed and step, as the executive calls it):")
    print(f"  {'case':<30}{'median µs':>11}{'p99 µs':>9}{'plans/s':>9}")
    for name, r in res["cost"].items():
        print(f"  {name:<30}{r['median_us']:>11.2f}{r['p99_us']:>9.2f}{r['replans_per_s']:>9.0f}")
    print("host-to-motion delay, 60 Hz host, 20 mm heave step (virtual time):")
    for name, r in res["delay"].items():
        print(f"  {name:<36} reference moves {r['reference_moves_ms']:.0f} ms, 1 mm true motion "
              f"{r['one_mm_true_ms']:.0f} ms, faults {r['faults']}")
    if "property" in res:
        p = res["property"]
        print(f"random host behaviour: {p['simulated_s']:g} s simulated in {p['wall_s']:.0f} s, {p['episodes']} episodes, "
              f"{p['datagrams']} datagrams, {p['teleports']} teleports, {p['held_targets']} held targets "
              f"({p['outside_envelope']} outside the envelope)")
        print(f"  faults {p['faults']}, targets missed {p['misses']}, worst reach {p['worst_reach_mm']:.3f} mm / "
              f"{p['worst_reach_deg']:.4f}°; legs: commanded ≤ {p['cmd_leg_v_max_mps']:.3f} m/s, true ≤ "
              f"{p['true_leg_v_max_mps']:.3f} m/s and {p['true_leg_a_max_mps2']:.2f} m/s², true lengths "
              f"{p['true_leg_range_m'][0]:.4f}..{p['true_leg_range_m'][1]:.4f} m")
    return 0


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _as_override(path: str) -> dict:
    import yaml

    with open(path, encoding="utf-8") as f:
        return yaml.safe_load(f) or {}
