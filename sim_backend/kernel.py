"""The plant's compiled sub-step loop: one numba call per ``HydraulicPlant.step()``.

State vector ``y`` (N_STATE,):

====== ===================================================================
0:6    pose (surge, sway, heave m; roll, pitch, yaw rad)
6:12   velocity (ċ m/s, ω rad/s, base frame)
12:18  load pressures p_L, Pa
18:24  spool positions x_v (normalised, ±1 at ± rated current)
24:30  spool velocities, 1/s
30     ∫ Σ p_L·q_L dt          hydraulic energy delivered by the valves, J
31     ∫ Σ f_friction·l̇ dt     friction dissipation, J
32     ∫ Σ (C_te·p_L² + p_L·q_ext/2) dt   leakage dissipation, J
33     ∫ (Σ f_end_stop·l̇ + τ_rot·ω) dt   work of the end stops and the rotation stop, J
34     ∫ Σ q_supply dt         oil the servovalves drew from the supply, m³ (the power unit's draw)
====== ===================================================================

``hp`` (6, N_HP): per-leg hydraulic parameters (columns H_*); ``gp`` (N_GP,): global ones (G_*).
``dyn``, ``A``, ``B``: the rigid-body model of :mod:`rtctl.model.kernels` (true payload).

Integration: classical RK4 at a fixed sub-step h = dt / ceil(dt / substep_s), with the D/A
command held over the whole step (zero-order hold). The stiffest dynamics at the defaults are
the spool (|λ| = 2π·120 Hz ≈ 750 s⁻¹), the end-stop cushion (≈ 300 s⁻¹) and the friction slope
near v = 0 (1.7·10³ s⁻¹, the fastest eigenvalue of the plant linearised at rest); with the
default h = 0.5 ms, |λ|·h ≤ 0.9, inside RK4's stability limit (2.78) with a wide margin.
Beyond ``sim.rotation_stop_rad`` of rotation from pose 0 (the angle of the axis-angle form of R,
so tilt and yaw alike), a cushioned moment about the rotation axis stands in for the joints'
angle limits, so that a runaway cannot turn the platform through a singularity while every leg
is still inside its stroke (this geometry admits tilts of ~70° within the stroke).
After each sub-step the spool is clamped to its stops (±1, outward velocity removed) and a stuck
spool is held where it stuck.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rtctl.model.kernels import dynamics_into, euler_rates_into, ik_into, jacobian_into, rotation_into

from .hydraulics import end_stop_force, friction_force, spool_acceleration, valve_flow
from .sensors import dac_quantise_ma

__all__ = ["N_STATE", "N_HP", "N_GP", "new_scratch", "rhs_into", "step_into", "legs_into",
           "legs_kinematics_into"]

# state layout
S_POSE, S_VEL, S_P, S_X, S_XD, S_E = 0, 6, 12, 18, 24, 30
E_IN, E_FRICTION, E_LEAK, E_STOP = 30, 31, 32, 33
S_QS = 34
N_STATE = 35

# per-leg hydraulic parameters
H_AREA = 0          # piston area A, m²
H_STIFF = 1         # 4E/V_t, Pa/m³
H_CTE = 2           # total leakage C_te, m³/(s·Pa)
H_VISC = 3          # viscous friction, N·s/m
H_COUL = 4          # Coulomb friction, N
H_BREAK = 5         # breakaway friction, N
H_QN = 6            # rated flow, m³/s
H_DPN = 7           # rated valve drop, Pa
H_WN = 8            # spool natural frequency, rad/s
H_ZETA = 9          # spool damping ratio
H_IRATED = 10       # rated current, mA
H_BIAS = 11         # null bias: the current of zero flow, mA
H_LEAK_EXT = 12     # external leak from the extending chamber, m³/(s·Pa)
H_STUCK = 13        # 1.0: spool stuck at H_STUCK_POS
H_STUCK_POS = 14
H_LMIN = 15         # stroke, m
H_LMAX = 16
H_KSTOP = 17        # end-stop stiffness, N/m
H_CSTOP = 18        # end-stop damping, N·s/m
H_KC = 19           # valve flow-pressure coefficient K_c (internal valve leakage), m³/(s·Pa)
H_DESC = 20         # descent flow regulator across the piston (open while the manifold blocks), m³/s
H_DKNEE = 21        # its knee pressure, Pa
N_HP = 22

# global parameters
G_PS = 0            # supply pressure, Pa (a supply-loss fault lowers it)
G_PR = 1            # return pressure, Pa
G_DAC_BITS = 2
G_ROT = 3           # rotation stop: rotation angle from pose 0 where it starts, rad
G_KROT = 4          # its stiffness, N·m/rad
G_CROT = 5          # its damping, N·m·s/rad
G_BLOCK = 6         # blocking manifold: 1 open (the valves reach the cylinders), 0 blocked (descent orifices)
N_GP = 7

# scratch layout (one flat array, see new_scratch)
_W_MODEL = 0        # 0:192 reserved for the model kernels' work
_W_U = 192          # 192:198 normalised valve command
_W_LEN = 198        # leg lengths
_W_LDOT = 204       # leg velocities
_W_F = 210          # leg forces
_W_H = 216          # h = V*·Θ̇ − G*
_W_RHS = 222        # Jᵀ·F − h
_W_ACC = 228        # Θ̈
_W_M = 234          # 234:270 M*
_W_J = 270          # 270:306 J
_W_UNITS = 306      # 306:324
_W_RA = 324         # 324:342
_W_R = 342          # 342:351 rotation matrix
_W_L = 351          # 351:387 Cholesky factor of M*
_W_K = 387          # 4 RK4 slopes, 4·N_STATE
_W_Y = _W_K + 4 * N_STATE
SCRATCH_SIZE = _W_Y + N_STATE


def new_scratch() -> np.ndarray:
    """Preallocated scratch for :func:`step_into` / :func:`rhs_into` (one per plant)."""
    return np.zeros(SCRATCH_SIZE)


@njit(cache=True)
def rhs_into(y, u, hp, gp, dyn, A, B, w, dy):
    """dy = f(y) for the normalised valve commands u (6,); see the module docstring. Also leaves
    leg lengths, leg velocities and leg forces in the scratch ``w``."""
    pose = y[S_POSE:S_POSE + 6]
    vel = y[S_VEL:S_VEL + 6]
    lengths = w[_W_LEN:_W_LEN + 6]
    ldot = w[_W_LDOT:_W_LDOT + 6]
    force = w[_W_F:_W_F + 6]
    hvec = w[_W_H:_W_H + 6]
    rhs = w[_W_RHS:_W_RHS + 6]
    acc = w[_W_ACC:_W_ACC + 6]
    M = w[_W_M:_W_M + 36].reshape((6, 6))
    J = w[_W_J:_W_J + 36].reshape((6, 6))
    units = w[_W_UNITS:_W_UNITS + 18].reshape((3, 6))
    ra = w[_W_RA:_W_RA + 18].reshape((3, 6))
    ik_into(A, B, pose, lengths, units, ra)
    dynamics_into(dyn, A, B, pose, vel, M, hvec, J)
    ps = gp[G_PS]
    pr = gp[G_PR]
    p_in = 0.0
    p_fric = 0.0
    p_leak = 0.0
    p_stop = 0.0
    q_sup = 0.0
    blk = gp[G_BLOCK]
    for i in range(6):
        v = 0.0
        for j in range(6):
            v += J[i, j] * vel[j]
        ldot[i] = v
        p = y[S_P + i]
        x = y[S_X + i]
        area = hp[i, H_AREA]
        qv = blk * valve_flow(x, p, ps, pr, hp[i, H_QN], hp[i, H_DPN])
        q = qv - blk * hp[i, H_KC] * p
        if blk < 1.0 and p > 0.0:
            # the manifold blocks the valve: the leg's descent regulator lets the loaded (cap-side)
            # chamber down to tank; one way, so that a leg pulled in tension stays blocked
            q -= (1.0 - blk) * hp[i, H_DESC] * p / math.sqrt(p * p + hp[i, H_DKNEE] * hp[i, H_DKNEE])
        q_sup += qv if x >= 0.0 else -qv
        ff = friction_force(v, hp[i, H_VISC], hp[i, H_COUL], hp[i, H_BREAK])
        fs = end_stop_force(lengths[i], v, hp[i, H_LMIN], hp[i, H_LMAX], hp[i, H_KSTOP], hp[i, H_CSTOP])
        # external leak from the extending chamber, at (p_s + p_r + p_L)/2, to tank
        p1 = blk * 0.5 * (ps + pr + p) + (1.0 - blk) * (p if p > 0.0 else 0.0)   # blocked: no supply behind it
        q_ext = hp[i, H_LEAK_EXT] * p1 if p1 > 0.0 else 0.0
        leak = hp[i, H_CTE] * p + 0.5 * q_ext
        dy[S_P + i] = hp[i, H_STIFF] * (q - area * v - leak)
        force[i] = area * p - ff + fs
        if hp[i, H_STUCK] != 0.0:
            dy[S_X + i] = 0.0
            dy[S_XD + i] = 0.0
        else:
            xd = y[S_XD + i]
            dy[S_X + i] = xd
            dy[S_XD + i] = spool_acceleration(x, xd, u[i], hp[i, H_WN], hp[i, H_ZETA])
        p_in += p * q
        p_fric += ff * v
        p_leak += p * leak
        p_stop += fs * v
    for j in range(6):
        s = -hvec[j]
        for i in range(6):
            s += J[i, j] * force[i]
        rhs[j] = s
    p_stop += _rotation_stop_into(pose, vel, gp, w, rhs)
    if not _spd_solve(M, rhs, acc, w[_W_L:_W_L + 36].reshape((6, 6))):
        for j in range(6):
            acc[j] = np.nan  # not positive definite: let the caller see it, never hide it
    for j in range(3):
        dy[S_POSE + j] = vel[j]
    euler_rates_into(pose, vel[3:6], dy[S_POSE + 3:S_POSE + 6])
    for j in range(6):
        dy[S_VEL + j] = acc[j]
    dy[E_IN] = p_in
    dy[E_FRICTION] = p_fric
    dy[E_LEAK] = p_leak
    dy[E_STOP] = p_stop
    dy[S_QS] = q_sup


@njit(cache=True)
def _spd_solve(M, b, x, L):
    """x = M⁻¹·b for a symmetric positive definite 6×6 M by Cholesky (L: scratch). M* is SPD, and
    this is about twice as fast as the general pivoting LU of the model kernels; False when M is
    not positive definite."""
    for j in range(6):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, 6):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    for i in range(6):
        t = b[i]
        for k in range(i):
            t -= L[i, k] * x[k]
        x[i] = t / L[i, i]
    for i in range(5, -1, -1):
        t = x[i]
        for k in range(i + 1, 6):
            t -= L[k, i] * x[k]
        x[i] = t / L[i, i]
    return True


@njit(cache=True)
def rotation_stop(pose, gp, R):
    """(rotation angle of the platform from pose 0 in rad, penetration beyond the rotation stop in
    rad, unit rotation axis (3-tuple, base frame)). R: (3, 3) scratch."""
    rotation_into(pose, R)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    c = 1.0 if c > 1.0 else (-1.0 if c < -1.0 else c)
    angle = math.acos(c)
    ux, uy, uz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s = math.sqrt(ux * ux + uy * uy + uz * uz)
    if s > 1e-12:
        ux /= s
        uy /= s
        uz /= s
    else:
        ux, uy, uz = 0.0, 0.0, 1.0
    pen = angle - gp[G_ROT]
    return angle, pen if pen > 0.0 else 0.0, (ux, uy, uz)


@njit(cache=True)
def _rotation_stop_into(pose, vel, gp, w, rhs):
    """Add the cushioned rotation stop's moment to rhs[3:6]; returns its power τ·ω (W)."""
    R = w[_W_R:_W_R + 9].reshape((3, 3))
    _, pen, u = rotation_stop(pose, gp, R)
    if pen <= 0.0:
        return 0.0
    wu = vel[3] * u[0] + vel[4] * u[1] + vel[5] * u[2]   # d(angle)/dt = ω·u
    mag = gp[G_KROT] * pen + gp[G_CROT] * wu
    if mag <= 0.0:
        return 0.0  # a cushion pushes back, never pulls
    rhs[3] -= mag * u[0]
    rhs[4] -= mag * u[1]
    rhs[5] -= mag * u[2]
    return -mag * wu


