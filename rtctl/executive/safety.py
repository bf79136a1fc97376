"""The safety supervisor's per-cycle checks: sensor plausibility (length range, rate, stuck; load
pressure range), hard stroke limits, following error, and the open-loop settle current. One compiled kernel per cycle; a message
is built only when a check trips.

Pure: times and periods are arguments.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .states import Fault

__all__ = ["SensorChecks", "open_loop_settle_current_ma", "check_frame", "quiet_frames"]

# kernel result codes (leg index in the low byte)
_OK, _RANGE, _RATE, _STUCK, _HARD, _QUIET, _PRANGE = 0, 1, 2, 3, 4, 5, 6
_CODE_TO_FAULT = {_RANGE: Fault.SENSOR_RANGE, _RATE: Fault.SENSOR_RATE, _STUCK: Fault.SENSOR_STUCK,
                  _HARD: Fault.HARD_LIMIT, _QUIET: Fault.SENSOR_STUCK, _PRANGE: Fault.SENSOR_RANGE}

#: Layout of the check limits ``SensorChecks.lim``.
L_SENS_LO, L_SENS_HI, L_STROKE_LO, L_STROKE_HI, L_RATE, L_STUCK_MA, L_STUCK_N, L_QUIET_N, L_PRESS_LO, L_PRESS_HI, L_RAIL_N = range(11)
#: Layout of the check state ``SensorChecks.state``: previous frame's time, have-previous flag, lengths.
S_PREV_T, S_HAVE, S_PREV = 0, 1, 2

#: A live sensor may hold one A/D code for N frames with probability at most this (see ``quiet_frames``).
QUIET_FALSE_ALARM = 1e-12


@njit(cache=True)
def check_frame(lengths, pressures, t_s, lim, state, stuck_count, quiet_count, rail_count, cmd_ma, null_ma):
    """Plausibility and hard limits of one frame at time ``t_s``; returns ``code * 256 + leg`` (0: good).

    A load pressure reading (Pa) outside (``L_PRESS_LO``, ``L_PRESS_HI``), the transducer's range
    less its two rail codes, for ``L_RAIL_N`` frames in a row (``rail_count``, int (6,), updated in
    place) trips: a sensor that failed open or shorted stays on a rail, and PDGC's pressure terms
    would steer the legs by it; a real pressure peak past the range (a hard stop of the platform)
    passes within a few cycles.

    ``lim``: limits (L_* layout); ``state``: previous time, flag and lengths (S_* layout), updated
    when the frame is good. ``stuck_count`` / ``quiet_count`` (int (6,)), updated in place: frames a
    reading stayed bit-identical while its valve was commanded at least ``stuck_ma`` away from its
    null / under any command (the quiet check trips at ``L_QUIET_N`` frames; 0 = off).
    """
    have_prev = state[S_HAVE] > 0.0
    dt_s = t_s - state[S_PREV_T]
    for i in range(6):
        x = lengths[i]
        if not (x > lim[L_SENS_LO] and x < lim[L_SENS_HI]):  # NaN fails both
            return _RANGE * 256 + i
    for i in range(6):
        p = pressures[i]
        if p > lim[L_PRESS_LO] and p < lim[L_PRESS_HI]:
            rail_count[i] = 0
        else:
            rail_count[i] += 1
            if rail_count[i] >= lim[L_RAIL_N]:
                return _PRANGE * 256 + i
    if have_prev and dt_s > 0.0:
        for i in range(6):
            if abs(lengths[i] - state[S_PREV + i]) > lim[L_RATE] * dt_s:
                return _RATE * 256 + i
    quiet_n = lim[L_QUIET_N]
    for i in range(6):
        same = have_prev and lengths[i] == state[S_PREV + i]
        if same and abs(cmd_ma[i] - null_ma[i]) >= lim[L_STUCK_MA]:
            stuck_count[i] += 1
            if stuck_count[i] >= lim[L_STUCK_N]:
                return _STUCK * 256 + i
        else:
            stuck_count[i] = 0
        if same:
            quiet_count[i] += 1
            if quiet_n > 0.0 and quiet_count[i] >= quiet_n:
                return _QUIET * 256 + i
        else:
            quiet_count[i] = 0
    for i in range(6):
        if lengths[i] < lim[L_STROKE_LO] or lengths[i] > lim[L_STROKE_HI]:
            return _HARD * 256 + i
    state[S_PREV_T] = t_s
    state[S_HAVE] = 1.0
    for i in range(6):
        state[S_PREV + i] = lengths[i]
    return 0


def quiet_frames(noise_m: float, lsb_m: float, false_alarm: float = QUIET_FALSE_ALARM) -> float:
    """Frames after which a reading that never changed cannot be a live sensor (inf if never).

    A reading with Gaussian noise σ holds its A/D code (step q) for one more frame with probability
    at most p = erf(q / (2·√2·σ)) (true value at the code's centre); N frames in a row have p^N.
    N = ln(false_alarm) / ln(p).
    """
    if noise_m <= 0.0:
        return math.inf
    p = math.erf(lsb_m / (2.0 * math.sqrt(2.0) * noise_m))
    if p >= 1.0:
        return math.inf
    return math.ceil(math.log(false_alarm) / math.log(p))


class SensorChecks:
    """Holds the limits and the state (previous frame, stuck counters) of the per-frame checks.

    ``warning`` is set when the config turns the quiet stuck check off or the noise model cannot
    support it.
    """

    def __init__(self, config, period_s: float) -> None:
        s, g, sf = config.sensors, config.geometry, config.safety
        self.stuck_limit = max(1, int(math.ceil(sf.stuck_time_s / period_s)))
        lsb = (s.length_max_m - s.length_min_m) / 2.0 ** s.length_adc_bits
        n = quiet_frames(s.length_noise_m, lsb)
        self.warning = ""
        if sf.stuck_quiet_time_max_s > 0 and n * period_s <= sf.stuck_quiet_time_max_s:
            self.quiet_limit = int(n)
        else:
            self.quiet_limit = 0
            if sf.stuck_quiet_time_max_s > 0:
                self.warning = (f"stuck-sensor check near the reference is off: with sensors.length_noise_m = "
                                f"{s.length_noise_m:g} m over an A/D step of {lsb:.3g} m a live reading can hold "
                                f"one code longer than safety.stuck_quiet_time_max_s = {sf.stuck_quiet_time_max_s:g} s")
        over = sf.hard_limit_overtravel_m
        # the pressure rails: code 0 reads -full scale, the top code full scale less one LSB; half an
        # LSB inside each (per-leg offsets of the bridge's scaling are not taken into account)
        p_lsb = 2.0 * s.pressure_full_scale_pa / 2.0 ** s.pressure_adc_bits
        self.press_lo = -s.pressure_full_scale_pa + 0.5 * p_lsb
        self.press_hi = s.pressure_full_scale_pa - 1.5 * p_lsb
        self.rail_limit = max(1, int(math.ceil(sf.pressure_rail_time_s / period_s - 1e-9)))
        self.lim = np.array([s.length_min_m, s.length_max_m, g.length_min_m - over, g.length_max_m + over,
                             sf.length_rate_max_mps,
                             sf.stuck_current_ma, self.stuck_limit, self.quiet_limit, self.press_lo, self.press_hi,
                             self.rail_limit], dtype=float)
        self.sens_lo, self.sens_hi = s.length_min_m, s.length_max_m
        self.stroke_lo, self.stroke_hi = g.length_min_m, g.length_max_m
        self.overtravel_m = over
        self.rate_max = sf.length_rate_max_mps
        self.stuck_ma = sf.stuck_current_ma
        self.state = np.zeros(S_PREV + 6)
        self.prev = self.state[S_PREV:]
        # frames frozen: under command, under any command; frames a pressure read a rail
        self.counts = np.zeros((3, 6), dtype=np.int64)
        self.stuck_count, self.quiet_count, self.rail_count = self.counts[0], self.counts[1], self.counts[2]

    def reset(self) -> None:
        self.state[S_HAVE] = 0.0
        self.counts[:] = 0

    def check(self, lengths: np.ndarray, t_s: float, cmd_ma: np.ndarray, null_ma: np.ndarray,
              pressures_pa: np.ndarray | None = None) -> tuple[Fault, str]:
        """(Fault.NONE, "") or the first failed check with a message naming the leg and the limit
        (``pressures_pa`` None: zero load pressures)."""
        dt = t_s - self.state[S_PREV_T]
        p = np.zeros(6) if pressures_pa is None else pressures_pa
        r = check_frame(lengths, p, t_s, self.lim, self.state, self.stuck_count, self.quiet_count, self.rail_count,
                        cmd_ma, null_ma)
        if r == 0:
            return Fault.NONE, ""
        return self.describe(r, lengths, dt, cmd_ma, p)

    def describe(self, r: int, lengths: np.ndarray, dt: float, cmd_ma: np.ndarray,
                 pressures_pa: np.ndarray | None = None) -> tuple[Fault, str]:
        """The fault and message of ``check_frame``'s result ``r`` (not 0) for these readings."""
        code, leg = divmod(int(r), 256)
        x = float(lengths[leg])
        if code == _PRANGE:
            pr = float("nan") if pressures_pa is None else float(pressures_pa[leg])
            return _CODE_TO_FAULT[code], (
                f"leg {leg} load pressure reading {pr!r} Pa has not been inside the transducer range less its "
                f"rails ({self.press_lo:.6g}, {self.press_hi:.6g}) Pa for {self.rail_limit} cycles "
                f"(sensors.pressure_full_scale_pa, pressure_adc_bits; safety.pressure_rail_time_s)")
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
        elif code == _QUIET:
            msg = (f"leg {leg} length reading frozen at {x:.6f} m for {self.quiet_limit} cycles, which the "
                   f"transducer noise (sensors.length_noise_m) makes impossible for a live sensor "
                   f"(P < {QUIET_FALSE_ALARM:g}; safety.stuck_quiet_time_max_s)")
        else:
            msg = (f"leg {leg} measured {x:.4f} m, beyond the stroke [{self.stroke_lo:g}, {self.stroke_hi:g}] m "
                   f"by more than safety.hard_limit_overtravel_m = {self.overtravel_m:g} m")
        return _CODE_TO_FAULT[code], msg


def open_loop_settle_current_ma(config) -> float:
    """Retract current (mA, negative) whose flow cannot move a leg faster than
    ``safety.open_loop_settle_fraction`` of the settle velocity.

    Rated-flow law: q = q_N·(i/i_N)·√(Δp/Δp_N). Retracting a leg that carries load, the valve drop
    is at most p_s + p_L ≤ 2·p_s, so |i| = v·A·i_N / (q_N·√(2·p_s/Δp_N)) keeps |v_leg| ≤ v for any
    load pressure up to the supply (eq. 9 with the rated-flow parametrisation).
    """
    v, h, sf = config.valve, config.hydraulics, config.safety
    worst_drop = 2.0 * (h.supply_pressure_pa - h.return_pressure_pa)
    flow_per_ma = v.rated_flow_m3ps / v.rated_current_ma * math.sqrt(worst_drop / v.rated_drop_pa)
    return -sf.open_loop_settle_fraction * sf.settle_velocity_mps * h.piston_area_m2 / flow_per_ma
