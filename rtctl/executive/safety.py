"""The safety supervisor's per-cycle checks: sensor plausibility (range, rate, stuck), hard stroke
limits, following error, and the open-loop settle current. One compiled kernel per cycle; a message
is built only when a check trips.

Pure: times and periods are arguments.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .states import Fault

__all__ = ["SensorChecks", "open_loop_settle_current_ma", "check_frame"]

# kernel result codes (leg index in the low byte)
_OK, _RANGE, _RATE, _STUCK, _HARD = 0, 1, 2, 3, 4
_CODE_TO_FAULT = {_RANGE: Fault.SENSOR_RANGE, _RATE: Fault.SENSOR_RATE, _STUCK: Fault.SENSOR_STUCK,
                  _HARD: Fault.HARD_LIMIT}


@njit(cache=True)
def check_frame(lengths, prev, have_prev, dt_s, sens_lo, sens_hi, stroke_lo, stroke_hi, rate_max,
                cmd_ma, null_ma, stuck_ma, stuck_count, stuck_limit):
    """Plausibility and hard limits of one frame; returns ``code * 256 + leg`` (0: all good).

    ``stuck_count`` (int (6,)) is updated in place: cycles a reading stayed bit-identical while
    its valve was commanded at least ``stuck_ma`` away from its null.
    """
    for i in range(6):
        x = lengths[i]
        if not (x > sens_lo and x < sens_hi):  # NaN fails both
            return _RANGE * 256 + i
    if have_prev and dt_s > 0.0:
        for i in range(6):
            if abs(lengths[i] - prev[i]) > rate_max * dt_s:
                return _RATE * 256 + i
    for i in range(6):
        if have_prev and lengths[i] == prev[i] and abs(cmd_ma[i] - null_ma[i]) >= stuck_ma:
            stuck_count[i] += 1
            if stuck_count[i] >= stuck_limit:
                return _STUCK * 256 + i
        else:
            stuck_count[i] = 0
    for i in range(6):
        if lengths[i] < stroke_lo or lengths[i] > stroke_hi:
            return _HARD * 256 + i
    return 0


class SensorChecks:
    """Holds the limits and the state (previous frame, stuck counters) of the per-frame checks."""

    def __init__(self, config, period_s: float) -> None:
        s, g, sf = config.sensors, config.geometry, config.safety
        self.sens_lo, self.sens_hi = s.length_min_m, s.length_max_m
        self.stroke_lo, self.stroke_hi = g.length_min_m, g.length_max_m
        self.rate_max = sf.length_rate_max_mps
        self.stuck_ma = sf.stuck_current_ma
        self.stuck_limit = max(1, int(math.ceil(sf.stuck_time_s / period_s)))
        self.prev = np.zeros(6)
        self.prev_t = 0.0
        self.have_prev = False
        self.stuck_count = np.zeros(6, dtype=np.int64)

    def reset(self) -> None:
        self.have_prev = False
        self.stuck_count[:] = 0

    def check(self, lengths: np.ndarray, t_s: float, cmd_ma: np.ndarray, null_ma: np.ndarray) -> tuple[Fault, str]:
        """(Fault.NONE, "") or the first failed check with a message naming the leg and the limit."""
        dt = t_s - self.prev_t
        r = check_frame(lengths, self.prev, self.have_prev, dt, self.sens_lo, self.sens_hi, self.stroke_lo,
                        self.stroke_hi, self.rate_max, cmd_ma, null_ma, self.stuck_ma, self.stuck_count,
                        self.stuck_limit)
        if r == 0:
            self.prev[:] = lengths
            self.prev_t = t_s
            self.have_prev = True
            return Fault.NONE, ""
        code, leg = divmod(int(r), 256)
        x = float(lengths[leg])
        if code == _RANGE:
            msg = (f"leg {leg} length reading {x!r} m is not inside the transducer range "
                   f"({self.sens_lo:g}, {self.sens_hi:g}) m (sensors.length_min_m/length_max_m)")
        elif code == _RATE:
            rate = abs(x - self.prev[leg]) / dt
            msg = (f"leg {leg} length reading moved {rate:.3g} m/s, faster than "
                   f"safety.length_rate_max_mps = {self.rate_max:g} m/s")
        elif code == _STUCK:
            msg = (f"leg {leg} length reading frozen at {x:.6f} m for {self.stuck_limit} cycles while its valve "
                   f"was commanded {float(cmd_ma[leg]):.2f} mA (safety.stuck_time_s, safety.stuck_current_ma)")
        else:
            msg = (f"leg {leg} measured {x:.4f} m, beyond the stroke [{self.stroke_lo:g}, {self.stroke_hi:g}] m")
        return _CODE_TO_FAULT[code], msg


def open_loop_settle_current_ma(config) -> float:
    """Retract current (mA, negative) whose flow cannot move a leg faster than the settle velocity.

    Rated-flow law: q = q_N·(i/i_N)·√(Δp/Δp_N). Retracting a leg that carries load, the valve drop
    is at most p_s + p_L ≤ 2·p_s, so |i| = v·A·i_N / (q_N·√(2·p_s/Δp_N)) keeps |v_leg| ≤ v for any
    load pressure up to the supply (eq. 9 with the rated-flow parametrisation).
    """
    v, h = config.valve, config.hydraulics
    worst_drop = 2.0 * (h.supply_pressure_pa - h.return_pressure_pa)
    flow_per_ma = v.rated_flow_m3ps / v.rated_current_ma * math.sqrt(worst_drop / v.rated_drop_pa)
    return -config.safety.settle_velocity_mps * h.piston_area_m2 / flow_per_ma
