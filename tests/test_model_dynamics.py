"""13-body dynamics against physics that does not use the code under test: energy conservation,
momentum conservation, the potential's gradient, static equilibrium, power balance."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl import config
from rtctl.model import Platform
from rtctl.model import kernels as k
from rtctl.model import reference as ref

from model_poses import perturbed, random_poses

OFF_AXIS = {"platform": {"com_m": [0.04, -0.03, 0.25]}}
NO_LEG_MASS = {"legs": {"cylinder_mass_kg": 0.0, "rod_mass_kg": 0.0,
                        "cylinder_inertia_kgm2": 0.0, "rod_inertia_kgm2": 0.0}}


def _rig(*overrides):
    merged: dict = {}
    for o in overrides:
        for key, value in o.items():
            merged[key] = {**merged.get(key, {}), **value} if isinstance(value, dict) else value
    cfg = config.load_dict(merged)
    return cfg, Platform(cfg)


def _simulate(p: Platform, pose0, vel0, duration_s: float, dt_s: float):
    """Integrate M*·Θ̈ + V*·Θ̇ − G* = 0 (no actuator force) with RK4; yields (pose, vel) each step.

    The pose integrates ċ and the Euler-angle rates T(q)⁻¹·ω."""
    A, B, params, work = p.A, p.B, p.params, k.new_work()
    zero_f = np.zeros(6)

    def deriv(state):
        pose, vel = state[:6], state[6:]
        out = np.empty(12)
        out[:3] = vel[:3]
        k.euler_rates_into(pose, vel[3:], out[3:6])
        assert k.forward_dynamics_into(params, A, B, pose, vel, zero_f, out[6:], work)
        return out

    state = np.concatenate([pose0, vel0])
    for _ in range(int(round(duration_s / dt_s))):
        k1 = deriv(state)
        k2 = deriv(state + 0.5 * dt_s * k1)
        k3 = deriv(state + 0.5 * dt_s * k2)
        k4 = deriv(state + dt_s * k3)
        state = state + dt_s / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        yield state[:6], state[6:]


def test_mass_matrix_symmetric_positive_definite_over_the_workspace() -> None:
    _, p = _rig(OFF_AXIS)
    for pose in random_poses(p, 300, seed=21):
        M = p.mass_matrix(pose)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
        assert np.linalg.eigvalsh(M).min() > 1.0  # kg·m² scale: far from zero


def test_energy_is_conserved_without_gravity() -> None:
    """Unforced 13-body motion, gravity off: kinetic energy, computed body by body by the
    reference, drifts < 1e-6 relative over 0.5 s. A wrong V* term breaks this."""
    cfg, p = _rig(OFF_AXIS, {"gravity_mps2": 0.0})
    pose0 = np.array([0.02, -0.03, 0.05, 0.03, -0.02, 0.05])
    vel0 = np.array([0.15, -0.12, 0.2, 0.35, -0.3, 0.45])
    e0 = ref.kinetic_energy(cfg, p.A, p.B, pose0, vel0)
    worst = 0.0
    pose = vel = None
    for step, (pose, vel) in enumerate(_simulate(p, pose0, vel0, 0.5, 5e-4)):
        if step % 50 == 0:
            assert p.in_stroke(pose)
            worst = max(worst, abs(ref.kinetic_energy(cfg, p.A, p.B, pose, vel) - e0) / e0)
    worst = max(worst, abs(ref.kinetic_energy(cfg, p.A, p.B, pose, vel) - e0) / e0)
    assert np.linalg.norm(pose[:3] - pose0[:3]) > 0.05  # it really moved
    assert worst < 1e-6


def test_energy_with_gravity_is_conserved_too() -> None:
    """Gravity on, no actuator force: T + U is conserved while the platform falls (0.2 s)."""
    cfg, p = _rig(OFF_AXIS)
    pose0 = np.array([0.0, 0.0, 0.2, 0.02, 0.01, 0.0])
    vel0 = np.array([0.05, 0.0, 0.0, 0.1, -0.1, 0.2])
    e0 = ref.kinetic_energy(cfg, p.A, p.B, pose0, vel0) + ref.potential_energy(cfg, p.A, p.B, pose0)
    for pose, vel in _simulate(p, pose0, vel0, 0.2, 5e-4):
        pass
    e1 = ref.kinetic_energy(cfg, p.A, p.B, pose, vel) + ref.potential_energy(cfg, p.A, p.B, pose)
    assert pose[2] < 0.05  # fell about g t²/2
    assert abs(e1 - e0) < 1e-6 * ref.kinetic_energy(cfg, p.A, p.B, pose, vel)


def test_free_platform_conserves_momentum() -> None:
    """Massless legs, no gravity: the platform is a free rigid body, so its linear momentum and
    its angular momentum about the base origin stay constant (catches gyroscopic terms that do no
    work and are invisible to the energy test)."""
    cfg, p = _rig(OFF_AXIS, NO_LEG_MASS, {"gravity_mps2": 0.0})
    m = cfg.platform.mass_kg
    com = np.array(cfg.platform.com_m)

    def momenta(pose, vel):
        R = ref.rotation(pose)
        r = R @ com
        v_cm = vel[:3] + np.cross(vel[3:], r)
        I_w = R @ np.diag(cfg.platform.inertia_kgm2) @ R.T
        return m * v_cm, m * np.cross(pose[:3] + r, v_cm) + I_w @ vel[3:]

    pose0 = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    vel0 = np.array([0.1, -0.05, 0.1, 0.6, -0.4, 0.9])
    p0, l0 = momenta(pose0, vel0)
    for pose, vel in _simulate(p, pose0, vel0, 0.3, 5e-4):
        pass
    p1, l1 = momenta(pose, vel)
    np.testing.assert_allclose(p1, p0, atol=1e-8 * np.linalg.norm(p0))
    np.testing.assert_allclose(l1, l0, atol=1e-8 * np.linalg.norm(l0))


def test_generalized_gravity_is_minus_the_gradient_of_the_potential() -> None:
    cfg, p = _rig(OFF_AXIS)
    eps = 1e-6
    for pose in random_poses(p, 20, seed=22):
        G = p.generalized_gravity(pose)
        for kk in range(6):
            plus, minus = perturbed(pose, kk, eps)
            grad = (ref.potential_energy(cfg, p.A, p.B, plus) - ref.potential_energy(cfg, p.A, p.B, minus)) / (2 * eps)
            assert G[kk] == pytest.approx(-grad, abs=2e-4)


def test_static_balance_without_leg_mass_is_the_platform_weight_wrench() -> None:
    cfg, p = _rig(OFF_AXIS, NO_LEG_MASS)
    w = cfg.platform.mass_kg * cfg.gravity_mps2
    for pose in random_poses(p, 50, seed=23):
        F = p.gravity_forces(pose)
        r = ref.rotation(pose) @ np.array(cfg.platform.com_m)
        weight = np.array([0.0, 0.0, -w])
        wrench = np.concatenate([weight, np.cross(r, weight)])  # about the platform origin
        np.testing.assert_allclose(ref.jacobian(p.A, p.B, pose).T @ F + wrench, 0.0, atol=1e-7 * w)


def test_neutral_leg_force_by_symmetry() -> None:
    """CoM on the axis, massless legs: each leg carries m·g / (6·n_z) at pose 0."""
    cfg, p = _rig(NO_LEG_MASS, {"platform": {"com_m": [0.0, 0.0, 0.0]}})
    A, B = p.joints()
    n_z = -B[2, 0] / 1.830
    np.testing.assert_allclose(p.gravity_forces(np.zeros(6)), cfg.platform.mass_kg * cfg.gravity_mps2 / (6 * n_z),
                               rtol=1e-12)
    assert 5300 < p.gravity_forces(np.zeros(6))[0] < 5450  # the notes: about 5.37 kN


def test_legs_add_to_the_static_load() -> None:
    _, with_legs = _rig()
    _, without = _rig(NO_LEG_MASS)
    extra = with_legs.gravity_forces(np.zeros(6)) - without.gravity_forces(np.zeros(6))
    assert np.all(extra > 0) and np.all(extra < (32 + 16) * 9.81)


def test_inverse_dynamics_power_balance() -> None:
    """Fᵀ·l̇ = d(T + U)/dt along a path with the given velocity and acceleration (central finite
    difference in time of the reference energies)."""
    cfg, p = _rig(OFF_AXIS)
    rng = np.random.default_rng(24)
    eps = 1e-5

    def energy_at(pose, vel, acc, t):
        c = pose[:3] + t * vel[:3] + 0.5 * t * t * acc[:3]
        moved = ref.rotate_pose(pose, t * vel[3:] + 0.5 * t * t * acc[3:])
        moved[:3] = c
        v = vel + t * acc
        return ref.kinetic_energy(cfg, p.A, p.B, moved, v) + ref.potential_energy(cfg, p.A, p.B, moved)

    for pose in random_poses(p, 20, seed=25):
        vel = rng.normal(0, [0.2, 0.2, 0.2, 0.4, 0.4, 0.4])
        acc = rng.normal(0, [2, 2, 2, 3, 3, 3])
        F = p.inverse_dynamics(pose, vel, acc)
        power = F @ (p.jacobian(pose) @ vel)
        de_dt = (energy_at(pose, vel, acc, eps) - energy_at(pose, vel, acc, -eps)) / (2 * eps)
        assert power == pytest.approx(de_dt, rel=1e-6, abs=1e-4)


def test_inverse_dynamics_at_rest_is_the_gravity_force() -> None:
    _, p = _rig(OFF_AXIS)
    pose = np.array([0.1, -0.05, 0.1, 0.05, 0.08, -0.1])
    np.testing.assert_allclose(p.inverse_dynamics(pose, np.zeros(6), np.zeros(6)), p.gravity_forces(pose), rtol=1e-12)
