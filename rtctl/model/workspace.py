"""Workspace of the platform: how far each DOF can move with every leg inside the stroke.

Pure: bisection on inverse kinematics. Units: m and rad.
"""

from __future__ import annotations

import numpy as np

from .platform import Platform

__all__ = ["dof_extents", "DOF_SEARCH_LIMITS"]

# Bisection brackets per DOF (m, m, m, rad, rad, rad): beyond any rig this model describes, and
# below the pitch = ±90° gimbal lock of the Euler angles.
DOF_SEARCH_LIMITS = np.array([5.0, 5.0, 5.0, np.radians(80), np.radians(80), np.radians(170)])


def _reach(platform: Platform, base: np.ndarray, axis: int, sign: float, tol: float) -> float:
    """Largest excursion t ≥ 0 along ``sign``·axis from ``base`` with every leg in the stroke.

    Assumes the reachable set along the line is an interval containing ``base`` (true for a
    Gough–Stewart stroke about a central pose)."""
    lo, hi = 0.0, float(DOF_SEARCH_LIMITS[axis])
    step = np.zeros(6)
    step[axis] = sign
    if platform.in_stroke(base + hi * step):
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if platform.in_stroke(base + mid * step):
            lo = mid
        else:
            hi = mid
    return lo


def dof_extents(platform: Platform, base=None, tol: float = 1e-7) -> np.ndarray:
    """(6, 2) array: the min and max of each DOF (m, rad), the others held at ``base`` (default
    pose 0). Raises ValueError when ``base`` itself has a leg outside the stroke."""
    origin = np.zeros(6) if base is None else np.asarray(base, dtype=float)
    if not platform.in_stroke(origin):
        raise ValueError(f"pose {origin.tolist()} has a leg outside the stroke")
    out = np.empty((6, 2))
    for axis in range(6):
        out[axis, 0] = origin[axis] - _reach(platform, origin, axis, -1.0, tol)
        out[axis, 1] = origin[axis] + _reach(platform, origin, axis, +1.0, tol)
    return out
