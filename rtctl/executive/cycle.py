"""Compiled (numba, ``cache=True``) arithmetic of one executive cycle, on preallocated arrays.

``Executive.step`` stays plain Python for the decisions (states, commands, messages); the numbers
of a cycle go through a few kernels, one call each, so that a cycle costs a handful of Python-level
calls instead of some thirty:

* :func:`sense` — plausibility and hard limits of the frame (:func:`rtctl.executive.safety.check_frame`),
  forward kinematics of the measured lengths (eq. 3), and whether the legs sit at the park lengths.
* :func:`track` — ENGAGED: pose limiter (limit3) with a stroke look-ahead in pose space, inverse
  kinematics (eq. 1), leg limiter (the stroke guard), the reference the legs imply if the guard
  acted, and the following error.
* :func:`legs` — ENGAGING, PARKING and the closed-loop fault settle: leg limiter, the reference the
  commanded legs imply, at-rest test and the following error.
* :func:`brake` — the closed-loop fault settle's first phase: the moving legs brought to rest
  together on a raised-cosine velocity, and the reference they imply.
* :func:`engaged_pdgc` — the ENGAGED cycle with PDGC fused into one call: sense, track, the
  controller's kernel and the output clamp (the loop's fast path; the separate calls otherwise).
* :func:`record` — one ring row in the layout of :data:`rtctl.executive.telemetry.COLUMNS` and the
  three timing histograms.

Each has a plain-Python counterpart in the tests (tests/test_executive_cycle.py) built from the
separate pieces it replaces. Pure: times are arguments, no clock, no I/O.

Array layouts: ``fkp`` = [length_min_m, length_max_m, tol_m, max_iterations, max_condition];
``ref`` (3, 6) = reference pose, generalised velocity (ċ, ω), acceleration; ``pl``/``ll`` are the
packed states of the pose and leg limiters (:class:`rtctl.executive.limits.Limiter` ``buf``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rtctl.control import kernels as ck
from rtctl.model import kernels as mk

from .limits import A as ACC
from .limits import AMAX, PREV, V, VMAX, X, XMAX, XMIN, H, at_rest_on, limiter_step, spacing_s, stop_distance
from .safety import check_frame
from .timing import hist_add

__all__ = ["FK_CODE", "TRACK_SCRATCH", "sense", "track", "legs", "brake", "record", "max_abs_diff", "settled_on", "clip_finite",
           "reference_from_legs", "path_legs", "path_leg_rate", "sense_packed", "track_packed", "legs_packed", "brake_packed", "engaged_pdgc", "record_packed",
           "N_VEC", "N_GEO", "N_PRM"]

#: ``sense`` result code of a forward-kinematics failure: ``FK_CODE * 256 + FK status``.
FK_CODE = 16


@njit(cache=True)
def settled_on(lengths: np.ndarray, park_lengths: np.ndarray, tol_m: float) -> bool:
    """Every leg at or below its park length + ``tol_m``: settled (NaN is not).

    A parked platform whose valves are off sinks by leakage onto its bottom cushions; resting there,
    below the park position, it is as settled as at the park position itself.
    """
    for i in range(lengths.shape[0]):
        if not lengths[i] <= park_lengths[i] + tol_m:
            return False
    return True


@njit(cache=True)
def max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| over the channels (NaN propagates)."""
    m = 0.0
    for i in range(a.shape[0]):
        d = abs(a[i] - b[i])
        if d > m or d != d:
            m = d
    return m


@njit(cache=True)
def clip_finite(x: np.ndarray, lim: float, out: np.ndarray) -> bool:
    """out = clip(x, −lim, lim); False if any x is not finite."""
    ok = True
    for i in range(x.shape[0]):
        v = x[i]
        if not math.isfinite(v):
            ok = False
        out[i] = min(max(v, -lim), lim)
    return ok


