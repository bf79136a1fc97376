"""PARK from anywhere: from ENGAGED the commanded pose first comes to rest in pose space (a stop at
the tracking limits, no reversal), then every leg descends together, scaled to its share of the
longest move, so that the platform goes down along a straight line without tilting on the way."""

from __future__ import annotations

import math

import numpy as np

from rtctl.executive.states import State
from tests.executive_rig import Rig, Sine

TILTED = np.array([0.08, -0.05, 0.10, math.radians(6), math.radians(-4), math.radians(3)])


class _RampTo:
    """A smooth (cosine) move from pose 0 to ``pose`` over ``t_move_s``, then holds it."""

    def __init__(self, pose: np.ndarray, t_move_s: float = 1.5) -> None:
        self.pose, self.t_move_s = pose, t_move_s

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        s = min(max(t_s / self.t_move_s, 0.0), 1.0)
        out[:] = (0.5 - 0.5 * math.cos(math.pi * s)) * self.pose
        return True

    def done(self, t_s: float) -> bool:
        return False


def _park_rows(rig: Rig) -> tuple[np.ndarray, dict]:
    k0 = rig.k
    r = rig.ex.request("park")
    rig.run(8.0, until=lambda ex: ex.state is State.IDLE or ex.state is State.FAULT)
    assert r.result == (True, "PARKING")
    assert rig.ex.state is State.IDLE and rig.ex.settled, rig.ex.fault_log
    rows = rig.ex.ring.last(rig.k - k0)
    return rows[rows[:, 2] == int(State.PARKING)], rig.ex.ring.slices


def test_park_from_a_tilted_pose_goes_down_a_straight_line(tmp_path) -> None:
    rig = Rig(tmp_path, source=_RampTo(TILTED))
    try:
        rig.engage()
        rig.run(2.0)
        np.testing.assert_allclose(rig.ex.reference.pose, TILTED, atol=1e-9)
        rows, sl = _park_rows(rig)
        pose, legs = rows[:, sl["ref_pose"]], rows[:, sl["cmd_lengths_m"]]
        start, end = pose[0], rig.ex.park_pose
        # no component leaves the range between where it started and where it parks
        lo, hi = np.minimum(start, end), np.maximum(start, end)
        tol = np.array([2e-4] * 3 + [math.radians(0.01)] * 3)
        assert np.all(pose >= lo - tol) and np.all(pose <= hi + tol), (pose.min(0) - lo, pose.max(0) - hi)
        # and the path stays near the straight line between the two poses (by heave progress);
        # each leg on its own (the old way) tilted the platform 4.4° in roll and moved surge 42 mm off it
        s = np.clip((pose[:, 2] - start[2]) / (end[2] - start[2]), 0.0, 1.0)
        off = np.abs(pose - (start + s[:, None] * (end - start)))
        # the tilt (roll, pitch) within 0.1° of the straight path (issue 13; measured 0.038° / 0.009°),
        # yaw within 0.3° (measured 0.143°: the legs descend synchronised in leg space, not in pose space)
        assert np.degrees(off[:, 3:5].max()) < 0.1, np.degrees(off[:, 3:].max(axis=0))
        assert np.degrees(off[:, 5].max()) < 0.3, np.degrees(off[:, 3:].max(axis=0))
        assert off[:, :2].max() < 8e-3, off[:, :2].max(axis=0)
        # every leg starts and arrives together: the same fraction of its own move at every cycle
        frac = (legs - legs[0]) / (rig.ex.park_lengths - legs[0])
        assert np.ptp(frac, axis=1).max() < 1e-6
        rig.assert_true_legs_in_stroke()
    finally:
        rig.close()


def test_park_while_moving_first_stops_in_pose_space_without_a_kick(tmp_path) -> None:
    rig = Rig(tmp_path, source=Sine())
    try:
        rig.engage()
        rig.run(1.0)  # surge and roll near their fastest (sin at t = 1 s: zero crossing)
        v0 = rig.ex.pose_limiter.v.copy()
        assert abs(v0[0]) > 0.2 and abs(v0[3]) > 0.1, v0
        rows, sl = _park_rows(rig)
        pose = rows[:, sl["ref_pose"]]
        dt = rig.cfg.executive.period_s
        lim = rig.cfg.control.limits
        vmax = np.array([lim.linear_velocity_mps] * 3 + [lim.angular_velocity_radps] * 3)
        amax = np.array([lim.linear_acceleration_mps2] * 3 + [lim.angular_acceleration_radps2] * 3)
        v = np.diff(pose, axis=0) / dt
        a = np.diff(v, axis=0) / dt
        assert np.all(np.abs(v) <= vmax * (1 + 1e-6))
        assert np.all(np.abs(a) <= amax * (1 + 1e-6) + 1e-6)
        # the stop: surge and roll keep the direction they had and come to rest (no coming back),
        # and only then does the descent start (heave still where it was until they are at rest)
        stop = int(np.argmax(np.abs(pose[:, 2] - pose[0, 2]) > 1e-6))
        assert stop > 10
        for j in (0, 3):
            assert np.all(v[:stop - 1, j] * np.sign(v0[j]) >= -1e-9), j
        assert np.all(np.abs(v[stop - 2, :]) < 1e-6)
        rig.assert_true_legs_in_stroke()
    finally:
        rig.close()


def test_engage_from_an_uneven_rest_brings_every_leg_up_together(tmp_path) -> None:
    """ENGAGE from legs resting at different lengths (sunk unevenly on the cushions): every
    commanded leg covers the same fraction of its own move at every cycle, and arrives."""
    rig = Rig(tmp_path)
    try:
        rig.run(0.05)
        assert rig.ex.state is State.IDLE
        uneven = rig.ex.meas_lengths + np.array([0.0, -1e-3, -2e-3, 0.0, -0.5e-3, -1.5e-3])
        k0 = rig.k
        rig.ex.request("engage")
        rig.ex.meas_lengths[:] = uneven  # what ENGAGE, applied at the start of the next cycle, starts from
        rig.run(5.0, until=lambda ex: ex.state is not State.ENGAGING and ex.state is not State.IDLE)
        assert rig.ex.state is State.ENGAGED, rig.ex.fault_log
        rows = rig.ex.ring.last(rig.k - k0)
        legs = rows[rows[:, 2] == int(State.ENGAGING)][:, rig.ex.ring.slices["cmd_lengths_m"]]
        frac = (legs - uneven) / (rig.ex.neutral_lengths - uneven)
        assert np.ptp(frac, axis=1).max() < 1e-9, np.ptp(frac, axis=1).max()
        assert frac[0, 0] < 0.01 and abs(frac[-1, 0] - 1.0) < 1e-9
    finally:
        rig.close()
