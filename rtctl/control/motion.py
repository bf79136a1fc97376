"""The pose-space motion generator: whatever a setpoint source asks for, motion the rig can make.

Between every setpoint source (host stream, playback, script, jog) and the executive's limiters,
:class:`MotionGenerator` turns the source's pose target of each cycle into a jerk-, acceleration-
and velocity-limited motion, re-planned online with `ruckig <https://ruckig.com>`_ (the community
edition: time-optimal, jerk-limited, six DOF). A target that needs more than the rig can do is
slowed, never refused:

- **Knots.** Each time the source's target changes it is a knot: its position, and its velocity and
  acceleration estimated from the previous knots (:meth:`MotionGenerator.feed`). A smooth source
  sampled every cycle is followed exactly (the plan reaches each knot in one cycle); a knot whose
  implied velocity or acceleration is beyond the bounds (a step, a teleport) is taken as a jump:
  the generator goes there and stops, time-synchronised across the six DOF on the straight line in
  pose space (ruckig's phase synchronisation), without overshoot.
- **Bounds from the valves** (:func:`valve_leg_speeds`): the leg speed a servovalve delivers at the
  leg's present load pressure, by the orifice law
  ``v = margin · Q_N · √((p_s − p_r ∓ p_L) / Δp_N) / A_p`` (− extending, + retracting; the
  valve's rated drop Δp_N is the drop over the whole valve), mapped to pose space through the
  Jacobian at the present pose along the direction of the motion (:func:`path_scale`): the
  nominal per-axis bounds are scaled down together until no leg needs more than its valve gives,
  and no leg more than its acceleration bound.
- **Envelope** (:func:`envelope_fraction`): a target with a leg outside the soft stroke, or an axis
  outside its pose limit, is brought back to the reachable pose nearest to it along the straight
  line from the present pose, and counted (``envelope_limited``).

Pure: arrays in, arrays out; ``dt`` is fixed at construction (the executive's period), there is no
clock. Units: m, rad (roll, pitch, yaw), their first to third time derivatives; Pa; m³/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig, RuckigError, Synchronization

from rtctl.jit import bound
from rtctl.model import kernels as mk

__all__ = ["MotionBounds", "MotionGenerator", "valve_leg_speeds", "path_scale", "envelope_fraction"]

#: A knot later than this after the one before (s) starts from rest: a source at 30 Hz or faster
#: gives one every 33 ms, a dropped datagram or two included.
PAUSE_S = 0.1
#: The legs are asked for at most this share of safety.leg_velocity_max_mps (the leg limiter's).
LEG_SHARE = 0.9
#: The generator's envelope keeps the legs this much further inside than the leg limiter's soft
#: stroke: the extrapolation between knots may carry a pose a little past its knot (m).
ENVELOPE_MARGIN_M = 0.01
#: A knot whose velocity is more than this many times an axis's bound is a jump (a step, a teleport).
JUMP_RATIO = 2.0
#: A knot further than this many seconds at the nominal velocity from the generator is caught up
#: with at its position (its own velocity left out until the generator is near it).
FAR_S = 0.05
#: The valve and leg scaling never takes the bounds below this share of the nominal ones.
MIN_SCALE = 0.05
#: A knot closer than this to the last one (every axis, m or rad) is the same target: no re-plan.
SAME_TARGET = 1e-12


@njit(cache=True)
def valve_leg_speeds(load_pressures_pa: np.ndarray, supply_pa: float, return_pa: float, rated_flow_m3ps: float,
                     rated_drop_pa: float, area_m2: float, margin: float, v_ext: np.ndarray,
                     v_ret: np.ndarray, cap_mps: float = math.inf) -> None:
    """The leg speed (m/s) each valve delivers at its load pressure ``p_L`` (Pa), extending into
    ``v_ext`` and retracting into ``v_ret``: the orifice law at full opening, times ``margin``
    (the share of the valve kept for the position loop's own corrections), at most ``cap_mps``."""
    q = margin * rated_flow_m3ps / area_m2
    for i in range(load_pressures_pa.shape[0]):
        p = load_pressures_pa[i]
        v_ext[i] = min(q * math.sqrt(max(supply_pa - return_pa - p, 0.0) / rated_drop_pa), cap_mps)
        v_ret[i] = min(q * math.sqrt(max(supply_pa - return_pa + p, 0.0) / rated_drop_pa), cap_mps)


@njit(cache=True)
def _leg_rates(A: np.ndarray, B: np.ndarray, pose: np.ndarray, rates: np.ndarray, lengths: np.ndarray,
               units: np.ndarray, ra: np.ndarray, J: np.ndarray, omega: np.ndarray, out: np.ndarray) -> None:
    """Leg rates ``out`` = J(pose)·(ċ, T(pose)·q̇) for pose rates ``rates`` (IK at ``pose`` into the
    scratch arrays)."""
    mk.ik_into(A, B, pose, lengths, units, ra)
    mk.jacobian_into(units, ra, J)
    mk.omega_into(pose, rates[3:6], omega)
    for i in range(6):
        out[i] = J[i, 0] * rates[0] + J[i, 1] * rates[1] + J[i, 2] * rates[2] + \
            J[i, 3] * omega[0] + J[i, 4] * omega[1] + J[i, 5] * omega[2]


@njit(cache=True)
def leg_rates(A: np.ndarray, B: np.ndarray, pose: np.ndarray, rates: np.ndarray, scratch: np.ndarray,
              out: np.ndarray) -> None:
    """Leg rates ``out`` (m/s) of the pose rates ``rates`` at ``pose``; ``scratch``: (SCRATCH,)."""
    _leg_rates(A, B, pose, rates, scratch[0:6], scratch[6:24].reshape((3, 6)), scratch[24:42].reshape((3, 6)),
               scratch[48:84].reshape((6, 6)), scratch[42:45], out)


@njit(cache=True)
def path_scale(A: np.ndarray, B: np.ndarray, pose: np.ndarray, direction: np.ndarray, v_nom: np.ndarray,
               a_nom: np.ndarray, v_ext: np.ndarray, v_ret: np.ndarray, a_leg: float,
               scratch: np.ndarray) -> tuple[float, float]:
    """The factors (k_v, k_a) ≤ 1 by which the nominal per-axis bounds ``v_nom``, ``a_nom`` must
    shrink so that a straight-line motion along ``direction`` (pose space) at those bounds needs no
    leg faster than ``v_ext`` (extending) / ``v_ret`` (retracting, m/s) or accelerating faster than
    ``a_leg`` (m/s²). On that line the motion is limited by the axis that reaches its bound first:
    pose rate σ·d with σ = min_j v_nom_j / |d_j| (the same for a). ``scratch``: (SCRATCH,) floats.
    Returns (1, 1) for a zero direction."""
    sv = math.inf
    sa = math.inf
    for j in range(6):
        d = abs(direction[j])
        if d > 0.0:
            sv = min(sv, v_nom[j] / d)
            sa = min(sa, a_nom[j] / d)
    if sv == math.inf:
        return 1.0, 1.0
    rates = scratch[84:90]
    leg_rates(A, B, pose, direction, scratch, rates)
    kv = 1.0
    ka = 1.0
    for i in range(6):
        r = rates[i]
        if r > 0.0:
            kv = min(kv, v_ext[i] / (r * sv))
        elif r < 0.0:
            kv = min(kv, v_ret[i] / (-r * sv))
        if r != 0.0:
            ka = min(ka, a_leg / (abs(r) * sa))
    return kv, ka


@njit(cache=True)
def box_scale(A: np.ndarray, B: np.ndarray, pose: np.ndarray, v_box: np.ndarray, v_leg: np.ndarray,
              scratch: np.ndarray) -> float:
    """The factor k ≤ 1 by which the per-axis velocity box ``v_box`` (pose rates) must shrink so that
    no velocity inside it, in any direction, needs a leg faster than ``v_leg`` (m/s): leg i's worst
    case is Σ_j |M_ij|·v_box_j with M = J(pose)·diag(I, T(pose)). For motion that is not a straight
    line (a moving target caught up with). ``scratch``: (SCRATCH,) floats."""
    lengths = scratch[0:6]
    units = scratch[6:24].reshape((3, 6))
    ra = scratch[24:42].reshape((3, 6))
    J = scratch[48:84].reshape((6, 6))
    e = scratch[84:87]
    omega = scratch[87:90]
    worst = scratch[102:108]
    mk.ik_into(A, B, pose, lengths, units, ra)   # once: the columns of M from J and T(pose)
    mk.jacobian_into(units, ra, J)
    for i in range(6):
        worst[i] = abs(J[i, 0]) * v_box[0] + abs(J[i, 1]) * v_box[1] + abs(J[i, 2]) * v_box[2]
    for c in range(3):
        e[0] = 0.0
        e[1] = 0.0
        e[2] = 0.0
        e[c] = 1.0
        mk.omega_into(pose, e, omega)            # column c of T: ω of a unit rate of angle c
        for i in range(6):
            m = J[i, 3] * omega[0] + J[i, 4] * omega[1] + J[i, 5] * omega[2]
            worst[i] += abs(m) * v_box[3 + c]
    k = 1.0
    for i in range(6):
        if worst[i] > 0.0:
            k = min(k, v_leg[i] / worst[i])
    return k


#: Floats of scratch the kernels above take.
SCRATCH = 108


@njit(cache=True)
def _inside(A: np.ndarray, B: np.ndarray, pose: np.ndarray, lo: float, hi: float, pose_lim: np.ndarray,
            lengths: np.ndarray, units: np.ndarray, ra: np.ndarray) -> bool:
    for j in range(6):
        if abs(pose[j]) > pose_lim[j]:
            return False
    mk.ik_into(A, B, pose, lengths, units, ra)
    for i in range(6):
        if not (lo <= lengths[i] <= hi):
            return False
    return True


@njit(cache=True)
def envelope_fraction(A: np.ndarray, B: np.ndarray, start: np.ndarray, target: np.ndarray, lo: float, hi: float,
                      pose_lim: np.ndarray, scratch: np.ndarray) -> float:
    """The largest λ ∈ [0, 1] (to 1e-6) with ``start + λ·(target − start)`` inside the envelope (every
    leg in [lo, hi] m, every axis within ±``pose_lim``); 1 when the target is inside, 0 when the
    start is not (and the target is not either). The envelope is not convex in general, so this is
    the first exit along the line (bisection between the last inside and the first outside of 16
    samples)."""
    lengths = scratch[0:6]
    units = scratch[6:24].reshape((3, 6))
    ra = scratch[24:42].reshape((3, 6))
    p = scratch[90:96]
    if _inside(A, B, target, lo, hi, pose_lim, lengths, units, ra):
        return 1.0
    if not _inside(A, B, start, lo, hi, pose_lim, lengths, units, ra):
        return 0.0   # both outside: stay (a start outside is brought in by a target inside)
    good = 0.0   # the start, inside
    bad = 1.0    # the target, outside
    for k in range(1, _ENVELOPE_SAMPLES):
        lam = k / _ENVELOPE_SAMPLES
        if not _inside_along(A, B, start, target, lam, lo, hi, pose_lim, p, lengths, units, ra):
            bad = lam
            break
        good = lam
    for _ in range(20):
        mid = 0.5 * (good + bad)
        if _inside_along(A, B, start, target, mid, lo, hi, pose_lim, p, lengths, units, ra):
            good = mid
        else:
            bad = mid
    return good


#: envelope_fraction samples the line this many times before it bisects.
_ENVELOPE_SAMPLES = 16


@njit(cache=True)
def _inside_along(A: np.ndarray, B: np.ndarray, start: np.ndarray, target: np.ndarray, lam: float, lo: float,
                  hi: float, pose_lim: np.ndarray, p: np.ndarray, lengths: np.ndarray, units: np.ndarray,
                  ra: np.ndarray) -> bool:
    """``_inside`` of the pose ``start + lam·(target − start)`` (written into ``p``)."""
    for j in range(6):
        p[j] = start[j] + lam * (target[j] - start[j])
    return _inside(A, B, p, lo, hi, pose_lim, lengths, units, ra)


@dataclass(frozen=True)
class MotionBounds:
    """What the generator may ask of the rig. Per axis (surge, sway, heave, roll, pitch, yaw):
    ``v_nom`` (m/s, rad/s), ``a_nom`` (m/s², rad/s²), ``j_nom`` (m/s³, rad/s³); per leg:
    ``leg_acceleration_mps2`` and ``leg_velocity_cap_mps``; the valves (orifice law): ``supply_pa``, ``return_pa``,
    ``rated_flow_m3ps``, ``rated_drop_pa``, ``piston_area_m2``, ``valve_margin`` (0–1]; the envelope:
    legs in [``leg_min_m``, ``leg_max_m``], axes within ±``pose_limit``; a move from rest of at most
    ``short_move_m_rad`` (largest axis, m or rad) gets up to ``short_move_jerk_factor`` × the jerk."""

    v_nom: np.ndarray
    a_nom: np.ndarray
    j_nom: np.ndarray
    leg_acceleration_mps2: float
    supply_pa: float
    return_pa: float
    rated_flow_m3ps: float
    rated_drop_pa: float
    piston_area_m2: float
    valve_margin: float
    leg_min_m: float
    leg_max_m: float
    pose_limit: np.ndarray
    leg_velocity_cap_mps: float = math.inf
    short_move_jerk_factor: float = 1.0
    short_move_m_rad: float = 0.0

    @classmethod
    def from_config(cls, config) -> "MotionBounds":
        """The bounds of ``control.motion`` with the rig's valves, stroke and pose limits."""
        m, h, v, g, sf = config.control.motion, config.hydraulics, config.valve, config.geometry, config.safety
        margin = max(config.control.limits.stroke_margin_m, sf.soft_stroke_margin_m)
        return cls(
            v_nom=np.array([m.linear_velocity_mps] * 3 + [m.angular_velocity_radps] * 3),
            a_nom=np.array([m.linear_acceleration_mps2] * 3 + [m.angular_acceleration_radps2] * 3),
            j_nom=np.array([m.linear_jerk_mps3] * 3 + [m.angular_jerk_radps3] * 3),
            leg_acceleration_mps2=m.leg_acceleration_mps2, supply_pa=h.supply_pressure_pa,
            return_pa=h.return_pressure_pa, rated_flow_m3ps=v.rated_flow_m3ps, rated_drop_pa=v.rated_drop_pa,
            piston_area_m2=h.piston_area_m2, valve_margin=m.valve_margin,
            leg_min_m=g.length_min_m + margin + ENVELOPE_MARGIN_M, leg_max_m=g.length_max_m - margin - ENVELOPE_MARGIN_M,
            pose_limit=np.array(sf.pose_limit_m_rad, dtype=float),
            # the leg limiter downstream must pass the legs unchanged (the Jacobian changes along a
            # plan, made once at its start: a tenth to spare)
            leg_velocity_cap_mps=LEG_SHARE * sf.leg_velocity_max_mps,
            short_move_jerk_factor=m.short_move_jerk_factor, short_move_m_rad=m.short_move_m_rad)


# --- the generator's packed state (numba kernels below; the class is the Python face) ----------

#: Rows of the state ``st`` (N_ST, 6).
(S_X, S_V, S_A, S_KP, S_KV, S_KA, S_RAW, S_RAWV, S_VMAX, S_AMAX, S_VNOM, S_ANOM, S_JNOM, S_PLIM, S_VEXT, S_VRET,
 S_DIR, S_PROBE, S_TGT,
 S_RP, S_RV, S_RA, S_RVMAX, S_RAMAX, S_RJMAX, S_TMP_V, S_TMP_A, S_LR, S_REXT, S_RRET) = range(30)
N_ST = 30
#: Entries of the scalars ``sc``.
(T, KNOT_T, PERIOD, FRESH, MODE, N_ENV, N_JUMP, N_PLAN, N_ERR, KVS, KAS, LIMITED, TAU, IN_RUN, SPAN) = range(15)
N_SC = 15
#: Entries of the parameters ``prm``.
(P_DT, P_SUPPLY, P_RETURN, P_QN, P_DPN, P_AREA, P_MARGIN, P_ALEG, P_LMIN, P_LMAX, P_PAUSE, P_VCAP, P_SHORT_JF,
 P_SHORT_D) = range(14)
N_PRM = 14
#: Modes: at rest on the target; on the extrapolated target (no plan); a ruckig plan; a stop.
REST, FOLLOW, PLAN, STOP = 0, 1, 2, 3
#: Codes of the kernels: nothing for ruckig; load a plan (time-, phase-synchronised); stop first.
LOAD_NONE, LOAD_TIME, LOAD_PHASE, LOAD_STOP = 0, 1, 2, 3


@njit(cache=True)
def _extrapolate(st: np.ndarray, sc: np.ndarray, t: float) -> None:
    """st[S_TGT] = p̂(t): the last knot carried on at its velocity and acceleration (≤ two periods)."""
    tau = min(t - sc[KNOT_T], 2.0 * sc[PERIOD])
    sc[TAU] = tau
    for j in range(6):
        st[S_TGT, j] = st[S_KP, j] + st[S_KV, j] * tau + 0.5 * st[S_KA, j] * tau * tau


@njit(cache=True)
def _load_relative(st: np.ndarray, sc: np.ndarray, prm: np.ndarray, jump: bool) -> int:
    """Fill the relative state (RP, RV, RA) to p̂ at the generator's time and its bounds; a plan of
    it to zero follows. From rest to a target at rest, the bounds are in proportion to the
    displacement, so that every axis runs the same normalised profile (the straight line); a short
    such move (its largest axis within ``prm[P_SHORT_D]``, m or rad) has its jerk raised by
    ``min(prm[P_SHORT_JF], P_SHORT_D / displacement)``: from rest the valves' flow builds the load
    pressure, none of it is spent on piston speed, and a short move never comes near the speeds of
    a long one (docs/motion.md, "Short steps")."""
    _extrapolate(st, sc, sc[T])
    tau = sc[TAU]
    period = sc[PERIOD]
    rest = True
    moved = False
    for j in range(6):
        vt = st[S_KV, j] + st[S_KA, j] * tau
        st[S_RP, j] = st[S_X, j] - st[S_TGT, j]
        st[S_RV, j] = st[S_V, j] - vt
        st[S_RA, j] = st[S_A, j] - st[S_KA, j]
        # the relative motion gets what p̂ leaves of each axis's bound (VMAX, AMAX: already what it
        # leaves of the valves and of the leg acceleration)
        reach = abs(st[S_KV, j]) + abs(st[S_KA, j]) * 2.0 * period
        st[S_RVMAX, j] = max(min(st[S_VMAX, j], st[S_VNOM, j] - reach), MIN_SCALE * st[S_VMAX, j])
        st[S_RAMAX, j] = max(min(st[S_AMAX, j], st[S_ANOM, j] - abs(st[S_KA, j])), MIN_SCALE * st[S_AMAX, j])
        st[S_RJMAX, j] = st[S_JNOM, j]
        if vt != 0.0 or st[S_KA, j] != 0.0 or abs(st[S_V, j]) > 1e-9 or abs(st[S_A, j]) > 1e-9:
            rest = False
        if st[S_RP, j] != 0.0:
            moved = True
    if rest and moved:
        sv = math.inf
        sa = math.inf
        sj = math.inf
        for j in range(6):
            d = abs(st[S_RP, j])
            if d > 0.0:
                sv = min(sv, st[S_RVMAX, j] / d)
                sa = min(sa, st[S_RAMAX, j] / d)
                sj = min(sj, st[S_RJMAX, j] / d)
        dmax = 0.0
        for j in range(6):
            dmax = max(dmax, abs(st[S_RP, j]))
        if dmax > 0.0:
            sj *= min(prm[P_SHORT_JF], max(1.0, prm[P_SHORT_D] / dmax))
        for j in range(6):
            d = abs(st[S_RP, j])
            st[S_RVMAX, j] = max(sv * d, 1e-9 * st[S_RVMAX, j])
            st[S_RAMAX, j] = max(sa * d, 1e-9 * st[S_RAMAX, j])
            st[S_RJMAX, j] = max(sj * d, 1e-9 * st[S_RJMAX, j])
    sc[MODE] = PLAN
    sc[N_PLAN] += 1
    return LOAD_PHASE if jump else LOAD_TIME


@njit(cache=True)
def mg_feed(st: np.ndarray, sc: np.ndarray, prm: np.ndarray, A: np.ndarray, B: np.ndarray, target: np.ndarray,
            pressures: np.ndarray, now: float, scratch: np.ndarray, force_jump: bool) -> int:
    """A source's target for the cycle at ``now`` (s): nothing when it did not change; else a knot
    (see :meth:`MotionGenerator.feed`). ``force_jump``: plan ``target`` as a jump whatever it is
    (the jump a stop was made for). Returns a LOAD_* code."""
    same = not force_jump
    for j in range(6):
        if abs(target[j] - st[S_RAW, j]) > SAME_TARGET:
            same = False
    if same:
        sc[IN_RUN] = 0.0
        return LOAD_NONE
    dt = prm[P_DT]
    # a knot at each call since the last one: a source sampled at the loop's own times (a script,
    # or a stream as fast as the loop), whose time between knots is exact even when the loop
    # skipped periods; a stream's knots arrive on its host's clock, quantised by the loop
    in_run = sc[IN_RUN] != 0.0
    sc[IN_RUN] = 1.0
    elapsed = max(now - sc[KNOT_T], dt)
    on_time = elapsed <= prm[P_PAUSE] and not force_jump
    if not on_time and not force_jump:
        # after a pause: a source sampled every cycle that held still and now moves on by a step
        # its bounds allow in one cycle has resumed (a script's hold, then its next move); only a
        # larger step is a jump
        resumed = True
        for j in range(6):
            if abs(target[j] - st[S_RAW, j]) > st[S_VNOM, j] * dt:
                resumed = False
        if resumed:
            on_time = True
            elapsed = dt
            sc[PERIOD] = dt
            sc[FRESH] = 0.0
            sc[SPAN] = 0.0
            for j in range(6):
                st[S_RAWV, j] = 0.0
    # a stream's dropped knots: the interval is whole periods, and the period is smoothed per knot
    # (an interval with a dropped one in it would otherwise stretch the period of the knots after it)
    knots = max(1.0, round(elapsed / sc[PERIOD]))
    if on_time and sc[FRESH] != 0.0:   # the first interval of a stream is its period's first estimate
        sc[PERIOD] = elapsed
    elif on_time:
        sc[PERIOD] = 0.7 * sc[PERIOD] + 0.3 * elapsed / knots
    if not force_jump:
        sc[FRESH] = 0.0 if on_time else 1.0
    period = sc[PERIOD]
    span = elapsed if in_run else max(1.0, round(elapsed / period)) * period
    vel = st[S_TMP_V]
    acc = st[S_TMP_A]
    # the mean velocities of this span and the last are (span + last span)/2 apart
    between = 0.5 * (span + sc[SPAN]) if sc[SPAN] > 0.0 else span
    sc[SPAN] = span if on_time else 0.0
    for j in range(6):
        if on_time:
            mean_v = (target[j] - st[S_RAW, j]) / span     # the velocity half a span ago
            acc[j] = (mean_v - st[S_RAWV, j]) / between
            vel[j] = mean_v + 0.5 * span * acc[j]       # ... carried on to the knot
        else:
            mean_v = 0.0
            acc[j] = 0.0
            vel[j] = 0.0
        st[S_RAW, j] = target[j]
        st[S_RAWV, j] = mean_v
    sc[KNOT_T] = now
    jump = not on_time
    lam = envelope_fraction(A, B, st[S_X], target, prm[P_LMIN], prm[P_LMAX], st[S_PLIM], scratch)
    sc[LIMITED] = 1.0 if lam < 1.0 else 0.0
    if lam < 1.0:
        sc[N_ENV] += 1
        jump = True
    moved = False
    for j in range(6):
        st[S_KP, j] = st[S_X, j] + lam * (target[j] - st[S_X, j]) if lam < 1.0 else target[j]
        st[S_DIR, j] = st[S_KP, j] - st[S_X, j]
        if st[S_DIR, j] != 0.0:
            moved = True
    if not moved:
        for j in range(6):
            st[S_DIR, j] = vel[j]
    valve_leg_speeds(pressures, prm[P_SUPPLY], prm[P_RETURN], prm[P_QN], prm[P_DPN], prm[P_AREA], prm[P_MARGIN],
                     st[S_VEXT], st[S_VRET], prm[P_VCAP])
    # a knot far beyond the axis bounds (a step, a teleport) is a jump; one a little beyond them, or
    # whose legs would need more than the valves give, is the source moving faster than the rig:
    # it is followed at the speed the rig has (its velocity and acceleration scaled down)
    over = 0.0
    for j in range(6):
        over = max(over, abs(vel[j]) / st[S_VNOM, j])
    if over > JUMP_RATIO:
        jump = True
    # far from the knot (behind a source after a jump, or slower than it): catch up with where it
    # is, not with how it moves; following its velocity would leave the catch-up no valve to spare
    far = False
    if not jump:
        for j in range(6):
            if abs(st[S_KP, j] - st[S_X, j]) > FAR_S * st[S_VNOM, j]:
                far = True
                break
        else:
            far = False
        if far:
            for j in range(6):
                vel[j] = 0.0
                acc[j] = 0.0
    a_left = prm[P_ALEG]
    if not jump:
        lr = st[S_LR]
        leg_rates(A, B, st[S_X], vel, scratch, lr)
        s_v = 1.0 / over if over > 1.0 else 1.0
        for i in range(6):
            r = lr[i] * s_v
            cap = st[S_VEXT, i] if r > 0.0 else st[S_VRET, i]
            if abs(r) > cap:
                s_v *= cap / abs(r)
        leg_rates(A, B, st[S_X], acc, scratch, lr)
        s_a = 1.0
        for i in range(6):
            if abs(lr[i]) * s_v > 0.5 * prm[P_ALEG]:
                s_a = min(s_a, 0.5 * prm[P_ALEG] / (abs(lr[i]) * s_v))
        for j in range(6):
            vel[j] *= s_v
            acc[j] *= s_v * s_a
        if s_v == 1.0 and s_a == 1.0 and not far and _lands(st, vel, acc, dt):
            # a knot the rig can follow as it is, landed on within the jerk bound: no plan, and
            # no bounds needed (the common case of a smooth source)
            sc[MODE] = FOLLOW
            return LOAD_NONE
        # what the knot's own motion leaves of each valve's speed (and of the leg acceleration)
        leg_rates(A, B, st[S_X], vel, scratch, lr)
        a_used = 0.0
        for i in range(6):
            st[S_REXT, i] = max(st[S_VEXT, i] - abs(lr[i]), MIN_SCALE * st[S_VEXT, i])
            st[S_RRET, i] = max(st[S_VRET, i] - abs(lr[i]), MIN_SCALE * st[S_VRET, i])
        leg_rates(A, B, st[S_X], acc, scratch, lr)
        for i in range(6):
            a_used = max(a_used, abs(lr[i]))
        a_left = max(prm[P_ALEG] - a_used, MIN_SCALE * prm[P_ALEG])
    else:
        for i in range(6):
            st[S_REXT, i] = st[S_VEXT, i]
            st[S_RRET, i] = st[S_VRET, i]
    kv = 1.0
    ka = 1.0
    for f in range(3):   # the Jacobian changes along the line: its start, middle and end
        frac = 0.5 * f
        for j in range(6):
            st[S_PROBE, j] = st[S_X, j] + frac * st[S_DIR, j]
        kv_f, ka_f = path_scale(A, B, st[S_PROBE], st[S_DIR], st[S_VNOM], st[S_ANOM], st[S_REXT], st[S_RRET],
                                a_left, scratch)
        kv = min(kv, kv_f)
        ka = min(ka, ka_f)
    at_rest = True
    for j in range(6):
        if abs(st[S_V, j]) > 1e-9 or abs(st[S_A, j]) > 1e-9 or (not jump and vel[j] != 0.0):
            at_rest = False
    if not at_rest:
        # not a straight line from rest (a moving target, a turn): the whole velocity box must keep
        # every leg inside what its valve leaves, in whatever direction the plan goes
        for i in range(6):
            st[S_PROBE, i] = min(st[S_REXT, i], st[S_RRET, i])
        kv = min(kv, box_scale(A, B, st[S_X], st[S_VNOM], st[S_PROBE], scratch))
    # never below a twentieth: a load pressure at a rail is a sensor fault (the supervisor's), and
    # ruckig needs bounds above zero
    kv = max(kv, MIN_SCALE)
    ka = max(ka, MIN_SCALE)
    sc[KVS] = kv
    sc[KAS] = ka
    for j in range(6):
        st[S_VMAX, j] = st[S_VNOM, j] * kv
        st[S_AMAX, j] = st[S_ANOM, j] * ka
    if jump:
        if not force_jump:
            sc[N_JUMP] += 1
        moving = False
        for j in range(6):
            st[S_KV, j] = 0.0
            st[S_KA, j] = 0.0
            if abs(st[S_V, j]) > 1e-9 or abs(st[S_A, j]) > 1e-9:
                moving = True
        if moving:
            # a jump in motion: first stop (jerk-limited, no coming back), then go there on the
            # straight line, at the speed a line from rest may have; unless the stop would leave the
            # envelope (the stop distance at the acceleration bound, with a jerk ramp's worth more)
            for j in range(6):
                v = st[S_V, j]
                a_b = st[S_ANOM, j]
                st[S_PROBE, j] = st[S_X, j] + v * abs(v) / (2.0 * a_b) + v * a_b / st[S_JNOM, j]
            if _inside(A, B, st[S_PROBE], prm[P_LMIN], prm[P_LMAX], st[S_PLIM], scratch[0:6],
                       scratch[6:24].reshape((3, 6)), scratch[24:42].reshape((3, 6))):
                return LOAD_STOP
            for i in range(6):   # straight on to the target instead: the whole box within the valves
                st[S_PROBE, i] = min(st[S_VEXT, i], st[S_VRET, i])
            kv = min(kv, box_scale(A, B, st[S_X], st[S_VNOM], st[S_PROBE], scratch))
            for j in range(6):
                st[S_VMAX, j] = st[S_VNOM, j] * kv
            sc[KVS] = kv
        return _load_relative(st, sc, prm, True)
    if _lands(st, vel, acc, dt):
        sc[MODE] = FOLLOW
        return LOAD_NONE
    return _load_relative(st, sc, prm, False)


@njit(cache=True)
def _lands(st: np.ndarray, vel: np.ndarray, acc: np.ndarray, dt: float) -> bool:
    """Set the knot's velocity and acceleration (KV, KA; the acceleration, a second-difference
    estimate, kept to half the bound: the rest is for a catch-up) and tell whether this cycle lands
    on the knot within half the jerk bound each way (a smooth source on target): what the cycle's
    finite differences see then stays inside the bound."""
    land = True
    for j in range(6):
        st[S_KV, j] = vel[j]
        st[S_KA, j] = min(max(acc[j], -0.5 * st[S_ANOM, j]), 0.5 * st[S_ANOM, j])
        jdt = 0.5 * st[S_JNOM, j] * dt
        if not (abs(st[S_KA, j] - st[S_A, j]) <= jdt and abs(st[S_V, j] + st[S_A, j] * dt - st[S_KV, j]) <= jdt * dt and
                abs(st[S_X, j] + (st[S_V, j] + 0.5 * st[S_A, j] * dt) * dt - st[S_KP, j]) <= jdt * dt * dt + 1e-12):
            land = False
    return land


@njit(cache=True)
def mg_before_step(st: np.ndarray, sc: np.ndarray, prm: np.ndarray) -> int:
    """Before a step: a target unchanged for two knot periods has stopped there (the extrapolation
    ends; the generator comes to rest on the last knot as given). Returns a LOAD_* code."""
    if sc[MODE] == REST or sc[MODE] == STOP:
        return LOAD_NONE
    moving = False
    for j in range(6):
        if st[S_KV, j] != 0.0 or st[S_KA, j] != 0.0:
            moving = True
    if moving and sc[T] + prm[P_DT] - sc[KNOT_T] > 2.0 * sc[PERIOD]:
        for j in range(6):
            st[S_KP, j] = st[S_RAW, j]
            st[S_KV, j] = 0.0
            st[S_KA, j] = 0.0
        return _load_relative(st, sc, prm, True)
    return LOAD_NONE


@njit(cache=True)
def mg_follow(st: np.ndarray, sc: np.ndarray, prm: np.ndarray) -> bool:
    """Advance the time one period and p̂; in FOLLOW (or REST) that is the step: True."""
    sc[T] += prm[P_DT]
    if sc[MODE] == REST:
        return True
    _extrapolate(st, sc, sc[T])
    if sc[MODE] != FOLLOW:
        return False
    tau = sc[TAU]
    for j in range(6):
        st[S_X, j] = st[S_TGT, j]
        st[S_V, j] = st[S_KV, j] + st[S_KA, j] * tau
        st[S_A, j] = st[S_KA, j]
    return True


#: mg_advance's code when the step is done (FOLLOW, REST); else a LOAD_* code, then a ruckig step.
ADVANCED = -1


@njit(cache=True)
def mg_advance(st: np.ndarray, sc: np.ndarray, prm: np.ndarray) -> int:
    """One step's kernel work: :func:`mg_before_step`, then :func:`mg_follow`. ADVANCED when that is
    the whole step; else the LOAD_* code of a plan to load before ruckig's step."""
    code = mg_before_step(st, sc, prm)
    if mg_follow(st, sc, prm) and code == LOAD_NONE:
        return ADVANCED
    return code


#: mg_cycle's ``todo`` when the cycle is done in the kernel; else ruckig's share of it (below).
CYCLE_DONE = -2


@njit(cache=True)
def mg_cycle(st: np.ndarray, sc: np.ndarray, prm: np.ndarray, A: np.ndarray, B: np.ndarray, target: np.ndarray,
             fed: bool, pressures: np.ndarray, now: float, scratch: np.ndarray,
             out: np.ndarray) -> tuple[int, int, int]:
    """A cycle's feed (when ``fed``) and steps up to ``now`` in one call, as far as they need no
    ruckig (REST, FOLLOW: the common case), so that a cycle costs one dispatch. Returns
    (feed code, todo, steps left): a feed code other than LOAD_NONE stops before any step (the
    caller dispatches it, then steps); else ``todo`` is CYCLE_DONE, ADVANCED (a STOP step is
    next: the caller steps ``steps left`` more), or the LOAD_* code of a plan step that
    :func:`mg_advance` began (the caller finishes it, then steps ``steps left`` more). A cycle
    done here leaves the generated pose in ``out`` too (``st[S_X]`` itself is fine)."""
    if fed:
        code = mg_feed(st, sc, prm, A, B, target, pressures, now, scratch, False)
        if code != LOAD_NONE:
            return code, CYCLE_DONE, 0
    dt = prm[P_DT]
    n = min(max(int((now - sc[T]) / dt + 0.5), 0), 100)
    for k in range(n):
        if sc[MODE] == STOP:
            return LOAD_NONE, ADVANCED, n - k
        code = mg_advance(st, sc, prm)
        if code != ADVANCED:
            return LOAD_NONE, code, n - k - 1
    for j in range(6):
        out[j] = st[S_X, j]
    return LOAD_NONE, CYCLE_DONE, 0


@njit(cache=True)
def mg_compose(st: np.ndarray, sc: np.ndarray, rel: np.ndarray, finished: bool) -> None:
    """The step of a plan: p̂ plus ruckig's relative state ``rel`` (3, 6); at its end, FOLLOW a
    moving target or REST on it (exactly)."""
    tau = sc[TAU]
    moving = False
    for j in range(6):
        st[S_X, j] = st[S_TGT, j] + rel[0, j]
        st[S_V, j] = st[S_KV, j] + st[S_KA, j] * tau + rel[1, j]
        st[S_A, j] = st[S_KA, j] + rel[2, j]
        if st[S_KV, j] != 0.0 or st[S_KA, j] != 0.0:
            moving = True
    if finished:
        if moving:
            sc[MODE] = FOLLOW
        else:
            sc[MODE] = REST
            for j in range(6):
                st[S_X, j] = st[S_KP, j]
                st[S_V, j] = 0.0
                st[S_A, j] = 0.0


class MotionGenerator:
    """Online six-DOF jerk-limited motion toward the targets of a setpoint source (ruckig).

    ``A``, ``B``: the platform's upper and lower joints (3, 6) for the Jacobian and the envelope;
    ``dt``: the control period (s). Call :meth:`reset` at the pose the motion starts from, then each
    cycle :meth:`feed` (the source's target; a no-op when it did not change) and :meth:`step`
    (advance to the cycle's time). ``x``, ``v``, ``a`` hold the generated pose, rates and their
    derivatives.

    The source's target is extrapolated from its last knot, ``p̂(t) = p + v·τ + a·τ²/2`` (τ since
    the knot, at most two knot periods), and ruckig plans the generator's state *relative* to p̂ to
    zero (bounds: what p̂ leaves of the rig's), so that a moving target is caught up with, not
    aimed at where it was. A knot the generator can land on within the cycle's jerk is followed
    without a plan. The arithmetic is compiled (``mg_*`` kernels on packed arrays); only ruckig's
    own calls are Python. Counters: ``envelope_limited`` (targets brought back into the envelope),
    ``jumps`` (knots taken as a jump), ``replans``, ``errors`` (plans ruckig refused; the generator
    then stops where it is).
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, dt: float, bounds: MotionBounds) -> None:
        self.A = np.ascontiguousarray(A, dtype=float)
        self.B = np.ascontiguousarray(B, dtype=float)
        self.dt = float(dt)
        self.bounds = bounds
        self._otg = Ruckig(6, self.dt)
        self._in = InputParameter(6)
        self._out = OutputParameter(6)
        self.st = np.zeros((N_ST, 6))
        self.sc = np.zeros(N_SC)
        self.prm = np.zeros(N_PRM)
        b = bounds
        self.st[S_VNOM], self.st[S_ANOM], self.st[S_JNOM], self.st[S_PLIM] = b.v_nom, b.a_nom, b.j_nom, b.pose_limit
        self.st[S_VMAX], self.st[S_AMAX] = b.v_nom, b.a_nom
        self.prm[:] = (self.dt, b.supply_pa, b.return_pa, b.rated_flow_m3ps, b.rated_drop_pa, b.piston_area_m2,
                       b.valve_margin, b.leg_acceleration_mps2, b.leg_min_m, b.leg_max_m, PAUSE_S,
                       b.leg_velocity_cap_mps, b.short_move_jerk_factor, b.short_move_m_rad)
        self.x, self.v, self.a = self.st[S_X], self.st[S_V], self.st[S_A]
        self.target = self.st[S_TGT]       # where the source's target is now (p̂, after the envelope)
        self._rel = np.zeros((3, 6))
        self._pending_jump = False       # a stop is running for a jump that follows it
        self._pressures = np.zeros(6)
        self._scratch = np.zeros(SCRATCH)
        # cycle()'s arrays when bound (bind): then its kernel skips the dispatcher's type resolution
        self._bound_target: np.ndarray | None = None
        self._bound_pressures: np.ndarray | None = None
        self._bound_out: np.ndarray | None = None
        self._bound_cycle: Any = mg_cycle
        self.reset(np.zeros(6))

    def reset(self, pose: np.ndarray, t_s: float | None = None) -> None:
        """At rest at ``pose`` at time ``t_s`` (s; default: the generator's own); the target is
        ``pose``."""
        st, sc = self.st, self.sc
        for row in (S_X, S_TGT, S_KP, S_RAW):
            st[row] = pose
        for row in (S_V, S_A, S_KV, S_KA, S_RAWV):
            st[row] = 0.0
        if t_s is not None:
            sc[T] = t_s
        sc[KNOT_T] = sc[T]
        sc[PERIOD] = self.dt
        sc[FRESH] = 1.0
        sc[IN_RUN] = 0.0
        sc[SPAN] = 0.0
        sc[MODE] = REST

    # counters and state, read by the executive's status
    envelope_limited = property(lambda self: int(self.sc[N_ENV]))
    jumps = property(lambda self: int(self.sc[N_JUMP]))
    replans = property(lambda self: int(self.sc[N_PLAN]))
    errors = property(lambda self: int(self.sc[N_ERR]))
    scale = property(lambda self: (float(self.sc[KVS]), float(self.sc[KAS])),
                     doc="the last (k_v, k_a) from the valves and the legs")
    last_limited = property(lambda self: bool(self.sc[LIMITED]), doc="the last knot was outside the envelope")

    @property
    def at_rest(self) -> bool:
        """True when the generator stands still on a target that stands still."""
        return self.sc[MODE] == REST

    def feed(self, target: np.ndarray, load_pressures_pa: np.ndarray, t_s: float | None = None) -> None:
        """The source's target (m, rad) for the cycle at ``t_s`` (s; default: one period on). A
        target equal to the last one changes nothing; a new one is a knot, planned with the bounds
        the valves give at ``load_pressures_pa`` (Pa, per leg).

        The knot's velocity and acceleration are estimated from the knots before it, on the knot
        period (one cycle for a source sampled every cycle, the host's period for a stream; a
        smoothed estimate, so that arrival jitter does not become velocity noise). A knot after a
        pause of more than ``PAUSE_S``, or whose velocity is beyond the bounds (a step, a
        teleport), is a jump: the generator goes there and stops, on the straight line."""
        now = self.sc[T] + self.dt if t_s is None else t_s
        self._pressures = load_pressures_pa
        code = mg_feed(self.st, self.sc, self.prm, self.A, self.B, target, load_pressures_pa, now, self._scratch,
                       False)
        self._dispatch(code)

    def _dispatch(self, code: int) -> None:
        if code == LOAD_STOP:
            self.stop()
            self._pending_jump = True
        elif code != LOAD_NONE:
            self._pending_jump = False
            self._load(code)

    def _load(self, code: int) -> None:
        st, inp = self.st, self._in
        inp.control_interface = ControlInterface.Position
        inp.current_position = st[S_RP].tolist()
        inp.current_velocity = st[S_RV].tolist()
        inp.current_acceleration = st[S_RA].tolist()
        inp.target_position = _ZEROS
        inp.target_velocity = _ZEROS
        inp.target_acceleration = _ZEROS
        inp.max_velocity = st[S_RVMAX].tolist()
        inp.max_acceleration = st[S_RAMAX].tolist()
        inp.max_jerk = st[S_RJMAX].tolist()
        inp.synchronization = Synchronization.Phase if code == LOAD_PHASE else Synchronization.Time

    def stop(self) -> None:
        """Come to rest as soon as the bounds allow (a park): the velocity is brought to zero,
        jerk-limited and synchronised across the axes, wherever that ends (no coming back)."""
        st, sc, inp = self.st, self.sc, self._in
        st[S_KV] = 0.0
        st[S_KA] = 0.0
        st[S_RAWV] = 0.0
        sc[KNOT_T] = sc[T]
        sc[FRESH] = 1.0
        sc[IN_RUN] = 0.0
        sc[SPAN] = 0.0
        if sc[MODE] == REST:
            return
        inp.control_interface = ControlInterface.Velocity
        inp.current_position = st[S_X].tolist()
        inp.current_velocity = st[S_V].tolist()
        inp.current_acceleration = st[S_A].tolist()
        inp.target_velocity = _ZEROS
        inp.target_acceleration = _ZEROS
        inp.max_velocity = np.maximum(st[S_VMAX], np.abs(st[S_V])).tolist()
        inp.max_acceleration = np.maximum(st[S_AMAX], np.abs(st[S_A])).tolist()
        inp.max_jerk = st[S_JNOM].tolist()
        inp.synchronization = Synchronization.Phase
        sc[MODE] = STOP
        self._pending_jump = False

    def bind(self, target: np.ndarray, load_pressures_pa: np.ndarray, out: np.ndarray) -> None:
        """The arrays the caller passes to :meth:`cycle` every cycle (6 float64 each, owned, never
        rebound): its calls with them then skip the kernel dispatcher's type resolution
        (:func:`rtctl.jit.bound`). Calls with other arrays still go through the dispatcher."""
        for name, a in (("target", target), ("load_pressures_pa", load_pressures_pa), ("out", out)):
            if a.shape != (6,) or a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError(f"MotionGenerator.bind: {name} must be 6 contiguous float64, got {a.dtype} {a.shape}")
        self._bound_target, self._bound_pressures, self._bound_out = target, load_pressures_pa, out
        self._bound_cycle = bound(mg_cycle, self.st, self.sc, self.prm, self.A, self.B, target, True,
                                  load_pressures_pa, 0.0, self._scratch, out)

    def cycle(self, target: np.ndarray | None, load_pressures_pa: np.ndarray, t_s: float,
              out: np.ndarray | None = None) -> None:
        """:meth:`feed` (``target``; None: the source gave none this cycle) and :meth:`step` to
        ``t_s`` (s), in one compiled call when neither needs ruckig: the executive's per-cycle call.
        ``out``: where the generated pose goes too (6 floats; default: only :attr:`x`)."""
        fed = target is not None
        if out is None:
            out = self.x
        if (target is self._bound_target or not fed) and load_pressures_pa is self._bound_pressures and \
                out is self._bound_out:
            kernel, tgt = self._bound_cycle, self._bound_target
        else:
            kernel, tgt = mg_cycle, (target if fed else self._pressures)
        code, todo, left = kernel(self.st, self.sc, self.prm, self.A, self.B, tgt, fed, load_pressures_pa, t_s,
                                  self._scratch, out)
        if fed:
            self._pressures = load_pressures_pa
        if code != LOAD_NONE:
            self._dispatch(code)
            self.step(t_s)
        elif todo != CYCLE_DONE:
            if todo != ADVANCED:
                self._plan_step(todo)
            for _ in range(left):
                self._step_one()
        else:
            return
        if out is not self.x:
            out[:] = self.x

    def step(self, t_s: float | None = None) -> None:
        """Advance to the cycle at ``t_s`` (s; default: one period on): one period, or as many as
        the loop skipped (an overrun), so that the generator keeps the loop's time."""
        if t_s is None:
            self._step_one()
            return
        # 0 steps when the generator is already there (the cycle it was reset in); more after an overrun
        n = min(max(int((t_s - self.sc[T]) / self.dt + 0.5), 0), 100)
        for _ in range(n):
            self._step_one()

    def _step_one(self) -> None:
        st, sc = self.st, self.sc
        mode = sc[MODE]
        if mode == REST:
            sc[T] += self.dt
            return
        if mode == STOP:
            sc[T] += self.dt
            r = self._update()
            o = self._out
            st[S_X] = o.new_position
            st[S_V] = o.new_velocity
            st[S_A] = o.new_acceleration
            o.pass_to_input(self._in)
            if r != Result.Working:
                pending = self._pending_jump
                self._pending_jump = False
                goal = st[S_RAW].copy()
                for row in (S_KP, S_RAW, S_TGT):
                    st[row] = st[S_X]
                st[S_V] = 0.0
                st[S_A] = 0.0
                sc[MODE] = REST
                if pending:   # the jump this stop was for, now from rest
                    self._dispatch(mg_feed(st, sc, self.prm, self.A, self.B, goal, self._pressures, sc[T],
                                           self._scratch, True))
            return
        code = mg_advance(st, sc, self.prm)
        if code != ADVANCED:
            self._plan_step(code)

    def _plan_step(self, code: int) -> None:
        """The rest of a PLAN step :func:`mg_advance` began: load (``code`` ≠ LOAD_NONE), ruckig's
        update, the composition."""
        st, sc = self.st, self.sc
        if code != LOAD_NONE:
            self._load(code)
        r = self._update()
        if r != Result.Working and r != Result.Finished:
            # ruckig refused the plan: stop where it is (a new knot plans again)
            sc[N_ERR] += 1
            st[S_KP] = st[S_X]
            for row in (S_V, S_A, S_KV, S_KA):
                st[row] = 0.0
            sc[KNOT_T] = sc[T]
            sc[MODE] = REST
            return
        o, rel = self._out, self._rel
        rel[0] = o.new_position
        rel[1] = o.new_velocity
        rel[2] = o.new_acceleration
        o.pass_to_input(self._in)
        mg_compose(st, sc, rel, r == Result.Finished)

    def _update(self) -> Any:
        try:
            return self._otg.update(self._in, self._out)
        except RuckigError:   # ruckig raises on an input it cannot plan
            return Result.Error


_ZEROS = [0.0] * 6
