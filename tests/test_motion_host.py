"""Host motion on the default simulated rig through the executive, in virtual time: the steps that
latched FOLLOWING_ERROR before the motion generator are followed and reached, measured on the
plant's true pose (not the loop's own FK)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from executive_rig import Rig
from rtctl.executive.states import State
from rtctl.service.hoststream import HostPoseSource

DEG = math.pi / 180.0
#: The first step a host client sent in the issue (a reset / teleport of a game).
ISSUE_STEP = np.array([0.024, -0.015, 0.030, 1.8 * DEG, -1.2 * DEG, 0.9 * DEG])
#: The full multi-axis step of the issue.
FULL_STEP = np.array([0.08, -0.05, 0.10, 6 * DEG, -4 * DEG, 3 * DEG])
HOST_PERIOD_S = 1.0 / 60.0


class VirtualHost:
    """A host stream on the loop's virtual clock: the receiver's :class:`HostPoseSource` fed at
    ``rate_hz`` with whatever pose ``pose_at(t)`` gives (None: send nothing)."""

    def __init__(self, rig: Rig, pose_at, rate_hz: float = 60.0, delay_s: float | None = None) -> None:
        self.rig = rig
        self.pose_at = pose_at
        self.period_s = 1.0 / rate_hz
        delay = rig.cfg.service.host.interpolation_delay_s if delay_s is None else delay_s
        self.poses = HostPoseSource(delay)
        self._next_s = 0.0
        self.true_poses: list[np.ndarray] = []   # the plant's true pose after each cycle run here

    # the executive's setpoint-source face, on the virtual clock
    def sample(self, t_s: float, out) -> bool:
        return self.poses.sample(self.now(), out)

    def done(self, t_s: float) -> bool:
        return False

    def now(self) -> float:
        return self.rig.k * self.rig.cfg.executive.period_s

    def run(self, seconds: float) -> None:
        """Step the loop; a datagram whenever one is due (before the cycle that first sees it)."""
        dt = self.rig.cfg.executive.period_s
        for _ in range(int(round(seconds / dt))):
            t = self.now()
            if t + 1e-12 >= self._next_s:
                p = self.pose_at(t)
                if p is not None:
                    self.poses.push(t, tuple(float(v) for v in p))
                self._next_s += self.period_s
            self.rig.run(dt)
            self.true_poses.append(np.array(self.rig.plant.truth.pose))
            if self.rig.ex.state is State.FAULT:
                return


def _host_rig(tmp_path, pose_at, **kw):
    rig = Rig(tmp_path)
    host = VirtualHost(rig, pose_at, **kw)
    rig.ex.source = host
    rig.engage()
    return rig, host


def test_the_issue_step_from_a_60_hz_host_is_reached_not_faulted(tmp_path) -> None:
    """The host's first step (24 mm, −15 mm, 30 mm, 1.8°, −1.2°, 0.9°) latched FOLLOWING_ERROR and
    the session was over; now it is followed and reached within 1 mm / 0.05°."""
    t_step = [None]

    def pose_at(t):
        if t_step[0] is None:
            t_step[0] = t
        return ISSUE_STEP if t >= t_step[0] + 0.2 else np.zeros(6)

    rig, host = _host_rig(tmp_path, pose_at)
    try:
        host.run(2.5)
        assert rig.ex.state is State.ENGAGED, rig.ex.fault_log
        true = np.array(host.true_poses)
        err = np.abs(true[-300:] - ISSUE_STEP)
        assert err[:, :3].max() < 1e-3 and err[:, 3:].max() < 0.05 * DEG, (err[:, :3].max(), np.degrees(err[:, 3:].max()))
        rig.assert_true_legs_in_stroke()
    finally:
        rig.close()


@pytest.mark.parametrize("target", [FULL_STEP, -FULL_STEP], ids=["out", "out-negative"])
def test_the_full_step_and_back_within_one_second_and_two_millimetres(tmp_path, target) -> None:
    """(80 mm, −50 mm, 100 mm, 6°, −4°, 3°) and back from a 60 Hz host on the default rig (the
    plant's seeded valve nulls and parameter scatter): each within 1 mm / 0.05° in ≤ 1.0 s of the
    datagram, overshoot ≤ 2 mm / 0.1°, no fault."""
    sched = {"t0": None}

    def pose_at(t):
        if sched["t0"] is None:
            sched["t0"] = t
        rel = t - sched["t0"]
        return target if 0.5 <= rel < 3.0 else np.zeros(6)

    rig, host = _host_rig(tmp_path, pose_at)
    try:
        k0 = rig.k
        host.run(5.5)
        assert rig.ex.state is State.ENGAGED, rig.ex.fault_log
        true = np.array(host.true_poses)
        dt = rig.cfg.executive.period_s
        t0 = sched["t0"]
        k_out = int(round((t0 + 0.5) / dt)) - k0
        k_back = int(round((t0 + 3.0) / dt)) - k0
        for start, goal, end in ((np.zeros(6), target, k_back), (target, np.zeros(6), len(true))):
            k_first = k_out if end == k_back else k_back
            seg = true[k_first:end]
            err = np.abs(seg - goal)
            inside = np.all(err[:, :3] <= 1e-3, axis=1) & np.all(err[:, 3:] <= 0.05 * DEG, axis=1)
            # reached: inside from some cycle on, for good
            outside = np.nonzero(~inside)[0]
            reach_s = (outside[-1] + 1) * dt if outside.size else 0.0
            assert reach_s <= 1.0, f"reached {goal} only after {reach_s:.3f} s"
            # overshoot: beyond the goal along each axis's own direction of travel
            sign = np.sign(goal - start)
            over = np.max((seg - goal) * sign, axis=0)
            print(f"to {np.round(goal, 4).tolist()}: reached in {reach_s:.3f} s, overshoot "
                  f"{over[:3].max() * 1e3:.2f} mm / {np.degrees(over[3:].max()):.3f} deg")
            assert over[:3].max() <= 2e-3 and over[3:].max() <= 0.1 * DEG, (over[:3], np.degrees(over[3:]))
        rig.assert_true_legs_in_stroke()
    finally:
        rig.close()


def test_host_to_motion_delay_at_60_hz_meets_the_issue_goals() -> None:
    """The default stream render (extrapolating) and generator, virtual time, a 20 mm heave step from
    a 60 Hz host: the reference moves within one host period + 5 ms of the first datagram, the true
    platform 1 mm within two host periods (33 ms), so that the host's third datagram is answered
    with it (issue 25; issue 13's goal was 40 ms; 34 ms with the jerk of 200 m/s³ for every move).
    The short-move jerk is what does it: off, the platform needs 34 ms."""
    from rtctl.commands.bench_motion import host_delay

    d = host_delay({})
    assert d["faults"] == 0, d
    assert d["reference_moves_ms"] <= 1e3 * HOST_PERIOD_S + 5.0, d
    assert d["one_mm_true_ms"] < 2e3 * HOST_PERIOD_S - 1.0, d
    off = host_delay({"control": {"motion": {"short_move_jerk_factor": 1.0}}})
    assert off["one_mm_true_ms"] > d["one_mm_true_ms"] + 3.0, (off, d)
