"""Position, velocity and acceleration limiter with stopping-distance look-ahead (like LinuxCNC's
``limit3``), one independent channel per axis, for commanded poses and commanded leg lengths.

Discrete model, per channel and cycle of length dt: ``v' = v + Δv`` with ``|Δv| ≤ a_max·dt``,
``|v'| ≤ v_max``, ``x' = x + v'·dt``. On uneven steps (a loop that ran late) ``v`` and ``v'`` are
the mean velocities over their own steps, which lie ``h = (dt_last + dt)/2`` apart (row ``H``; 0:
dt): the acceleration is ``Δv/h``, and the velocity change allowed ``a_max·max(h, dt)``. With
``a_max·dt`` alone the first regular step after a 14 ms stall of the loop missed a feasible
reference that accelerated at 0.8 rad/s² (of 5): the limiter chased it, its velocity rang for four
cycles and the inverse-dynamics feed-forward turned that into ±10 mA on the valves. Never less than
``a_max·dt``, so that full braking stays allowed on a long step (the invariant below).

From velocity v > 0 the shortest stop at full deceleration travels exactly
``D(v) = dt · Σ_{k≥1} max(v − k·a·dt, 0)``. The limiter keeps the invariant ``x + D(v) ≤ x_max`` (and the mirror image for ``x_min``); choosing ``v' = v − a·dt`` always keeps
it (``x + v'dt + D(v') = x + D(v)``), so once inside, the output can never pass a position limit,
whatever the target does. That is the property the tests check hard, because limit3 had overshoot
bugs for years.

Tracking: when the target's next position is reachable in one step without breaking a limit, at a
speed relative to the target that the next cycle can cancel, the output lands on it exactly (a
feasible reference passes unchanged); otherwise it chases the target
with the largest approach speed from which it can still stop at the target relative to the target's
own velocity.

Pure numerics (numba, cache=True), no I/O and no clock: ``dt`` is an argument.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["Limiter", "stop_distance", "max_speed_within", "limiter_step", "at_rest_on", "spacing_s"]


@njit(cache=True)
def stop_distance(v: float, a: float, dt: float) -> float:
    """D(|v|): the distance travelled while braking from speed |v| at a per cycle dt (m or rad)."""
    v = abs(v)
    step = a * dt
    n = math.floor(v / step)
    return dt * (n * v - step * n * (n + 1) / 2.0)


@njit(cache=True)
def max_speed_within(room: float, a: float, dt: float) -> float:
    """Largest speed v ≥ 0 with ``v·dt + D(v) ≤ room`` (0 when room ≤ 0): one more step, then a stop."""
    if room <= 0.0:
        return 0.0
    step = a * dt
    # on v in [n·step, (n+1)·step): v·dt + D(v) = dt·((n+1)·v − step·n(n+1)/2), increasing in v
    guess = a * (-dt + math.sqrt(dt * dt + 2.0 * room / a))
    n = max(int(math.floor(guess / step)) - 2, 0)
    while True:
        v = (room / dt + step * n * (n + 1) / 2.0) / (n + 1)
        if v < (n + 1) * step:
            return max(v, n * step)
        n += 1


@njit(cache=True)
def _limit_step(x: np.ndarray, v: np.ndarray, target: np.ndarray, target_prev: np.ndarray,
                x_min: np.ndarray, x_max: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                dt: float, out_a: np.ndarray, h: float) -> int:
    """Advance every channel one cycle in place; returns a bit mask of channels that were limited
    (chased rather than landed on, or whose target lay outside [x_min, x_max] and was clamped).
    ``h`` (s): the time from the last step's velocity to this one's (see the module's docstring)."""
    limited = 0
    for i in range(x.shape[0]):
        lo_x = x_min[i]
        hi_x = x_max[i]
        t_new = min(max(target[i], lo_x), hi_x)
        if t_new != target[i]:  # a clamped target is landed on without a chase: limited all the same
            limited |= 1 << i
        t_old = min(max(target_prev[i], lo_x), hi_x)
        vt = (t_new - t_old) / dt
        dv = a_max[i] * max(h, dt)
        # feasible velocity interval
        lo = max(v[i] - dv, -v_max[i])
        hi = min(v[i] + dv, v_max[i])
        up = max_speed_within(hi_x - x[i], a_max[i], dt)
        down = max_speed_within(x[i] - lo_x, a_max[i], dt)
        hi = min(hi, up)
        lo = max(lo, -down)
        if lo > hi:  # started outside the invariant (limits changed under it): brake as hard as allowed
            lo = hi = max(v[i] - dv, -v_max[i]) if v[i] > 0 else min(v[i] + dv, v_max[i])
        direct = (t_new - x[i]) / dt
        # land on the target only at a relative speed the next cycle can cancel (D(direct - vt) = 0)
        if lo <= direct <= hi and abs(direct - vt) <= a_max[i] * dt:
            vn = direct
        else:
            # chase: e shrinks by (v' - vt)·dt per cycle; approach no faster than lets it stop at 0
            e = t_old - x[i]
            rel = max_speed_within(abs(e), a_max[i], dt)
            want = vt + (rel if e > 0 else -rel)
            vn = min(max(want, lo), hi)
            limited |= 1 << i
        out_a[i] = (vn - v[i]) / h
        v[i] = vn
        x[i] = x[i] + vn * dt
    return limited


#: Rows of a limiter's packed state (``Limiter.buf``, shape (N_ROWS, n)). ``H``: the velocity
#: spacing of the next step (s, every channel the same; 0: the step's dt).
X, V, A, PREV, XMIN, XMAX, VMAX, AMAX, H = range(9)
N_ROWS = 9


@njit(cache=True)
def spacing_s(buf: np.ndarray, dt: float) -> float:
    """The velocity spacing of a step of ``dt`` (s): row ``H``, or ``dt`` when it is unset."""
    h = buf[H, 0]
    return h if h > 0.0 else dt


@njit(cache=True)
def limiter_step(buf: np.ndarray, target: np.ndarray, dt: float) -> int:
    """One cycle of the limiter whose packed state is ``buf`` (rows X … AMAX) toward ``target``;
    returns the mask of limited channels. The compiled cycle kernels call this directly."""
    m = _limit_step(buf[X], buf[V], target, buf[PREV], buf[XMIN], buf[XMAX], buf[VMAX], buf[AMAX], dt, buf[A],
                    spacing_s(buf, dt))
    for i in range(target.shape[0]):
        buf[PREV, i] = target[i]
    return m


@njit(cache=True)
def at_rest_on(buf: np.ndarray, target: np.ndarray, tol: float) -> bool:
    """True when the output sits on ``target`` (clamped to the limits) with zero velocity."""
    for i in range(target.shape[0]):
        t = min(max(target[i], buf[XMIN, i]), buf[XMAX, i])
        if not (abs(buf[X, i] - t) <= tol and abs(buf[V, i]) <= tol):  # NaN is not at rest
            return False
    return True


class Limiter:
    """Per-axis limit3 over ``n`` channels. ``x``/``v``/``a`` are the limited position, velocity and
    acceleration of the last step (owned arrays, overwritten each step).

    ``x_min``/``x_max``: position limits; ``v_max`` (> 0) and ``a_max`` (> 0) per channel. All units
    per channel (m, m/s, m/s² or rad, rad/s, rad/s²). Every array is a row view of ``buf`` (see
    ``X`` … ``AMAX``), so that a compiled kernel can take the whole limiter as one argument.
    """

    def __init__(self, x_min: np.ndarray, x_max: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> None:
        x_min = np.array(x_min, dtype=float).reshape(-1)
        n = x_min.shape[0]
        rows = {"x_max": x_max, "v_max": v_max, "a_max": a_max}
        for name, value in rows.items():
            if np.shape(value) != (n,):
                raise ValueError(f"Limiter: {name} must have {n} values")
        self.buf = np.zeros((N_ROWS, n))
        self.x, self.v, self.a, self._target_prev = self.buf[X], self.buf[V], self.buf[A], self.buf[PREV]
        self.x_min, self.x_max, self.v_max, self.a_max = self.buf[XMIN], self.buf[XMAX], self.buf[VMAX], self.buf[AMAX]
        self.x_min[:] = x_min
        self.x_max[:] = x_max
        self.v_max[:] = v_max
        self.a_max[:] = a_max
        if np.any(self.x_min > self.x_max) or np.any(self.v_max <= 0) or np.any(self.a_max <= 0):
            raise ValueError("Limiter: need x_min <= x_max and positive v_max, a_max")
        self.limited_mask = 0

    def reset(self, x: np.ndarray, v: np.ndarray | None = None) -> None:
        """Start from position ``x`` (velocity ``v``, default 0); the target is assumed at ``x``."""
        self.x[:] = x
        self.v[:] = 0.0 if v is None else v
        self.a[:] = 0.0
        self._target_prev[:] = x
        self.limited_mask = 0

    def hold_target(self, target: np.ndarray) -> None:
        """Make ``target`` the previous target too, so that the next steps take it as standing still
        (a jump to a new target is otherwise read as the target's own speed and chased as such)."""
        self._target_prev[:] = target

    def step(self, target: np.ndarray, dt: float, spacing: float = 0.0) -> np.ndarray:
        """One cycle of ``dt`` (s) toward ``target``; returns the limited position (``self.x``).
        ``spacing`` (s): the time since the last step's mid-point, ``(dt_last + dt)/2``; 0: ``dt``."""
        self.buf[H, :] = spacing
        self.limited_mask = limiter_step(self.buf, target, dt)
        return self.x

    def at_rest_on(self, target: np.ndarray, tol: float = 1e-9) -> bool:
        """True when the output sits on ``target`` (clamped to the limits) with zero velocity."""
        return bool(at_rest_on(self.buf, target, tol))
