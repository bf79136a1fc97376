"""Setpoint sources for the ENGAGED state, and the internal script (engage → motions → park).

A source has ``sample(t_s, out_pose) -> bool`` (writes the pose for time ``t_s`` since ENGAGED began;
False when it has nothing) and ``done(t_s) -> bool``. The sampled sources here read precomputed,
limit-checked samples (:func:`rtctl.control.limits.sample_and_check`), so the loop only indexes an
array.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rtctl.control.limits import ReferenceSamples, sample_and_check
from rtctl.trajectory import SCurveMove, SineComponent, SumOfSines, Trajectory, load_csv

from .states import State

_S_FAULT, _S_IDLE, _S_ENGAGED = State.FAULT, State.IDLE, State.ENGAGED  # ~0.1 µs per class lookup, per cycle

__all__ = ["SampledSource", "csv_source", "sequence_source", "paper_sequence", "Script"]


class SampledSource:
    """Plays back checked samples taken every ``period_s``; holds the last one after the end."""

    def __init__(self, samples: ReferenceSamples, period_s: float, name: str = "sampled") -> None:
        self.pose = np.ascontiguousarray(samples.pose)
        self.velocity, self.acceleration = samples.velocity, samples.acceleration
        self.period_s = float(period_s)
        self.n = self.pose.shape[0]
        self.duration_s = (self.n - 1) * self.period_s
        self.name = name

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        k = int(t_s / self.period_s + 0.5)
        if k < 0:
            k = 0
        elif k >= self.n:
            k = self.n - 1
        out[:] = self.pose[k]
        return True

    def done(self, t_s: float) -> bool:
        return t_s >= self.duration_s

    def derivatives(self, t_s: float, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        """The samples' own velocity (ċ, ω) and its derivative at ``t_s`` (the executive's
        ``source_derivatives`` option, not the product's path)."""
        k = min(max(int(t_s / self.period_s + 0.5), 0), self.n - 1)
        velocity[:] = self.velocity[k]
        acceleration[:] = self.acceleration[k]


class _Concat(Trajectory):
    """Segments one after another (each defined from its own t = 0)."""

    def __init__(self, segments: Sequence[Trajectory]) -> None:
        self.segments = list(segments)
        self.starts = np.cumsum([0.0] + [s.duration_s for s in self.segments[:-1]])
        self.duration_s = float(sum(s.duration_s for s in self.segments))

    def euler(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd, qdd = (np.zeros((t.shape[0], 6)) for _ in range(3))
        idx = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments) - 1)
        for i, seg in enumerate(self.segments):
            m = idx == i
            if m.any():
                q[m], qd[m], qdd[m] = seg.euler(t[m] - self.starts[i])
        return q, qd, qdd


def sequence_source(segments: Sequence[Trajectory], config: Any, platform: Any, name: str = "script") -> SampledSource:
    """Segments in order, sampled at the loop period and checked against the limits (raises
    :class:`rtctl.control.limits.ReferenceLimitError` naming time and axis)."""
    traj = _Concat(segments)
    period = config.executive.period_s
    samples = sample_and_check(traj, platform, config.geometry, config.control.limits, period)
    return SampledSource(samples, period, name)


def csv_source(path: str | Path, config: Any, platform: Any) -> SampledSource:
    """CSV playback (columns t, surge, sway, heave, roll, pitch, yaw; s, m, degrees; or length mode:
    t, leg1..leg6 in m, each row through the executive's forward kinematics, so that the same limits
    and the envelope apply)."""
    from rtctl.model.platform import fk_solver

    traj = load_csv(path, lengths_to_pose=fk_solver(platform, config))
    period = config.executive.period_s
    samples = sample_and_check(traj, platform, config.geometry, config.control.limits, period)
    return SampledSource(samples, period, f"csv:{Path(path).name}")