@njit(cache=True)
def sense(A, B, lengths, pressures, t_s, lim, chk_state, stuck_count, quiet_count, rail_count, cmd_ma, null_ma, fkp,
          pose, guess, work, park_lengths, settled_tol, home):
    """Checks, FK and the settled test of one fresh frame: (code, settled).

    code 0: good, ``pose`` updated to FK(lengths), warm-started from ``pose`` and, if that fails,
    from ``home`` (as LinuxCNC's genhexkins falls back to its home pose); otherwise the
    ``check_frame`` code, or ``FK_CODE * 256 + status`` when FK failed (``pose`` untouched).
    """
    settled = settled_on(lengths, park_lengths, settled_tol)
    r = check_frame(lengths, pressures, t_s, lim, chk_state, stuck_count, quiet_count, rail_count, cmd_ma, null_ma)
    if r != 0:
        return r, settled
    _, _, status = mk.fk_into(A, B, lengths, pose, fkp[0], fkp[1], fkp[2], int(fkp[3]), fkp[4], guess, work)
    if status != mk.FK_OK:
        _, _, status = mk.fk_into(A, B, lengths, home, fkp[0], fkp[1], fkp[2], int(fkp[3]), fkp[4], guess, work)
    if status != mk.FK_OK:
        return FK_CODE * 256 + status, settled
    for i in range(6):
        pose[i] = guess[i]
    return 0, settled


@njit(cache=True)
def reference_from_legs(A, B, ll, ref, fkp, guess, units, ra, J, tmp6, work):
    """Reference pose = FK(commanded legs) (kept if FK fails), velocity = J⁻¹·l̇, acceleration 0."""
    _, _, status = mk.fk_into(A, B, ll[X], ref[0], fkp[0], fkp[1], fkp[2], int(fkp[3]), fkp[4], guess, work)
    if status == mk.FK_OK:
        for i in range(6):
            ref[0, i] = guess[i]
    mk.ik_into(A, B, ref[0], tmp6, units, ra)
    mk.jacobian_into(units, ra, J)
    mk.solve_into(J, ll[V], ref[1], work)
    for i in range(6):
        ref[2, i] = 0.0


#: Size of the scratch array of :func:`track`.
TRACK_SCRATCH = 48
_SEARCH_STEPS = 12
#: The look-ahead (pose limits, stroke) assumes the pose brakes at this fraction of its acceleration
#: limit, gentle enough that braking every axis at once stays inside the legs' acceleration limit.
STROKE_BRAKE_FRACTION = 0.3
#: The braking path is checked at the axes' stop instants only when the stop pose has a leg this
#: close to the soft stroke (farther in, a leg cannot dip that much on the way).
_PATH_CHECK_ROOM_M = 0.03
_BRAKE_GRID = 8


@njit(cache=True)
def _set_pose_step(pl, scr, s, dt):
    """Pose limiter state for the step ``s`` ∈ [−1, 1] from the previous state (x0, v0): the new
    velocity runs from full braking (−1) through coasting at v0 (0) to the limiter's own step (1).
    Every such step keeps the acceleration limit (|v' − v0| ≤ a·max(h, dt), h the limiter's velocity
    spacing)."""
    h = spacing_s(pl, dt)
    for i in range(6):
        x0, v0 = scr[i], scr[6 + i]
        end = scr[18 + i] if s >= 0.0 else scr[12 + i]
        vn = v0 + abs(s) * (end - v0)
        pl[X, i] = x0 + vn * dt
        pl[ACC, i] = (vn - v0) / h
        pl[V, i] = vn


