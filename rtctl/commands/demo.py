"""``rtctl demo [--config FILE] [--json]``: a report of the rig's model.

Neutral height, leg lengths, static leg forces and load pressures at a few poses, the workspace
along each DOF and the Jacobian condition number. (`make demo` runs this until the executive's main
job replaces it.)
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from rtctl import config as rconfig
from rtctl.commands.model import POSE_UNITS, statics, workspace_table
from rtctl.model import Platform

# (label, pose in m and degrees)
REPORT_POSES = [
    ("neutral", [0, 0, 0, 0, 0, 0]),
    ("heave +0.2 m", [0, 0, 0.2, 0, 0, 0]),
    ("heave -0.3 m", [0, 0, -0.3, 0, 0, 0]),
    ("surge +0.2 m", [0.2, 0, 0, 0, 0, 0]),
    ("roll +10 deg", [0, 0, 0, 10, 0, 0]),
    ("pitch +10 deg", [0, 0, 0, 0, 10, 0]),
    ("yaw +15 deg", [0, 0, 0, 0, 0, 15]),
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="report of the rig's model (geometry, statics, workspace)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def build_report(cfg) -> dict:
    platform = Platform(cfg)
    A, B = platform.joints()
    zero = np.zeros(6)
    lengths = platform.inverse_kinematics(zero)
    units = platform.leg_units(zero)
    poses = []
    for label, values in REPORT_POSES:
        pose = np.array(values, dtype=float)
        pose[3:] = np.radians(pose[3:])
        if platform.in_stroke(pose):
            poses.append({"label": label, **statics(platform, pose)})
    return {
        "rig_id": cfg.rig_id,
        "neutral_height_m": float(-B[2].mean()),
        "neutral_lengths_m": lengths.tolist(),
        "stroke_m": [cfg.geometry.length_min_m, cfg.geometry.length_max_m],
        "leg_lean_deg": float(np.degrees(np.arccos(units[2].mean()))),
        "platform_mass_kg": cfg.platform.mass_kg,
        "supply_pressure_pa": cfg.hydraulics.supply_pressure_pa,
        "piston_area_m2": cfg.hydraulics.piston_area_m2,
        "jacobian_condition_neutral": float(np.linalg.cond(platform.jacobian(zero))),
        "poses": poses,
        "workspace": workspace_table(platform),
    }


def format_report(r: dict) -> str:
    lines = [
        f"rig {r['rig_id']}: platform {r['platform_mass_kg']:.0f} kg, supply {r['supply_pressure_pa'] / 1e6:.1f} MPa, "
        f"piston area {r['piston_area_m2'] * 1e4:.3f} cm²",
        f"neutral height (upper above lower joint plane): {r['neutral_height_m']:.4f} m",
        "neutral leg lengths: " + ", ".join(f"{l:.4f}" for l in r["neutral_lengths_m"]) + " m"
        f" (stroke {r['stroke_m'][0]:.3f} … {r['stroke_m'][1]:.3f} m), legs lean {r['leg_lean_deg']:.1f}° from vertical",
        f"Jacobian condition number at pose 0 (2-norm): {r['jacobian_condition_neutral']:.3f}",
        "",
        "static leg forces (legs included) and load pressures F/A:",
    ]
    for p in r["poses"]:
        f = np.array(p["forces_n"])
        pl = np.array(p["load_pressures_pa"]) / 1e6
        lines.append(f"  {p['label']:14s} forces {f.min() / 1e3:6.2f} … {f.max() / 1e3:6.2f} kN, "
                     f"load pressure {pl.min():5.2f} … {pl.max():5.2f} MPa, cond(J) {p['jacobian_condition']:.2f}")
    lines.append("")
    lines.append("workspace (each DOF alone, the others at 0):")
    for (name, (lo, hi)), unit in zip(r["workspace"].items(), POSE_UNITS):
        lines.append(f"  {name:6s} {lo:+9.3f} … {hi:+9.3f} {unit}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    report = build_report(rconfig.load(args.config))
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0
