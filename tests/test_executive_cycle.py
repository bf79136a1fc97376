"""The compiled cycle kernels (rtctl/executive/cycle.py) against the plain pieces they replace, and
the commanded pose of ``track`` checked by finite differences against every limit it must keep."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rtctl import config
from rtctl.executive import cycle as kc
from rtctl.executive.limits import H, Limiter
from rtctl.executive.safety import SensorChecks
from rtctl.executive.telemetry import Ring
from rtctl.executive.timing import Histogram, hist_add
from rtctl.model import Platform
from rtctl.model import kernels as mk

CFG = config.load()
PLATFORM = Platform(CFG)
A, B = np.ascontiguousarray(PLATFORM.A), np.ascontiguousarray(PLATFORM.B)
G = CFG.geometry
DT = CFG.executive.period_s
FKP = np.array([G.length_min_m, G.length_max_m, CFG.fk.tolerance_m, CFG.fk.max_iterations, CFG.fk.max_condition_number])
L0 = PLATFORM.inverse_kinematics(np.zeros(6))
MARGIN = max(CFG.control.limits.stroke_margin_m, CFG.safety.soft_stroke_margin_m)
SOFT_LO, SOFT_HI = G.length_min_m + MARGIN, G.length_max_m - MARGIN
LIM = CFG.control.limits
POSE_V = np.array([LIM.linear_velocity_mps] * 3 + [LIM.angular_velocity_radps] * 3)
POSE_A = np.array([LIM.linear_acceleration_mps2] * 3 + [LIM.angular_acceleration_radps2] * 3)
POSE_LIM = np.array(CFG.safety.pose_limit_m_rad)


def _limiters() -> tuple[Limiter, Limiter]:
    pl = Limiter(-POSE_LIM, POSE_LIM, POSE_V, POSE_A)
    ll = Limiter(np.full(6, SOFT_LO), np.full(6, SOFT_HI), np.full(6, CFG.safety.leg_velocity_max_mps),
                 np.full(6, CFG.safety.leg_acceleration_max_mps2))
    ll.reset(L0)
    return pl, ll


def _scratch() -> dict:
    return {"guess": np.zeros(6), "units": np.zeros((3, 6)), "ra": np.zeros((3, 6)), "J": np.zeros((6, 6)),
            "tmp6": np.zeros(6), "scr": np.zeros(kc.TRACK_SCRATCH), "work": mk.new_work()}


def _plain_reference_from_legs(lengths: np.ndarray, leg_v: np.ndarray, guess: np.ndarray) -> np.ndarray:
    """FK by the model's Platform API, velocity by numpy's solve of its Jacobian."""
    fk = PLATFORM.forward_kinematics(lengths, guess=guess)
    assert fk.converged
    pose = np.asarray(fk.pose, dtype=float)
    return np.vstack([pose, np.linalg.solve(PLATFORM.jacobian(pose), leg_v), np.zeros(6)])


# ---------------------------------------------------------------- sense
def test_sense_matches_checks_and_fk_on_good_and_bad_frames() -> None:
    rng = np.random.default_rng(4)
    checks_k, checks_p = SensorChecks(CFG, DT), SensorChecks(CFG, DT)
    pose_k, pose_p = np.zeros(6), np.zeros(6)
    s = _scratch()
    park = np.full(6, G.neutral_leg_length_m + CFG.executive.park_stroke_m)
    z = np.zeros(6)
    poses = [np.zeros(6)] + [rng.uniform(-1, 1, 6) * [0.05, 0.05, 0.05, 0.05, 0.05, 0.05] for _ in range(20)]
    t = 0.0
    for k, target in enumerate(poses):
        lengths = PLATFORM.inverse_kinematics(target)
        if k == 7:
            lengths[2] = np.nan          # range
        if k == 12:
            lengths[4] += 0.1            # rate
        t += DT
        code, settled = kc.sense(A, B, lengths, z, t, checks_k.lim, checks_k.state, checks_k.stuck_count,
                                 checks_k.quiet_count, checks_k.rail_count, z, z, FKP, pose_k, s["guess"], s["work"],
                                 park, 0.005, np.zeros(6))
        fault, _ = checks_p.check(lengths, t, z, z)
        assert settled == (np.max(np.abs(lengths - park)) <= 0.005)
        if fault.name != "NONE":
            assert code != 0 and checks_k.describe(code, lengths, DT, z)[0] is fault
            continue
        out = np.zeros(6)
        _, _, status = mk.fk_into(A, B, lengths, pose_p, *FKP[:2], FKP[2], int(FKP[3]), FKP[4], out, mk.new_work())
        assert status == mk.FK_OK and code == 0
        pose_p[:] = out
        np.testing.assert_allclose(pose_k, pose_p, atol=1e-12)
        np.testing.assert_allclose(pose_k, target, atol=1e-8)  # and it is the pose the lengths came from
        np.testing.assert_array_equal(checks_k.state, checks_p.state)


def test_a_load_pressure_reading_on_a_rail_trips_when_it_stays_there() -> None:
    """The rails as the bridge's own scaling decodes them (code 0, the top code) trip SENSOR_RANGE,
    naming the leg and the pressure, at the ``safety.pressure_rail_time_s``-th frame in a row (a
    real pressure peak past the range passes); the codes next to them, and live readings, never."""
    from drivers.scaling import Scaling
    from rtctl.executive.states import Fault

    sc = Scaling.from_config(CFG)
    n = round(CFG.safety.pressure_rail_time_s / DT)
    assert n >= 2
    rails = (sc.code_to_pressure(0, 3), sc.code_to_pressure(sc.pressure_top, 3), float("nan"))
    inside = (sc.code_to_pressure(1, 3), sc.code_to_pressure(sc.pressure_top - 1, 3), 12.3e6, -4e6)
    for value in rails + inside:
        checks = SensorChecks(CFG, DT)
        p = np.full(6, 5e6)
        for k in range(1, 3 * n):
            p[3] = value if k % (n + 1) else 5e6   # a rail for n frames, one good frame, a rail again
            fault, msg = checks.check(L0, k * DT, np.zeros(6), np.zeros(6), p)
            if fault is not Fault.NONE:
                break
        if value in inside:
            assert fault is Fault.NONE, (value, msg)
        else:
            assert fault is Fault.SENSOR_RANGE and msg.startswith("leg 3 load pressure reading"), (value, msg)
            assert k == n, (value, k, n)   # the n-th frame in a row, not before


def test_sense_reports_fk_failure_and_leaves_the_pose() -> None:
    checks = SensorChecks(CFG, DT)
    s = _scratch()
    lengths = L0 + 0.25 * np.array([1, -1, 1, -1, 1, -1.0])  # in the stroke, no pose near pose 0 has them
    pose = np.zeros(6)
    code, _ = kc.sense(A, B, lengths, np.zeros(6), DT, checks.lim, checks.state, checks.stuck_count, checks.quiet_count,
                       checks.rail_count, np.zeros(6), np.zeros(6), FKP, pose, s["guess"], s["work"], L0, 0.005, np.zeros(6))
    assert code // 256 == kc.FK_CODE and code % 256 != mk.FK_OK
    assert np.all(pose == 0.0)


# ---------------------------------------------------------------- legs
def test_legs_matches_limiter_and_plain_reference() -> None:
    _, ll_k = _limiters()
    _, ll_p = _limiters()
    s = _scratch()
    ref = np.zeros((3, 6))
    target = L0 - 0.2
    meas = L0 + 0.001
    for k in range(400):
        rest, err = kc.legs(A, B, ll_k.buf, target, DT, ref, meas, FKP, s["guess"], s["units"], s["ra"], s["J"],
                            s["tmp6"], s["work"])
        ll_p.step(target, DT)
        np.testing.assert_array_equal(ll_k.buf, ll_p.buf)
        if k % 50 == 0:
            np.testing.assert_allclose(ref, _plain_reference_from_legs(ll_p.x, ll_p.v, ref[0]), atol=1e-9)
        assert rest == ll_p.at_rest_on(target)
        assert err == pytest.approx(np.max(np.abs(ll_p.x - meas)), abs=1e-15)


# ---------------------------------------------------------------- track
def _plain_track(pl: Limiter, ll: Limiter, target: np.ndarray) -> np.ndarray:
    """What the loop did before the kernel, when the stroke guard does not act: limit, IK, limit."""
    pl.step(target, DT)
    legs = PLATFORM.inverse_kinematics(pl.x)
    ll.step(legs, DT)
    return legs


def test_track_on_a_feasible_reference_matches_the_plain_chain() -> None:
    pl_k, ll_k = _limiters()
    pl_p, ll_p = _limiters()
    s = _scratch()
    ref = np.zeros((3, 6))
    leg_target = np.zeros(6)
    for k in range(600):
        t = k * DT
        # starts at rest, every axis at once, well inside every limit: a feasible reference
        target = np.array([0.02, -0.01, 0.015, 0.02, -0.01, 0.03]) * (1.0 - math.cos(2.0 * math.pi * t))
        mask, cut, err = kc.track(A, B, pl_k.buf, target, ll_k.buf, leg_target, DT, ref, L0, FKP, SOFT_LO, SOFT_HI,
                                  s["guess"], s["units"], s["ra"], s["J"], s["tmp6"], s["scr"], s["work"])
        legs = _plain_track(pl_p, ll_p, target)
        assert mask == 0 and not cut and ll_p.limited_mask == 0
        np.testing.assert_allclose(pl_k.buf, pl_p.buf, atol=1e-12)
        np.testing.assert_allclose(ll_k.buf[:3], ll_p.buf[:3], atol=1e-12)
        np.testing.assert_allclose(leg_target, legs, atol=1e-12)
        # the reference carries the angular velocity ω = T(q)·q̇, not the Euler rates; T(q) written
        # out here (roll φ, pitch θ, yaw ψ: columns roll, pitch, yaw rates), not the kernel's
        th, psi = pl_p.x[4], pl_p.x[5]
        T = np.array([[math.cos(psi) * math.cos(th), -math.sin(psi), 0.0],
                      [math.sin(psi) * math.cos(th), math.cos(psi), 0.0], [-math.sin(th), 0.0, 1.0]])
        np.testing.assert_allclose(ref[1], np.concatenate([pl_p.v[:3], T @ pl_p.v[3:]]), atol=1e-12)
        np.testing.assert_allclose(ref[2], np.concatenate([pl_p.a[:3], T @ pl_p.a[3:]]), atol=1e-9)
        assert err == pytest.approx(np.max(np.abs(ll_p.x - L0)), abs=1e-12)


def test_track_reference_angular_velocity_is_that_of_the_rotation_matrices() -> None:
    """ω of the reference against the rotation matrices alone (no T(q)): the limiter's pose of two
    successive cycles, R_k·R_{k-1}ᵀ ≈ I + [ω]×·dt. Pitch and yaw far from 0, where T(q) differs
    most from I: reading the wrong entries for them (the angles' slice instead of the whole pose,
    as the kernel once did) put 15 % of angular velocity error into the feed-forward, 0.04° rms of
    roll error on a multi-axis sum of sines."""
    from rtctl.model.reference import rotation

    pl, ll = _limiters()
    s = _scratch()
    ref = np.zeros((3, 6))
    leg_target = np.zeros(6)
    amp = np.array([0.0, 0.0, 0.0, 0.06, 0.08, 0.09])
    worst = 0.0
    for k in range(400):
        t = k * DT
        target = amp * (1.0 - math.cos(2.0 * math.pi * t))
        prev = pl.x.copy()
        kc.track(A, B, pl.buf, target, ll.buf, leg_target, DT, ref, L0, FKP, SOFT_LO, SOFT_HI, s["guess"], s["units"],
                 s["ra"], s["J"], s["tmp6"], s["scr"], s["work"])
        if k < 100:
            continue
        # the limiter's step is the mean rate over [t - dt, t]: the rotation from prev to now, at its midpoint
        w = (rotation(pl.x) - rotation(prev)) / DT @ (0.5 * (rotation(pl.x) + rotation(prev))).T
        omega = np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]]) * 0.5
        # T(q_k)·q̇ against the midpoint's rotation: O(dt·|q̇|) apart, far below the 15 % of the bug
        np.testing.assert_allclose(ref[1, 3:], omega, atol=0.01 * np.linalg.norm(omega) + 1e-9)
        worst = max(worst, float(np.linalg.norm(omega)))
    assert worst > 0.5   # rad/s: the check ran on a moving reference


CI_FAR = [0.0625, -1.0, -1.0, -1.0, -1.0, 0.125]


@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), st.integers(0, 1))
@settings(max_examples=40)
# found by CI: the last-resort guard clamped a leg onto the soft stroke without flagging it, and the
# commanded pose was left 42 µm past what the legs allow (legs != IK(pose))
@example(CI_FAR, 0)
def test_track_toward_any_far_pose_keeps_pose_and_leg_limits(far: list[float], start_moving: int) -> None:
    """The all-axes far step the README describes, from random far targets, on the kernel alone."""
    _track_far(far, start_moving)


def test_the_leg_guard_acts_toward_the_ci_far_pose_and_the_pose_limits_hold_around_it() -> None:
    """The pose limits are checked on the cycles the guard left alone, so an example where it acts
    must be among those run: this one (9 guarded cycles of 700 measured)."""
    assert 3 <= _track_far(CI_FAR, 0) <= 90


def _track_far(far: list[float], start_moving: int) -> int:
    """Track toward ``far`` for 0.7 s on the kernel; check the limits; return the guarded cycles."""
    pl, ll = _limiters()
    s = _scratch()
    ref = np.zeros((3, 6))
    leg_target = np.zeros(6)
    far_pose = np.array(far)
    poses, legs, guard = [], [], []
    for k in range(700):
        target = far_pose if (k > 5 or start_moving) else np.zeros(6)
        mask, _, _ = kc.track(A, B, pl.buf, target, ll.buf, leg_target, DT, ref, L0, FKP, SOFT_LO, SOFT_HI,
                              s["guess"], s["units"], s["ra"], s["J"], s["tmp6"], s["scr"], s["work"])
        poses.append(ref[0].copy())
        legs.append(ll.x.copy())
        guard.append(mask != 0)
    pose, leg = np.array(poses), np.array(legs)
    v = np.diff(pose, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    tol = 1 + 1e-6
    # the legs keep their limits always (the leg guard has the last word) ...
    assert leg.min() >= SOFT_LO - 1e-9 and leg.max() <= SOFT_HI + 1e-9
    # ... and the pose keeps its own unless the guard had to act (no acceptable pose step: rare, see
    # the README), which leaves the pose where the guarded legs put it
    assert np.mean(guard) < 0.02
    # so: position on every cycle; velocity between two cycles the guard left alone, acceleration
    # over three (before, an example where the guard ever acted had its pose limits not checked at all)
    free = ~np.array(guard)
    free_v = free[1:] & free[:-1]
    free_a = free_v[1:] & free_v[:-1]
    assert np.all(np.abs(pose) <= POSE_LIM * tol)
    assert np.all(np.abs(v[free_v]) <= POSE_V * tol)
    assert np.all(np.abs(a[free_a]) <= POSE_A * tol + 1e-6)
    lv = np.diff(leg, axis=0) / DT
    assert np.abs(lv).max() <= CFG.safety.leg_velocity_max_mps * tol
    assert np.abs(np.diff(lv, axis=0) / DT).max() <= CFG.safety.leg_acceleration_max_mps2 * tol + 1e-6
    # the commanded legs are the inverse kinematics of the commanded pose
    np.testing.assert_allclose(leg[-1], PLATFORM.inverse_kinematics(pose[-1]), atol=1e-9)
    return int(np.sum(~free))


# ---------------------------------------------------------------- record, histograms, ring
def test_record_writes_the_row_and_histograms_like_the_plain_code() -> None:
    ring = Ring(5)
    hk = [Histogram(100) for _ in range(3)]
    rng = np.random.default_rng(1)
    sl = ring.slices
    for k in range(7):
        ref = rng.normal(size=(3, 6))
        vecs = [rng.normal(size=6) for _ in range(5)]
        late, comp, plant = rng.uniform(0, 150, 3)
        kc.record(ring.data, ring.head, k * DT, k, 3, 0, late, comp, plant, k % 2 == 0, ref, *vecs,
                  hk[0].bins, hk[0].stats, hk[1].bins, hk[1].stats, hk[2].bins, hk[2].stats)
        ring.head += 1
        row = ring.last(1)[0]
        assert row[sl["t_s"]][0] == k * DT and row[sl["cycle"]][0] == k and row[sl["fresh"]][0] == (k % 2 == 0)
        assert row[sl["lateness_us"]][0] == late and row[sl["compute_us"]][0] == comp and row[sl["plant_us"]][0] == plant
        for name, v in zip(("ref_pose", "ref_velocity"), ref[:2]):
            np.testing.assert_array_equal(row[sl[name]], v)
        for name, v in zip(("cmd_lengths_m", "meas_lengths_m", "pressures_pa", "pose", "currents_ma"), vecs):
            np.testing.assert_array_equal(row[sl[name]], v)
        for h, value in zip(hk, (late, comp, comp - plant)):
            assert h.bins[min(int(max(value, 0.0)), 100)] >= 1
    assert [h.count for h in hk] == [7, 7, 7]


@given(st.lists(st.floats(-10.0, 3e4, allow_nan=False), min_size=1, max_size=200))
def test_hist_add_matches_a_plain_histogram(values: list[float]) -> None:
    bins, stats = np.zeros(1001, dtype=np.int64), np.zeros(3)
    for v in values:
        hist_add(bins, stats, v)
    clipped = [max(v, 0.0) for v in values]
    expect = np.zeros(1001, dtype=np.int64)
    for v in clipped:
        expect[min(int(v), 1000)] += 1
    np.testing.assert_array_equal(bins, expect)
    assert stats[0] == len(values) and stats[1] == max(clipped) and stats[2] == pytest.approx(sum(clipped))


@given(st.lists(st.integers(1, 9), min_size=1, max_size=12), st.integers(3, 7))
def test_ring_banks_keep_every_row_a_reader_can_ask_for(chunks: list[int], capacity: int) -> None:
    """Rows written in chunks, a freeze (bank switch) after each chunk when the other bank is free:
    ``rows`` returns exactly the rows a plain list says are still held, and a frozen bank is never
    written while it is busy."""
    ring = Ring(capacity)
    written: list[float] = []
    held_from = 0
    frozen_banks: list[tuple[int, int, int]] = []
    for n, chunk in enumerate(chunks):
        for _ in range(chunk):
            row = ring.next_row()
            for bank, _, _ in frozen_banks:
                assert not np.shares_memory(row, ring.banks[bank])
            row[:] = len(written)
            written.append(len(written))
            ring.commit()
        if n % 2 == 0:
            fr = ring.freeze()
            if fr is None:
                ring.release(frozen_banks.pop()[0])
                fr = ring.freeze()
            bank, start, end = fr
            np.testing.assert_array_equal(ring.frozen_rows(fr, end, capacity)[:, 0], written[start:end])
            frozen_banks.append(fr)
        rows, lost = ring.rows(0)
        assert rows.shape[0] + lost == len(written)
        np.testing.assert_array_equal(rows[:, 0], written[lost:])
        held_from = lost
    assert held_from >= 0


def test_packed_entry_points_match_the_kernels() -> None:
    """The loop's packed calls (one ``vec`` / ``geo`` / ``prm``) give what the kernels give."""
    geo, vec, prm = np.zeros((kc.N_GEO, 6)), np.zeros((kc.N_VEC, 6)), np.zeros(kc.N_PRM)
    geo[kc.G_A:kc.G_A + 3], geo[kc.G_B:kc.G_B + 3] = A, B
    prm[0:5], prm[kc.P_DT], prm[kc.P_SOFT_LO], prm[kc.P_SOFT_HI], prm[kc.P_SETTLED_TOL] = FKP, DT, SOFT_LO, SOFT_HI, 0.005
    prm[kc.P_SPACING] = DT   # a regular step (the loop sets it per cycle)
    vec[kc.V_MEAS] = PLATFORM.inverse_kinematics(np.array([0.01, 0, 0.02, 0, 0.01, 0]))
    vec[kc.V_PARK] = L0 - 0.35
    vec[kc.V_POSE_TARGET] = [0.3, -0.2, 0.1, 0.2, 0.0, -0.3]
    chk = SensorChecks(CFG, DT)
    r_p = kc.sense_packed(geo, vec, prm, DT, chk.lim, chk.state, chk.counts, mk.new_work())
    chk2, pose, s = SensorChecks(CFG, DT), np.zeros(6), _scratch()
    r_k = kc.sense(A, B, vec[kc.V_MEAS], vec[kc.V_PRESS], DT, chk2.lim, chk2.state, chk2.stuck_count,
                   chk2.quiet_count, chk2.rail_count, vec[kc.V_CUR], vec[kc.V_NULL], FKP, pose, s["guess"], s["work"], vec[kc.V_PARK], 0.005, vec[kc.V_HOME])
    assert r_p == r_k and np.array_equal(vec[kc.V_POSE], pose)
    (pl_p, ll_p), (pl_k, ll_k) = _limiters(), _limiters()
    for b in (pl_k.buf, ll_k.buf):
        b[H] = DT   # the velocity spacing the packed calls set from prm[P_SPACING]
    ref, leg_target, scr = np.zeros((3, 6)), np.zeros(6), np.zeros(kc.TRACK_SCRATCH)
    for _ in range(50):
        out_p = kc.track_packed(geo, vec, prm, pl_p.buf, ll_p.buf, np.zeros(kc.TRACK_SCRATCH), mk.new_work())
        out_k = kc.track(A, B, pl_k.buf, vec[kc.V_POSE_TARGET], ll_k.buf, leg_target, DT, ref, vec[kc.V_MEAS], FKP,
                         SOFT_LO, SOFT_HI, s["guess"], s["units"], s["ra"], s["J"], s["tmp6"], scr, s["work"])
        assert out_p == out_k
    np.testing.assert_array_equal(vec[kc.V_REF:kc.V_REF + 3], ref)
    np.testing.assert_array_equal(ll_p.buf, ll_k.buf)
    vec[kc.V_LEG_TARGET] = L0 - 0.1
    out_p = kc.legs_packed(geo, vec, prm, ll_p.buf, mk.new_work())
    out_k = kc.legs(A, B, ll_k.buf, vec[kc.V_LEG_TARGET], DT, ref, vec[kc.V_MEAS], FKP, s["guess"], s["units"], s["ra"],
                    s["J"], s["tmp6"], s["work"])
    assert out_p == out_k and np.array_equal(vec[kc.V_REF:kc.V_REF + 3], ref)
    vec[kc.V_BRAKE_X0], vec[kc.V_BRAKE_V0] = ll_k.x, [0.1, -0.1, 0.2, 0.0, 0.05, -0.3]
    out_p = kc.brake_packed(geo, vec, prm, ll_p.buf, 0.05, 0.4, mk.new_work())
    out_k = kc.brake(A, B, ll_k.buf, vec[kc.V_BRAKE_X0], vec[kc.V_BRAKE_V0], 0.05, 0.4, ref, vec[kc.V_MEAS], FKP,
                     s["guess"], s["units"], s["ra"], s["J"], s["tmp6"], s["work"])
    assert out_p == out_k and np.array_equal(vec[kc.V_REF:kc.V_REF + 3], ref)
    np.testing.assert_array_equal(ll_p.buf, ll_k.buf)
    data_p, data_k = np.zeros((2, Ring(1).width)), np.zeros((2, Ring(1).width))
    bins, stats = np.zeros((3, 101), dtype=np.int64), np.zeros((3, 3))
    hk = [Histogram(100) for _ in range(3)]
    kc.record_packed(data_p, 1, 0.5, 7, 3, 0, 12.0, 40.0, 15.0, True, vec, ll_p.buf, prm, bins, stats)
    kc.record(data_k, 1, 0.5, 7, 3, 0, 12.0, 40.0, 15.0, True, ref, ll_k.x, vec[kc.V_MEAS], vec[kc.V_PRESS],
              vec[kc.V_POSE], vec[kc.V_CUR], hk[0].bins, hk[0].stats, hk[1].bins, hk[1].stats, hk[2].bins, hk[2].stats)
    np.testing.assert_array_equal(data_p, data_k)
    np.testing.assert_array_equal(bins, np.array([h.bins for h in hk]))
