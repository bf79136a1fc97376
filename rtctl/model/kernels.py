"""Compiled (numba) kernels of the platform model, for the 1 kHz paths of the plant and controllers.

Conventions (same as :mod:`rtctl.model.platform`):

- ``pose`` (6,): surge, sway, heave in m; roll, pitch, yaw in rad; R = Rz(yaw)·Ry(pitch)·Rx(roll)
  (eq. 2). ``vel`` (6,): the generalised velocity Θ̇ = (ċ, ω) of eq. 5, ω the angular velocity in
  the BASE frame (not Euler-angle rates). ``acc`` (6,): its time derivative.
- ``A`` (3, 6): upper joints in the body frame; ``B`` (3, 6): lower joints in the base frame, m.
- ``params`` (N_PARAMS,): mass properties packed by :func:`dynamics_params`.
- ``work`` (WORK_SIZE,): scratch from :func:`new_work`; one per calling thread, contents undefined
  between calls. Kernels that take it allocate nothing.
- Eq. 8 of the paper, with the typos fixed: Jᵀ·F + G* = M*·Θ̇' + V*·Θ̇, F the six actuator forces in
  N (positive = leg pushing the platform away from the base).

Every kernel is ``@njit(cache=True)``, takes float64 arrays and writes into preallocated outputs.

Signatures (stable: the plant and the controllers call these):

``rotation_into(pose, R) -> None``
    R (3, 3) = Rz·Ry·Rx, eq. 2.
``ik_into(A, B, pose, lengths, units, ra) -> None``
    Eq. 1: lengths (6,) m, unit leg vectors ``units`` (3, 6) (from lower to upper joint) and
    ``ra`` (3, 6) = R·A (the upper joints relative to the platform origin, base axes).
``jacobian_into(units, ra, J) -> None``
    J (6, 6) with rows [nᵢᵀ, ((R·aᵢ) × nᵢ)ᵀ] from the outputs of ``ik_into``: l̇ = J·Θ̇.
``euler_rates_into(pose, omega, rates) -> None``
    Euler-angle rates (roll, pitch, yaw) from the base-frame angular velocity ω = T(q)·q̇.
``omega_into(pose, rates, omega) -> None``
    The inverse map: ω = T(q)·q̇_euler.
``fk_into(A, B, lengths, guess, length_min_m, length_max_m, tol_m, max_iter, max_cond, pose_out,
work) -> (iterations, residual_m, status)``
    Newton–Raphson (eq. 3) on (c, Euler angles) with the exact Jacobian J·blkdiag(I, T(q)); stops
    when max |Δl| ≤ tol_m. Checks before iterating: every input finite, every length inside
    [length_min_m, length_max_m]. Each iteration checks the 1-norm condition number of J against
    ``max_cond``. ``pose_out`` is written only when status == FK_OK (it may be the same array as
    ``guess``). Status codes: FK_OK, FK_NONFINITE_INPUT, FK_OUT_OF_STROKE, FK_SINGULAR,
    FK_MAX_ITERATIONS, FK_DIVERGED (names in FK_STATUS_NAMES).
``dynamics_into(params, A, B, pose, vel, M_out, h_out, J_out) -> None``
    M* (6, 6), h = V*·Θ̇ − G* (6,) so that M*·Θ̇' + h = Jᵀ·F, and J (6, 6). Cost ≈ 0.5 µs inside a
    numba caller, ≈ 1.1 µs called from Python (dispatch overhead; see
    ``rtctl bench model``); no allocation.
``generalized_gravity_into(params, A, B, pose, G_out, J_out) -> None``
    G* (6,) in (N, N·m) and J.
``gravity_forces_into(params, A, B, pose, forces, work) -> bool``
    F = −(Jᵀ)⁻¹·G*: the actuator forces that hold the pose at rest, legs included. False (and
    forces untouched) when J is singular.
``inverse_dynamics_into(params, A, B, pose, vel, acc, forces, work) -> bool``
    F = (Jᵀ)⁻¹·(M*·acc + V*·vel − G*). False when J is singular.
``forward_dynamics_into(params, A, B, pose, vel, forces, acc_out, work) -> bool``
    acc = M*⁻¹·(Jᵀ·F − h): the rigid-body acceleration under the actuator forces.
``solve_into(Mat, rhs, x, work) -> bool`` / ``solve_transposed_into(J, rhs, x, work) -> bool``
    x = Mat⁻¹·rhs / x = (Jᵀ)⁻¹·rhs for 6×6 matrices (partial pivoting; inputs not modified; False
    and x untouched when singular). Uses work[0:42] only.
``energies(params, A, B, pose, vel) -> (kinetic_J, potential_J)``
    Body by body, from each of the 13 bodies' own velocity and height.
``warm_up() -> float`` (plain Python)
    Compiles or loads every kernel from the numba cache; call it before the daemon reports ready.

Dynamics (13 bodies: platform with payload, six cylinders, six rods), checked by tests against
energy conservation, finite differences of the potential energy and of body momenta:

- Platform: r = R·com, v_cm = ċ + ω × r, I_w = R·diag(I)·Rᵀ. Its velocity-product acceleration is
  ω × (ω × r), its gyroscopic moment ω × I_w·ω, and its weight gives the wrench [m·g; r × m·g]
  (the paper's A.1c omits the moment).
- Leg i: upper joint p = c + R·aᵢ moves with v_a = ċ + ω × R·aᵢ = J_a·Θ̇; l n = p − bᵢ;
  l̇ = n·v_a; ṅ = (v_a − l̇ n)/l; leg angular velocity w = n × ṅ (no spin about its axis: axial
  inertia neglected). Cylinder CoM at bᵢ + e_t n, rod CoM at bᵢ + (l − e_u) n. With the
  transverse inertias I_t, I_u this gives (B.2a/B.2b) M_leg = m_u nnᵀ + k (I − nnᵀ),
  k = [m_t e_t² + m_u (l − e_u)² + I_t + I_u]/l², contributing J_aᵀ M_leg J_a
  = k·J_aᵀJ_a + (m_u − k)·jᵢ jᵢᵀ (jᵢ the Jacobian row) to M*. Velocity products from the joint
  acceleration at Θ̇' = 0, a_a = ω × (ω × R·aᵢ): l̈ = n·a_a + l|ṅ|², n̈ = (a_a − l̈ n − 2 l̇ ṅ)/l,
  cylinder CoM e_t n̈, rod CoM l̈ n + 2 l̇ ṅ + (l − e_u) n̈, ẇ = n × n̈.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "N_PARAMS", "WORK_SIZE", "FK_OK", "FK_NONFINITE_INPUT", "FK_OUT_OF_STROKE", "FK_SINGULAR",
    "FK_MAX_ITERATIONS", "FK_DIVERGED", "FK_STATUS_NAMES", "dynamics_params", "new_work",
    "rotation_into", "ik_into", "jacobian_into", "euler_rates_into", "omega_into", "fk_into",
    "dynamics_into", "generalized_gravity_into", "gravity_forces_into", "inverse_dynamics_into",
    "forward_dynamics_into", "solve_into", "solve_transposed_into", "energies", "warm_up",
]

# Layout of the packed mass properties (dynamics_params).
P_GRAVITY = 0          # m/s², magnitude; gravity points along −z of the base frame
P_MASS = 1             # platform with payload, kg
P_INERTIA = 2          # 2, 3, 4: principal inertias about the CoM, body axes, kg·m²
P_COM = 5              # 5, 6, 7: CoM in the body frame, m
P_CYL_MASS = 8         # kg
P_ROD_MASS = 9         # kg
P_CYL_INERTIA = 10     # transverse, about its CoM, kg·m²
P_ROD_INERTIA = 11     # transverse, about its CoM, kg·m²
P_CYL_COM = 12         # cylinder CoM distance from the lower joint, m
P_ROD_COM = 13         # rod CoM distance from the upper joint, m
N_PARAMS = 14

WORK_SIZE = 192

FK_OK = 0
FK_NONFINITE_INPUT = 1
FK_OUT_OF_STROKE = 2
FK_SINGULAR = 3
FK_MAX_ITERATIONS = 4
FK_DIVERGED = 5
FK_STATUS_NAMES = ("ok", "nonfinite_input", "out_of_stroke", "singular", "max_iterations", "diverged")

# A residual this large (m) after an iteration means Newton has left the basin: stop.
_DIVERGED_RESIDUAL_M = 1.0
# |cos(pitch)| below this: the Euler-angle map T(q) is singular (gimbal lock).
_MIN_COS_PITCH = 1e-6


def dynamics_params(config) -> np.ndarray:
    """Pack the mass properties of a :class:`rtctl.config.RigConfig` for the dynamics kernels."""
    p = np.zeros(N_PARAMS)
    p[P_GRAVITY] = config.gravity_mps2
    p[P_MASS] = config.platform.mass_kg
    p[P_INERTIA:P_INERTIA + 3] = config.platform.inertia_kgm2
    p[P_COM:P_COM + 3] = config.platform.com_m
    legs = config.legs
    p[P_CYL_MASS] = legs.cylinder_mass_kg
    p[P_ROD_MASS] = legs.rod_mass_kg
    p[P_CYL_INERTIA] = legs.cylinder_inertia_kgm2
    p[P_ROD_INERTIA] = legs.rod_inertia_kgm2
    p[P_CYL_COM] = legs.cylinder_com_from_lower_joint_m
    p[P_ROD_COM] = legs.rod_com_from_upper_joint_m
    return p


def new_work() -> np.ndarray:
    """Scratch for the kernels that take ``work``: one per calling thread."""
    return np.zeros(WORK_SIZE)


# --- small 3-vector helpers on tuples (no allocation) ---------------------------------------

@njit(cache=True)
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@njit(cache=True)
def _rot(pose):
    """R = Rz(yaw)·Ry(pitch)·Rx(roll) as a row-major 9-tuple (eq. 2)."""
    sr, cr = math.sin(pose[3]), math.cos(pose[3])
    sp, cp = math.sin(pose[4]), math.cos(pose[4])
    sy, cy = math.sin(pose[5]), math.cos(pose[5])
    return (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
            sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
            -sp, cp * sr, cp * cr)

@njit(cache=True)
def _leg(R, A, B, pose, i):
    """Leg i at pose (R the 9-tuple of _rot): R·aᵢ (3), length l, unit vector n (3)."""
    a0, a1, a2 = A[0, i], A[1, i], A[2, i]
    awx = R[0] * a0 + R[1] * a1 + R[2] * a2
    awy = R[3] * a0 + R[4] * a1 + R[5] * a2
    awz = R[6] * a0 + R[7] * a1 + R[8] * a2
    dx = pose[0] + awx - B[0, i]
    dy = pose[1] + awy - B[1, i]
    dz = pose[2] + awz - B[2, i]
    l = math.sqrt(dx * dx + dy * dy + dz * dz)
    il = 1.0 / l
    return awx, awy, awz, l, dx * il, dy * il, dz * il


@njit(cache=True)
def rotation_into(pose, R):
    """R (3, 3) = Rz(yaw)·Ry(pitch)·Rx(roll), eq. 2."""
    r = _rot(pose)
    R[0, 0], R[0, 1], R[0, 2] = r[0], r[1], r[2]
    R[1, 0], R[1, 1], R[1, 2] = r[3], r[4], r[5]
    R[2, 0], R[2, 1], R[2, 2] = r[6], r[7], r[8]


@njit(cache=True)
def ik_into(A, B, pose, lengths, units, ra):
    """Eq. 1: leg lengths (m), unit leg vectors (lower → upper joint) and R·A, all for ``pose``."""
    r = _rot(pose)
    for i in range(6):
        ax, ay, az = A[0, i], A[1, i], A[2, i]
        wx = r[0] * ax + r[1] * ay + r[2] * az
        wy = r[3] * ax + r[4] * ay + r[5] * az
        wz = r[6] * ax + r[7] * ay + r[8] * az
        ra[0, i], ra[1, i], ra[2, i] = wx, wy, wz
        dx = pose[0] + wx - B[0, i]
        dy = pose[1] + wy - B[1, i]
        dz = pose[2] + wz - B[2, i]
        l = math.sqrt(dx * dx + dy * dy + dz * dz)
        lengths[i] = l
        units[0, i], units[1, i], units[2, i] = dx / l, dy / l, dz / l


@njit(cache=True)
def jacobian_into(units, ra, J):
    """J (6, 6), rows [nᵢᵀ, ((R·aᵢ) × nᵢ)ᵀ], so that l̇ = J·(ċ, ω)."""
    for i in range(6):
        nx, ny, nz = units[0, i], units[1, i], units[2, i]
        cx, cy, cz = _cross(ra[0, i], ra[1, i], ra[2, i], nx, ny, nz)
        J[i, 0], J[i, 1], J[i, 2] = nx, ny, nz
        J[i, 3], J[i, 4], J[i, 5] = cx, cy, cz


@njit(cache=True)
def euler_rates_into(pose, omega, rates):
    """q̇ = T(q)⁻¹·ω: roll, pitch, yaw rates (rad/s) from the base-frame angular velocity.

    T = [[cψ cθ, −sψ, 0], [sψ cθ, cψ, 0], [−sθ, 0, 1]] (columns: roll, pitch, yaw rates);
    singular at pitch = ±90°. ``pose``: the whole pose (6,), not its angles alone.
    """
    if pose.shape[0] != 6:   # numba does not bounds-check: a (3,) angle slice would read past its end
        raise ValueError("euler_rates_into: pose must be the whole pose (6,)")
    sp, cp = math.sin(pose[4]), math.cos(pose[4])
    sy, cy = math.sin(pose[5]), math.cos(pose[5])
    roll_rate = (cy * omega[0] + sy * omega[1]) / cp
    rates[0] = roll_rate
    rates[1] = -sy * omega[0] + cy * omega[1]
    rates[2] = omega[2] + sp * roll_rate


@njit(cache=True)
def omega_into(pose, rates, omega):
    """ω = T(q)·q̇: base-frame angular velocity from roll, pitch, yaw rates. ``pose``: the whole
    pose (6,), not its angles alone."""
    if pose.shape[0] != 6:   # numba does not bounds-check: a (3,) angle slice would read past its end
        raise ValueError("omega_into: pose must be the whole pose (6,)")
    sp, cp = math.sin(pose[4]), math.cos(pose[4])
    sy, cy = math.sin(pose[5]), math.cos(pose[5])
    omega[0] = cy * cp * rates[0] - sy * rates[1]
    omega[1] = sy * cp * rates[0] + cy * rates[1]
    omega[2] = -sp * rates[0] + rates[2]


# --- 6×6 linear algebra without allocation --------------------------------------------------

@njit(cache=True)
def _norm1(Mat):
    """‖Mat‖₁: the largest column sum of |Mat|."""
    norm = 0.0
    for j in range(6):
        s = 0.0
        for i in range(6):
            s += abs(Mat[i, j])
        norm = max(norm, s)
    return norm


@njit(cache=True)
def _pivot(Mat, k):
    """Row index and magnitude of the largest |Mat[i, k]| for i ≥ k."""
    p = k
    best = abs(Mat[k, k])
    for i in range(k + 1, 6):
        v = abs(Mat[i, k])
        if v > best:
            best, p = v, i
    return p, best


@njit(cache=True)
def _lu_solve_inplace(Mat, b):
    """Gaussian elimination with partial pivoting; overwrites Mat, leaves the solution in b."""
    n = 6
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(Mat[i, j]))
    if not scale > 0.0:
        return False
    for k in range(n):
        p, best = _pivot(Mat, k)
        if not best > 1e-13 * scale:  # also catches NaN
            return False
        if p != k:
            for j in range(n):
                Mat[k, j], Mat[p, j] = Mat[p, j], Mat[k, j]
            b[k], b[p] = b[p], b[k]
        inv = 1.0 / Mat[k, k]
        for i in range(k + 1, n):
            f = Mat[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    Mat[i, j] -= f * Mat[k, j]
                b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        s = b[k]
        for j in range(k + 1, n):
            s -= Mat[k, j] * b[j]
        b[k] = s / Mat[k, k]
    return True


@njit(cache=True)
def _invert_inplace(Mat, Inv):
    """Gauss–Jordan inverse with partial pivoting (Mat is destroyed). Returns the 1-norm
    condition number ‖Mat‖₁·‖Mat⁻¹‖₁, or inf when singular."""
    n = 6
    norm = _norm1(Mat)
    if not norm > 0.0:
        return np.inf
    for i in range(n):
        for j in range(n):
            Inv[i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        p, best = _pivot(Mat, k)
        if not best > 1e-300:
            return np.inf
        if p != k:
            for j in range(n):
                Mat[k, j], Mat[p, j] = Mat[p, j], Mat[k, j]
                Inv[k, j], Inv[p, j] = Inv[p, j], Inv[k, j]
        inv = 1.0 / Mat[k, k]
        for j in range(n):
            Mat[k, j] *= inv
            Inv[k, j] *= inv
        for i in range(n):
            if i != k:
                f = Mat[i, k]
                if f != 0.0:
                    for j in range(n):
                        Mat[i, j] -= f * Mat[k, j]
                        Inv[i, j] -= f * Inv[k, j]
    cond = norm * _norm1(Inv)
    if not math.isfinite(cond):
        return np.inf
    return cond


@njit(cache=True)
def _solve_copy(Mat, rhs, x, work, transpose):
    """x = Mat⁻¹·rhs (or Matᵀ⁻¹·rhs) via a copy in work[0:42]; Mat, rhs not modified."""
    T = work[0:36].reshape((6, 6))
    b = work[36:42]
    for i in range(6):
        b[i] = rhs[i]
        for j in range(6):
            T[i, j] = Mat[j, i] if transpose else Mat[i, j]
    if not _lu_solve_inplace(T, b):
        return False
    for i in range(6):
        x[i] = b[i]
    return True


@njit(cache=True)
def solve_into(Mat, rhs, x, work):
    """x = Mat⁻¹·rhs for a 6×6 Mat (not modified). False when Mat is singular (x untouched)."""
    return _solve_copy(Mat, rhs, x, work, False)


@njit(cache=True)
def solve_transposed_into(J, rhs, x, work):
    """x = (Jᵀ)⁻¹·rhs (J not modified): leg forces from a generalised force. False when singular."""
    return _solve_copy(J, rhs, x, work, True)


# --- forward kinematics ---------------------------------------------------------------------

@njit(cache=True)
def fk_into(A, B, lengths, guess, length_min_m, length_max_m, tol_m, max_iter, max_cond, pose_out, work):
    """Newton–Raphson forward kinematics (eq. 3); see the module docstring. Returns
    (iterations, residual_m, status)."""
    for i in range(6):
        if not math.isfinite(lengths[i]) or not math.isfinite(guess[i]):
            return 0, np.inf, FK_NONFINITE_INPUT
    for i in range(6):
        if lengths[i] < length_min_m or lengths[i] > length_max_m:
            return 0, np.inf, FK_OUT_OF_STROKE
    lcur = work[0:6]
    units = work[6:24].reshape((3, 6))
    ra = work[24:42].reshape((3, 6))
    J = work[42:78].reshape((6, 6))
    Jinv = work[78:114].reshape((6, 6))
    q = work[114:120]
    r = work[120:126]
    for i in range(6):
        q[i] = guess[i]
    it = 0
    while True:
        ik_into(A, B, q, lcur, units, ra)
        res = 0.0
        for i in range(6):
            r[i] = lengths[i] - lcur[i]
            res = max(res, abs(r[i]))
        if not math.isfinite(res):
            return it, res, FK_DIVERGED
        if res <= tol_m:
            for i in range(6):
                pose_out[i] = q[i]
            return it, res, FK_OK
        if it >= max_iter:
            return it, res, FK_MAX_ITERATIONS
        if res > _DIVERGED_RESIDUAL_M:
            return it, res, FK_DIVERGED
        jacobian_into(units, ra, J)
        cond = _invert_inplace(J, Jinv)
        if not cond <= max_cond:
            return it, res, FK_SINGULAR
        cp = math.cos(q[4])
        if abs(cp) < _MIN_COS_PITCH:
            return it, res, FK_SINGULAR
        # Δ(ċ, ω) = J⁻¹·Δl, then Δq_euler = T(q)⁻¹·Δω: the exact Newton step on Euler angles.
        d0 = d1 = d2 = d3 = d4 = d5 = 0.0
        for j in range(6):
            rj = r[j]
            d0 += Jinv[0, j] * rj
            d1 += Jinv[1, j] * rj
            d2 += Jinv[2, j] * rj
            d3 += Jinv[3, j] * rj
            d4 += Jinv[4, j] * rj
            d5 += Jinv[5, j] * rj
        sp = math.sin(q[4])
        sy, cy = math.sin(q[5]), math.cos(q[5])
        droll = (cy * d3 + sy * d4) / cp
        q[0] += d0
        q[1] += d1
        q[2] += d2
        q[3] += droll
        q[4] += -sy * d3 + cy * d4
        q[5] += d5 + sp * droll
        it += 1


# --- dynamics -------------------------------------------------------------------------------

@njit(cache=True)
def dynamics_into(params, A, B, pose, vel, M_out, h_out, J_out):
    """M* (6, 6), h = V*·Θ̇ − G* (6,) and J (6, 6) at (pose, vel): M*·Θ̇' + h = Jᵀ·F (eq. 8)."""
    g0 = params[P_GRAVITY]
    mp = params[P_MASS]
    mt = params[P_CYL_MASS]
    mu = params[P_ROD_MASS]
    i_leg = params[P_CYL_INERTIA] + params[P_ROD_INERTIA]
    et = params[P_CYL_COM]
    eu = params[P_ROD_COM]
    R = _rot(pose)
    wx, wy, wz = vel[3], vel[4], vel[5]
    vx, vy, vz = vel[0], vel[1], vel[2]

    # Platform: r = R·com; I_w = R·diag(I)·Rᵀ.
    cx, cy, cz = params[P_COM], params[P_COM + 1], params[P_COM + 2]
    rx = R[0] * cx + R[1] * cy + R[2] * cz
    ry = R[3] * cx + R[4] * cy + R[5] * cz
    rz = R[6] * cx + R[7] * cy + R[8] * cz
    d0, d1, d2 = params[P_INERTIA], params[P_INERTIA + 1], params[P_INERTIA + 2]
    i00 = R[0] * R[0] * d0 + R[1] * R[1] * d1 + R[2] * R[2] * d2
    i01 = R[0] * R[3] * d0 + R[1] * R[4] * d1 + R[2] * R[5] * d2
    i02 = R[0] * R[6] * d0 + R[1] * R[7] * d1 + R[2] * R[8] * d2
    i11 = R[3] * R[3] * d0 + R[4] * R[4] * d1 + R[5] * R[5] * d2
    i12 = R[3] * R[6] * d0 + R[4] * R[7] * d1 + R[5] * R[8] * d2
    i22 = R[6] * R[6] * d0 + R[7] * R[7] * d1 + R[8] * R[8] * d2

    # Translational block and the coupling S = Σ m·s (mass moment): top-right block is −[S]×,
    # bottom-left [S]×. Rotational block accumulates Σ m(|s|² I − s sᵀ) + inertias.
    mtot = mp
    Sx, Sy, Sz = mp * rx, mp * ry, mp * rz
    r2 = rx * rx + ry * ry + rz * rz
    q00 = mp * (r2 - rx * rx) + i00
    q11 = mp * (r2 - ry * ry) + i11
    q22 = mp * (r2 - rz * rz) + i22
    q01 = -mp * rx * ry + i01
    q02 = -mp * rx * rz + i02
    q12 = -mp * ry * rz + i12

    # h, platform: f = m(ω×(ω×r) − g); moment r×f + ω×I_w ω.
    ux, uy, uz = _cross(wx, wy, wz, rx, ry, rz)
    ax, ay, az = _cross(wx, wy, wz, ux, uy, uz)
    fx, fy, fz = mp * ax, mp * ay, mp * (az + g0)
    Iwx = i00 * wx + i01 * wy + i02 * wz
    Iwy = i01 * wx + i11 * wy + i12 * wz
    Iwz = i02 * wx + i12 * wy + i22 * wz
    gx, gy, gz = _cross(wx, wy, wz, Iwx, Iwy, Iwz)
    mx, my, mz = _cross(rx, ry, rz, fx, fy, fz)
    h0, h1, h2 = fx, fy, fz
    h3, h4, h5 = mx + gx, my + gy, mz + gz

    for j in range(6):
        for k in range(6):
            M_out[j, k] = 0.0

    leg_mass = mt + mu
    for i in range(6):
        awx, awy, awz, l, nx, ny, nz = _leg(R, A, B, pose, i)
        il = 1.0 / l
        jx, jy, jz = _cross(awx, awy, awz, nx, ny, nz)
        J_out[i, 0], J_out[i, 1], J_out[i, 2] = nx, ny, nz
        J_out[i, 3], J_out[i, 4], J_out[i, 5] = jx, jy, jz
        if leg_mass == 0.0 and i_leg == 0.0:
            continue

        # Mass matrix: k·J_aᵀJ_a + (m_u − k)·j jᵀ.
        lr = l - eu
        k = (mt * et * et + mu * lr * lr + i_leg) * il * il
        mtot += k
        Sx += k * awx
        Sy += k * awy
        Sz += k * awz
        a2n = awx * awx + awy * awy + awz * awz
        q00 += k * (a2n - awx * awx)
        q11 += k * (a2n - awy * awy)
        q22 += k * (a2n - awz * awz)
        q01 -= k * awx * awy
        q02 -= k * awx * awz
        q12 -= k * awy * awz
        mu_k = mu - k
        row = (nx, ny, nz, jx, jy, jz)
        for j in range(6):
            rj = mu_k * row[j]
            for kk in range(j, 6):
                M_out[j, kk] += rj * row[kk]

        # Velocity products with Θ̇' = 0.
        ox, oy, oz = _cross(wx, wy, wz, awx, awy, awz)
        vax, vay, vaz = vx + ox, vy + oy, vz + oz
        aax, aay, aaz = _cross(wx, wy, wz, ox, oy, oz)
        ld = nx * vax + ny * vay + nz * vaz
        ndx, ndy, ndz = (vax - ld * nx) * il, (vay - ld * ny) * il, (vaz - ld * nz) * il
        ldd = nx * aax + ny * aay + nz * aaz + l * (ndx * ndx + ndy * ndy + ndz * ndz)
        nddx = (aax - ldd * nx - 2.0 * ld * ndx) * il
        nddy = (aay - ldd * ny - 2.0 * ld * ndy) * il
        nddz = (aaz - ldd * nz - 2.0 * ld * ndz) * il
        # m·(a_cm − g) of cylinder and rod
        ftx, fty, ftz = mt * et * nddx, mt * et * nddy, mt * (et * nddz + g0)
        fux = mu * (ldd * nx + 2.0 * ld * ndx + lr * nddx)
        fuy = mu * (ldd * ny + 2.0 * ld * ndy + lr * nddy)
        fuz = mu * (ldd * nz + 2.0 * ld * ndz + lr * nddz + g0)
        # map back to the upper joint: P_tᵀ = (e_t/l)(I − nnᵀ), P_uᵀ = nnᵀ + ((l−e_u)/l)(I − nnᵀ)
        nft = nx * ftx + ny * fty + nz * ftz
        nfu = nx * fux + ny * fuy + nz * fuz
        ct = et * il
        cu = lr * il
        pax = ct * (ftx - nft * nx) + nfu * nx + cu * (fux - nfu * nx)
        pay = ct * (fty - nft * ny) + nfu * ny + cu * (fuy - nfu * ny)
        paz = ct * (ftz - nft * nz) + nfu * nz + cu * (fuz - nfu * nz)
        # rotation: ([n]×/l)ᵀ·I·ẇ = I (ẇ × n)/l with ẇ = n × n̈
        wdx, wdy, wdz = _cross(nx, ny, nz, nddx, nddy, nddz)
        cwx, cwy, cwz = _cross(wdx, wdy, wdz, nx, ny, nz)
        s = i_leg * il
        pax += s * cwx
        pay += s * cwy
        paz += s * cwz
        tx, ty, tz = _cross(awx, awy, awz, pax, pay, paz)
        h0 += pax
        h1 += pay
        h2 += paz
        h3 += tx
        h4 += ty
        h5 += tz

    M_out[0, 0] += mtot
    M_out[1, 1] += mtot
    M_out[2, 2] += mtot
    # top-right −[S]×
    M_out[0, 4] += Sz
    M_out[0, 5] -= Sy
    M_out[1, 3] -= Sz
    M_out[1, 5] += Sx
    M_out[2, 3] += Sy
    M_out[2, 4] -= Sx
    M_out[3, 3] += q00
    M_out[4, 4] += q11
    M_out[5, 5] += q22
    M_out[3, 4] += q01
    M_out[3, 5] += q02
    M_out[4, 5] += q12
    for j in range(6):
        for kk in range(j + 1, 6):
            M_out[kk, j] = M_out[j, kk]
    h_out[0], h_out[1], h_out[2] = h0, h1, h2
    h_out[3], h_out[4], h_out[5] = h3, h4, h5


