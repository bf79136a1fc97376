"""A reference step far beyond every limit: the commanded pose moves under the velocity and
acceleration limits (no kick), and the commanded legs stay inside the stroke less its margin."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.executive.states import State
from tests.executive_rig import JumpSource, Rig


@pytest.mark.parametrize("far", [
    [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],          # heave far above the workspace
    [-2.0, 0.0, 0.0, 0.0, 0.0, 0.0],         # surge far out
    [0.0, 0.0, 0.0, 1.5, 0.0, 0.0],          # roll 86°
    # everything at once: the stroke look-ahead in pose space brakes the commanded pose before the
    # leg-space guard has to act on single legs
    [0.5, -0.5, -0.5, 0.5, -0.5, 1.0],
])
def test_far_reference_step_is_limited(tmp_path, far) -> None:
    rig = Rig(tmp_path, source=JumpSource(far))
    try:
        rig.engage()
        k0 = rig.k
        rig.run(2.0)
        # all axes at their limits at once may exceed the following-error limit: that fault is allowed
        assert rig.ex.state is State.ENGAGED or rig.ex.fault.name == "FOLLOWING_ERROR", rig.ex.fault_log
        rows = rig.ex.ring.last(rig.k - k0)
        if rig.ex.state is State.FAULT:  # check the commands up to the fault
            rows = rows[:int(np.argmax(rows[:, 2] == State.FAULT))]
        sl = rig.ex.ring.slices
        dt = rig.cfg.executive.period_s
        lim = rig.cfg.control.limits
        vmax = np.array([lim.linear_velocity_mps] * 3 + [lim.angular_velocity_radps] * 3)
        amax = np.array([lim.linear_acceleration_mps2] * 3 + [lim.angular_acceleration_radps2] * 3)
        pose = rows[:, sl["ref_pose"]]
        vel = rows[:, sl["ref_velocity"]]
        # limits checked on the commanded pose itself (finite differences), not on what the code says
        v_fd = np.diff(pose, axis=0) / dt
        a_fd = np.diff(v_fd, axis=0) / dt
        lin, ang = slice(0, 3), slice(3, 6)
        assert np.all(np.abs(v_fd[:, lin]) <= vmax[lin] * (1 + 1e-6))
        assert np.all(np.abs(a_fd[:, lin]) <= amax[lin] * (1 + 1e-6) + 1e-6)
        # angular: the limiter works on Euler angles; ω differs from Euler rates by T(q), |T| ≈ 1 here
        assert np.all(np.abs(vel[:, ang]) <= vmax[ang] * 1.5)
        assert np.all(np.abs(v_fd[:, ang]) <= vmax[ang] * (1 + 1e-6))
        assert np.all(np.abs(a_fd[:, ang]) <= amax[ang] * (1 + 1e-6) + 1e-6)
        legs = rows[:, sl["cmd_lengths_m"]]
        g = rig.cfg.geometry
        margin = max(lim.stroke_margin_m, rig.cfg.safety.soft_stroke_margin_m)
        assert legs.min() >= g.length_min_m + margin - 1e-9 and legs.max() <= g.length_max_m - margin + 1e-9
        leg_v = np.abs(np.diff(legs, axis=0)) / dt
        assert leg_v.max() <= rig.cfg.safety.leg_velocity_max_mps * (1 + 1e-6)
        # it did move toward the far pose: to a limit (not pose 0) when it stayed engaged; when the
        # loop could not follow every axis at its limit at once (the allowed fault), along every axis
        if rig.ex.state is State.ENGAGED:
            assert np.max(np.abs(pose[-1])) > 0.05
        else:
            assert np.all(pose[-1] * np.sign(far) > 0.005), pose[-1]
        tl = np.array(rig.truth_lengths)[k0:]
        assert tl.min() >= g.length_min_m and tl.max() <= g.length_max_m
    finally:
        rig.close()


def test_tight_leg_acceleration_limit_brakes_the_pose_instead_of_letting_it_coast(tmp_path) -> None:
    """Leg limits tighter than the pose limits imply (0.45 m/s, 6 m/s² against 10 m/s² per pose
    axis): approaching its target the pose limiter brakes harder than the legs accept and the cut
    must keep as much of that braking as they do accept. Before the fix it fell back to the least
    braking that passed, and the commanded pose coasted 240 mm past a 24 mm target."""
    target = 0.3 * np.array([0.08, -0.05, 0.10, np.radians(6), np.radians(-4), np.radians(3)])
    rig = Rig(tmp_path, {"safety": {"leg_velocity_max_mps": 0.45, "leg_acceleration_max_mps2": 6.0,
                                    "following_error_max_m": 0.05}}, source=JumpSource(target))
    try:
        rig.engage()
        k0 = rig.k
        rig.run(3.0)
        assert rig.ex.state is State.ENGAGED, rig.ex.fault_log
        rows = rig.ex.ring.last(rig.k - k0)
        sl = rig.ex.ring.slices
        pose, legs = rows[:, sl["ref_pose"]], rows[:, sl["cmd_lengths_m"]]
        lo, hi = np.minimum(0.0, target), np.maximum(0.0, target)
        over = np.maximum(pose.max(axis=0) - hi, lo - pose.min(axis=0))
        assert np.all(over[:3] < 0.03) and np.all(over[3:] < np.radians(1.0)), over  # measured 16 mm, 0.6°
        np.testing.assert_allclose(pose[-1], target, atol=1e-9)  # and it settles on the target
        dt = rig.cfg.executive.period_s
        leg_v = np.diff(legs, axis=0) / dt
        assert np.abs(leg_v).max() <= 0.45 * (1 + 1e-6)
        assert np.abs(np.diff(leg_v, axis=0) / dt).max() <= 6.0 * (1 + 1e-6) + 1e-6
    finally:
        rig.close()