@njit(cache=True)
def _braking_path_inside(A, B, pl, soft_lo, soft_hi, pose, legs_out, units, ra):
    """Every leg inside [soft_lo, soft_hi] at the instants the axes stop while every axis brakes at
    ``STROKE_BRAKE_FRACTION`` of its limit (axes stop one after another, so a leg can dip past the
    stroke between the pose now and the stop pose)."""
    for j in range(6):
        vj = pl[V, j]
        if vj == 0.0:
            continue
        t = abs(vj) / (STROKE_BRAKE_FRACTION * pl[AMAX, j])
        for i in range(6):
            v = pl[V, i]
            b = STROKE_BRAKE_FRACTION * pl[AMAX, i]
            ti = min(t, abs(v) / b)
            pose[i] = pl[X, i] + v * ti - (0.5 * b * ti * ti if v > 0.0 else -0.5 * b * ti * ti)
        mk.ik_into(A, B, pose, legs_out, units, ra)
        for i in range(6):
            if not (legs_out[i] >= soft_lo and legs_out[i] <= soft_hi):
                return False
    return True


@njit(cache=True)
def _pose_step_ok(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra):
    """Whether the pose limiter's current step is acceptable, and the leg guard's mask for it.

    Acceptable: braking at ``STROKE_BRAKE_FRACTION`` of its acceleration limit, every axis stops
    inside its position limits, and the pose where they stop, the poses where each axis stops on
    the way (near the stroke) and the pose now have every leg inside [soft_lo, soft_hi] (braking at
    that fraction keeps the stop pose exactly, harder braking brings it closer, and the legs'
    accelerations stay well inside their limit); no axis is faster than its limit (or than it
    was); and the legs IK(x) pass the leg limiter unchanged (leg stroke with its braking
    look-ahead, leg v and a). Leaves the leg limiter stepped toward IK(x) when the pose part passes.
    """
    for i in range(6):
        v = pl[V, i]
        if not (abs(v) <= pl[VMAX, i] * (1.0 + 1e-9) or abs(v) <= abs(scr[6 + i])):
            return False, 0
        # where the axis stops braking at a fraction of its limit: braking every axis at once at its
        # full limit can ask a leg for more than the leg acceleration limit
        d = stop_distance(v, STROKE_BRAKE_FRACTION * pl[AMAX, i], dt)
        tmp6[i] = pl[X, i] + (d if v > 0.0 else -d)
        if not (tmp6[i] <= pl[XMAX, i] + 1e-9 and tmp6[i] >= pl[XMIN, i] - 1e-9):
            return False, 0
    mk.ik_into(A, B, tmp6, leg_target, units, ra)
    room = 1e9
    for i in range(6):
        if not (leg_target[i] >= soft_lo and leg_target[i] <= soft_hi):
            return False, 0
        room = min(room, leg_target[i] - soft_lo, soft_hi - leg_target[i])
    if room < _PATH_CHECK_ROOM_M and not _braking_path_inside(A, B, pl, soft_lo, soft_hi, tmp6, leg_target, units, ra):
        return False, 0
    for k in range(4):  # restore the leg limiter's rows X, V, A, PREV (0..3) to this cycle's start
        for i in range(6):
            ll[k, i] = scr[24 + 6 * k + i]
    mk.ik_into(A, B, pl[X], leg_target, units, ra)
    inside = True
    for i in range(6):  # the path to the stop pose may bulge: the legs now must be inside too
        if not (leg_target[i] >= soft_lo and leg_target[i] <= soft_hi):
            inside = False
    mask = limiter_step(ll, leg_target, dt)
    return inside and mask == 0, mask


@njit(cache=True)
def _best_step(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra, lo, hi):
    """Bisect for the largest acceptable step in [lo, hi] (``lo`` acceptable); leaves it applied."""
    for _ in range(_SEARCH_STEPS):
        mid = 0.5 * (lo + hi)
        _set_pose_step(pl, scr, mid, dt)
        good, _m = _pose_step_ok(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra)
        if good:
            lo = mid
        else:
            hi = mid
    _set_pose_step(pl, scr, lo, dt)
    return _pose_step_ok(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra)