def paper_sequence(config: Any, scale: float = 1.0) -> list[Trajectory]:
    """A short paper-like motion sequence about the neutral pose: S-curve steps of 0.02 m in heave and
    surge and 2° in roll and yaw (there and back), then 1 Hz heave and 1 Hz roll sines (0.01 m, 1°)."""
    lim = config.control.limits
    v = (lim.linear_velocity_mps * 0.1, lim.angular_velocity_radps * 0.1)
    a = (lim.linear_acceleration_mps2 * 0.05, lim.angular_acceleration_radps2 * 0.05)
    deg = math.radians(1.0)
    segs: list[Trajectory] = []
    for axis, amp in ((2, 0.02), (0, 0.02), (3, 2 * deg), (5, 2 * deg)):
        end = np.zeros(6)
        end[axis] = amp * scale
        segs.append(SCurveMove(None, end, 0.0, max_velocity=v, max_acceleration=a, hold_after_s=0.6))
        segs.append(SCurveMove(end, np.zeros(6), 0.0, max_velocity=v, max_acceleration=a,
                               hold_after_s=0.4))
    segs.append(SumOfSines([SineComponent(2, 0.01 * scale, 1.0)], duration_s=3.0, ramp_s=0.5))
    segs.append(SumOfSines([SineComponent(3, 1.0 * deg * scale, 1.0)], duration_s=3.0, ramp_s=0.5))
    return segs


class Script:
    """The internal script: ENGAGE once settled in IDLE, run the source once ENGAGED, PARK when the
    source is done, finish back in IDLE. ``poll`` runs on the loop thread every 10th cycle (cheap).

    ``retry_engage=False`` (a maintenance jog): ask for ENGAGE once, as soon as the loop is in IDLE,
    and finish (``outcome = "engage refused: <reason>"``) if the executive refuses it, rather than
    wait for the platform to settle: the mode starts only when the executive accepts ENGAGE.

    ``depressurise=True`` (``rtctl run``, a whole session): once parked, DEPRESSURISE too where the
    rig has a power unit, and finish when that is done (the daemon leaves the supply up between
    host sessions unless ``power_unit.depressurise_after_park``).
    """

    def __init__(self, retry_engage: bool = True, depressurise: bool = False) -> None:
        self.retry_engage = retry_engage
        self.depressurise = depressurise
        self._depressurise: Any = None
        self.phase = "engage"
        self._left_idle = False
        self._engage: Any = None
        self.finished = False
        self.outcome = ""

    def poll(self, ex: Any) -> None:
        st = ex.state
        phase = self.phase
        if phase == "done":
            return
        if st is _S_FAULT:
            self.phase, self.finished, self.outcome = "done", True, f"fault: {ex.fault.name}: {ex.fault_cause}"
            return
        if phase == "engage":
            if st is _S_IDLE and (ex.settled or not self.retry_engage):
                self._engage = ex.request("engage")
                self.phase = "run"
            return
        if st is _S_IDLE and not self._left_idle:
            r = self._engage
            if r is not None and r.result is not None and not r.result[0]:
                if self.retry_engage:
                    self.phase = "engage"  # refused (e.g. settled flickered): ask again once settled
                else:
                    self.phase, self.finished, self.outcome = "done", True, f"engage refused: {r.result[1]}"
            return
        if phase == "run" and st is _S_ENGAGED and ex.source_done():
            ex.request("park")
            self.phase = "park"
        if st is not _S_IDLE:
            self._left_idle = True
        elif phase == "depressurise":
            r = self._depressurise
            if r.result is not None and (not r.result[0] or ex.power.depressurised):
                self.phase, self.finished, self.outcome = "done", True, "parked"
        elif self.depressurise and ex.power.enabled and not ex.power.depressurised and ex.settled:
            self._depressurise = ex.request("depressurise")   # parked: the session ends depressurised
            self.phase = "depressurise"
        elif not (self.depressurise and ex.power.enabled and not ex.power.depressurised):
            # back in IDLE: parked (by the script, an operator or a duration limit)
            self.phase, self.finished, self.outcome = "done", True, "parked"