@njit(cache=True)
def _clamp_spools(y, hp):
    for i in range(6):
        if hp[i, H_STUCK] != 0.0:
            y[S_X + i] = hp[i, H_STUCK_POS]
            y[S_XD + i] = 0.0
            continue
        x = y[S_X + i]
        if x > 1.0:
            y[S_X + i] = 1.0
            if y[S_XD + i] > 0.0:
                y[S_XD + i] = 0.0
        elif x < -1.0:
            y[S_X + i] = -1.0
            if y[S_XD + i] < 0.0:
                y[S_XD + i] = 0.0


@njit(cache=True)
def step_into(y, currents_ma, command_ma, hp, gp, dyn, A, B, dt_s, n_sub, w, legs):
    """Advance ``y`` by dt_s in n_sub RK4 sub-steps, holding the D/A output of ``currents_ma``.

    ``command_ma`` receives the quantised currents, ``legs`` (2, 6) the leg lengths (m) and leg
    velocities (m/s) at the end of the step. Returns 0, or i + 1 when currents_ma[i] is
    not finite (nothing advanced), or −1 when the state became non-finite (the state is kept
    as it was before the failing sub-step).
    """
    u = w[_W_U:_W_U + 6]
    bits = int(gp[G_DAC_BITS])
    for i in range(6):
        c = currents_ma[i]
        if not math.isfinite(c):
            return i + 1
    for i in range(6):
        c = dac_quantise_ma(currents_ma[i], hp[i, H_IRATED], bits)
        command_ma[i] = c
        u[i] = (c - hp[i, H_BIAS]) / hp[i, H_IRATED]
    h = dt_s / n_sub
    k1 = w[_W_K:_W_K + N_STATE]
    k2 = w[_W_K + N_STATE:_W_K + 2 * N_STATE]
    k3 = w[_W_K + 2 * N_STATE:_W_K + 3 * N_STATE]
    k4 = w[_W_K + 3 * N_STATE:_W_K + 4 * N_STATE]
    yt = w[_W_Y:_W_Y + N_STATE]
    for _ in range(n_sub):
        rhs_into(y, u, hp, gp, dyn, A, B, w, k1)
        for j in range(N_STATE):
            yt[j] = y[j] + 0.5 * h * k1[j]
        rhs_into(yt, u, hp, gp, dyn, A, B, w, k2)
        for j in range(N_STATE):
            yt[j] = y[j] + 0.5 * h * k2[j]
        rhs_into(yt, u, hp, gp, dyn, A, B, w, k3)
        for j in range(N_STATE):
            yt[j] = y[j] + h * k3[j]
        rhs_into(yt, u, hp, gp, dyn, A, B, w, k4)
        ok = True
        for j in range(N_STATE):
            yt[j] = y[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            if not math.isfinite(yt[j]):
                ok = False
        if not ok:
            return -1
        for j in range(N_STATE):
            y[j] = yt[j]
        _clamp_spools(y, hp)
    legs_kinematics_into(y, A, B, w, legs)
    return 0


@njit(cache=True)
def legs_kinematics_into(y, A, B, w, legs):
    """legs[0] = leg lengths (m), legs[1] = leg velocities (m/s) at state y."""
    units = w[_W_UNITS:_W_UNITS + 18].reshape((3, 6))
    ra = w[_W_RA:_W_RA + 18].reshape((3, 6))
    J = w[_W_J:_W_J + 36].reshape((6, 6))
    ik_into(A, B, y[S_POSE:S_POSE + 6], legs[0], units, ra)
    jacobian_into(units, ra, J)
    for i in range(6):
        v = 0.0
        for j in range(6):
            v += J[i, j] * y[S_VEL + j]
        legs[1, i] = v


@njit(cache=True)
def legs_into(y, hp, gp, dyn, A, B, w, lengths_out, ldot_out, force_out):
    """Leg lengths (m), velocities (m/s) and net leg forces (N) at state y (a full evaluation of
    the equations: for the truth, not the fast path)."""
    dy = w[_W_K:_W_K + N_STATE]
    u = w[_W_U:_W_U + 6]
    for i in range(6):
        u[i] = 0.0
    rhs_into(y, u, hp, gp, dyn, A, B, w, dy)
    for i in range(6):
        lengths_out[i] = w[_W_LEN + i]
        ldot_out[i] = w[_W_LDOT + i]
        force_out[i] = w[_W_F + i]