@njit(cache=True)
def generalized_gravity_into(params, A, B, pose, G_out, J_out):
    """G* (6,): the generalised gravity force of the 13 bodies (N; N·m about the platform
    origin), and J. Eq. 8's G*, with the platform's weight moment r × m·g included."""
    g0 = params[P_GRAVITY]
    mp = params[P_MASS]
    mt = params[P_CYL_MASS]
    mu = params[P_ROD_MASS]
    et = params[P_CYL_COM]
    eu = params[P_ROD_COM]
    R = _rot(pose)
    cx, cy, cz = params[P_COM], params[P_COM + 1], params[P_COM + 2]
    rx = R[0] * cx + R[1] * cy + R[2] * cz
    ry = R[3] * cx + R[4] * cy + R[5] * cz
    # weight (0, 0, −m g): force, and moment r × weight = (−ry·m g, rx·m g, 0)
    w = mp * g0
    G0, G1, G2, G3, G4, G5 = 0.0, 0.0, -w, -ry * w, rx * w, 0.0
    for i in range(6):
        awx, awy, awz, l, nx, ny, nz = _leg(R, A, B, pose, i)
        il = 1.0 / l
        jx, jy, jz = _cross(awx, awy, awz, nx, ny, nz)
        J_out[i, 0], J_out[i, 1], J_out[i, 2] = nx, ny, nz
        J_out[i, 3], J_out[i, 4], J_out[i, 5] = jx, jy, jz
        # P_tᵀ m_t g + P_uᵀ m_u g with g = −g0·z
        ct = et * il
        cu = (l - eu) * il
        fz_t = -mt * g0
        fz_u = -mu * g0
        px = ct * (-nz * fz_t * nx) + nz * fz_u * nx + cu * (-nz * fz_u * nx)
        py = ct * (-nz * fz_t * ny) + nz * fz_u * ny + cu * (-nz * fz_u * ny)
        pz = ct * (fz_t - nz * fz_t * nz) + nz * fz_u * nz + cu * (fz_u - nz * fz_u * nz)
        tx, ty, tz = _cross(awx, awy, awz, px, py, pz)
        G0 += px
        G1 += py
        G2 += pz
        G3 += tx
        G4 += ty
        G5 += tz
    G_out[0], G_out[1], G_out[2] = G0, G1, G2
    G_out[3], G_out[4], G_out[5] = G3, G4, G5


