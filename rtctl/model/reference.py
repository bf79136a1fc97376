"""Plain NumPy reference of the platform model, written independently of the kernels; tests only.

Everything is built body by body from each of the 13 bodies' velocity Jacobians (v_cm = J_v·Θ̇,
ω_b = J_ω·Θ̇) and their world inertias:

- M* = Σ J_vᵀ m J_v + J_ωᵀ I_w J_ω;  G* = Σ J_vᵀ m g;
- M*·Θ̈ + V*·Θ̇ = Σ J_vᵀ m a_cm + J_ωᵀ dH/dt (Kane's generalised inertia forces), where the body
  accelerations a_cm = d(J_v Θ̇)/dt and the momentum rates dH/dt = d(I_w ω_b)/dt are taken by
  complex-step differentiation along a path with the given velocity and acceleration (exact to
  machine precision, and free of any hand-derived acceleration formula).

Conventions as in :mod:`rtctl.model.platform`. Slow (tens of µs per call); never on a 1 ms path.
"""

from __future__ import annotations

import numpy as np

_STEP = 1e-30  # complex step


def rotation(pose) -> np.ndarray:
    """R = Rz(yaw)·Ry(pitch)·Rx(roll), eq. 2, from three elementary rotations."""
    r, p, y = pose[3], pose[4], pose[5]
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def skew(v) -> np.ndarray:
    """[v]×, so that skew(v) @ u = v × u."""
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]], dtype=np.result_type(v, float))


