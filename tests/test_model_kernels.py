"""The compiled kernels against the independent NumPy reference (rtctl.model.reference), to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl import config
from rtctl.model import Platform
from rtctl.model import kernels as k
from rtctl.model import reference as ref

from model_poses import random_poses


@pytest.fixture(scope="module")
def rig():
    cfg = config.load_dict({"platform": {"com_m": [0.03, -0.02, 0.25]}})  # off-axis CoM: all terms live
    return cfg, Platform(cfg)


def _close(actual, expected, rel=1e-12):
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=rel, atol=rel * scale)


def test_rotation_and_ik_match_reference(rig) -> None:
    cfg, p = rig
    for pose in random_poses(p, 50, seed=1):
        _close(p.rotation(pose), ref.rotation(pose))
        lengths, units = ref.inverse_kinematics(p.A, p.B, pose)
        _close(p.inverse_kinematics(pose), lengths)
        _close(p.leg_units(pose), units)
        _close(p.jacobian(pose), ref.jacobian(p.A, p.B, pose))


def test_dynamics_match_reference(rig) -> None:
    cfg, p = rig
    rng = np.random.default_rng(2)
    for pose in random_poses(p, 30, seed=3):
        vel = rng.normal(0, [0.3, 0.3, 0.3, 0.5, 0.5, 0.5])
        acc = rng.normal(0, [2, 2, 2, 3, 3, 3])
        _close(p.mass_matrix(pose), ref.mass_matrix(cfg, p.A, p.B, pose))
        _close(p.generalized_gravity(pose), ref.generalized_gravity(cfg, p.A, p.B, pose))
        _close(p.coriolis(pose, vel), ref.coriolis(cfg, p.A, p.B, pose, vel))
        _close(p.inverse_dynamics(pose, vel, acc), ref.inverse_dynamics(cfg, p.A, p.B, pose, vel, acc))
        _close(p.kinetic_energy(pose, vel), ref.kinetic_energy(cfg, p.A, p.B, pose, vel))
        _close(p.potential_energy(pose), ref.potential_energy(cfg, p.A, p.B, pose))


def test_dynamics_into_h_is_coriolis_minus_gravity(rig) -> None:
    cfg, p = rig
    pose = np.array([0.05, -0.1, 0.08, 0.1, -0.05, 0.2])
    vel = np.array([0.2, -0.1, 0.3, 0.4, -0.3, 0.2])
    M, h, J = np.empty((6, 6)), np.empty(6), np.empty((6, 6))
    k.dynamics_into(p.params, p.A, p.B, pose, vel, M, h, J)
    expected = ref.coriolis(cfg, p.A, p.B, pose, vel) - ref.generalized_gravity(cfg, p.A, p.B, pose)
    _close(h, expected)
    _close(J, ref.jacobian(p.A, p.B, pose))


def test_forward_dynamics_inverts_inverse_dynamics(rig) -> None:
    _, p = rig
    pose = np.array([-0.05, 0.1, -0.08, -0.1, 0.05, -0.2])
    vel = np.array([0.1, 0.2, -0.3, -0.2, 0.3, 0.1])
    acc = np.array([1.0, -2.0, 0.5, 2.0, -1.0, 3.0])
    forces = p.inverse_dynamics(pose, vel, acc)
    _close(p.forward_dynamics(pose, vel, forces), acc, rel=1e-9)


def test_solve_into_and_euler_rates() -> None:
    rng = np.random.default_rng(4)
    work = k.new_work()
    for _ in range(20):
        Mat = rng.normal(size=(6, 6)) + 6 * np.eye(6)
        rhs = rng.normal(size=6)
        keep = Mat.copy()
        x = np.empty(6)
        assert k.solve_into(Mat, rhs, x, work)
        np.testing.assert_allclose(keep @ x, rhs, atol=1e-12)
        np.testing.assert_array_equal(Mat, keep)
    assert not k.solve_into(np.zeros((6, 6)), np.ones(6), np.empty(6), work)
    pose = np.array([0, 0, 0, 0.3, -0.4, 1.1])
    rates = np.array([0.2, -0.5, 0.7])
    omega, back = np.empty(3), np.empty(3)
    k.omega_into(pose, rates, omega)
    k.euler_rates_into(pose, omega, back)
    np.testing.assert_allclose(back, rates, atol=1e-14)
    # ω from the rotation's time derivative: Ṙ Rᵀ = [ω]× (finite difference of the Euler angles)
    eps = 1e-6
    p1, p0 = pose.copy(), pose.copy()
    p1[3:] += eps * rates
    p0[3:] -= eps * rates
    W = (ref.rotation(p1) - ref.rotation(p0)) / (2 * eps) @ ref.rotation(pose).T
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], omega, atol=1e-8)
