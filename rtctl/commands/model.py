"""``rtctl model ik|fk|statics|workspace``: the platform model from the command line.

Poses are given and printed as surge sway heave in m and roll pitch yaw in degrees; lengths in m,
forces in N, load pressures in MPa (F / piston area). ``--json`` prints one JSON object. A pose or
a length set outside the stroke, or a failed forward kinematics, exits 2 with one line.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from rtctl import config as rconfig
from rtctl.cli import UsageError
from rtctl.model import POSE_NAMES, ModelInputError, Platform
from rtctl.model.workspace import dof_extents

POSE_UNITS = ("m", "m", "m", "deg", "deg", "deg")


def pose_from_cli(values: list[float], what: str = "pose") -> np.ndarray:
    """(surge, sway, heave m; roll, pitch, yaw deg) from the command line → SI pose."""
    if len(values) != 6:
        raise UsageError(f"{what}: expected 6 values (surge sway heave in m, roll pitch yaw in deg), got {len(values)}")
    pose = np.array(values, dtype=float)
    for i, v in enumerate(pose):
        if not math.isfinite(v):
            raise UsageError(f"{what}: {POSE_NAMES[i]} is {v}: must be finite")
    pose[3:] = np.radians(pose[3:])
    return pose


def pose_to_cli(pose: np.ndarray) -> list[float]:
    """SI pose → [m, m, m, deg, deg, deg]."""
    out = np.array(pose, dtype=float)
    out[3:] = np.degrees(out[3:])
    return [float(v) for v in out]


def format_pose(pose: np.ndarray) -> str:
    vals = pose_to_cli(pose)
    return ", ".join(f"{n} {v:+.6f} {u}" for n, v, u in zip(POSE_NAMES, vals, POSE_UNITS))


def check_in_stroke(platform: Platform, pose: np.ndarray, lengths: np.ndarray) -> None:
    """UsageError naming the first leg outside the stroke."""
    for i, l in enumerate(lengths):
        if not platform.length_min_m <= l <= platform.length_max_m:
            raise UsageError(f"pose ({format_pose(pose)}): leg {i} would be {l:.6f} m, outside the stroke "
                             f"[{platform.length_min_m:g}, {platform.length_max_m:g}] m")


def statics(platform: Platform, pose: np.ndarray) -> dict[str, Any]:
    """Leg lengths, static leg forces (legs included) and load pressures that hold ``pose``."""
    lengths = platform.inverse_kinematics(pose)
    check_in_stroke(platform, pose, lengths)
    forces = platform.gravity_forces(pose)
    area = platform.config.hydraulics.piston_area_m2
    J = platform.jacobian(pose)
    return {
        "pose": pose_to_cli(pose),
        "lengths_m": lengths.tolist(),
        "forces_n": forces.tolist(),
        "load_pressures_pa": (forces / area).tolist(),
        "jacobian_condition": float(np.linalg.cond(J)),
        "generalized_gravity": platform.generalized_gravity(pose).tolist(),
    }


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="platform kinematics and statics (poses in m and degrees)")
    cmds = p.add_subparsers(dest="model_command", metavar="ACTION", parser_class=type(p))
    cmds.required = True

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--config", help="rig config YAML (default: built-in)")
        q.add_argument("--json", action="store_true", help="print JSON")

    q = cmds.add_parser("ik", help="leg lengths of a pose")
    q.add_argument("pose", nargs="*", type=float, metavar="V", help="surge sway heave (m) roll pitch yaw (deg)")
    common(q)
    q.set_defaults(func=run_ik)

    q = cmds.add_parser("fk", help="pose from six leg lengths (Newton-Raphson)")
    q.add_argument("lengths", nargs="*", type=float, metavar="L", help="six leg lengths in m")
    q.add_argument("--guess", nargs=6, type=float, metavar="V", help="start pose (m, deg); default pose 0")
    common(q)
    q.set_defaults(func=run_fk)

    q = cmds.add_parser("statics", help="static leg forces and load pressures that hold a pose")
    q.add_argument("pose", nargs="*", type=float, metavar="V", help="surge sway heave (m) roll pitch yaw (deg)")
    common(q)
    q.set_defaults(func=run_statics)

    q = cmds.add_parser("workspace", help="range of each DOF with the others held")
    q.add_argument("--around", nargs=6, type=float, metavar="V", help="pose the others are held at (m, deg)")
    common(q)
    q.set_defaults(func=run_workspace)


def _emit(args: argparse.Namespace, data: dict[str, Any], text: str) -> int:
    print(json.dumps(data, indent=2) if args.json else text)
    return 0


def run_ik(args: argparse.Namespace) -> int:
    platform = Platform(rconfig.load(args.config))
    pose = pose_from_cli(args.pose)
    lengths = platform.inverse_kinematics(pose)
    check_in_stroke(platform, pose, lengths)
    l0 = platform.config.geometry.neutral_leg_length_m
    data = {"pose": pose_to_cli(pose), "lengths_m": lengths.tolist(), "strokes_m": (lengths - l0).tolist()}
    lines = [f"pose: {format_pose(pose)}"] + [
        f"leg {i}: {l:.6f} m (stroke {l - l0:+.6f} m)" for i, l in enumerate(lengths)]
    return _emit(args, data, "\n".join(lines))


def run_fk(args: argparse.Namespace) -> int:
    platform = Platform(rconfig.load(args.config))
    if len(args.lengths) != 6:
        raise UsageError(f"lengths: expected 6 leg lengths in m, got {len(args.lengths)}")
    guess = None if args.guess is None else pose_from_cli(args.guess, "--guess")
    result = platform.forward_kinematics(np.array(args.lengths), guess=guess)
    if not result.converged:
        raise UsageError(f"forward kinematics failed ({result.status}): {result.message}")
    data = {"pose": pose_to_cli(result.pose), "iterations": result.iterations,
            "residual_m": result.residual_m, "status": result.status}
    text = f"pose: {format_pose(result.pose)}\n{result.message}"
    return _emit(args, data, text)


def run_statics(args: argparse.Namespace) -> int:
    platform = Platform(rconfig.load(args.config))
    pose = pose_from_cli(args.pose)
    try:
        data = statics(platform, pose)
    except ModelInputError as exc:
        raise UsageError(str(exc)) from exc
    lines = [f"pose: {format_pose(pose)}"]
    for i in range(6):
        lines.append(f"leg {i}: {data['lengths_m'][i]:.6f} m, force {data['forces_n'][i]:10.1f} N, "
                     f"load pressure {data['load_pressures_pa'][i] / 1e6:7.3f} MPa")
    lines.append(f"Jacobian condition number (2-norm): {data['jacobian_condition']:.3f}")
    return _emit(args, data, "\n".join(lines))


def workspace_table(platform: Platform, around: np.ndarray | None = None) -> dict[str, list[float]]:
    """{dof: [min, max]} in m / deg."""
    ext = dof_extents(platform, around)
    out = {}
    for i, name in enumerate(POSE_NAMES):
        lo, hi = ext[i]
        if i >= 3:
            lo, hi = math.degrees(lo), math.degrees(hi)
        out[name] = [float(lo), float(hi)]
    return out


def run_workspace(args: argparse.Namespace) -> int:
    platform = Platform(rconfig.load(args.config))
    around = None if args.around is None else pose_from_cli(args.around, "--around")
    try:
        table = workspace_table(platform, around)
    except ValueError as exc:
        raise UsageError(f"--around: {exc}") from exc
    lines = [f"{name:6s} {lo:+10.4f} … {hi:+10.4f} {unit}" for (name, (lo, hi)), unit in zip(table.items(), POSE_UNITS)]
    return _emit(args, {"extents": table, "units": dict(zip(POSE_NAMES, POSE_UNITS))},
                 "range of each DOF, the others held:\n" + "\n".join(lines))
