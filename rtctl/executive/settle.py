"""The fault settle: what the valves get from the cycle a fault latches until the platform is down
and the valves are off (or held at null, for ``executive.estop_action: null``).

A sub-machine with explicit phases (:class:`SettlePhase`), entered by :meth:`FaultSettle.begin`:

- ``BRAKE`` — closed loop, the sensors trusted: the legs come to rest together on a raised cosine
  (:meth:`FaultSettle.brake_time_s`), from the measured legs or the commanded ones;
- ``BRAKE_AT_LIMIT`` — closed loop, when no raised-cosine stop has room: each leg brakes at the
  track acceleration limit, then descends (the descent's own acceleration once it is slow);
- ``DESCENT`` — closed loop: the synchronised leg-space descent to the park lengths;
- ``OPEN_LOOP`` — the sensors are not trusted: a raised cosine from the last valve currents to the
  retract current, held until the highest leg can be down;
- ``NULL_HOLD`` — the valves held at their null with the amplifiers on, until reset;
- ``DONE`` — valves at 0 mA and disabled.

Pure of time: every method gets the loop time it acts at.
"""

from __future__ import annotations

import enum
import math
from typing import Any

import numpy as np

from . import cycle as kc
from .states import DUMP_FAULTS, SENSOR_FAULTS, Fault

__all__ = ["FaultSettle", "SettlePhase"]


class SettlePhase(enum.IntEnum):
    NONE = 0            # no fault settle (not in FAULT, or reset)
    BRAKE = 1
    BRAKE_AT_LIMIT = 2
    DESCENT = 3
    OPEN_LOOP = 4
    NULL_HOLD = 5
    DONE = 6


#: The open-loop settle's retract current returns to null over this at its end, s.
_RELEASE_S = 0.3
_CLOSED_LOOP = frozenset({SettlePhase.BRAKE, SettlePhase.BRAKE_AT_LIMIT, SettlePhase.DESCENT})
_P_OPEN, _P_BRAKE, _P_DESCENT, _P_HARD = SettlePhase.OPEN_LOOP, SettlePhase.BRAKE, SettlePhase.DESCENT, \
    SettlePhase.BRAKE_AT_LIMIT


