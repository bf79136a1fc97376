"""Compiled (numba) per-cycle arithmetic of the controllers: one call per 1 ms cycle, no allocation.

Both kernels write every term of the cycle into ``terms`` (N_TERMS, 6), so that the telemetry
reads exactly what produced the output. Rows (all mA unless marked):

====  ============================================================================
P     k_p·e through the flow gain
D     k_d·ė through the flow gain (PDGC: ė = l̇_des − l̇, plus the dynamic pressure feedback
      −K_pf·(p_L − low-pass(p_L)); PID: −k_d·l̇, on the measurement)
I     integral (PID only; 0 for PDGC)
GRAV  PDGC: the current whose flow feeds the leakage under the modelled load, (K_c + C_te)·F/A,
      plus the compressibility flow (V_t/4E)·d(F/A)/dt when inverse dynamics is on (eq. 20)
VEL   PDGC: velocity compensation, the current whose flow is A·l̇_des (eq. 20's A·s·L)
BIAS  the calibrated valve null
TOTAL the sum before saturation
OUT   the output: TOTAL clipped to ± rated current, then noise-shaped to the D/A grid (if on)
FORCE N: the modelled actuator force F (gravity or full inverse dynamics) (PDGC)
ERR   m: e = l_des − l
LDES  m: desired leg lengths, IK of the reference (eq. 1)
LVEL  m/s: filtered measured leg velocity
====  ============================================================================

Valve model of the inverse servo system (eq. 9 and 20, rated-flow form): a load flow q needs
the current i = q / (K_N·√(Δp_v/Δp_N)), K_N = Q_N/i_N the flow per mA at the rated drop Δp_N,
and Δp_v = p_s − p_r − sign(q)·p_L the drop across the metering lands, floored at
``MIN_DROP_FRACTION``·(p_s − p_r) so that a load pressure near supply cannot divide by zero.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rtctl.model import kernels as mk

__all__ = ["N_TERMS", "TERM_NAMES", "N_STATE", "MIN_DROP_FRACTION", "pdgc_step", "pid_step", "shape_output",
           "pressure_feedback_flow",
           "PDGC_PARAMS", "PID_PARAMS", "current_for_flow_ma"]

T_P, T_D, T_I, T_GRAV, T_VEL, T_BIAS, T_TOTAL, T_OUT, T_FORCE, T_ERR, T_LDES, T_LVEL = range(12)
N_TERMS = 12
TERM_NAMES = ("p_ma", "d_ma", "i_ma", "gravity_ma", "velocity_ma", "bias_ma", "total_ma", "output_ma",
              "force_n", "error_m", "desired_lengths_m", "leg_velocity_m_s")

MIN_DROP_FRACTION = 0.05

# Layout of the PDGC parameter vector (built by rtctl.control.pdgc).
PDGC_PARAMS = ("kp", "kd", "area", "leakage", "capacitance", "flow_per_ma", "rated_drop", "supply_drop",
               "rated_ma", "vel_ff", "leak_comp", "inv_dyn", "payload_est", "viscous", "lpf_hz",
               "payload_tau_s", "payload_speed_mps", "lmin", "lmax", "fk_tol", "fk_maxit", "fk_maxcond",
               "mass_kg", "ixx", "iyy", "izz", "dac_lsb_ma", "pf_gain", "pf_hz",
               "fric_ff", "coulomb_n", "fric_v_mps", "null_mode", "null_tau_s", "null_max_ma",
               "null_rate_ma_per_s", "null_speed_mps")
#: control.pdgc.null_estimation as the kernel's number
NULL_MODES = ("off", "warn", "correct")
# Layout of the PID parameter vector (built by rtctl.control.pid).
PID_PARAMS = ("kp", "ki", "kd", "area", "flow_per_ma_fixed", "rated_ma", "lpf_hz", "i_limit_ma", "dac_lsb_ma",
              "pf_gain", "pf_hz")

# State vector: [0] cycles run, [1] last time, [2] payload factor, [3] last F/A valid,
# [4] payload fits so far, [6:12] last measured lengths, [12:18] last F/A (Pa), [18:24] integral (PID, mA),
# [24:30] FK pose (warm start), [30:36] D/A noise-shaping carry (mA), [36:42] low-passed
# measured load pressure (Pa, for the dynamic pressure feedback), [42:48] online null correction
# applied (mA), [48:54] low-passed position-term current while slow (mA): the null estimate's rest,
# [54:60] the last compressibility flow (m³/s), held over a repeated sample
N_STATE = 60
S_QCOMP = 54
S_N, S_T, S_PAYLOAD, S_FA_VALID, S_PAYLOAD_SEEN = 0, 1, 2, 3, 4
S_L, S_FA, S_INT, S_POSE, S_CARRY, S_PLP, S_NULL_CORR, S_NULL_LP = 6, 12, 18, 24, 30, 36, 42, 48


@njit(cache=True)
def pressure_feedback_flow(state, i, p_meas, dt, gain, corner_hz):
    """Dynamic pressure feedback flow −K_pf·(p_L − low-pass(p_L)) of leg i, m³/s.

    Damps the oil-column resonance like a larger K_c would, but high-passed at ``corner_hz`` so
    that it leaves the static load (and so the steady state) alone.
    """
    if gain <= 0.0:
        return 0.0
    if state[S_N] < 1.0:
        state[S_PLP + i] = p_meas
    elif dt > 0.0:
        state[S_PLP + i] += (1.0 - math.exp(-2.0 * math.pi * corner_hz * dt)) * (p_meas - state[S_PLP + i])
    return -gain * (p_meas - state[S_PLP + i])


@njit(cache=True)
def shape_output(terms, state, rated_ma, lsb_ma):
    """Saturate TOTAL at ± rated into OUT, then (lsb_ma > 0) first-order noise shaping for the D/A.

    A 12-bit D/A over ± 40 mA steps by 0.0195 mA, about 0.35 mm/s of leg velocity: a plain
    rounding leaves the position loop a dead band of ~lsb/k_p. Error diffusion rounds to the D/A
    grid and carries the rounding error to the next cycle, so the mean current over a few cycles
    is the wanted one; the valve (120 Hz) and the oil column filter the 1 kHz alternation.
    """
    for i in range(6):
        want = min(max(terms[T_TOTAL, i], -rated_ma), rated_ma)
        if lsb_ma > 0.0:
            v = want + state[S_CARRY + i]
            q = math.floor(v / lsb_ma + 0.5) * lsb_ma
            q = min(max(q, -rated_ma), rated_ma)
            c = v - q
            state[S_CARRY + i] = min(max(c, -lsb_ma), lsb_ma)
            terms[T_OUT, i] = q
        else:
            terms[T_OUT, i] = want


@njit(cache=True)
def current_for_flow_ma(q, p_load, flow_per_ma, rated_drop, supply_drop):
    """mA per (m³/s) at this flow direction and load pressure: 1 / (K_N·√(Δp_v/Δp_N))."""
    drop = supply_drop - p_load if q >= 0.0 else supply_drop + p_load
    floor = MIN_DROP_FRACTION * supply_drop
    if drop < floor:
        drop = floor
    return 1.0 / (flow_per_ma * math.sqrt(drop / rated_drop))


@njit(cache=True)
def _desired(A, B, ref_pose, ref_vel, ldes, ldot_des, units, ra, J):
    mk.ik_into(A, B, ref_pose, ldes, units, ra)
    mk.jacobian_into(units, ra, J)
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += J[i, j] * ref_vel[j]
        ldot_des[i] = s


@njit(cache=True)
def _estimate_null(state, terms, ldot_des, dt, mode, tau_s, max_ma, rate_ma_per_s, speed_mps):
    """Online valve-null estimate while ENGAGED (beyond the paper), the flow balance the
    calibration uses at rest: while every leg is slow (the desired leg speed under ``speed_mps``),
    the position term's current is what the model's null and leakage leave
    unexplained. It is low-passed over ``tau_s`` into S_NULL_LP; with ``mode`` 2 (correct) that
    estimate is integrated into the applied correction S_NULL_CORR at most ``rate_ma_per_s`` and
    clamped to ± ``max_ma``, so a wrong estimate can move the platform by at most the steady error of
    ``max_ma`` (k_p folds it back). The estimate is S_NULL_CORR + S_NULL_LP (mA)."""
    # gated on the reference alone: the measured leg velocity's noise (a 12 µm A/D step is 12 mm/s
    # in one cycle) would stop the estimate at random; the estimate is slow and bounded anyway
    slow = True
    for i in range(6):
        if abs(ldot_des[i]) >= speed_mps:
            slow = False
    if not slow:
        return
    a = dt / (tau_s + dt)
    step_max = rate_ma_per_s * dt
    for i in range(6):
        state[S_NULL_LP + i] += a * (terms[T_P, i] - state[S_NULL_LP + i])
        if mode > 1.5:
            step = min(max(a * state[S_NULL_LP + i], -step_max), step_max)
            state[S_NULL_CORR + i] = min(max(state[S_NULL_CORR + i] + step, -max_ma), max_ma)


@njit(cache=True)
def _leg_velocity(state, lengths, dt, lpf_hz, terms):
    """First-order filtered difference of the measured lengths (m/s) into terms[T_LVEL].

    ``dt`` is the time between the samples (their own times, not the loop's): a repeated sample
    (``dt`` = 0: no fresh frame this cycle) keeps the estimate, and the next fresh one spans the
    whole gap. Differencing a repeated sample on the loop's period would read 0 then twice the
    speed, a velocity noise the D term turns into valve chatter at every late frame."""
    if state[S_N] < 1.0:
        for i in range(6):
            terms[T_LVEL, i] = 0.0
    elif dt <= 0.0:
        return
    else:
        alpha = 1.0 - math.exp(-2.0 * math.pi * lpf_hz * dt)
        for i in range(6):
            raw = (lengths[i] - state[S_L + i]) / dt
            terms[T_LVEL, i] += alpha * (raw - terms[T_LVEL, i])
    for i in range(6):
        state[S_L + i] = lengths[i]


@njit(cache=True)
def pdgc_step(P, A, B, params, params_legs, params_unit, state, null_ma, leak, t_s, lengths, p_meas, have_p,
              ref_pose, ref_vel, ref_acc, terms, work, fk_work, pose_given):
    """One PDGC cycle (eq. 20–22). Returns the FK status (model kernels' FK_* codes).

    ``pose_given``: the caller has already put FK(``lengths``) in ``state[S_POSE:]`` (the executive
    solves it every cycle); else it is solved here, warm-started from the last solution.

    ``leak`` (6,): per-leg C_te + K_c in m³/(s·Pa) (the calibrated values, or the nominal one).

    ``P``: PDGC_PARAMS values; ``params``: mass properties used (payload factor applied);
    ``params_legs``/``params_unit``: legs alone / platform of 1 kg alone, for payload estimation.
    """
    dt = t_s - state[S_T] if state[S_N] >= 1.0 else 0.0
    kp, kd, area, cap = P[0], P[1], P[2], P[4]
    flow_per_ma, rated_drop, supply_drop, rated_ma = P[5], P[6], P[7], P[8]
    ldes = terms[T_LDES]
    ldot_des = work[0:6]
    units = work[6:24].reshape((3, 6))
    ra = work[24:42].reshape((3, 6))
    J = work[42:78].reshape((6, 6))
    force = terms[T_FORCE]
    _desired(A, B, ref_pose, ref_vel, ldes, ldot_des, units, ra, J)
    _leg_velocity(state, lengths, dt, P[14], terms)
    # Θ from FK of the measured lengths, warm-started from the last solution (eq. 21's G*(Θ)).
    pose = state[S_POSE:S_POSE + 6]
    if pose_given:
        status = mk.FK_OK
    else:
        it, res, status = mk.fk_into(A, B, lengths, pose, P[17], P[18], P[19], int(P[20]), P[21], pose, fk_work)
    # payload factor from the load pressures while slow (beyond the paper)
    if P[12] > 0.5 and have_p and status == mk.FK_OK:
        speed = 0.0
        for i in range(6):
            speed = max(speed, abs(ldot_des[i]), abs(terms[T_LVEL, i]))
        if speed < P[16]:
            f_legs = work[78:84]
            f_unit = work[84:90]
            ok1 = mk.gravity_forces_into(params_legs, A, B, pose, f_legs, fk_work)
            ok2 = mk.gravity_forces_into(params_unit, A, B, pose, f_unit, fk_work)
            if ok1 and ok2:
                num = 0.0
                den = 0.0
                for i in range(6):
                    num += f_unit[i] * (area * p_meas[i] - f_legs[i])
                    den += f_unit[i] * f_unit[i]
                if den > 0.0:
                    # least-squares platform mass from A·p_L = F_legs + m·F_unit; as a factor
                    target = (num / den) / P[22]
                    # averaged in over τ from the nominal mass. Not the first fit as it is: the first
                    # slow cycles after a reset are the start of ENGAGE, from a platform parked on its
                    # blocked valves, static friction holding an unknown share of its weight (6 %
                    # light on the default rig, 10 % heavy at +12 % payload); kept, they stayed in
                    # the feed-forward for seconds (+0.26 dB on the 2 Hz sway sine)
                    n = state[S_PAYLOAD_SEEN] + 1.0
                    a = dt / (P[15] + dt)
                    state[S_PAYLOAD] += a * (min(max(target, 0.5), 2.0) - state[S_PAYLOAD])
                    state[S_PAYLOAD_SEEN] = n
                    params[mk.P_MASS] = state[S_PAYLOAD] * P[22]
                    for k in range(3):
                        params[mk.P_INERTIA + k] = state[S_PAYLOAD] * P[23 + k]
    # modelled actuator force: gravity at Θ (the paper), or the full inverse dynamics
    if P[11] > 0.5:
        ok = mk.inverse_dynamics_into(params, A, B, pose, ref_vel, ref_acc, force, fk_work)
        for i in range(6):
            force[i] += P[13] * ldot_des[i]
    else:
        ok = mk.gravity_forces_into(params, A, B, pose, force, fk_work)
    if not ok:
        for i in range(6):
            force[i] = 0.0
    if P[29] > 0.5:
        # Coulomb friction of the nominal model along the desired leg velocity (eq. 12-15), smoothed
        # over fric_v so that a reversal is a ramp of the force, not a step of the pressure
        for i in range(6):
            force[i] += P[30] * math.tanh(ldot_des[i] / P[31])
    for i in range(6):
        e = ldes[i] - lengths[i]
        terms[T_ERR, i] = e
        fa = force[i] / area
        q_p = area * kp * e
        q_d = area * kd * (ldot_des[i] - terms[T_LVEL, i])
        if have_p:
            # on the pressure the model does not explain, so that it never fights the feed-forward
            q_d += pressure_feedback_flow(state, i, p_meas[i] - fa, dt, P[27], P[28])
        q_vel = area * ldot_des[i] if P[9] > 0.5 else 0.0
        q_grav = leak[i] * fa if P[10] > 0.5 else 0.0
        if P[11] > 0.5 and state[S_FA_VALID] > 0.5:
            if dt > 0.0:
                state[S_QCOMP + i] = cap * (fa - state[S_FA + i]) / dt
            q_grav += state[S_QCOMP + i]   # a repeated sample (dt = 0): the rate of the last one
        if dt > 0.0 or state[S_FA_VALID] < 0.5:
            state[S_FA + i] = fa   # differenced on fresh samples only, over the whole gap
        q = q_p + q_d + q_vel + q_grav
        # the valve drop from the measured load pressure when there is one: it is what the
        # metering lands see, inertial and friction loads included; else the modelled F/A
        p_load = p_meas[i] if have_p else fa
        g = current_for_flow_ma(q, p_load, flow_per_ma, rated_drop, supply_drop)
        terms[T_P, i] = q_p * g
        terms[T_D, i] = q_d * g
        terms[T_I, i] = 0.0
        terms[T_GRAV, i] = q_grav * g
        terms[T_VEL, i] = q_vel * g
        bias = null_ma[i] + state[S_NULL_CORR + i]
        terms[T_BIAS, i] = bias
        terms[T_TOTAL, i] = q * g + bias
    if P[32] > 0.5 and dt > 0.0:
        _estimate_null(state, terms, ldot_des, dt, P[32], P[33], P[34], P[35], P[36])
    shape_output(terms, state, rated_ma, P[26])
    state[S_FA_VALID] = 1.0
    state[S_N] += 1.0
    state[S_T] = t_s
    return status


@njit(cache=True)
def pid_step(P, A, B, state, null_ma, t_s, lengths, p_meas, have_p, ref_pose, ref_vel, terms, work):
    """One cycle of the classical joint-space PID (no model): fixed linear flow gain.

    Integral with anti-windup: clamped to ± i_limit and frozen while the output is saturated in
    the direction the error would push it. Derivative on the measured leg velocity, filtered.
    """
    dt = t_s - state[S_T] if state[S_N] >= 1.0 else 0.0
    kp, ki, kd, area, k0, rated_ma, lpf_hz, i_lim = P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7]
    ldes = terms[T_LDES]
    ldot_des = work[0:6]
    units = work[6:24].reshape((3, 6))
    ra = work[24:42].reshape((3, 6))
    J = work[42:78].reshape((6, 6))
    _desired(A, B, ref_pose, ref_vel, ldes, ldot_des, units, ra, J)
    _leg_velocity(state, lengths, dt, lpf_hz, terms)
    g = 1.0 / k0
    for i in range(6):
        e = ldes[i] - lengths[i]
        terms[T_ERR, i] = e
        p_ma = area * kp * e * g
        q_d = -area * kd * terms[T_LVEL, i]
        if have_p:
            q_d += pressure_feedback_flow(state, i, p_meas[i], dt, P[9], P[10])
        d_ma = q_d * g
        integ = state[S_INT + i]
        trial = integ + area * ki * e * dt * g
        trial = min(max(trial, -i_lim), i_lim)
        total = p_ma + d_ma + trial + null_ma[i]
        if (total > rated_ma and e > 0.0) or (total < -rated_ma and e < 0.0):
            trial = integ  # freeze: integrating would only deepen the saturation
            total = p_ma + d_ma + trial + null_ma[i]
        state[S_INT + i] = trial
        terms[T_P, i] = p_ma
        terms[T_D, i] = d_ma
        terms[T_I, i] = trial
        terms[T_GRAV, i] = 0.0
        terms[T_VEL, i] = 0.0
        terms[T_BIAS, i] = null_ma[i]
        terms[T_FORCE, i] = 0.0
        terms[T_TOTAL, i] = total
    shape_output(terms, state, rated_ma, P[8])
    state[S_N] += 1.0
    state[S_T] = t_s
    return 0