def euler_from_rotation(R: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of a Z-Y-X rotation matrix (pitch within ±90°)."""
    return np.array([np.arctan2(R[2, 1], R[2, 2]), -np.arcsin(np.clip(R[2, 0], -1, 1)), np.arctan2(R[1, 0], R[0, 0])])


def rotate_pose(pose, dphi) -> np.ndarray:
    """The pose whose rotation is exp([dphi]×)·R(pose) (dphi a small base-frame rotation vector)."""
    angle = float(np.linalg.norm(dphi))
    K = skew(np.asarray(dphi, dtype=float))
    if angle > 0:
        E = np.eye(3) + np.sin(angle) / angle * K + (1 - np.cos(angle)) / angle**2 * K @ K
    else:
        E = np.eye(3)
    out = np.array(pose, dtype=float)
    out[3:] = euler_from_rotation(E @ rotation(pose))
    return out


def inverse_kinematics(A, B, pose):
    """(lengths (6,), units (3, 6)) of eq. 1: l = R·A − B + c."""
    legs = rotation(pose) @ A - B + np.asarray(pose[:3])[:, None]
    lengths = np.linalg.norm(legs, axis=0)
    return lengths, legs / lengths


def jacobian(A, B, pose) -> np.ndarray:
    """Rows [nᵢᵀ, ((R·aᵢ) × nᵢ)ᵀ]."""
    _, units = inverse_kinematics(A, B, pose)
    ra = rotation(pose) @ A
    return np.hstack([units.T, np.cross(ra.T, units.T)])


def _bodies(cfg, A, B, c, R):
    """The 13 bodies at (c, R): list of (mass, J_v (3, 6), J_ω (3, 6), I_world (3, 3)).

    Works for complex c, R (for the complex step): only analytic operations are used.
    """
    I3 = np.eye(3)
    z36 = np.zeros((3, 6))
    pc = cfg.platform
    r = R @ np.asarray(pc.com_m, dtype=float)
    out = [(pc.mass_kg, np.hstack([I3, -skew(r)]), np.hstack([z36[:, :3], I3]),
            R @ np.diag(pc.inertia_kgm2) @ R.T)]
    lc = cfg.legs
    for i in range(6):
        ra = R @ A[:, i]
        d = c + ra - B[:, i]
        l = np.sqrt(d @ d)
        n = d / l
        Ja = np.hstack([I3, -skew(ra)])          # upper joint velocity v_a = J_a·Θ̇
        across = I3 - np.outer(n, n)              # transverse projector
        Pt = lc.cylinder_com_from_lower_joint_m / l * across
        Pu = np.outer(n, n) + (l - lc.rod_com_from_upper_joint_m) / l * across
        Pw = skew(n) / l                          # leg angular velocity n × v_a / l
        out.append((lc.cylinder_mass_kg, Pt @ Ja, Pw @ Ja, lc.cylinder_inertia_kgm2 * across))
        out.append((lc.rod_mass_kg, Pu @ Ja, Pw @ Ja, lc.rod_inertia_kgm2 * across))
    return out


def _base_point(cfg, A, B, c, R):
    """Heights of the 13 centres of mass (for the potential energy)."""
    heights = [c[2] + (R @ np.asarray(cfg.platform.com_m, dtype=float))[2]]
    lc = cfg.legs
    for i in range(6):
        d = c + R @ A[:, i] - B[:, i]
        l = np.sqrt(d @ d)
        n = d / l
        heights.append(B[2, i] + lc.cylinder_com_from_lower_joint_m * n[2])
        heights.append(B[2, i] + (l - lc.rod_com_from_upper_joint_m) * n[2])
    return heights


def _masses(cfg):
    return [cfg.platform.mass_kg] + [cfg.legs.cylinder_mass_kg, cfg.legs.rod_mass_kg] * 6


def mass_matrix(cfg, A, B, pose) -> np.ndarray:
    """M* = Σ J_vᵀ m J_v + J_ωᵀ I_w J_ω."""
    M = np.zeros((6, 6))
    for m, Jv, Jw, Iw in _bodies(cfg, A, B, np.asarray(pose[:3], float), rotation(pose)):
        M += m * Jv.T @ Jv + Jw.T @ Iw @ Jw
    return M


def generalized_gravity(cfg, A, B, pose) -> np.ndarray:
    """G* = Σ J_vᵀ m g, g = (0, 0, −g)."""
    g = np.array([0.0, 0.0, -cfg.gravity_mps2])
    G = np.zeros(6)
    for m, Jv, _, _ in _bodies(cfg, A, B, np.asarray(pose[:3], float), rotation(pose)):
        G += Jv.T @ (m * g)
    return G


def generalized_inertia_forces(cfg, A, B, pose, vel, acc) -> np.ndarray:
    """M*·Θ̈ + V*·Θ̇ from each body's acceleration and momentum rate (complex step in time)."""
    vel = np.asarray(vel, dtype=float)
    acc = np.asarray(acc, dtype=float)
    c0 = np.asarray(pose[:3], dtype=float)
    R0 = rotation(pose)
    t = 1j * _STEP
    W = skew(vel[3:])
    # a path with Θ̇(0) = vel, Θ̈(0) = acc: c(t) = c + t ċ, R(t) = exp(t[ω]×)·R (to second order)
    c_t = c0 + t * vel[:3]
    R_t = (np.eye(3) + t * W + 0.5 * t * t * W @ W) @ R0
    v_t = vel + t * acc
    now = _bodies(cfg, A, B, c0, R0)
    moved = _bodies(cfg, A, B, c_t, R_t)
    Q = np.zeros(6)
    for (m, Jv, Jw, _), (_, Jv_t, Jw_t, Iw_t) in zip(now, moved):
        a_cm = np.imag(Jv_t @ v_t) / _STEP
        h_dot = np.imag(Iw_t @ (Jw_t @ v_t)) / _STEP
        Q += Jv.T @ (m * a_cm) + Jw.T @ h_dot
    return Q


def coriolis(cfg, A, B, pose, vel) -> np.ndarray:
    """V*·Θ̇."""
    return generalized_inertia_forces(cfg, A, B, pose, vel, np.zeros(6))


def inverse_dynamics(cfg, A, B, pose, vel, acc) -> np.ndarray:
    """F = (Jᵀ)⁻¹·(M*·Θ̈ + V*·Θ̇ − G*)."""
    rhs = generalized_inertia_forces(cfg, A, B, pose, vel, acc) - generalized_gravity(cfg, A, B, pose)
    return np.linalg.solve(jacobian(A, B, pose).T, rhs)


def kinetic_energy(cfg, A, B, pose, vel) -> float:
    """Σ ½ m |v_cm|² + ½ ω_b·I_w ω_b."""
    vel = np.asarray(vel, dtype=float)
    T = 0.0
    for m, Jv, Jw, Iw in _bodies(cfg, A, B, np.asarray(pose[:3], float), rotation(pose)):
        v = Jv @ vel
        w = Jw @ vel
        T += 0.5 * m * v @ v + 0.5 * w @ Iw @ w
    return float(T)


def potential_energy(cfg, A, B, pose) -> float:
    """Σ m g z_cm."""
    heights = _base_point(cfg, A, B, np.asarray(pose[:3], float), rotation(pose))
    return float(cfg.gravity_mps2 * sum(m * z for m, z in zip(_masses(cfg), heights)))
