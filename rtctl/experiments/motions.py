"""Generated test motions for ``rtctl sim motion``: smooth multi-axis trajectories, seeded.

Beyond the paper's one-DOF experiments, the controller is judged on motions it was never tuned on:
each shape is drawn from a seed, so any number of them can be made, and the tests use seeds and
shapes the defaults were not tuned on. Every motion starts and ends at rest at pose 0 and keeps
within ``control.limits`` and the stroke (the runner checks it before it runs).

Shapes (``SHAPES``):

- ``sines``: on every DOF a sum of three sines (frequencies drawn in [0.15, f_max] Hz, phases
  random), each DOF scaled to a peak of ``LINEAR_M`` / ``ANGULAR_RAD`` or of the speed cap,
  whichever is lower, faded in and out over 1 s;
- ``moves``: a sequence of time-synchronised multi-axis S-curve moves between random poses (up to
  ``LINEAR_M`` and ``ANGULAR_RAD`` on every axis at once), at the speed cap, with short holds, each
  within ``JERK_MPS3`` / ``JERK_RADPS3``;
- ``chirp``: one DOF at a time, a sine whose frequency rises linearly from 0.2 Hz to f_max over the
  run, at an amplitude that keeps its speed under the cap.

``speed`` scales the caps (1.0: 0.25 m/s and 0.3 rad/s per DOF, about half of what the valves give a
loaded leg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rtctl.trajectory import SCurveMove, SineComponent, SumOfSines, Trajectory

__all__ = ["SHAPES", "LINEAR_M", "ANGULAR_RAD", "make_motion", "Chirp", "MoveSequence"]

SHAPES = ("sines", "moves", "chirp")
LINEAR_M = 0.065                  # peak excursion per linear DOF
ANGULAR_RAD = math.radians(5.4)   # per angular DOF
SPEED_MPS = 0.25                  # per linear DOF, at speed 1.0
SPEED_RADPS = 0.3                 # per angular DOF
ACCEL_MPS2 = 2.0                  # the moves' accelerations at speed 1.0
ACCEL_RADPS2 = 2.5
#: The moves' jerk (at the start and end of each cycloidal move, 4π²·D/T³) at most 90 % of the motion
#: generator's default bounds (control.motion.linear_jerk_mps3, angular_jerk_radps3): beyond them the
#: generator cannot land on the knots and plans a catch-up, which overshoots a move that then stops
#: (0.32° in roll on moves seed 11 at 51 rad/s³).
JERK_MPS3 = 180.0
JERK_RADPS3 = 36.0


def _fade(t: np.ndarray, duration_s: float, ramp_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A raised-cosine window (w, ẇ, ẅ) that rises over ``ramp_s`` and falls over the last ``ramp_s``."""
    w, wd, wdd = np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
    k = math.pi / ramp_s
    for edge, sign in ((t, 1.0), (duration_s - t, -1.0)):
        inside = (edge >= 0.0) & (edge < ramp_s)
        x = np.clip(edge / ramp_s, 0.0, 1.0)
        w = np.where(inside, w * 0.5 * (1.0 - np.cos(math.pi * x)), w)
        wd = np.where(inside, sign * 0.5 * k * np.sin(math.pi * x), wd)
        wdd = np.where(inside, 0.5 * k * k * np.cos(math.pi * x), wdd)
    outside = (t < 0.0) | (t > duration_s)
    return np.where(outside, 0.0, w), np.where(outside, 0.0, wd), np.where(outside, 0.0, wdd)