@njit(cache=True)
def gravity_forces_into(params, A, B, pose, forces, work):
    """F = −(Jᵀ)⁻¹·G* (N, positive pushing): holds the pose at rest, legs included."""
    J = work[42:78].reshape((6, 6))
    G = work[78:84]
    generalized_gravity_into(params, A, B, pose, G, J)
    for i in range(6):
        G[i] = -G[i]
    return solve_transposed_into(J, G, forces, work)


@njit(cache=True)
def inverse_dynamics_into(params, A, B, pose, vel, acc, forces, work):
    """F = (Jᵀ)⁻¹·(M*·acc + V*·vel − G*) in N (eq. 8 solved for the actuator forces)."""
    M = work[42:78].reshape((6, 6))
    J = work[78:114].reshape((6, 6))
    h = work[114:120]
    dynamics_into(params, A, B, pose, vel, M, h, J)
    for i in range(6):
        s = h[i]
        for j in range(6):
            s += M[i, j] * acc[j]
        h[i] = s
    return solve_transposed_into(J, h, forces, work)


@njit(cache=True)
def forward_dynamics_into(params, A, B, pose, vel, forces, acc_out, work):
    """acc = M*⁻¹·(Jᵀ·F − h): the acceleration (c̈, ω̇) under actuator forces F (N)."""
    M = work[42:78].reshape((6, 6))
    J = work[78:114].reshape((6, 6))
    h = work[114:120]
    dynamics_into(params, A, B, pose, vel, M, h, J)
    for j in range(6):
        s = -h[j]
        for i in range(6):
            s += J[i, j] * forces[i]
        h[j] = s
    return solve_into(M, h, acc_out, work)