@njit(cache=True)
def _first_on_grid(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra, first, last):
    """The first acceptable step ``s = j / _BRAKE_GRID`` for j from ``first`` to ``last`` (either
    direction), refined by bisection up to the next grid point above it; leaves it applied.
    Returns (ok, leg guard mask); (False, 0) when no grid point is acceptable."""
    step = 1 if last >= first else -1
    for j in range(first, last + step, step):
        s = j / _BRAKE_GRID
        _set_pose_step(pl, scr, s, dt)
        ok, _m = _pose_step_ok(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra)
        if ok:
            return _best_step(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra,
                              s, s + 1.0 / _BRAKE_GRID)
    return False, 0


@njit(cache=True)
def track(A, B, pl, pose_target, ll, leg_target, dt, ref, meas, fkp, soft_lo, soft_hi, guess, units, ra, J,
          tmp6, scr, work):
    """ENGAGED: one cycle of the commanded pose and legs. Returns (leg guard mask, pose step cut, error).

    1. The pose limiter steps toward ``pose_target`` (per axis: position, velocity, acceleration).
    2. The step is kept if it is acceptable (:func:`_pose_step_ok`: the leg guard would not have
       to act on IK(pose), and the pose where every axis would stop braking keeps the legs inside
       the soft stroke). Otherwise the pose's velocity change is cut back toward coasting, or past
       it toward full braking, to the largest acceptable step (a coarse grid, then bisection).
       Every candidate keeps
       the pose v/a limits, so the commanded pose keeps them while the legs keep theirs.
    3. legs = IK(pose) through the leg limiter. Only when not even full braking is acceptable does
       the guard change the legs; then the reference becomes FK of the guarded legs and the pose
       limiter restarts there (the last resort: the legs' limits win over the pose's).
    4. error = max |commanded − measured| leg length.
    """
    for i in range(6):
        scr[i] = pl[X, i]
        scr[6 + i] = pl[V, i]
        scr[24 + i] = ll[X, i]
        scr[30 + i] = ll[V, i]
        scr[36 + i] = ll[ACC, i]
        scr[42 + i] = ll[PREV, i]
    limiter_step(pl, pose_target, dt)
    h = spacing_s(pl, dt)
    for i in range(6):
        v0 = scr[6 + i]
        dv = pl[AMAX, i] * max(h, dt)   # as the limiter allows (limits.py)
        scr[12 + i] = v0 - dv if v0 > dv else (v0 + dv if v0 < -dv else 0.0)   # full braking
        scr[18 + i] = pl[V, i]                                                # the limiter's step
    ok, mask = _pose_step_ok(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra)
    cut = not ok
    if not ok:
        _set_pose_step(pl, scr, 0.0, dt)
        ok, mask = _pose_step_ok(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra)
        if ok:
            ok, mask = _best_step(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra, 0.0, 1.0)
        else:
            # coasting fails too: first the part of the limiter's own step the legs accept (the
            # largest on a grid, then bisection). When the limiter is braking toward its target this
            # is braking, gentler than it wants; skipping it for the "least braking" below would let
            # the pose coast far past the target.
            ok, mask = _first_on_grid(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra,
                                      _BRAKE_GRID - 1, 1)
        if not ok:  # brake: the least braking that passes (too hard a brake can break the legs' a limit)
            ok, mask = _first_on_grid(A, B, pl, ll, leg_target, dt, soft_lo, soft_hi, scr, tmp6, units, ra,
                                      -1, -_BRAKE_GRID)
        if not ok:  # nothing acceptable: the leg guard acts on IK(full braking pose)
            _set_pose_step(pl, scr, -1.0, dt)
            for k in range(4):
                for i in range(6):
                    ll[k, i] = scr[24 + 6 * k + i]
            mk.ik_into(A, B, pl[X], leg_target, units, ra)
            mask = limiter_step(ll, leg_target, dt)
    # reference: pose, (ċ, ω) and its derivative (ω̇ ≈ T·q̈, the Ṫ·q̇ term neglected)
    for i in range(6):
        ref[0, i] = pl[X, i]
    for i in range(3):
        ref[1, i] = pl[V, i]
        ref[2, i] = pl[ACC, i]
    mk.omega_into(pl[X], pl[V, 3:6], ref[1, 3:6])   # the whole pose: T(q) reads pitch and yaw at [4], [5]
    mk.omega_into(pl[X], pl[ACC, 3:6], ref[2, 3:6])
    if mask != 0:  # the stroke guard changed the command: keep pose and legs consistent
        reference_from_legs(A, B, ll, ref, fkp, guess, units, ra, J, tmp6, work)
        for i in range(6):
            pl[X, i] = ref[0, i]
            pl[ACC, i] = 0.0
        for i in range(3):
            pl[V, i] = ref[1, i]
        mk.euler_rates_into(ref[0], ref[1, 3:6], pl[V, 3:6])
    return mask, cut, max_abs_diff(ll[X], meas)


