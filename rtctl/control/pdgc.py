"""PDGC: PD on leg-length errors with dynamic gravity compensation (eq. 20–22 of the paper).

Per leg, the inverse servo model of eq. 20 turns a wanted actuator force F and a wanted leg
velocity into a load flow, and the valve's rated-flow law turns the flow into a current::

    q = A·l̇_des                         velocity compensation (eq. 20's A·s·L)
      + (K_c + C_te)·F/A                 leakage under the modelled load: removes the
                                         gravity-induced steady-state error
      [+ (V_t/4E)·d(F/A)/dt]             oil compressibility (with inverse dynamics only)
      + A·(k_p·e + k_d·ė)                PD on e = l_des − l (k_p in 1/s, k_d dimensionless)
    i = q / (K_N·√((p_s − p_r − sign(q)·p_L)/Δp_N)) + i_null

C_te + K_c is per leg when the calibration file identified it (``leakage_m3_per_s_pa``: the
leakage scatter between legs is otherwise a steady-state error of ΔC·p_L/(A·k_p), ~5 µm per 10 %),
else the nominal value. F = (Jᵀ)⁻¹·(−G*(Θ)) with Θ from forward kinematics of the measured lengths, warm-started from the
last solution (eq. 21); with ``inverse_dynamics_feedforward`` F is the full inverse dynamics
(Jᵀ)⁻¹·(M*·Θ̈_ref + V*·Θ̇_ref − G*) at Θ plus the viscous friction B·l̇_des. With
``payload_estimation`` the platform mass (and inertia, in proportion) of the model is the
least-squares fit of the measured load pressures to the gravity forces, averaged while every leg
is slow. The output saturates at ± rated current; PDGC has no integrator, so nothing winds up.

The valve drop uses the measured load pressure when the caller gives it (what the metering
lands actually see, including the inertial and friction loads that the gravity model omits);
without it, the modelled F/A.
"""

from __future__ import annotations

import numpy as np

from rtctl.config import RigConfig
from rtctl.model import Platform
from rtctl.model import kernels as mk
from rtctl.trajectory import Reference

from . import kernels as ck
from .base import Controller, check_leakage, dac_lsb_ma

__all__ = ["PDGC"]