@njit(cache=True)
def energies(params, A, B, pose, vel):
    """(kinetic, potential) energy in J of the 13 bodies, each from its own velocity and height
    (potential zero at z = 0 of the base frame)."""
    g0 = params[P_GRAVITY]
    mp = params[P_MASS]
    mt = params[P_CYL_MASS]
    mu = params[P_ROD_MASS]
    i_leg = params[P_CYL_INERTIA] + params[P_ROD_INERTIA]
    et = params[P_CYL_COM]
    eu = params[P_ROD_COM]
    R = _rot(pose)
    wx, wy, wz = vel[3], vel[4], vel[5]
    cx, cy, cz = params[P_COM], params[P_COM + 1], params[P_COM + 2]
    rx = R[0] * cx + R[1] * cy + R[2] * cz
    ry = R[3] * cx + R[4] * cy + R[5] * cz
    rz = R[6] * cx + R[7] * cy + R[8] * cz
    ox, oy, oz = _cross(wx, wy, wz, rx, ry, rz)
    vcx, vcy, vcz = vel[0] + ox, vel[1] + oy, vel[2] + oz
    # ω·I_w·ω = Σ d_k (column k of R · ω)²
    b0 = R[0] * wx + R[3] * wy + R[6] * wz
    b1 = R[1] * wx + R[4] * wy + R[7] * wz
    b2 = R[2] * wx + R[5] * wy + R[8] * wz
    kin = 0.5 * mp * (vcx * vcx + vcy * vcy + vcz * vcz)
    kin += 0.5 * (params[P_INERTIA] * b0 * b0 + params[P_INERTIA + 1] * b1 * b1 + params[P_INERTIA + 2] * b2 * b2)
    pot = mp * g0 * (pose[2] + rz)
    for i in range(6):
        awx, awy, awz, l, nx, ny, nz = _leg(R, A, B, pose, i)
        px, py, pz = _cross(wx, wy, wz, awx, awy, awz)
        vax, vay, vaz = vel[0] + px, vel[1] + py, vel[2] + pz
        ld = nx * vax + ny * vay + nz * vaz
        ndx, ndy, ndz = (vax - ld * nx) / l, (vay - ld * ny) / l, (vaz - ld * nz) / l
        nd2 = ndx * ndx + ndy * ndy + ndz * ndz
        lr = l - eu
        # cylinder: e_t ṅ; rod: l̇ n + (l − e_u) ṅ (ṅ ⊥ n); leg rotation |n × ṅ| = |ṅ|
        kin += 0.5 * mt * et * et * nd2
        kin += 0.5 * mu * (ld * ld + lr * lr * nd2)
        kin += 0.5 * i_leg * nd2
        pot += mt * g0 * (B[2, i] + et * nz) + mu * g0 * (B[2, i] + lr * nz)
    return kin, pot