@njit(cache=True)
def legs(A, B, ll, leg_target, dt, ref, meas, fkp, guess, units, ra, J, tmp6, work):
    """ENGAGING / PARKING / settle: leg limiter toward ``leg_target`` and the reference it implies.
    Returns (at rest on the target, following error)."""
    limiter_step(ll, leg_target, dt)
    reference_from_legs(A, B, ll, ref, fkp, guess, units, ra, J, tmp6, work)
    return at_rest_on(ll, leg_target, 1e-9), max_abs_diff(ll[X], meas)


@njit(cache=True)
def path_legs(A, B, ll, leg_target, dt, ref, meas, path, p0, dp, cmd, pose_s, la, lb, units, ra, J, work):
    """ENGAGING / PARKING / the settle's descent along the straight line in pose space from ``p0``
    to ``p0 + dp``: the leg limiter, synchronised (every leg at the same fraction of its move), gives
    the progress s = (x_k − x0)/span of its longest leg k (``path`` = on, k, x0, span); the reference
    pose is p0 + s·dp, its velocity J⁻¹·(dl/ds)·ṡ (dl/ds by a central difference along the line),
    and the commanded legs ``cmd`` its inverse kinematics, so the platform moves level and straight
    whatever curve the legs take. Returns (at rest on the target, following error)."""
    limiter_step(ll, leg_target, dt)
    k = int(path[1])
    span = path[3]
    s = (ll[X, k] - path[2]) / span
    sd = ll[V, k] / span
    h = 1e-4
    for i in range(6):
        pose_s[i] = p0[i] + (s + h) * dp[i]
    mk.ik_into(A, B, pose_s, la, units, ra)
    for i in range(6):
        pose_s[i] = p0[i] + (s - h) * dp[i]
    mk.ik_into(A, B, pose_s, lb, units, ra)
    for i in range(6):
        ref[0, i] = p0[i] + s * dp[i]
        ref[2, i] = 0.0
    mk.ik_into(A, B, ref[0], cmd, units, ra)
    mk.jacobian_into(units, ra, J)
    for i in range(6):
        la[i] = (la[i] - lb[i]) / (2.0 * h) * sd
    mk.solve_into(J, la, ref[1], work)
    return at_rest_on(ll, leg_target, 1e-9), max_abs_diff(cmd, meas)


@njit(cache=True)
def path_leg_rate(A, B, p0, dp, pose_s, la, lb, units, ra):
    """max over the legs and over s ∈ [0, 1] (64 intervals) of |dl/ds| (m per unit s) on the line
    p0 + s·dp: how fast a leg moves per unit of progress where it moves fastest."""
    n = 64
    for i in range(6):
        pose_s[i] = p0[i]
    mk.ik_into(A, B, pose_s, lb, units, ra)
    m = 0.0
    for j in range(1, n + 1):
        s = j / n
        for i in range(6):
            pose_s[i] = p0[i] + s * dp[i]
        mk.ik_into(A, B, pose_s, la, units, ra)
        for i in range(6):
            r = abs(la[i] - lb[i]) * n
            if r > m:
                m = r
            lb[i] = la[i]
    return m


