"""The passive descent from many poses: the dump valve opens with the valves at their true null and
the legs come down on their descent regulators (docs/power-unit.md). For each start pose: the
fastest leg after the brake, whether the platform landed level (every leg on its bottom cushion)
and, if not, where it hung. Plant only, virtual time; ``rtctl bench descent`` prints it."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .plant import HydraulicPlant

__all__ = ["DescentRun", "workspace_poses", "run_descent", "sweep", "summary"]

#: the brake: the blocking manifold closes over ~5 pilot time constants after the dump valve opens
BRAKE_S = 0.3
#: a leg within this of its bottom stop has landed, m
LANDED_M = 3e-3


@dataclass
class DescentRun:
    pose: list[float]            # start pose (m, rad)
    worst_speed_mps: float       # fastest leg after the brake
    worst_at_s: float
    level: bool                  # every leg landed
    end_lengths_m: list[float]
    end_tilt_deg: float          # the larger of |roll|, |pitch| at the end
    min_load_pressure_pa: float  # the most negative load pressure seen (a leg in tension)


def workspace_poses(n: int, rng: np.random.Generator, plant: HydraulicPlant) -> list[np.ndarray]:
    """``n`` poses uniform in ±0.12 m surge and sway, −0.08..0.12 m heave and ±9° on every angle,
    each inside the stroke (others are drawn again)."""
    g = plant.config.geometry
    out: list[np.ndarray] = []
    while len(out) < n:
        pose = np.concatenate([rng.uniform(-0.12, 0.12, 2), rng.uniform(-0.08, 0.12, 1),
                               np.radians(rng.uniform(-9.0, 9.0, 3))])
        lengths = plant.platform.inverse_kinematics(pose)
        if np.all((lengths > g.length_min_m) & (lengths < g.length_max_m)):
            out.append(pose)
    return out


def run_descent(plant: HydraulicPlant, pose: np.ndarray, duration_s: float = 30.0,
                dt_s: float = 1e-3) -> DescentRun:
    """Reset ``plant`` at rest at ``pose``, open the dump valve and let it come down for ``duration_s``."""
    plant.reset(pose)
    null = plant.truth.valve_null_bias_ma
    plant.set_power_outputs(False, False)
    worst, worst_i, min_p = 0.0, 0, math.inf
    n_brake = int(round(BRAKE_S / dt_s))
    for i in range(int(round(duration_s / dt_s))):
        plant.step(null, dt_s)
        if i >= n_brake:
            s = float(np.abs(plant.true_legs()[1]).max())
            if s > worst:
                worst, worst_i = s, i
            if i % 20 == 0:
                min_p = min(min_p, float(plant.truth.load_pressures_pa.min()))
    lengths = plant.true_legs()[0].copy()
    end = plant.true_pose()
    level = bool(np.all(lengths - plant.config.geometry.length_min_m < LANDED_M))
    return DescentRun([float(x) for x in pose], worst, (worst_i + 1) * dt_s, level,
                      [float(x) for x in lengths], math.degrees(max(abs(end[3]), abs(end[4]))), min_p)


def sweep(config, poses: list[np.ndarray], seeds: int = 8) -> list[DescentRun]:
    """One descent per pose, the plant seed cycling through ``seeds`` rigs."""
    plants = [HydraulicPlant(config, seed=s) for s in range(seeds)]
    return [run_descent(plants[k % seeds], p) for k, p in enumerate(poses)]


def summary(runs: list[DescentRun], limit_mps: float) -> dict:
    """Counts and the speed spread of a sweep (speeds in m/s)."""
    speeds = np.array([r.worst_speed_mps for r in runs])
    return {"runs": len(runs), "level": sum(r.level for r in runs),
            "over_limit": int(np.sum(speeds > limit_mps)), "limit_mps": limit_mps,
            "speed_median_mps": float(np.median(speeds)), "speed_max_mps": float(speeds.max()),
            "hung": [asdict(r) for r in runs if not r.level]}
