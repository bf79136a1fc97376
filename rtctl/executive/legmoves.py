"""The moves of the executive between two rests: the rise of ENGAGE, the descent of PARK and of the
fault settle. Each leg goes through the leg limiter (:class:`~rtctl.executive.limits.Limiter`)
toward ``leg_target`` with the limits of its mode; from rest the legs are synchronised (every leg
starts and arrives together) and the limiter's progress is mapped onto the straight line in pose
space between the two poses (:func:`~rtctl.executive.cycle.path_legs`): the platform stays level
and on that line. A move that starts with the legs moving (the settle's hard brake) stays in leg
space.

One object per executive; it steps on the executive's packed per-cycle arrays (``cycle.V_*``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from . import cycle as kc
from .limits import Limiter

__all__ = ["LegMoves", "MODES"]

#: The leg-limiter modes: tracking (the guard behind the pose limiter), engage/park, fault settle.
MODES = ("track", "engage", "settle")


class LegMoves:
    """Leg limits per mode and the synchronised leg-space move toward ``leg_target`` (m).

    ``mode``: one of :data:`MODES`; ``rest_cycles``: consecutive cycles the commanded legs have
    been at rest on their target (the descent's end condition).
    """

    def __init__(self, config: Any, limiter: Limiter, leg_target: np.ndarray, period_s: float, geo: np.ndarray,
                 vec: np.ndarray, prm: np.ndarray, fk: Callable[[np.ndarray, np.ndarray], bool]) -> None:
        """``geo``/``vec``/``prm``: the executive's packed arrays (geometry; the path's rows and entries);
        ``fk(lengths, out_pose)``: forward kinematics, False when it fails."""
        sf = config.safety
        # The settle command runs at 80 % of the settle limit: the limit caps the *true* leg speed,
        # and the closed loop overshoots a velocity corner (the 4.2 Hz mode; 28 % at 0.5 m/s², ~6 % at
        # the default 0.15 m/s²).
        self.v_mps = {"track": sf.leg_velocity_max_mps, "engage": sf.engage_velocity_mps,
                      "settle": 0.8 * sf.settle_velocity_mps}
        self.a_mps2 = {"track": sf.leg_acceleration_max_mps2, "engage": sf.engage_acceleration_mps2,
                       "settle": sf.settle_acceleration_mps2}
        self.limiter = limiter
        self.leg_target = leg_target
        self.period_s = period_s
        self.mode = "track"
        self.rest_cycles = 0
        self._zero6 = np.zeros(6)
        self._geo, self._vec, self._prm, self._fk = geo, vec, prm, fk

    def clear_path(self) -> None:
        """The next leg steps stay in leg space (a new mode, a fault, the end of a move)."""
        self._prm[kc.P_PATH] = 0.0

    def _set_path(self) -> None:
        """The pose-space line from the pose of the legs now to the pose of ``leg_target`` (kept in
        leg space when FK fails at either end)."""
        lim, vec = self.limiter, self._vec
        d = self.leg_target - lim.x
        k = int(np.argmax(np.abs(d)))
        p0, dp = vec[kc.V_PATH_P0], vec[kc.V_PATH_DP]
        if not (self._fk(lim.x, p0) and self._fk(self.leg_target, dp)):
            return
        dp -= p0
        # the legs on the line are not linear in the progress: where one moves fastest per unit of
        # progress the progress slows, so that no leg passes its mode's limits (2.5 % over, before)
        rate = kc.path_leg_rate(self._geo[kc.G_A:kc.G_A + 3], self._geo[kc.G_B:kc.G_B + 3], p0, dp,
                                vec[kc.V_PATH_S0], vec[kc.V_PATH_S1], vec[kc.V_PATH_S2],
                                self._geo[kc.G_UNITS:kc.G_UNITS + 3], self._geo[kc.G_RA:kc.G_RA + 3])
        slow = min(1.0, abs(float(d[k])) / rate) if rate > 0.0 else 1.0
        lim.v_max *= slow
        lim.a_max *= slow
        vec[kc.V_PATH_LEGS] = lim.x   # the commanded legs until the first step on the path
        self._prm[kc.P_PATH:kc.P_PATH + 4] = (1.0, float(k), float(lim.x[k]), float(d[k]))

    def set_mode(self, mode: str) -> None:
        """Every leg gets the velocity and acceleration limits of ``mode`` (unscaled)."""
        self.mode = mode
        self.clear_path()
        self.limiter.v_max[:] = self.v_mps[mode]
        self.limiter.a_max[:] = self.a_mps2[mode]

    def start(self, mode: str, target: np.ndarray) -> None:
        """Begin a move to ``target`` (lengths, m) in ``mode``: from rest synchronised and on the
        straight line in pose space; with the legs moving, in leg space."""
        self.set_mode(mode)
        self.leg_target[:] = target
        self.rest_cycles = 0
        if self.synchronise():
            self._set_path()

    def synchronise(self) -> bool:
        """Scale each leg's velocity and acceleration limits by its share of the longest move to
        ``leg_target``, so that every leg starts and arrives together and the platform moves along a
        straight line in leg space (no tilt on the way that neither end has). Done only from rest:
        a moving leg keeps the full limits it may need to brake. True when scaled."""
        lim = self.limiter
        if kc.max_abs_diff(lim.v, self._zero6) > 1e-6:
            return False
        d = np.abs(self.leg_target - lim.x)
        longest = float(d.max())
        if longest <= 1e-9:
            return False
        share = np.maximum(d / longest, 1e-6)  # the limiter needs positive limits
        lim.v_max[:] = self.v_mps[self.mode] * share
        lim.a_max[:] = self.a_mps2[self.mode] * share
        return True

    def brake_at_limit_where_needed(self) -> None:
        """The fault settle's hard brake: a leg faster than the settle speed, or still running away
        from its target (toward a limit), brakes at the track limit; the settle's own would overrun."""
        lim, v_settle = self.limiter, self.v_mps["settle"]
        a_track, a_settle = self.a_mps2["track"], self.a_mps2["settle"]
        for i in range(6):
            v = lim.v[i]
            fast = abs(v) > v_settle or v * (self.leg_target[i] - lim.x[i]) < 0.0
            lim.a_max[i] = a_track if fast else a_settle

    def step(self, geo: np.ndarray, vec: np.ndarray, prm: np.ndarray, work: np.ndarray,
             settled: bool) -> tuple[bool, bool, float]:
        """One cycle of the move (the legs' reference from the limiter): (at rest on the target,
        down, following error m). ``down``: at rest and settled, or at rest for 1 s (a steady error
        of the loop under load must not keep the valves powered for ever)."""
        at_rest, err = kc.legs_packed(geo, vec, prm, self.limiter.buf, work)
        if not at_rest:
            self.rest_cycles = 0
            return False, False, err
        self.rest_cycles += 1
        return True, settled or self.rest_cycles * self.period_s >= 1.0, err