@njit(cache=True)
def brake(A, B, ll, x0, v0, t_s, brake_s, ref, meas, fkp, guess, units, ra, J, tmp6, work):
    """Fault settle, first phase: every leg from (``x0``, ``v0``) to rest, together, over ``brake_s``
    on a raised-cosine velocity l̇ = v0·(1 + cos(π·t/T))/2 (deceleration a half sine, peak
    π·|v0|/(2T); no acceleration step at either end to ring the platform's lowest mode). ``t_s``:
    time since the fault. Sets the leg limiter's state and the reference the legs imply; returns
    (at rest, following error)."""
    s = min(max(t_s / brake_s, 0.0), 1.0)
    c = math.cos(math.pi * s)
    sn = math.sin(math.pi * s)
    for i in range(6):
        ll[X, i] = x0[i] + 0.5 * v0[i] * brake_s * (s + sn / math.pi)
        ll[V, i] = 0.5 * v0[i] * (1.0 + c)
        ll[ACC, i] = -0.5 * math.pi * v0[i] / brake_s * sn
        ll[PREV, i] = ll[X, i]
    reference_from_legs(A, B, ll, ref, fkp, guess, units, ra, J, tmp6, work)
    return s >= 1.0, max_abs_diff(ll[X], meas)


@njit(cache=True)
def record(data, head, t_s, cycle, state, fault, lateness_us, compute_us, plant_us, fresh, ref, cmd_l, meas_l,
           press, pose, cur, late_bins, late_stats, comp_bins, comp_stats, ctrl_bins, ctrl_stats, sample_t_s=0.0,
           target=None):
    """Row ``head % capacity`` of ``data`` (telemetry.COLUMNS layout) and the timing histograms;
    ``target``: the setpoint source's pose target of this cycle (None: zeros)."""
    row = data[head % data.shape[0]]
    row[0] = t_s
    row[1] = cycle
    row[2] = state
    row[3] = fault
    row[4] = lateness_us
    row[5] = compute_us
    row[6] = plant_us
    row[7] = 1.0 if fresh else 0.0
    for i in range(6):
        row[8 + i] = ref[0, i]
        row[14 + i] = ref[1, i]
        row[20 + i] = cmd_l[i]
        row[26 + i] = meas_l[i]
        row[32 + i] = press[i]
        row[38 + i] = pose[i]
        row[44 + i] = cur[i]
    row[50] = sample_t_s
    if row.shape[0] >= 57:
        for i in range(6):
            row[51 + i] = 0.0 if target is None else target[i]
    hist_add(late_bins, late_stats, lateness_us)
    hist_add(comp_bins, comp_stats, compute_us)
    hist_add(ctrl_bins, ctrl_stats, compute_us - plant_us)


# ---------------------------------------------------------------- packed entry points of the loop
# The loop keeps its per-cycle 6-vectors as rows of one array ``vec`` and its geometry and scratch
# matrices as row blocks of one array ``geo``, so that each kernel call passes a few arrays: numba's
# dispatcher costs about 0.1 µs per array argument, which added up to several µs a cycle.

