"""The controller interface the executive swaps, and the telemetry terms of the last update.

A controller is pure: it receives the time explicitly, keeps no clock, does no I/O. ``update``
runs one cycle and returns the valve currents in mA (an internal array, overwritten by the next
call: copy it to keep it). Shared policy lives here (reference IK, valve null, saturation,
state); the subclasses supply the per-cycle kernel.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from rtctl.config import ConfigError, RigConfig
from rtctl.model import Platform
from rtctl.trajectory import Reference

from . import kernels as ck

__all__ = ["Controller", "ControlTerms", "check_null", "check_leakage", "dac_lsb_ma", "loop_gain_limit_per_s", "check_loop_gain"]


class ControlTerms:
    """Views on the terms of the last update, each (6,) per leg: see :mod:`rtctl.control.kernels`.

    Attributes: ``p_ma, d_ma, i_ma, gravity_ma, velocity_ma, bias_ma, total_ma, output_ma``
    (currents, mA), ``force_n`` (modelled actuator force, N), ``error_m`` (l_des − l),
    ``desired_lengths_m``, ``leg_velocity_m_s``; ``saturated`` (bool (6,)), ``pose`` (FK of the
    measured lengths; PDGC only), ``fk_status`` (0 = ok), ``payload_factor`` (PDGC).
    """

    def __init__(self) -> None:
        self.array = np.zeros((ck.N_TERMS, 6))
        for k, name in enumerate(ck.TERM_NAMES):
            setattr(self, name, self.array[k])
        self.pose = np.zeros(6)
        self.fk_status = 0
        self.payload_factor = 1.0

    @property
    def saturated(self) -> np.ndarray:
        return self.total_ma != self.output_ma

    def as_dict(self) -> dict[str, list[float]]:
        """A copy for reports (allocates; not for the 1 kHz path)."""
        return {name: self.array[k].tolist() for k, name in enumerate(ck.TERM_NAMES)}


def check_null(valve_null_ma: np.ndarray | None, config: RigConfig) -> np.ndarray:
    """The calibrated valve null as a (6,) float array, checked against the rated current."""
    if valve_null_ma is None:
        return np.zeros(6)
    arr = np.asarray(valve_null_ma, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ConfigError("valve_null_ma", f"expected 6 values (one per valve), got {arr.size}")
    rated = config.valve.rated_current_ma
    for i, v in enumerate(arr):
        if not np.isfinite(v) or abs(v) > rated:
            raise ConfigError(f"valve_null_ma[{i}]", f"{v!r} mA is outside ± valve.rated_current_ma = {rated:g} mA")
    return arr


def check_leakage(leakage_m3_per_s_pa: np.ndarray | None, config: RigConfig) -> np.ndarray:
    """Per-leg C_te + K_c (6,), from a calibration, or the nominal value for every leg."""
    if leakage_m3_per_s_pa is None:
        nominal = config.hydraulics.leakage_m3_per_s_pa + config.valve.flow_pressure_coeff_m3_per_s_pa
        return np.full(6, nominal)
    arr = np.asarray(leakage_m3_per_s_pa, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ConfigError("leakage_m3_per_s_pa", f"expected 6 values (one per leg), got {arr.size}")
    for i, v in enumerate(arr):
        if not np.isfinite(v) or not 0.0 <= v <= 1e-9:
            raise ConfigError(f"leakage_m3_per_s_pa[{i}]", f"{v!r} m³/(s·Pa) is outside [0, 1e-09]")
    return arr.copy()


def dac_lsb_ma(config: RigConfig) -> float:
    """The D/A step in mA for noise shaping, or 0 when ``control.dac_noise_shaping`` is off."""
    if not config.control.dac_noise_shaping:
        return 0.0
    return config.valve.rated_current_ma / 2.0 ** (config.sensors.dac_bits - 1)


def loop_gain_limit_per_s(config: RigConfig, platform: Platform) -> tuple[float, float, float]:
    """(K_v limit in 1/s, lowest oil-column mode in Hz, its damping ratio) at pose 0.

    The lowest mode of M*⁻¹·Jᵀ·K_h·J (K_h = 4·E·A²/V_t per leg) with modal mass per leg
    m = K_h/ω²; ζ = (C_te + K_c + K_pf)/A·√(E·m/V_t) + B/(4A)·√(V_t/(E·m)). A valve-driven oil
    column is stable for K_v < 2·ζ·ω; the limit returned is 0.8 of that (the simulated rig's
    measured limit with the default pressure feedback is 35–40 1/s against 45 from the formula).
    """
    h, v = config.hydraulics, config.valve
    kh = h.hydraulic_stiffness_npm
    pose = np.zeros(6)
    J = platform.jacobian(pose)
    M = platform.mass_matrix(pose)
    w2 = float(np.min(np.linalg.eigvals(np.linalg.solve(M, kh * J.T @ J)).real))
    omega = float(np.sqrt(max(w2, 1e-12)))
    m = kh / omega ** 2
    k = h.leakage_m3_per_s_pa + v.flow_pressure_coeff_m3_per_s_pa + config.control.pressure_feedback_m3_per_s_pa
    zeta = k / h.piston_area_m2 * np.sqrt(h.bulk_modulus_pa * m / h.total_volume_m3) + \
        h.viscous_friction_ns_per_m / (4.0 * h.piston_area_m2) * np.sqrt(h.total_volume_m3 / (h.bulk_modulus_pa * m))
    return 0.8 * 2.0 * zeta * omega, omega / (2.0 * np.pi), float(zeta)


def check_loop_gain(config: RigConfig, platform: Platform, gain_per_s: float, key: str) -> None:
    """ConfigError naming ``key`` when the position-loop gain exceeds :func:`loop_gain_limit_per_s`."""
    limit, f_hz, zeta = loop_gain_limit_per_s(config, platform)
    if gain_per_s > limit:
        raise ConfigError(key, f"{gain_per_s:g} 1/s would make the position loop unstable: the lowest "
                               f"oil-column mode ({f_hz:.1f} Hz, damping {zeta:.2f}) allows at most "
                               f"{limit:.3g} 1/s; lower the gain or raise "
                               "control.pressure_feedback_m3_per_s_pa")


class Controller(ABC):
    """One cycle: ``update(t_s, measured_lengths_m, reference, load_pressures_pa=None, pose_m_rad=None)
    -> mA (6,)``."""

    name: str = ""
    gain_key: str = ""          # config key of the position-loop gain, for errors
    loop_gain_per_s: float = 0.0

    def __init__(self, config: RigConfig, platform: Platform | None = None,
                 valve_null_ma: np.ndarray | None = None) -> None:
        self.config = config
        self.platform = platform if platform is not None else Platform(config)
        self.A = np.ascontiguousarray(self.platform.A)
        self.B = np.ascontiguousarray(self.platform.B)
        self.valve_null_ma = check_null(valve_null_ma, config)
        check_loop_gain(config, self.platform, self.loop_gain_per_s, self.gain_key)
        self.terms = ControlTerms()
        self._state = np.zeros(ck.N_STATE)
        self._work = np.zeros(128)
        self._no_pressure = np.zeros(6)
        self.terms.pose = self._state[ck.S_POSE:ck.S_POSE + 6]  # a view: FK of the last lengths
        self.reset()

    def reset(self, pose_guess: np.ndarray | None = None) -> None:
        """Forget all history (filters, integrals, FK warm start); the next update starts afresh."""
        self._state[:] = 0.0
        self._state[ck.S_PAYLOAD] = 1.0
        if pose_guess is not None:
            self._state[ck.S_POSE:ck.S_POSE + 6] = pose_guess
        self.terms.array[:] = 0.0

    @abstractmethod
    def update(self, t_s: float, measured_lengths_m: np.ndarray, reference: Reference,
               load_pressures_pa: np.ndarray | None = None, pose_m_rad: np.ndarray | None = None) -> np.ndarray:
        """Valve currents (6,) in mA for this cycle.

        ``t_s``: the sample time of ``measured_lengths_m`` (s, on any clock that only moves forward):
        the controller differentiates and filters on it, so a cycle without a fresh frame passes the
        last frame's time again (nothing new to differentiate) and the next fresh frame spans the gap.

        ``pose_m_rad``: the forward kinematics of ``measured_lengths_m`` when the caller already has
        it (the executive solves it every cycle for its safety checks), used as Θ instead of solving
        it a second time; None: the controller solves it (a controller that needs no pose ignores it).
        """
