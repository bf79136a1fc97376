"""Checks of a reference against the rig's limits before it is used (workspace, stroke, v, a).

A violation raises :class:`ReferenceLimitError` naming the time, the axis and the limit's config
key. The check runs on the whole trajectory, sampled at the controller's period, before a run
starts; the 1 kHz loop then only reads precomputed, checked samples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rtctl.config.schema import GeometryConfig, LimitsConfig
from rtctl.trajectory import AXES, Trajectory

__all__ = ["ReferenceLimitError", "ReferenceSamples", "check_samples", "sample_and_check"]


class ReferenceLimitError(ValueError):
    """A reference leaves the workspace or exceeds a velocity or acceleration limit."""

    def __init__(self, t_s: float, axis: str, message: str) -> None:
        self.t_s, self.axis = t_s, axis
        super().__init__(f"reference at t = {t_s:.3f} s, {axis}: {message}")


class _Kinematics(Protocol):
    def inverse_kinematics(self, pose: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class ReferenceSamples:
    """A checked reference sampled at a fixed period: times (N,), pose, velocity, acceleration (N, 6)."""

    times_s: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray


def _fmt(axis: int, value: float) -> str:
    return f"{value:.4g} {'m' if axis < 3 else 'rad'}"


def _culprit_axis(kin: _Kinematics, pose: np.ndarray, leg: int, lo: float, hi: float) -> int:
    """The axis whose return to zero brings the offending leg furthest back inside [lo, hi]."""
    def excess(p: np.ndarray) -> float:
        length = kin.inverse_kinematics(p)[leg]
        return max(lo - length, length - hi, 0.0)

    best, best_gain = int(np.argmax(np.abs(pose))), -1.0
    base = excess(pose)
    for j in range(6):
        trial = pose.copy()
        trial[j] = 0.0
        gain = base - excess(trial)
        if gain > best_gain:
            best, best_gain = j, gain
    return best


def check_samples(samples: ReferenceSamples, kin: _Kinematics, geometry: GeometryConfig,
                  limits: LimitsConfig, knots: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Raise :class:`ReferenceLimitError` at the first sample that breaks a limit."""
    vmax = np.array([limits.linear_velocity_mps] * 3 + [limits.angular_velocity_radps] * 3)
    amax = np.array([limits.linear_acceleration_mps2] * 3 + [limits.angular_acceleration_radps2] * 3)
    names_v = ["control.limits.linear_velocity_mps"] * 3 + ["control.limits.angular_velocity_radps"] * 3
    names_a = ["control.limits.linear_acceleration_mps2"] * 3 + ["control.limits.angular_acceleration_radps2"] * 3
    for arr, what in ((samples.pose, "pose"), (samples.velocity, "velocity"), (samples.acceleration, "acceleration")):
        bad = ~np.isfinite(arr)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            raise ReferenceLimitError(float(samples.times_s[k]), AXES[j], f"{what} is not finite")
    checks = [(np.abs(samples.velocity), vmax, names_v, "velocity", samples.times_s),
              (np.abs(samples.acceleration), amax, names_a, "acceleration", samples.times_s)]
    if knots is not None:
        checks.append((np.abs(knots[1]), amax, names_a, "acceleration (velocity jump at a knot)", knots[0]))
    for values, lim, names, what, times in checks:
        over = values > lim * (1.0 + 1e-9)
        if over.any():
            k, j = np.argwhere(over)[0]
            unit = ("m/s" if j < 3 else "rad/s") if what == "velocity" else ("m/s²" if j < 3 else "rad/s²")
            raise ReferenceLimitError(float(times[k]), AXES[j],
                                      f"{what} {values[k, j]:.4g} {unit} exceeds {names[j]} = {lim[j]:g} {unit}")
    lo = geometry.length_min_m + limits.stroke_margin_m
    hi = geometry.length_max_m - limits.stroke_margin_m
    for k in range(samples.times_s.size):
        lengths = kin.inverse_kinematics(samples.pose[k])
        if not (np.all(lengths >= lo) and np.all(lengths <= hi)) or not np.all(np.isfinite(lengths)):
            leg = int(np.argmax(np.maximum(lo - lengths, lengths - hi)))
            pose = samples.pose[k]
            j = _culprit_axis(kin, pose, leg, lo, hi)
            raise ReferenceLimitError(
                float(samples.times_s[k]), AXES[j],
                f"outside the workspace at {AXES[j]} = {_fmt(j, pose[j])}: leg {leg} would be "
                f"{lengths[leg]:.4f} m, allowed [{lo:.4f}, {hi:.4f}] m (the stroke less "
                f"control.limits.stroke_margin_m = {limits.stroke_margin_m:g} m)")


def sample_and_check(traj: Trajectory, kin: _Kinematics, geometry: GeometryConfig, limits: LimitsConfig,
                     period_s: float, duration_s: float | None = None) -> ReferenceSamples:
    """Sample ``traj`` every ``period_s`` over [0, duration] and check every sample."""
    duration = traj.duration_s if duration_s is None else duration_s
    n = int(round(duration / period_s)) + 1
    times = np.arange(n) * period_s
    pose, vel, acc = traj.sample_many(times)
    samples = ReferenceSamples(times, pose, vel, acc)
    check_samples(samples, kin, geometry, limits, traj.knot_accelerations())
    return samples
