"""Trajectories: derivatives against finite differences, ω against Ṙ·Rᵀ, limits, CSV reading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.trajectory import (
    AXES, CsvTrajectory, Hold, SCurveMove, SineComponent, Step, SumOfSines, TrajectoryError, load_csv,
)


def _rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _trajectories():
    comps = [SineComponent(i, a, f, ph) for i, a, f, ph in
             [(0, 0.01, 1.0, 0.0), (2, 0.02, 0.7, 0.3), (3, 0.2, 1.3, 0.1), (4, 0.25, 0.9, 1.0), (5, 0.3, 0.5, 2.0)]]
    yield SumOfSines(comps, 3.0, offset=[0, 0, 0.05, 0.1, -0.1, 0.2], ramp_s=0.8)
    yield SCurveMove([0, 0, 0, 0, 0, 0], [0.1, -0.05, 0.2, 0.3, -0.2, 0.4], t_start_s=0.2, move_s=1.5)


@pytest.mark.parametrize("traj", list(_trajectories()))
def test_derivatives_match_finite_differences(traj) -> None:
    h = 1e-5
    t = np.linspace(0.05, 1.6, 37)
    q, v, a = traj.sample_many(t)
    qp, vp, _ = traj.sample_many(t + h)
    qm, vm, _ = traj.sample_many(t - h)
    # linear part: velocity is dq/dt; every part: acceleration is d(velocity)/dt
    np.testing.assert_allclose(v[:, :3], (qp[:, :3] - qm[:, :3]) / (2 * h), atol=1e-7)
    np.testing.assert_allclose(a, (vp - vm) / (2 * h), atol=2e-6)
    # angular part: ω from Ṙ·Rᵀ = [ω]× (independent of the Euler-rate formula)
    for k in range(t.size):
        rdot = (_rot(*qp[k, 3:]) - _rot(*qm[k, 3:])) / (2 * h)
        w = rdot @ _rot(*q[k, 3:]).T
        np.testing.assert_allclose([w[2, 1], w[0, 2], w[1, 0]], v[k, 3:], atol=1e-7)
        np.testing.assert_allclose(w + w.T, 0.0, atol=1e-7)


def test_scurve_respects_limits_and_ends() -> None:
    move = SCurveMove(np.zeros(6), [0.02, 0, 0, 0, 0, math.radians(2)], t_start_s=0.5,
                      max_velocity=(0.5, 0.5), max_acceleration=(10.0, 5.0))
    t = np.linspace(0, move.duration_s + 0.5, 20001)
    q, v, a = move.sample_many(t)
    assert np.max(np.abs(v[:, :3])) <= 0.5 + 1e-9 and np.max(np.abs(a[:, :3])) <= 10.0 + 1e-9
    assert np.max(np.abs(a[:, 3:])) <= 5.0 + 1e-9
    # one limit is active: the move is as short as the limits allow
    assert max(np.max(np.abs(a[:, :3])) / 10.0, np.max(np.abs(a[:, 3:])) / 5.0) > 0.999
    np.testing.assert_allclose(q[0], 0.0)
    np.testing.assert_allclose(q[-1], move.end)
    np.testing.assert_allclose(v[[0, -1]], 0.0)


def test_sine_amplitude_and_ramp() -> None:
    s = SumOfSines([SineComponent(2, 0.01, 1.0)], 4.0, ramp_s=1.0)
    t = np.linspace(0, 4, 4001)
    q, v, _ = s.sample_many(t)
    assert abs(q[0, 2]) < 1e-12 and abs(v[0, 2]) < 1e-12
    assert np.max(np.abs(q[t > 1.0, 2])) == pytest.approx(0.01, rel=1e-4)


def test_step_and_hold() -> None:
    st = Step(None, [0, 0, 0.02, 0, 0, 0], 1.0, 2.0)
    q, v, _ = st.sample_many(np.array([0.5, 1.0, 1.5]))
    assert q[:, 2].tolist() == [0.0, 0.02, 0.02] and not v.any()
    h = Hold([0.1, 0, 0, 0, 0, 0], 1.0).sample(0.3)
    assert h.pose[0] == 0.1 and not h.velocity.any()
    with pytest.raises(TrajectoryError, match="expected 6 values"):
        Hold([0, 0, 0])
    with pytest.raises(TrajectoryError, match="pitch is not finite"):
        Hold([0, 0, 0, 0, float("nan"), 0])


def test_csv_playback_interpolates_in_degrees(tmp_path) -> None:
    f = tmp_path / "ref.csv"
    f.write_text("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n1,0.01,0,0.02,1,0,-2\n2,0.01,0,0.02,1,0,-2\n")
    traj = load_csv(f, interpolation="linear")
    r = traj.sample(0.5)
    np.testing.assert_allclose(r.pose, [0.005, 0, 0.01, math.radians(0.5), 0, math.radians(-1)], atol=1e-12)
    assert r.velocity[2] == pytest.approx(0.02)
    times, acc = traj.knot_accelerations()
    assert times.tolist() == [0, 1, 2] and acc[1, 2] == pytest.approx(-0.02)
    with pytest.raises(TrajectoryError, match="interpolation 'quadratic' is not one of cubic, linear"):
        load_csv(f, interpolation="quadratic")


def test_csv_cubic_playback_is_smooth_and_passes_through_the_samples() -> None:
    """The default playback: through every sample, at rest at both ends, and with velocity and
    acceleration that are the derivatives of the pose (central differences) and continuous at the
    knots, where linear playback's velocity jumps."""
    t = np.arange(0.0, 2.0 + 1e-9, 0.05)
    poses = np.zeros((t.size, 6))
    poses[:, 0] = 0.03 * np.sin(2 * np.pi * 0.7 * t) * np.sin(np.pi * t / 2.0) ** 2
    poses[:, 4] = math.radians(3.0) * np.sin(2 * np.pi * 1.1 * t + 0.3) * np.sin(np.pi * t / 2.0) ** 2
    traj = CsvTrajectory(t, poses)
    q, qd, qdd = traj.euler(t)
    np.testing.assert_allclose(q, poses, atol=1e-15)
    ends = traj.euler(np.array([0.0, t[-1] - 1e-9]))[1]
    assert np.abs(ends).max() < 1e-6
    h = 1e-5
    tt = np.linspace(0.013, 1.987, 397)
    qp, qm = traj.euler(tt + h)[0], traj.euler(tt - h)[0]
    _, qd_t, qdd_t = traj.euler(tt)
    np.testing.assert_allclose((qp - qm) / (2 * h), qd_t, atol=1e-8)
    np.testing.assert_allclose((traj.euler(tt + h)[1] - traj.euler(tt - h)[1]) / (2 * h), qdd_t, atol=1e-4)  # jerk jumps at knots
    knots = t[1:-1]
    for k in (1, 2):  # velocity and acceleration just before and after each inner knot
        before, after = traj.euler(knots - 1e-9)[k], traj.euler(knots + 1e-9)[k]
        assert np.abs(after - before).max() < 1e-5
    lin = CsvTrajectory(t, poses, interpolation="linear")
    jump = np.abs(lin.euler(knots + 1e-9)[1] - lin.euler(knots - 1e-9)[1]).max()
    assert jump > 1e-2  # the linear playback's velocity does jump: the check above can fail
    assert traj.knot_accelerations() is None


@pytest.mark.parametrize("text, words", [
    ("t,x,y\n", "expected t, surge"),
    ("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n1,0,0,abc,0,0,0\n", "row 3, column heave: not a number"),
    ("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,0\n0,0,0,0,0,0,0\n", "time must increase"),
    ("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0\n", "row 2: expected 7 values"),
    ("t,surge,sway,heave,roll,pitch,yaw\n0,0,0,0,0,0,nan\n1,0,0,0,0,0,0\n", "column yaw: not finite"),
])
def test_csv_errors_name_row_and_column(tmp_path, text, words) -> None:
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(TrajectoryError, match=words):
        load_csv(f)


def test_csv_missing_file(tmp_path) -> None:
    with pytest.raises(TrajectoryError, match="cannot read"):
        load_csv(tmp_path / "none.csv")
    assert AXES[3] == "roll"
    with pytest.raises(TrajectoryError):
        CsvTrajectory(np.array([0.0]), np.zeros((1, 6)))
