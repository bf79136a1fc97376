"""limit3-style limiter: never passes a position limit, never exceeds v_max or a_max, no overshoot
on a step, feasible references pass unchanged. Checked against brute-force simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rtctl.executive.limits import Limiter, max_speed_within, stop_distance

DT = 1e-3


def _brake_distance_by_simulation(v: float, a: float, dt: float) -> float:
    d = 0.0
    while v > 0:
        v = max(v - a * dt, 0.0)
        d += v * dt
    return d


@given(st.floats(0.0, 2.0), st.floats(0.05, 50.0))
@settings(max_examples=300, deadline=None)
def test_stop_distance_matches_simulation(v: float, a: float) -> None:
    assert stop_distance(v, a, DT) == pytest.approx(_brake_distance_by_simulation(v, a, DT), rel=1e-9, abs=1e-12)


@given(st.floats(1e-7, 1.0), st.floats(0.05, 50.0))
@settings(max_examples=300, deadline=None)
def test_max_speed_within_is_the_largest_safe_speed(room: float, a: float) -> None:
    v = max_speed_within(room, a, DT)
    assert v * DT + stop_distance(v, a, DT) <= room * (1 + 1e-9) + 1e-15
    w = v * (1 + 1e-6) + 1e-12
    assert w * DT + stop_distance(w, a, DT) > room


def _run(lim: Limiter, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xs, vs, acc = [], [], []
    for t in targets:
        lim.step(np.atleast_1d(t), DT)
        xs.append(lim.x.copy())
        vs.append(lim.v.copy())
        acc.append(lim.a.copy())
    return np.array(xs), np.array(vs), np.array(acc)


@given(st.lists(st.floats(-3.0, 3.0), min_size=1, max_size=12), st.integers(1, 400),
       st.floats(0.01, 1.0), st.floats(0.1, 20.0), st.floats(0.05, 0.5))
@settings(max_examples=200, deadline=None)
def test_random_jumping_targets_never_break_a_limit(levels, hold, v_max, a_max, half_range) -> None:
    lim = Limiter([-half_range], [half_range], [v_max], [a_max])
    lim.reset(np.array([0.0]))
    targets = np.repeat(np.array(levels), hold)
    x, v, a = _run(lim, targets)
    assert np.all(x >= -half_range - 1e-12) and np.all(x <= half_range + 1e-12)
    assert np.all(np.abs(v) <= v_max * (1 + 1e-12))
    assert np.all(np.abs(a) <= a_max * (1 + 1e-9))
    # velocity is the exact difference of positions: no hidden jump
    assert np.allclose(np.diff(x[:, 0]), v[1:, 0] * DT, atol=1e-15)


@pytest.mark.parametrize("distance, v_max, a_max", [(0.3, 0.1, 0.5), (0.02, 0.5, 10.0), (1e-5, 0.1, 1.0),
                                                    (-0.25, 0.2, 2.0), (0.123456, 0.05, 0.3)])
def test_step_from_rest_no_overshoot_near_optimal_time(distance, v_max, a_max) -> None:
    lim = Limiter([-1.0], [1.0], [v_max], [a_max])
    lim.reset(np.array([0.0]))
    n = 20000
    x, v, _ = _run(lim, np.full(n, distance))
    s = math.copysign(1.0, distance)
    assert np.all(s * x[:, 0] <= abs(distance) + 1e-12), "overshoot"
    assert np.all(s * np.diff(x[:, 0]) >= -1e-15), "moved backwards"
    arrived = int(np.argmax(np.abs(x[:, 0] - distance) <= 1e-12))
    assert abs(x[arrived, 0] - distance) <= 1e-12 and np.all(np.abs(x[arrived:, 0] - distance) <= 1e-12)
    d = abs(distance)
    t_opt = 2 * math.sqrt(d / a_max) if d <= v_max**2 / a_max else d / v_max + v_max / a_max
    assert arrived * DT <= t_opt * 1.02 + 5 * DT
    assert arrived * DT >= t_opt * 0.98 - 5 * DT


def test_fast_target_runs_into_limit_and_stops_on_it() -> None:
    lim = Limiter([-0.1], [0.1], [0.5], [2.0])
    lim.reset(np.array([0.0]))
    targets = np.linspace(0.0, 5.0, 5000)  # 1 m/s toward and far beyond the limit
    x, v, a = _run(lim, targets)
    assert x.max() <= 0.1 + 1e-12
    assert x[-1, 0] == pytest.approx(0.1, abs=1e-12) and v[-1, 0] == 0.0
    assert np.all(np.abs(a) <= 2.0 * (1 + 1e-9))


def test_feasible_reference_passes_unchanged() -> None:
    t = np.arange(3000) * DT
    ref = 0.02 * (1 - np.cos(2 * np.pi * 1.0 * t))  # starts at rest; 0.126 m/s, 0.79 m/s² peak
    lim = Limiter([-0.1], [0.1], [0.5], [5.0])
    lim.reset(np.array([0.0]))
    x, _, _ = _run(lim, ref)
    assert np.max(np.abs(x[:, 0] - ref)) < 1e-12
    # a sine that starts moving (a velocity jump) is caught up with, then passes unchanged
    lim.reset(np.array([0.0]))
    x, _, a = _run(lim, 0.02 * np.sin(2 * np.pi * t))
    assert np.all(np.abs(a) <= 5.0 * (1 + 1e-9))
    assert np.max(np.abs(x[1000:, 0] - 0.02 * np.sin(2 * np.pi * t[1000:]))) < 1e-12


@pytest.mark.parametrize("gap_s", [0.005, 0.014, 0.02, 0.05])
def test_feasible_reference_passes_unchanged_over_a_late_step(gap_s) -> None:
    """A loop that ran late steps once by ``gap_s``, then by periods again. The limiter's velocities
    are the means over their steps, (dt_last + dt)/2 apart: given that spacing, a feasible
    reference (0.79 m/s² of 5 at its peak) still passes unchanged on the late step and the steps
    after it, and the acceleration it reports is the reference's own second difference on the
    uneven times (within the sine's jerk over the spacing). Spaced by dt instead, the first step
    after a 14 ms one could change the velocity by a·1 ms where the reference needed a·7.5 ms: the
    limiter chased a reference it could follow, and its velocity rang for cycles."""
    times = np.concatenate([np.arange(500) * DT, 0.499 + gap_s + np.arange(400) * DT])
    ref = 0.02 * (1 - np.cos(2 * np.pi * times))   # the late step ends at the peak deceleration
    lim = Limiter([-0.1], [0.1], [0.5], [5.0])
    lim.reset(np.array([0.0]))
    steps = np.diff(times, prepend=-DT)
    last = DT
    xs, accs, masks = [], [], []
    for x_ref, dt in zip(ref, steps):
        lim.step(np.array([x_ref]), dt, 0.5 * (dt + last))
        last = dt
        xs.append(lim.x[0])
        accs.append(lim.a[0])
        masks.append(lim.limited_mask)
    assert masks == [0] * len(masks)
    assert np.max(np.abs(np.array(xs) - ref)) < 1e-12
    v_mean = np.diff(ref) / np.diff(times)                   # the mean velocity of each step
    spacing = 0.5 * (np.diff(times)[1:] + np.diff(times)[:-1])
    expected = np.diff(v_mean) / spacing
    jerk_s = (2 * np.pi) ** 3 * 0.02 * spacing               # the sine's jerk over the spacing
    assert np.all(np.abs(np.array(accs)[2:] - expected) <= jerk_s + 1e-9)


def test_limits_changed_under_a_moving_output_brake_at_a_max() -> None:
    lim = Limiter([-1.0], [1.0], [1.0], [1.0])
    lim.reset(np.array([0.0]), np.array([1.0]))
    lim.x_max[:] = 0.05  # now too close to stop in time: braking must stay within a_max
    _, v, a = _run(lim, np.full(3000, 0.05))
    assert np.all(np.abs(a) <= 1.0 * (1 + 1e-9))
    assert v[-1, 0] == pytest.approx(0.0, abs=1e-9)


def test_channels_are_independent() -> None:
    lim = Limiter([-1, -1, -1], [1, 1, 1], [0.1, 0.2, 0.3], [1.0, 1.0, 1.0])
    lim.reset(np.zeros(3))
    for _ in range(5200):  # 0.5 m at 0.1 m/s, 1 m/s²: 5.1 s
        lim.step(np.array([0.5, -0.5, 0.0]), DT)
    assert np.allclose(lim.x, [0.5, -0.5, 0.0], atol=1e-12)
    assert lim.at_rest_on(np.array([0.5, -0.5, 0.0]))