def warm_up() -> float:
    """Compile (or load from the numba cache) every kernel with the argument types the 1 kHz paths
    use. Call before reporting ready; returns the seconds it took."""
    import time

    t0 = time.perf_counter()
    a = np.zeros((3, 6))
    b = np.zeros((3, 6))
    for i in range(6):  # any non-degenerate layout will do
        ang = i * math.pi / 3
        a[0, i], a[1, i] = 0.5 * math.cos(ang + 0.3), 0.5 * math.sin(ang + 0.3)
        b[0, i], b[1, i], b[2, i] = math.cos(ang), math.sin(ang), -1.5
    params = np.zeros(N_PARAMS)
    params[P_GRAVITY], params[P_MASS] = 9.81, 1.0
    params[P_INERTIA:P_INERTIA + 3] = 1.0
    pose, vel, out6 = np.zeros(6), np.zeros(6), np.zeros(6)
    m66, j66, u36, r36, R = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((3, 6)), np.zeros((3, 6)), np.zeros((3, 3))
    work = new_work()
    rotation_into(pose, R)
    ik_into(a, b, pose, out6, u36, r36)
    jacobian_into(u36, r36, j66)
    euler_rates_into(pose, vel[3:], out6[:3])
    omega_into(pose, vel[3:], out6[:3])
    lengths = np.empty(6)
    ik_into(a, b, pose, lengths, u36, r36)
    fk_into(a, b, lengths, pose, 0.0, 10.0, 1e-10, 10, 1e9, out6, work)
    dynamics_into(params, a, b, pose, vel, m66, out6, j66)
    generalized_gravity_into(params, a, b, pose, out6, j66)
    gravity_forces_into(params, a, b, pose, out6, work)
    inverse_dynamics_into(params, a, b, pose, vel, vel, out6, work)
    forward_dynamics_into(params, a, b, pose, vel, vel, out6, work)
    solve_into(m66 + np.eye(6), vel, out6, work)
    solve_transposed_into(m66 + np.eye(6), vel, out6, work)
    energies(params, a, b, pose, vel)
    return time.perf_counter() - t0
