"""Reference limits: workspace, stroke, velocity and acceleration; errors name time, axis and key."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl import config
from rtctl.control.limits import ReferenceLimitError, sample_and_check
from rtctl.trajectory import CsvTrajectory, Hold, SCurveMove, Sine


class _Ik:
    """Leg lengths |R·a + c − b| written out here, independent of rtctl.model."""

    def __init__(self, cfg) -> None:
        self.a, self.b = cfg.geometry.joints()

    def inverse_kinematics(self, pose: np.ndarray) -> np.ndarray:
        r, p, y = pose[3:]
        rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
        ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
        rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
        return np.linalg.norm(rz @ ry @ rx @ self.a + pose[:3, None] - self.b, axis=0)


CFG = config.load()
IK = _Ik(CFG)


def _check(traj, period_s=0.01):
    return sample_and_check(traj, IK, CFG.geometry, CFG.control.limits, period_s)


def test_reference_inside_limits_passes() -> None:
    s = _check(Sine("heave", 0.01, 1.0, 2.0, ramp_s=0.5))
    assert s.pose.shape == (201, 6) and np.max(np.abs(s.pose[:, 2])) > 0.009


def test_outside_workspace_names_time_axis_and_leg() -> None:
    move = SCurveMove(None, [0, 0, 0.5, 0, 0, 0], t_start_s=1.0, move_s=4.0)
    with pytest.raises(ReferenceLimitError) as info:
        _check(move)
    err = info.value
    assert err.axis == "heave" and 1.0 < err.t_s < 5.0
    assert "outside the workspace" in str(err) and "control.limits.stroke_margin_m" in str(err)
    # the first refused sample really is the first one outside the stroke less the margin
    hi = CFG.geometry.length_max_m - CFG.control.limits.stroke_margin_m
    assert np.max(IK.inverse_kinematics(move.sample(err.t_s).pose)) > hi
    assert np.max(IK.inverse_kinematics(move.sample(err.t_s - 0.01).pose)) <= hi


def test_tilt_outside_workspace_blames_the_tilt() -> None:
    with pytest.raises(ReferenceLimitError) as info:
        _check(Hold([0.0, 0, 0, 0, math.radians(60), 0], 0.1))
    assert info.value.axis == "pitch" and info.value.t_s == 0.0


def test_velocity_and_acceleration_limits() -> None:
    with pytest.raises(ReferenceLimitError, match=r"roll: velocity .* exceeds control.limits.angular_velocity_radps"):
        _check(Sine("roll", math.radians(6), 1.0, 1.0))  # 0.66 rad/s, 4.1 rad/s² peak
    with pytest.raises(ReferenceLimitError, match=r"surge: acceleration .* control.limits.linear_acceleration_mps2"):
        _check(Sine("surge", 0.02, 3.6, 1.0))  # 10.2 m/s², 0.45 m/s peak
    # a CSV jump in velocity is an acceleration at the knot
    t = np.array([0.0, 1.0, 1.01, 2.0])
    poses = np.zeros((4, 6))
    poses[2:, 1] = 0.004  # 0.4 m/s for 10 ms: 40 m/s² at the knots
    with pytest.raises(ReferenceLimitError, match=r"t = 1.000 s, sway: acceleration \(velocity jump"):
        _check(CsvTrajectory(t, poses, interpolation="linear"))


def test_limits_are_config_values() -> None:
    cfg = config.load_dict({"control": {"limits": {"angular_velocity_radps": 1.0}}})
    sample_and_check(Sine("roll", math.radians(6), 1.0, 1.0), IK, cfg.geometry, cfg.control.limits, 0.01)
    with pytest.raises(config.ConfigError, match="control.limits.linear_velocity_mps"):
        config.load_dict({"control": {"limits": {"linear_velocity_mps": -1}}})
