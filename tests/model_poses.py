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
