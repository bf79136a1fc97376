"""Workspace of the platform: how far each DOF can move with every leg inside the stroke.

Pure: bisection on inverse kinematics (compiled). Units: m and rad.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .kernels import ik_into
from .platform import Platform

__all__ = ["dof_extents", "reach_along", "pull_into_stroke", "DOF_SEARCH_LIMITS"]

# Bisection brackets per DOF (m, m, m, rad, rad, rad): beyond any rig this model describes, and
# below the pitch = ±90° gimbal lock of the Euler angles.
DOF_SEARCH_LIMITS = np.array([5.0, 5.0, 5.0, np.radians(80), np.radians(80), np.radians(170)])


@njit(cache=True)
def _in_stroke(A, B, pose, lmin, lmax, lengths, units, ra):
    ik_into(A, B, pose, lengths, units, ra)
    for i in range(6):
        if not lmin <= lengths[i] <= lmax:
            return False
    return True


@njit(cache=True)
def _reach(A, B, base, direction, t_max, lmin, lmax, tol):
    """Largest t in [0, t_max] with base + t·direction inside the stroke (−1 if base is not)."""
    lengths, units, ra = np.empty(6), np.empty((3, 6)), np.empty((3, 6))
    pose = np.empty(6)
    if not _in_stroke(A, B, base, lmin, lmax, lengths, units, ra):
        return -1.0
    for j in range(6):
        pose[j] = base[j] + t_max * direction[j]
    if _in_stroke(A, B, pose, lmin, lmax, lengths, units, ra):
        return t_max
    lo, hi = 0.0, t_max
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        for j in range(6):
            pose[j] = base[j] + mid * direction[j]
        if _in_stroke(A, B, pose, lmin, lmax, lengths, units, ra):
            lo = mid
        else:
            hi = mid
    return lo


def reach_along(platform: Platform, base, direction, t_max: float, tol: float = 1e-9) -> float:
    """Largest t ≤ t_max with base + t·direction inside the stroke, by bisection.

    Assumes the reachable part of the line is an interval containing ``base`` (true for a
    Gough–Stewart stroke about a central pose). Raises ValueError when ``base`` is outside."""
    b = np.ascontiguousarray(base, dtype=float)
    t = _reach(platform.A, platform.B, b, np.ascontiguousarray(direction, dtype=float), float(t_max),
               platform.length_min_m, platform.length_max_m, tol)
    if t < 0:
        raise ValueError(f"pose {b.tolist()} has a leg outside the stroke")
    return float(t)


def pull_into_stroke(platform: Platform, pose) -> np.ndarray:
    """``pose`` itself when every leg is inside the stroke, else the pose scaled towards pose 0 to
    the stroke boundary (t·pose, t < 1)."""
    p = np.asarray(pose, dtype=float)
    return reach_along(platform, np.zeros(6), p, 1.0, tol=1e-12) * p


def dof_extents(platform: Platform, base=None, tol: float = 1e-9) -> np.ndarray:
    """(6, 2) array: the min and max of each DOF (m, rad), the others held at ``base`` (default
    pose 0). Raises ValueError when ``base`` itself has a leg outside the stroke."""
    origin = np.zeros(6) if base is None else np.asarray(base, dtype=float)
    out = np.empty((6, 2))
    for axis in range(6):
        step = np.zeros(6)
        step[axis] = 1.0
        out[axis, 0] = origin[axis] - reach_along(platform, origin, -step, DOF_SEARCH_LIMITS[axis], tol)
        out[axis, 1] = origin[axis] + reach_along(platform, origin, step, DOF_SEARCH_LIMITS[axis], tol)
    return out