class FaultSettle:
    """The settle sub-machine of one executive ``ex`` (its leg moves, packed arrays, driver and
    controller). ``phase``: the present :class:`SettlePhase`; ``open_loop``: this settle ran open
    loop (reported when it ends)."""

    def __init__(self, ex: Any) -> None:
        self.ex = ex
        self.phase = SettlePhase.NONE
        self.open_loop = False
        self.t0_s = 0.0           # the brake's start, s (loop time)
        self.brake_s = 0.0        # the closed-loop brake's length, s (0 when no brake runs)
        self.open_brake_s = 0.0   # the open-loop raised cosine's length, s
        self.until_s = 0.0        # the open-loop settle's end, s
        self.open_i0_ma = np.zeros(6)   # the valve current (off null) the open-loop brake starts from

    # ------------------------------------------------------------------ queries
    @property
    def done(self) -> bool:
        """The settle no longer moves the platform (valves off, or held at null)."""
        return self.phase is SettlePhase.DONE or self.phase is SettlePhase.NULL_HOLD

    @property
    def closed_loop(self) -> bool:
        """A closed-loop phase drives the valves (it steers by the measured lengths)."""
        return self.phase in _CLOSED_LOOP

    # ------------------------------------------------------------------ entering
    def begin(self, fault: Fault, t_s: float, *, sensors_trusted: bool) -> None:
        """Start the settle for ``fault`` at loop time ``t_s``."""
        ex = self.ex
        self.open_loop, self.brake_s = False, 0.0
        ex.legs.clear_path()
        action = ex.config.executive.estop_action if fault is Fault.ESTOP else "settle"
        if fault in DUMP_FAULTS:   # the valves cannot settle it: the dump valve at once, the settle meanwhile
            ex.power.dump(fault, "the valves cannot settle it")
        if action == "disable" and ex.power.enabled:
            self.phase = SettlePhase.DONE   # category 0: valves off and the dump valve open at once
            ex.power.dump(fault, "estop_action: disable", valves_off=True)
        elif fault is Fault.BRIDGE and ex.power.enabled and ex.driver.dump_opened_by_rig:
            # the bridge's own shutdown made it a category-0 stop (valves off, dump valve open): it
            # refuses the valves until re-armed, and the legs come down on their descent regulators
            self.phase = SettlePhase.DONE
            ex.power.dump(fault, "the bridge's watchdog or shutdown opened it and disabled the valves",
                          valves_off=True)
        elif fault is Fault.DRIVER or not ex.driver.valves_enabled or action == "disable":
            self.finish()
        elif action == "null":
            ex.currents_ma[:] = ex.valve_null_ma
            self.phase = SettlePhase.NULL_HOLD   # amplifiers on, at null, until reset
        elif fault in SENSOR_FAULTS or not sensors_trusted:
            self._begin_open_loop(t_s, from_closed_loop_settle=False)
        else:
            ex.legs.set_mode("settle")
            ex.leg_target[:] = ex.park_lengths
            self._plan_brake(t_s)

    def sensors_failed(self, fault: Fault, t_s: float) -> None:
        """A sensor fault while the settle runs closed loop (a stuck sensor found after a
        following-error trip): the settle steers by lengths that fault says are wrong; finish it
        open loop instead (or at once, valves off, when the driver itself failed)."""
        if not self.closed_loop:
            return
        self.brake_s = 0.0
        if fault is Fault.DRIVER or not self.ex.driver.valves_enabled:
            self.finish()
        else:
            self._begin_open_loop(t_s, from_closed_loop_settle=True)

    def reset(self) -> None:
        self.phase = SettlePhase.NONE
        self.brake_s = 0.0
        self.open_loop = False

    def _begin_open_loop(self, t_s: float, from_closed_loop_settle: bool) -> None:
        """The open-loop settle (the sensors are not trusted): every valve current goes on a raised
        cosine from the current the legs were moving with to the retract current
        (:func:`safety.open_loop_settle_current_ma`), over the closed-loop settle's brake time
        (:meth:`brake_time_s`, from the commanded legs; at least 0.25 s, several periods of the
        ~14 Hz oil-column mode); then the retract current holds until the highest leg can have
        come down to its park length (at the speed the retract current allows at most). A valve's
        flow is about proportional to its current, so the legs slow down on the same raised cosine
        instead of stopping at once (a step to null rang the platform at 1.1-1.2x the settle
        speed). The start current is the last command; when the settle was already running closed
        loop on a reading this fault says is wrong, that command may be wound up, so the start is
        the current the commanded leg velocity needs by the rated-flow law at the no-load valve
        drop instead."""
        ex = self.ex
        lim, sf, v, h = ex.leg_limiter, ex.config.safety, ex.config.valve, ex.config.hydraulics
        i0 = self.open_i0_ma
        if from_closed_loop_settle:
            flow_per_ma = v.rated_flow_m3ps / v.rated_current_ma * math.sqrt(
                (h.supply_pressure_pa - h.return_pressure_pa) / v.rated_drop_pa)
            i0[:] = lim.v * h.piston_area_m2 / flow_per_ma
        else:
            i0[:] = ex.currents_ma - ex.valve_null_ma
        np.clip(i0, -v.rated_current_ma, v.rated_current_ma, out=i0)
        brake_s = max(0.25, self.brake_time_s(lim.x, lim.v))
        self.open_brake_s = brake_s
        # the legs travel about half their speed times the brake before the retract descent
        drop = float(np.max(lim.x + 0.5 * brake_s * np.maximum(lim.v, 0.0) - ex.park_lengths))
        self.t0_s = t_s
        self.until_s = t_s + brake_s + max(drop, 0.0) / (sf.open_loop_settle_fraction * sf.settle_velocity_mps)
        self.phase, self.open_loop = SettlePhase.OPEN_LOOP, True

    def _plan_brake(self, t_s: float) -> None:
        """The closed-loop settle's stop: the legs come to rest together over
        ``safety.settle_brake_time_s``, longer if the peak deceleration would pass
        ``safety.settle_brake_deceleration_mps2`` (shortened so that no leg leaves the soft stroke on
        the way), then descend synchronised. The brake starts from the measured legs (lengths,
        filtered velocities: after a following-error trip the command has lost the platform), or
        from the commanded ones when a measured leg is outside the soft stroke or has no room to
        stop there. When neither has room for the stop within the track acceleration limit, or the
        brake time is 0, each leg brakes at that limit instead (the limiter, from the commanded
        state)."""
        ex = self.ex
        lim = ex.leg_limiter
        x0, v0 = ex._vec[kc.V_BRAKE_X0], ex._vec[kc.V_BRAKE_V0]
        # the controller's filtered measured leg velocities, if it keeps them (ControlTerms)
        meas_v = getattr(getattr(ex.controller, "terms", None), "leg_velocity_m_s", None)
        for measured in ((True, False) if meas_v is not None else (False,)):
            if measured:
                x0[:], v0[:] = ex.meas_lengths, meas_v
            else:
                x0[:], v0[:] = lim.x, lim.v
            brake_s = self.brake_time_s(x0, v0)
            if brake_s > 0.0:
                if measured:
                    lim.reset(x0, v0)
                self.brake_s, self.t0_s, self.phase = brake_s, t_s, SettlePhase.BRAKE
                return
        if float(np.max(np.abs(lim.v))) <= 1e-9:
            ex.legs.start("settle", ex.park_lengths)
            self.phase = SettlePhase.DESCENT
        else:
            self.phase = SettlePhase.BRAKE_AT_LIMIT

    def brake_time_s(self, x0: np.ndarray, v0: np.ndarray) -> float:
        """The raised-cosine stop from (``x0``, ``v0``) that keeps the soft stroke and the track
        acceleration limit (peak π·|v0|/(2T)), s; 0 when there is none."""
        ex = self.ex
        lim = ex.leg_limiter
        if not (np.all(x0 >= lim.x_min) and np.all(x0 <= lim.x_max)):
            return 0.0
        sf = ex.config.safety
        speed = float(np.max(np.abs(v0)))
        moving = np.abs(v0) > 1e-9
        if sf.settle_brake_time_s <= 0.0 or not moving.any():
            return 0.0
        brake_s = max(sf.settle_brake_time_s, 0.5 * math.pi * speed / sf.settle_brake_deceleration_mps2)
        room = np.where(v0 > 0.0, lim.x_max - x0, x0 - lim.x_min)
        brake_s = min(brake_s, float(np.min(2.0 * room[moving] / np.abs(v0[moving]))))
        return brake_s if brake_s >= 0.5 * math.pi * speed / ex.legs.a_mps2["track"] else 0.0

    # ------------------------------------------------------------------ each cycle
    def command(self, t_s: float) -> bool:
        """This cycle's settle command at loop time ``t_s``: the legs' reference for the controller
        (True: run the controller on it) or the valve currents themselves (False)."""
        ex = self.ex
        phase = self.phase
        if phase is _P_OPEN:
            release = t_s - self.until_s
            if release >= _RELEASE_S:
                self.finish()
                return False
            # from the legs' current to the retract current on a raised cosine (_begin_open_loop),
            # and at the end from the retract current back to null on another (a step to null stops
            # the legs still coming down at once and rings the oil column past the settle speed)
            u = min(1.0, (t_s - self.t0_s) / self.open_brake_s)
            w = 0.5 * (1.0 + math.cos(math.pi * u))
            out = ex.currents_ma
            np.multiply(self.open_i0_ma, w, out=out)
            out += (1.0 - w) * ex.retract_ma
            if release > 0.0:
                out *= 0.5 * (1.0 + math.cos(math.pi * release / _RELEASE_S))
            out += ex.valve_null_ma
            return False
        if phase is _P_BRAKE:
            stopped, _ = kc.brake_packed(ex._geo, ex._vec, ex._prm, ex.leg_limiter.buf, t_s - self.t0_s,
                                         self.brake_s, ex._work)
            if stopped:
                self.brake_s = 0.0
                ex.leg_limiter.hold_target(ex.leg_target)
                ex.legs.start("settle", ex.park_lengths)
                self.phase = SettlePhase.DESCENT
            return True
        if phase is _P_DESCENT or phase is _P_HARD:
            if phase is _P_HARD:
                ex.legs.brake_at_limit_where_needed()
            _, down, _ = ex.legs.step(ex._geo, ex._vec, ex._prm, ex._work, ex.settled)
            if down:
                self.finish()
                return False
            return True
        if phase is SettlePhase.NULL_HOLD:
            ex.currents_ma[:] = ex.valve_null_ma   # not 0 mA: off the null by its bias, the legs would drift
        else:
            ex.currents_ma[:] = 0.0
        return False

    def finish(self, remove_energy: bool = True) -> None:
        """The settle is over: valves to 0 mA and disabled; then (``remove_energy``) pump off and
        the dump valve open, the accumulator discharged (a latched fault leaves no stored energy)."""
        self.phase = SettlePhase.DONE
        ex = self.ex
        ex.valves_off()
        if remove_energy:
            ex.power.remove_energy("fault settle ended")
            if not ex.power.dumped:
                ex.power.note_came_down(f"{ex.fault.name}: {'open-loop' if self.open_loop else 'controlled'} settle "
                                        f"on the valves, then depressurised" if ex.power.enabled else
                                        f"{ex.fault.name}: {'open-loop' if self.open_loop else 'controlled'} settle "
                                        "on the valves, valves off")
