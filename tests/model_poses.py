"""Shared helpers of the model tests: random poses inside the workspace of the default rig."""

from __future__ import annotations

import numpy as np

# Box the random poses are drawn from (m, rad); poses with a leg outside the stroke are redrawn.
POSE_BOX = np.array([0.30, 0.30, 0.30, np.radians(20), np.radians(20), np.radians(25)])


def random_poses(platform, count: int, seed: int, box: np.ndarray = POSE_BOX) -> np.ndarray:
    """(count, 6) poses with every leg inside the stroke."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        pose = rng.uniform(-box, box)
        if platform.in_stroke(pose):
            out.append(pose)
    return np.array(out)


def perturbed(pose: np.ndarray, k: int, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """The poses moved by ±eps along generalised coordinate k of (ċ, ω): a translation for k < 3,
    a rotation R → exp([±eps·e]×)·R about base axis k − 3 otherwise (the ω convention)."""
    from rtctl.model import reference as ref

    if k < 3:
        d = np.zeros(6)
        d[k] = eps
        return pose + d, pose - d
    dphi = np.zeros(3)
    dphi[k - 3] = eps
    return ref.rotate_pose(pose, dphi), ref.rotate_pose(pose, -dphi)