#: Rows of ``vec`` (N_VEC, 6).
V_MEAS, V_PRESS, V_POSE, V_GUESS, V_CUR, V_NULL, V_PARK, V_LEG_TARGET, V_POSE_TARGET, V_TMP, V_HOME = range(11)
V_REF = 11          # three rows: reference pose, velocity (ċ, ω), acceleration
V_BRAKE_X0, V_BRAKE_V0 = 14, 15   # the fault brake's start: leg lengths and velocities (measured or commanded)
#: The pose-space path of a leg move (:func:`path_legs`): its start pose and its change, the
#: commanded legs on it, and three scratch rows.
V_PATH_P0, V_PATH_DP, V_PATH_LEGS, V_PATH_S0, V_PATH_S1, V_PATH_S2 = 16, 17, 18, 19, 20, 21
#: The setpoint source's pose target of the cycle, before the motion generator (recorded: the
#: reference of the tracking error, rtctl.tracking).
V_SOURCE_TARGET = 22
N_VEC = 23
#: Row blocks of ``geo`` (N_GEO, 6): A (3), B (3), units (3), R·a (3), J (6).
G_A, G_B, G_UNITS, G_RA, G_J = 0, 3, 6, 9, 12
N_GEO = 18
#: Entries of ``prm``: the FK parameters (``fkp`` layout), then these.
#: P_DT: this cycle's step (s: a period, more after an overrun); P_SPACING: the mean of this step
#: and the last (s), the time between the limiters' velocities, which are the means over their
#: steps (the limiters' row ``H``: their velocity change and acceleration on uneven steps).
P_DT, P_SOFT_LO, P_SOFT_HI, P_SETTLED_TOL, P_SPACING = 5, 6, 7, 8, 9
#: P_PATH: four entries (on, the longest leg, its start length m, its move m) of :func:`path_legs`.
P_PATH = 10
#: P_SAMPLE_T: the newest fresh frame's sample time (driver clock, s), recorded with every row.
P_SAMPLE_T = 14
N_PRM = 15


@njit(cache=True)
def sense_packed(geo, vec, prm, t_s, lim, chk_state, counts, work):
    """:func:`sense` on the loop's packed arrays (``counts`` rows: stuck, quiet, pressure rail)."""
    return sense(geo[G_A:G_A + 3], geo[G_B:G_B + 3], vec[V_MEAS], vec[V_PRESS], t_s, lim, chk_state, counts[0], counts[1],
                 counts[2],
                 vec[V_CUR], vec[V_NULL], prm[0:5], vec[V_POSE], vec[V_GUESS], work, vec[V_PARK],
                 prm[P_SETTLED_TOL], vec[V_HOME])


@njit(cache=True)
def track_packed(geo, vec, prm, pl, ll, scr, work):
    """:func:`track` on the loop's packed arrays, the limiters on the cycle's real steps."""
    for i in range(6):
        pl[H, i] = prm[P_SPACING]
        ll[H, i] = prm[P_SPACING]
    return track(geo[G_A:G_A + 3], geo[G_B:G_B + 3], pl, vec[V_POSE_TARGET], ll, vec[V_LEG_TARGET], prm[P_DT],
                vec[V_REF:V_REF + 3], vec[V_MEAS], prm[0:5], prm[P_SOFT_LO], prm[P_SOFT_HI], vec[V_GUESS],
                geo[G_UNITS:G_UNITS + 3], geo[G_RA:G_RA + 3], geo[G_J:G_J + 6], vec[V_TMP], scr, work)


@njit(cache=True)
def legs_packed(geo, vec, prm, ll, work):
    """:func:`path_legs` on the loop's packed arrays while a pose-space path is set (``prm[P_PATH]``),
    else :func:`legs`; the leg limiter on the cycle's real steps."""
    for i in range(6):
        ll[H, i] = prm[P_SPACING]
    if prm[P_PATH] > 0.5:
        return path_legs(geo[G_A:G_A + 3], geo[G_B:G_B + 3], ll, vec[V_LEG_TARGET], prm[P_DT], vec[V_REF:V_REF + 3],
                         vec[V_MEAS], prm[P_PATH:P_PATH + 4], vec[V_PATH_P0], vec[V_PATH_DP], vec[V_PATH_LEGS],
                         vec[V_PATH_S0], vec[V_PATH_S1], vec[V_PATH_S2], geo[G_UNITS:G_UNITS + 3],
                         geo[G_RA:G_RA + 3], geo[G_J:G_J + 6], work)
    return legs(geo[G_A:G_A + 3], geo[G_B:G_B + 3], ll, vec[V_LEG_TARGET], prm[P_DT], vec[V_REF:V_REF + 3],
                vec[V_MEAS], prm[0:5], vec[V_GUESS], geo[G_UNITS:G_UNITS + 3], geo[G_RA:G_RA + 3],
                geo[G_J:G_J + 6], vec[V_TMP], work)


