"""The pose-space motion generator on its own (rtctl.control.motion): straight lines, bounds checked
by finite differences of what it produced, valve speeds by an orifice law written out here, the
envelope by inverse kinematics, and the way it follows sources sampled every cycle and streams."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl import config
from rtctl.control.motion import MotionBounds, MotionGenerator
from rtctl.model import Platform

DT = 0.001
DEG = math.pi / 180.0
#: The issue's full multi-axis step (m, rad).
FULL_STEP = np.array([0.08, -0.05, 0.10, 6 * DEG, -4 * DEG, 3 * DEG])
#: The load pressure of a leg holding the default platform at rest, about (Pa).
STATIC_PL = 3.2e6


@pytest.fixture(scope="module")
def rig():
    cfg = config.load_dict({})
    return cfg, Platform(cfg)


#: The bounds these tests are written for (not the shipped defaults, which are tuned for the rig).
BOUNDS = {"linear_velocity_mps": 0.4, "angular_velocity_radps": 0.4, "linear_acceleration_mps2": 4.0,
          "angular_acceleration_radps2": 4.0, "linear_jerk_mps3": 40.0, "angular_jerk_radps3": 40.0,
          "leg_acceleration_mps2": 6.0, "valve_margin": 0.8}


def _gen(rig, **motion):
    _, pl = rig
    cfg = config.load_dict({"control": {"motion": {**BOUNDS, **motion}}})
    b = MotionBounds.from_config(cfg)
    return MotionGenerator(pl.A, pl.B, DT, b), b


def _run(g, targets, pl=STATIC_PL):
    """Feed one target per cycle (None: feed nothing), step; the generated poses (n, 6)."""
    out = np.empty((len(targets), 6))
    p = np.full(6, pl)
    for k, t in enumerate(targets):
        if t is not None:
            g.feed(t, p)
        g.step()
        out[k] = g.x
    return out


#: The jerk bound holds for each plan's cubic pieces; the third difference of the sampled poses spans
#: up to four of them (a plan each cycle while catching up a moving target) and sees up to 0.2 % more.
JERK_FD = 1.01


def _derivatives(x):
    v = np.diff(x, axis=0) / DT
    a = np.diff(v, axis=0) / DT
    j = np.diff(a, axis=0) / DT
    return v, a, j


def _orifice_speed(p_load, cfg, margin, extending):
    """v = margin·Q_N·sqrt((p_s − p_r ∓ p_L)/Δp_N)/A, written out independently of the module."""
    h, v = cfg.hydraulics, cfg.valve
    drop = h.supply_pressure_pa - h.return_pressure_pa + (-p_load if extending else p_load)
    return margin * v.rated_flow_m3ps * math.sqrt(max(drop, 0.0) / v.rated_drop_pa) / h.piston_area_m2


def test_a_step_from_rest_runs_on_the_straight_line_within_every_bound(rig) -> None:
    cfg, pl = rig
    g, b = _gen(rig)
    g.reset(np.zeros(6))
    x = _run(g, [FULL_STEP] * 1500)
    arrive = int(np.argmax(np.all(x == FULL_STEP, axis=1)))
    assert 0 < arrive < 700 and np.all(x[arrive:] == FULL_STEP), arrive   # lands exactly, and stays
    # every pose on the segment between start and target, at a progress that only grows
    s = x @ FULL_STEP / (FULL_STEP @ FULL_STEP)
    off = x - np.outer(s, FULL_STEP)
    assert np.abs(off).max() < 1e-12, np.abs(off).max()
    assert np.all(np.diff(s) >= -1e-15) and s.min() >= 0.0 and s.max() <= 1.0 + 1e-15
    v, a, j = _derivatives(np.vstack([np.zeros((3, 6)), x]))
    assert np.all(np.abs(v) <= b.v_nom * (1 + 1e-9))
    assert np.all(np.abs(a) <= b.a_nom * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(j) <= b.j_nom * JERK_FD)
    # and no leg faster than its valve gives at the load pressure (the orifice law, margin 0.8)
    legs = np.array([pl.inverse_kinematics(p) for p in x])
    lv = np.diff(legs, axis=0) / DT
    v_ext = _orifice_speed(STATIC_PL, cfg, b.valve_margin, True)
    v_ret = _orifice_speed(STATIC_PL, cfg, b.valve_margin, False)
    assert lv.max() <= v_ext * 1.01 and -lv.min() <= v_ret * 1.01, (lv.max(), v_ext, lv.min(), v_ret)
    assert lv.max() > 0.9 * v_ext, "the valve bound was not the one that limited this step"


@pytest.mark.parametrize("d_m, factor", [(0.02, 3.0), (0.04, 1.5), (0.06, 1.0), (0.12, 1.0)])
def test_a_short_step_from_rest_gets_the_raised_jerk_and_a_long_one_the_nominal(rig, d_m, factor) -> None:
    """control.motion.short_move_*: a heave step from rest of d runs at min(3, 0.06 m / d) × the
    jerk bound (measured by finite differences of the sampled poses: the peak jerk is that, not
    more and not less), velocity and acceleration still within theirs; it lands exactly."""
    g, b = _gen(rig, short_move_jerk_factor=3.0, short_move_m_rad=0.06)
    g.reset(np.zeros(6))
    step = np.array([0.0, 0.0, d_m, 0.0, 0.0, 0.0])
    x = _run(g, [step] * 1000)
    assert np.all(x[-1] == step)
    v, a, j = _derivatives(np.vstack([np.zeros((3, 6)), x]))
    peak = np.abs(j[:, 2]).max()
    assert 0.97 * factor * b.j_nom[2] <= peak <= factor * b.j_nom[2] * JERK_FD, (peak, factor * b.j_nom[2])
    assert np.all(np.abs(v) <= b.v_nom * (1 + 1e-9)) and np.all(np.abs(a) <= b.a_nom * (1 + 1e-6) + 1e-9)


def test_a_heavier_load_pressure_slows_the_extending_legs_by_the_orifice_law(rig) -> None:
    cfg, pl = rig
    heave = np.array([0.0, 0.0, 0.12, 0.0, 0.0, 0.0])
    peaks = {}
    for p_load in (3.2e6, 16e6):
        g, b = _gen(rig)
        g.reset(np.zeros(6))
        x = _run(g, [heave] * 1500, pl=p_load)
        legs = np.array([pl.inverse_kinematics(p) for p in x])
        peaks[p_load] = (np.diff(legs, axis=0) / DT).max()
    # at 16 MPa the valve is the bound: the legs run at what the orifice law gives, no faster
    v16 = _orifice_speed(16e6, cfg, b.valve_margin, True)
    assert 0.97 * v16 <= peaks[16e6] <= 1.01 * v16, (peaks[16e6], v16)
    # at the static load the axis bound (0.4 m/s heave) is the tighter one, and it is faster
    assert peaks[3.2e6] > 1.2 * peaks[16e6], peaks


def test_a_smooth_source_sampled_every_cycle_passes_unchanged(rig) -> None:
    """A smooth source within the bounds is followed exactly, without a single plan once started."""
    g, _ = _gen(rig)
    g.reset(np.zeros(6))
    t = np.arange(4000) * DT
    # starts at rest (1 − cos ramp of amplitude) so that nothing in it is beyond the bounds
    env = np.minimum(t / 1.0, 1.0)
    env = 0.5 - 0.5 * np.cos(math.pi * env)
    src = np.zeros((t.size, 6))
    src[:, 0] = 0.03 * env * np.sin(2 * math.pi * 1.0 * t)
    src[:, 4] = 0.6 * DEG * env * np.sin(2 * math.pi * 1.5 * t)
    _, _, j_src = _derivatives(src)
    # inside the bounds with room: a source is followed without a plan while its jerk is within half
    # the bound (the other half is what a landing on a knot may add)
    assert np.abs(j_src).max() < 0.4 * 40.0
    x = _run(g, list(src))
    assert np.abs(x - src).max() < 1e-7, np.abs(x - src).max(axis=0)   # 1.5e-8 measured
    assert g.jumps == 0 and g.errors == 0 and g.replans <= 3, (g.jumps, g.errors, g.replans)  # followed, not planned


def test_a_source_sampled_by_an_overrunning_loop_stays_on_its_path(rig) -> None:
    """A loop that overruns (a slow bridge read, a stall) skips periods: the same smooth source is
    then sampled 1, 2 or 3 ms apart, irregularly. Each sample is at the loop's own time, so the
    generator must take the time between them as it is, not round it to a knot period it
    estimated: the generated pose stays on the source (no wobble, no overshoot of its stops)."""
    g, _ = _gen(rig)
    g.reset(np.zeros(6), 0.0)
    rng = np.random.default_rng(3)
    # a 20 mm heave step the script blends in over 0.5 s and back, held 0.5 s between
    def source(t: float) -> np.ndarray:
        u = np.clip((t % 2.0) / 0.5, 0.0, 1.0) if (t % 2.0) < 1.0 else 1.0 - np.clip(((t % 2.0) - 1.0) / 0.5, 0.0, 1.0)
        p = np.zeros(6)
        p[2] = 0.02 * (0.5 - 0.5 * math.cos(math.pi * u))
        return p
    k, worst, lo, hi = 0, 0.0, 0.0, 0.0
    while k * DT < 6.0:
        k += int(rng.choice([1, 1, 1, 2, 2, 3]))      # periods skipped at random, as in an overrun storm
        t_s = k * DT
        g.feed(source(t_s), np.full(6, STATIC_PL), t_s)
        g.step(t_s)
        worst = max(worst, abs(g.x[2] - source(t_s)[2]))
        lo, hi = min(lo, g.x[2]), max(hi, g.x[2])
    assert g.jumps == 0 and g.errors == 0, (g.jumps, g.errors)
    assert worst < 1e-4, f"{worst * 1e3:.3f} mm off the source"   # follows it within 0.1 mm
    assert lo > -1e-5 and hi < 0.02 + 1e-5, (lo, hi)               # never past its stops


def test_a_60_hz_stream_is_followed_without_its_steps_and_without_delay(rig) -> None:
    """A host at 60 Hz (knots held between datagrams, one dropped in 20): the generated motion
    keeps within 1.5 mm of the continuous motion the host samples, with no step per datagram
    (jerk within the bound), once the stream has run for a second."""
    g, b = _gen(rig)
    g.reset(np.zeros(6))
    n = 5000
    t = np.arange(n) * DT
    env = 0.5 - 0.5 * np.cos(math.pi * np.minimum(t / 1.0, 1.0))
    truth = np.zeros((n, 6))
    truth[:, 0] = 0.05 * env * np.sin(2 * math.pi * 0.8 * t)
    truth[:, 2] = 0.03 * env * np.sin(2 * math.pi * 0.5 * t + 1.0)
    truth[:, 5] = 3 * DEG * env * np.sin(2 * math.pi * 0.3 * t)
    feed, held, k_dgram = [], None, 0
    for k in range(n):
        if k % 17 == 0:  # ~60 Hz
            k_dgram += 1
            if k_dgram % 20:
                held = truth[k].copy()
        feed.append(held)
    x = _run(g, feed)
    err = np.abs(x - truth)[1000:]
    assert err[:, :3].max() < 1.5e-3, err[:, :3].max(axis=0)
    assert err[:, 3:].max() < 0.05 * DEG, np.degrees(err[:, 3:].max(axis=0))
    _, _, j = _derivatives(x)
    assert np.all(np.abs(j) <= b.j_nom * JERK_FD), np.abs(j).max(axis=0)
    assert g.jumps <= 1   # at most the stream's first datagram


def test_a_teleport_in_motion_is_reached_without_overshoot_and_within_the_jerk(rig) -> None:
    g, b = _gen(rig)
    g.reset(np.zeros(6))
    t = np.arange(1500) * DT
    moving = np.zeros((1500, 6))
    moving[:, 1] = 0.02 * (0.5 - 0.5 * np.cos(math.pi * np.minimum(t / 0.7, 1.0)))
    far = np.array([-0.06, 0.09, 0.05, -3 * DEG, 2 * DEG, -5 * DEG])
    feed = list(moving) + [far] * 2000
    x = _run(g, feed)
    _, a, j = _derivatives(np.vstack([np.zeros((3, 6)), x]))
    assert np.all(np.abs(a) <= b.a_nom * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(j) <= b.j_nom * JERK_FD)
    assert np.all(x[-1] == far)
    # no axis passes the teleport target (each stays between where it was and where it goes)
    after = x[1500:]
    lo, hi = np.minimum(x[1499], far), np.maximum(x[1499], far)
    assert np.all(after >= lo - 1e-9) and np.all(after <= hi + 1e-9)


def test_a_target_beyond_the_stroke_stops_at_the_envelope_on_the_line(rig) -> None:
    cfg, pl = rig
    g, b = _gen(rig)
    g.reset(np.zeros(6))
    beyond = np.array([0.0, 0.0, 0.29, 0.2, 0.0, 0.0])   # inside the pose limits, legs past the stroke
    assert pl.inverse_kinematics(beyond).max() > b.leg_max_m
    x = _run(g, [beyond] * 3000)
    assert g.envelope_limited == 1
    legs = np.array([pl.inverse_kinematics(p) for p in x])
    assert legs.max() <= b.leg_max_m + 1e-9 and legs.min() >= b.leg_min_m - 1e-9
    assert legs[-1].max() > b.leg_max_m - 1e-5          # it went as far as the stroke lets it
    s = x[-1] @ beyond / (beyond @ beyond)
    assert 0.3 < s < 1.0 and np.abs(x[-1] - s * beyond).max() < 1e-12


def test_a_stop_in_motion_comes_to_rest_without_coming_back(rig) -> None:
    g, b = _gen(rig)
    g.reset(np.zeros(6))
    t = np.arange(1200) * DT
    src = np.zeros((1200, 6))
    src[:, 0] = 0.2 * (t - 0.35) * (t > 0.35)          # a ramp at 0.2 m/s after 0.35 s (a catch-up first)
    src[:, 3] = 0.1 * t
    x = list(_run(g, list(src)))
    v0 = g.v.copy()
    assert abs(v0[0] - 0.2) < 1e-6 and abs(v0[3] - 0.1) < 1e-6, v0   # caught up, on the ramp
    g.stop()
    x += list(_run(g, [None] * 800))
    x = np.array(x)[1199:]
    v, a, j = _derivatives(x)
    assert np.all(v[:, 0] >= -1e-12) and np.all(v[:, 3] >= -1e-12)
    assert g.at_rest and np.all(np.diff(x[-100:], axis=0) == 0.0)
    assert np.all(np.abs(j) <= b.j_nom * JERK_FD)


@pytest.mark.parametrize("bind", [False, True], ids=["dispatcher", "bound"])
def test_the_one_call_cycle_does_what_feed_then_step_does(rig, bind) -> None:
    """``cycle`` (the executive's call: feed and step in one kernel while no ruckig is needed) must
    leave the generator exactly where ``feed`` then ``step`` leave it, on every path: following a
    smooth source, a 60 Hz stream's plans, a teleport in motion (a stop, then the jump), a target
    beyond the stroke, a pause, an overrunning loop, a park's stop. Checked cycle by cycle, state
    and counters, bound to owned arrays (as the executive does) and through the dispatcher."""
    from rtctl.control.motion import FOLLOW, MODE, PLAN, REST, STOP

    a, _ = _gen(rig)
    c, _ = _gen(rig)
    for g in (a, c):
        g.reset(np.zeros(6), 0.0)
    target, pressures, out = np.zeros(6), np.full(6, STATIC_PL), np.zeros(6)
    if bind:
        c.bind(target, pressures, out)
    t = np.arange(4000) * DT
    smooth = np.zeros((4000, 6))
    smooth[:, 0] = 0.03 * np.sin(2 * math.pi * 0.5 * t)
    smooth[:, 4] = 2 * DEG * np.sin(2 * math.pi * 0.7 * t)
    far = np.array([-0.06, 0.09, 0.05, -3 * DEG, 2 * DEG, -5 * DEG])
    beyond = np.array([0.0, 0.0, 0.29, 0.2, 0.0, 0.0])
    plan: list[tuple[int, np.ndarray | None]] = []   # (periods since the last cycle, target or None)
    plan += [(1, smooth[k]) for k in range(600)]                                   # followed
    plan += [(2, None), (3, None)] + [(1, smooth[k]) for k in range(605, 700)]     # overruns, followed
    plan += [(1, smooth[600 + 17 * (k // 17)]) for k in range(600)]                # a 60 Hz stream
    plan += [(1, far)] * 900                                                       # teleport in motion
    plan += [(1, None)] * 150 + [(3, None)] * 5                                    # pause (at rest)
    plan += [(1, beyond)] * 700                                                    # the envelope
    plan += [(1 + k % 3, smooth[k]) for k in range(0, 900)]                        # an overrunning loop
    plan += [("stop", None)] + [(1, None)] * 400                                   # a park's stop
    modes, k_t = set(), 0
    for i, (periods, tgt) in enumerate(plan):
        if periods == "stop":
            a.stop()
            c.stop()
            continue
        k_t += periods
        t_s = k_t * DT
        if tgt is not None:
            a.feed(tgt, pressures, t_s)
            target[:] = tgt
        a.step(t_s)
        c.cycle(target if tgt is not None else None, pressures, t_s, out)
        modes.add(int(a.sc[MODE]))
        assert np.array_equal(a.st, c.st) and np.array_equal(a.sc, c.sc), f"cycle {i} (t = {t_s:.3f} s)"
        assert np.array_equal(out, c.x), f"cycle {i}: out is not the generated pose"
    assert modes == {REST, FOLLOW, PLAN, STOP}, modes
    assert a.jumps >= 2 and a.envelope_limited >= 1 and a.replans > 10, (a.jumps, a.envelope_limited, a.replans)