class PDGC(Controller):
    """The paper's controller; options from ``control.pdgc``."""

    name = "pdgc"

    def __init__(self, config: RigConfig, platform: Platform | None = None,
                 valve_null_ma: np.ndarray | None = None, leakage_m3_per_s_pa: np.ndarray | None = None) -> None:
        """``leakage_m3_per_s_pa``: per-leg C_te + K_c from the calibration file, if it has them;
        None: the nominal hydraulics.leakage_m3_per_s_pa + valve.flow_pressure_coeff_m3_per_s_pa."""
        c, h, v = config.control.pdgc, config.hydraulics, config.valve
        self.leakage_m3_per_s_pa = check_leakage(leakage_m3_per_s_pa, config)
        g = config.geometry
        values = {
            "kp": c.position_gain_per_s, "kd": c.derivative_gain, "area": h.piston_area_m2,
            "leakage": h.leakage_m3_per_s_pa + v.flow_pressure_coeff_m3_per_s_pa,
            "capacitance": h.total_volume_m3 / (4.0 * h.bulk_modulus_pa),
            "flow_per_ma": v.flow_per_ma_at_rated_drop, "rated_drop": v.rated_drop_pa,
            "supply_drop": h.supply_pressure_pa - h.return_pressure_pa, "rated_ma": v.rated_current_ma,
            "vel_ff": float(c.velocity_feedforward), "leak_comp": float(c.leakage_compensation),
            "inv_dyn": float(c.inverse_dynamics_feedforward), "payload_est": float(c.payload_estimation),
            "viscous": h.viscous_friction_ns_per_m, "lpf_hz": c.derivative_filter_hz,
            "payload_tau_s": c.payload_time_constant_s, "payload_speed_mps": c.payload_speed_limit_mps,
            "lmin": g.length_min_m, "lmax": g.length_max_m, "fk_tol": config.fk.tolerance_m,
            "fk_maxit": float(config.fk.max_iterations), "fk_maxcond": config.fk.max_condition_number,
            "mass_kg": config.platform.mass_kg, "ixx": config.platform.inertia_kgm2[0],
            "iyy": config.platform.inertia_kgm2[1], "izz": config.platform.inertia_kgm2[2],
            "dac_lsb_ma": dac_lsb_ma(config), "pf_gain": config.control.pressure_feedback_m3_per_s_pa,
            "pf_hz": config.control.pressure_feedback_hz,
            "fric_ff": float(c.friction_feedforward), "coulomb_n": h.coulomb_friction_n,
            "fric_v_mps": c.friction_velocity_mps, "null_mode": float(ck.NULL_MODES.index(c.null_estimation)),
            "null_tau_s": c.null_estimation_time_constant_s, "null_max_ma": c.null_estimation_max_ma,
            "null_rate_ma_per_s": c.null_estimation_rate_ma_per_s, "null_speed_mps": c.null_estimation_speed_mps,
        }
        self._p = np.array([values[k] for k in ck.PDGC_PARAMS])
        self.gain_key, self.loop_gain_per_s = "control.pdgc.position_gain_per_s", c.position_gain_per_s
        self._nominal = mk.dynamics_params(config)
        self._params = self._nominal.copy()
        self._params_legs = self._nominal.copy()
        self._params_legs[mk.P_MASS] = 0.0
        self._params_unit = self._nominal.copy()
        self._params_unit[mk.P_MASS] = 1.0
        self._params_unit[mk.P_CYL_MASS] = self._params_unit[mk.P_ROD_MASS] = 0.0
        self._fk_work = mk.new_work()
        super().__init__(config, platform, valve_null_ma)

    def reset(self, pose_guess: np.ndarray | None = None) -> None:
        super().reset(pose_guess)
        self._params[:] = self._nominal

    def update(self, t_s: float, measured_lengths_m: np.ndarray, reference: Reference,
               load_pressures_pa: np.ndarray | None = None, pose_m_rad: np.ndarray | None = None) -> np.ndarray:
        have_p = load_pressures_pa is not None
        given = pose_m_rad is not None
        if given:
            self._state[ck.S_POSE:ck.S_POSE + 6] = pose_m_rad
        status = ck.pdgc_step(self._p, self.A, self.B, self._params, self._params_legs, self._params_unit,
                              self._state, self.valve_null_ma, self.leakage_m3_per_s_pa, t_s, measured_lengths_m,
                              load_pressures_pa if have_p else self._no_pressure, have_p,
                              reference.pose, reference.velocity, reference.acceleration,
                              self.terms.array, self._work, self._fk_work, given)
        self.terms.fk_status = status
        return self.terms.output_ma

    def kernel_arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays :func:`rtctl.control.kernels.pdgc_step` works on, in its argument order
        (P, A, B, params, params_legs, params_unit, state, null_ma, leak, terms, work, fk_work), for
        a caller that fuses the controller's kernel into its own compiled cycle (the executive's
        ENGAGED fast path). Owned arrays, mutated in place, never rebound: valid for the
        controller's lifetime."""
        return (self._p, self.A, self.B, self._params, self._params_legs, self._params_unit, self._state,
                self.valve_null_ma, self.leakage_m3_per_s_pa, self.terms.array, self._work, self._fk_work)

    @property
    def pose_estimate(self) -> np.ndarray:
        """Θ from FK of the last measured lengths (a copy)."""
        return self._state[ck.S_POSE:ck.S_POSE + 6].copy()

    @property
    def null_estimate_ma(self) -> np.ndarray:
        """The online null estimate (``control.pdgc.null_estimation``), mA per valve, relative to the
        calibrated null: the correction applied so far plus what the position term still supplies
        while slow (a copy; zeros when the estimation is off)."""
        return self._state[ck.S_NULL_CORR:ck.S_NULL_CORR + 6] + self._state[ck.S_NULL_LP:ck.S_NULL_LP + 6]

    @property
    def null_correction_ma(self) -> np.ndarray:
        """The part of the estimate applied to the output (``correct`` mode), mA (a copy)."""
        return self._state[ck.S_NULL_CORR:ck.S_NULL_CORR + 6].copy()

    @property
    def payload_factor(self) -> float:
        """Estimated payload mass / nominal (1 unless payload estimation is on)."""
        return float(self._state[ck.S_PAYLOAD])