class _Faded(Trajectory):
    """``inner`` multiplied by a window that fades it in and out (starts and ends at rest at 0)."""

    def __init__(self, inner: Trajectory, duration_s: float, ramp_s: float = 1.0) -> None:
        self.inner, self.duration_s, self.ramp_s = inner, float(duration_s), float(ramp_s)

    def euler(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd, qdd = self.inner.euler(t)
        w, wd, wdd = (a[:, None] for a in _fade(t, self.duration_s, self.ramp_s))
        return w * q, wd * q + w * qd, wdd * q + 2.0 * wd * qd + w * qdd


class Chirp(Trajectory):
    """amplitude·sin(2π·(f0·t + (f1 − f0)·t²/(2T))) on one axis; with ``_Faded`` it starts at rest."""

    def __init__(self, axis: int, amplitude: float, f0_hz: float, f1_hz: float, duration_s: float) -> None:
        self.axis, self.amplitude = int(axis), float(amplitude)
        self.f0, self.f1, self.duration_s = float(f0_hz), float(f1_hz), float(duration_s)

    def euler(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = t.shape[0]
        tc = np.clip(t, 0.0, self.duration_s)
        rate = (self.f1 - self.f0) / self.duration_s
        phase = 2.0 * math.pi * (self.f0 * tc + 0.5 * rate * tc * tc)
        om = 2.0 * math.pi * (self.f0 + rate * tc)
        omd = 2.0 * math.pi * rate
        q, qd, qdd = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
        a = self.amplitude
        q[:, self.axis] = a * np.sin(phase)
        qd[:, self.axis] = a * om * np.cos(phase)
        qdd[:, self.axis] = a * (omd * np.cos(phase) - om * om * np.sin(phase))
        return q, qd, qdd


@dataclass(frozen=True)
class MoveSequence(Trajectory):
    """Time-synchronised S-curve moves through ``poses`` (each from the last), ``hold_s`` apart."""

    poses: tuple[tuple[float, ...], ...]
    max_velocity: tuple[float, float]
    max_acceleration: tuple[float, float]
    hold_s: float
    max_jerk: tuple[float, float] = (math.inf, math.inf)

    def _segments(self) -> list[tuple[float, SCurveMove]]:
        segs, t0, start = [], 0.0, np.zeros(6)
        v, a, j = (np.repeat(np.asarray(x, dtype=float), 3) for x in (self.max_velocity, self.max_acceleration,
                                                                       self.max_jerk))
        for p in self.poses:
            d = np.abs(np.array(p) - start)
            # the shortest cycloidal move within v (2D/T), a (2πD/T²) and j (4π²D/T³) on every axis
            move_s = float(np.max(np.maximum.reduce([2.0 * d / v, np.sqrt(2.0 * math.pi * d / a),
                                                     np.cbrt(4.0 * math.pi ** 2 * d / j)])))
            m = SCurveMove(start, np.array(p), t0, move_s=max(move_s, 1e-3), hold_after_s=self.hold_s)
            segs.append((t0, m))
            t0, start = m.duration_s, np.array(p)
        return segs

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return self._segments()[-1][1].duration_s

    def euler(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        segs = self._segments()
        q, qd, qdd = segs[0][1].euler(t)
        for t0, m in segs[1:]:
            later = t >= t0
            if later.any():
                a, b, c = m.euler(t[later])
                q[later], qd[later], qdd[later] = a, b, c
        return q, qd, qdd


def make_motion(shape: str, seed: int, *, duration_s: float = 12.0, f_max_hz: float = 1.5,
                speed: float = 1.0) -> Trajectory:
    """The test motion ``shape`` drawn from ``seed`` (see the module docstring)."""
    if shape not in SHAPES:
        raise ValueError(f"unknown motion shape {shape!r}; known: {', '.join(SHAPES)}")
    if not (0.0 < speed <= 2.0):
        raise ValueError(f"speed must be in (0, 2], got {speed!r}")
    rng = np.random.default_rng([seed, SHAPES.index(shape)])
    v_lin, v_ang = SPEED_MPS * speed, SPEED_RADPS * speed
    if shape == "sines":
        comps: list[SineComponent] = []
        for ax in range(6):
            w = rng.uniform(0.3, 1.0, 3)
            w /= w.sum()
            fs = rng.uniform(0.15, f_max_hz, 3)
            phases = rng.uniform(0.0, 2.0 * math.pi, 3)
            peak = LINEAR_M if ax < 3 else ANGULAR_RAD
            vcap = v_lin if ax < 3 else v_ang
            scale = min(peak, vcap / float(np.sum(w * 2.0 * math.pi * fs)))
            comps += [SineComponent(ax, scale * wk, fk, pk) for wk, fk, pk in zip(w, fs, phases)]
        return _Faded(SumOfSines(comps, duration_s), duration_s)
    if shape == "moves":
        poses: list[tuple[float, ...]] = []
        for _ in range(6):
            lin = rng.uniform(-1.0, 1.0, 3) * LINEAR_M
            ang = rng.uniform(-1.0, 1.0, 3) * ANGULAR_RAD
            poses.append(tuple(np.concatenate([lin, ang])))
        poses.append((0.0,) * 6)
        return MoveSequence(tuple(poses), (v_lin, v_ang), (ACCEL_MPS2 * speed, ACCEL_RADPS2 * speed), 0.6,
                            (JERK_MPS3, JERK_RADPS3))
    axis = int(rng.integers(0, 6))
    vcap = v_lin if axis < 3 else v_ang
    peak = LINEAR_M if axis < 3 else ANGULAR_RAD
    amp = min(peak, vcap / (2.0 * math.pi * f_max_hz))
    chirp = Chirp(axis, amp, 0.2, f_max_hz, duration_s)
    return _Faded(chirp, duration_s)


def describe(shape: str, seed: int, speed: float) -> str:
    return f"{shape} seed {seed} speed {speed:g}"


def sweep_frequencies_hz(f_max_hz: float = 3.0, step_hz: float = 0.25) -> Sequence[float]:
    """The frequencies of ``rtctl sim sweep``: 0.25 Hz steps from 0.5 Hz to ``f_max_hz``."""
    n = int(round((f_max_hz - 0.5) / step_hz)) + 1
    return [round(0.5 + k * step_hz, 6) for k in range(n)]
