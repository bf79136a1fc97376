"""Classical joint-space PID, the paper's baseline: no model, a fixed linear flow gain.

Per leg, with e = l_des − l (l_des from IK of the reference)::

    i = (A / K_0)·(k_p·e + k_i·∫e dt − k_d·l̇_f) + i_null,    K_0 = K_N·√((p_s − p_r)/Δp_N)

K_0 is the valve's no-load flow gain (mA → m³/s), so that k_p is the same position-loop gain as
PDGC's (the paper uses the same k_p for both). The integral is clamped to ± ``integral_limit_ma``
and frozen while the output is saturated in the direction the error pushes (anti-windup). The
derivative acts on the measured leg velocity l̇_f (first-order filtered difference), never on
the error, so a reference step gives no derivative kick. Same calibrated valve null as PDGC.
"""

from __future__ import annotations

import math

import numpy as np

from rtctl.config import RigConfig
from rtctl.model import Platform
from rtctl.trajectory import Reference

from . import kernels as ck
from .base import Controller, dac_lsb_ma

__all__ = ["ClassicalPID"]


class ClassicalPID(Controller):
    """The paper's classical PID; gains from ``control.pid``."""

    name = "pid"

    def __init__(self, config: RigConfig, platform: Platform | None = None,
                 valve_null_ma: np.ndarray | None = None) -> None:
        c, h, v = config.control.pid, config.hydraulics, config.valve
        k0 = v.flow_per_ma_at_rated_drop * math.sqrt((h.supply_pressure_pa - h.return_pressure_pa) / v.rated_drop_pa)
        values = {"kp": c.proportional_gain_per_s, "ki": c.integral_gain_per_s2, "kd": c.derivative_gain,
                  "area": h.piston_area_m2, "flow_per_ma_fixed": k0, "rated_ma": v.rated_current_ma,
                  "lpf_hz": c.derivative_filter_hz, "i_limit_ma": c.integral_limit_ma,
                  "dac_lsb_ma": dac_lsb_ma(config), "pf_gain": config.control.pressure_feedback_m3_per_s_pa,
                  "pf_hz": config.control.pressure_feedback_hz}
        self._p = np.array([values[k] for k in ck.PID_PARAMS])
        self.gain_key, self.loop_gain_per_s = "control.pid.proportional_gain_per_s", c.proportional_gain_per_s
        super().__init__(config, platform, valve_null_ma)

    def update(self, t_s: float, measured_lengths_m: np.ndarray, reference: Reference,
               load_pressures_pa: np.ndarray | None = None, pose_m_rad: np.ndarray | None = None) -> np.ndarray:
        have_p = load_pressures_pa is not None
        ck.pid_step(self._p, self.A, self.B, self._state, self.valve_null_ma, t_s, measured_lengths_m,
                    load_pressures_pa if have_p else self._no_pressure, have_p,
                    reference.pose, reference.velocity, self.terms.array, self._work)
        return self.terms.output_ma