@njit(cache=True)
def brake_packed(geo, vec, prm, ll, t_s, brake_s, work):
    """:func:`brake` on the loop's packed arrays."""
    return brake(geo[G_A:G_A + 3], geo[G_B:G_B + 3], ll, vec[V_BRAKE_X0], vec[V_BRAKE_V0], t_s, brake_s,
                 vec[V_REF:V_REF + 3], vec[V_MEAS], prm[0:5], vec[V_GUESS], geo[G_UNITS:G_UNITS + 3],
                 geo[G_RA:G_RA + 3], geo[G_J:G_J + 6], vec[V_TMP], work)


@njit(cache=True)
def engaged_pdgc(geo, vec, prm, frame_t_s, chk_lim, chk_state, chk_counts, pl, ll, scr, work, follow_max_m, max_ma,
                 t_s, P, A, B, params, params_legs, params_unit, cstate, null_ma, leak, terms, cwork, fk_work):
    """An ENGAGED cycle with PDGC in one call: :func:`sense_packed`, then (frame plausible)
    :func:`track_packed`, then (following error within ``follow_max_m``) the controller's own
    kernel on this cycle's FK pose (what ``PDGC.update(..., pose_m_rad=pose)`` runs) and the output
    clamp into ``vec[V_CUR]``. The same kernels in the same order as the separate calls: one
    dispatch instead of four and no Python between them (about 1 µs of the cycle's median here).

    ``P`` … ``fk_work``: :meth:`rtctl.control.pdgc.PDGC.kernel_arrays`. Returns (sense code,
    settled, following error, FK status, output finite); the caller acts on them as on the
    separate calls' results: a sense code ≠ 0 stops after ``sense`` (nothing else touched), a
    following error above the limit stops after ``track``."""
    r, settled = sense_packed(geo, vec, prm, frame_t_s, chk_lim, chk_state, chk_counts, work)
    if r != 0:
        return r, settled, 0.0, 0, True
    _, _, err = track_packed(geo, vec, prm, pl, ll, scr, work)
    if err > follow_max_m:
        return r, settled, err, 0, True
    for i in range(6):
        cstate[ck.S_POSE + i] = vec[V_POSE, i]
    # the controller differentiates on the frame's sample time (its velocity, its filters)
    status = ck.pdgc_step(P, A, B, params, params_legs, params_unit, cstate, null_ma, leak, frame_t_s, vec[V_MEAS],
                          vec[V_PRESS], True, vec[V_REF], vec[V_REF + 1], vec[V_REF + 2], terms, cwork, fk_work, True)
    ok = clip_finite(terms[ck.T_OUT], max_ma, vec[V_CUR])
    return r, settled, err, status, ok


@njit(cache=True)
def record_packed(data, head, t_s, cycle, state, fault, lateness_us, compute_us, plant_us, fresh, vec, ll, prm,
                  bins, stats):
    """:func:`record` on the loop's packed arrays (``bins``/``stats`` rows: lateness, compute, control);
    the commanded legs are the leg limiter's, or the pose-space path's while one is set."""
    record(data, head, t_s, cycle, state, fault, lateness_us, compute_us, plant_us, fresh, vec[V_REF:V_REF + 3],
           vec[V_PATH_LEGS] if prm[P_PATH] > 0.5 else ll[X], vec[V_MEAS], vec[V_PRESS], vec[V_POSE], vec[V_CUR], bins[0], stats[0], bins[1], stats[1], bins[2],
           stats[2], prm[P_SAMPLE_T], vec[V_SOURCE_TARGET])
