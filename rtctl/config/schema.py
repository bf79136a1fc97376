"""Typed, frozen configuration of a rig. Defaults live in ``rtctl/defaults/rig.yaml``.

Each field's bounds, unit and meaning (``doc``) are in its metadata (see ``loader.num``, ``choice``,
``opt``); each section's first docstring paragraph describes it. docs/config-reference.md is
generated from them (``python -m rtctl.config.reference --out docs/config-reference.md``; a test
fails when it is stale). Cross-field checks are in the ``validate`` methods, which name the key path
in any error. Units are in the key names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from rtctl.backends import BACKENDS

from .loader import ConfigError, choice, num, opt

Vec3 = tuple[float, float, float]
Joints = tuple[tuple[float, ...], ...]


def _key(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


@dataclass(frozen=True)
class GeometryConfig:
    """Joint layout and stroke (the paper's Table 1, or surveyed joints)."""

    upper_joint_radius_m: float = num(
        0.05, 10.0, unit="m",
        doc="radius of the circle through the six upper (platform) joints (Table 1)")
    lower_joint_radius_m: float = num(
        0.05, 10.0, unit="m",
        doc="radius of the circle through the six lower (base) joints (Table 1)")
    upper_joint_spacing_m: float = num(
        0.0, 10.0, lo_open=True, unit="m",
        doc="chord between the two upper joints of a pair")
    lower_joint_spacing_m: float = num(
        0.0, 10.0, lo_open=True, unit="m",
        doc="chord between the two lower joints of a pair")
    neutral_leg_length_m: float = num(0.1, 20.0, unit="m", doc="joint-to-joint length of every leg at pose 0")
    stroke_min_m: float = num(
        -10.0, 0.0, hi_open=True, unit="m",
        doc="shortest leg, as an offset from the neutral length")
    stroke_max_m: float = num(
        0.0, 10.0, lo_open=True, unit="m",
        doc="longest leg, as an offset from the neutral length")
    upper_joints_m: Optional[Joints] = num(
        -20.0, 20.0, length=6, unit="m",
        doc="surveyed upper joints, six [x, y, z] rows in the body frame (origin: centre of the upper joint "
            "plane); null: the Table 1 layout")
    lower_joints_m: Optional[Joints] = num(
        -20.0, 20.0, length=6, unit="m",
        doc="surveyed lower joints, six [x, y, z] rows in the base frame; give both or neither")

    def validate(self, prefix: str) -> None:
        for name in ("upper_joints_m", "lower_joints_m"):
            rows = getattr(self, name)
            if rows is not None and any(len(r) != 3 for r in rows):
                raise ConfigError(_key(prefix, name), "expected six [x, y, z] rows")
        if (self.upper_joints_m is None) != (self.lower_joints_m is None):
            raise ConfigError(_key(prefix, "upper_joints_m"),
                              "give both upper_joints_m and lower_joints_m, or neither")
        if self.neutral_leg_length_m + self.stroke_min_m <= 0.05:
            raise ConfigError(_key(prefix, "stroke_min_m"),
                              f"the shortest leg ({self.neutral_leg_length_m + self.stroke_min_m:g} m) "
                              "must be longer than 0.05 m")
        try:
            a, b = self.joints()
        except ValueError as exc:
            raise ConfigError(_key(prefix, "neutral_leg_length_m"), f"geometry cannot form six legs: {exc}") from exc
        lengths = np.linalg.norm(a - b, axis=0)
        if self.upper_joints_m is not None:
            lo = self.neutral_leg_length_m + self.stroke_min_m
            hi = self.neutral_leg_length_m + self.stroke_max_m
            for i, l in enumerate(lengths):
                if not lo <= l <= hi:
                    raise ConfigError(_key(prefix, f"upper_joints_m[{i}]"),
                                      f"leg {i} is {l:.4f} m long at pose 0, outside the stroke "
                                      f"[{lo:g}, {hi:g}] m")
        _check_six_legs(a, b, prefix)

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, B), each (3, 6) in m: upper joints in the body frame, lower joints in the base frame."""
        if self.upper_joints_m is not None and self.lower_joints_m is not None:
            return np.array(self.upper_joints_m, dtype=float).T.copy(), np.array(self.lower_joints_m, dtype=float).T.copy()
        from rtctl.model.geometry import table1_joints

        return table1_joints(self.upper_joint_radius_m, self.lower_joint_radius_m,
                             self.upper_joint_spacing_m, self.lower_joint_spacing_m,
                             self.neutral_leg_length_m)

    @property
    def length_min_m(self) -> float:
        return self.neutral_leg_length_m + self.stroke_min_m

    @property
    def length_max_m(self) -> float:
        return self.neutral_leg_length_m + self.stroke_max_m


def _check_six_legs(a: np.ndarray, b: np.ndarray, prefix: str) -> None:
    """Six distinct legs whose Jacobian at pose 0 has full rank."""
    for i in range(6):
        for j in range(i + 1, 6):
            if np.linalg.norm(a[:, i] - a[:, j]) < 1e-6 and np.linalg.norm(b[:, i] - b[:, j]) < 1e-6:
                raise ConfigError(_key(prefix, "upper_joints_m"), f"legs {i} and {j} coincide")
    n = a - b
    lengths = np.linalg.norm(n, axis=0)
    if np.any(lengths < 1e-3):
        raise ConfigError(_key(prefix, "neutral_leg_length_m"), "geometry cannot form six legs: a leg has zero length")
    n = n / lengths
    jac = np.hstack([n.T, np.cross(a.T, n.T)])
    cond = np.linalg.cond(jac)
    if not np.isfinite(cond) or cond > 1e8:
        raise ConfigError(_key(prefix, "upper_joints_m"),
                          f"geometry cannot form six legs: the Jacobian at pose 0 is singular (condition {cond:.3g})")


@dataclass(frozen=True)
class PlatformConfig:
    """The upper platform with its payload: mass and inertia."""

    mass_kg: float = num(1.0, 1e6, unit="kg", doc="mass of the upper platform with its payload")
    inertia_kgm2: Vec3 = num(
        1e-3, 1e7, length=3, unit="kg·m²",
        doc="principal inertias about the centre of mass, body axes")
    com_m: Vec3 = num(-5.0, 5.0, length=3, unit="m", doc="centre of mass in the body frame")

    def validate(self, prefix: str) -> None:
        ixx, iyy, izz = self.inertia_kgm2
        if ixx + iyy < izz or iyy + izz < ixx or ixx + izz < iyy:
            raise ConfigError(_key(prefix, "inertia_kgm2"),
                              "principal inertias must satisfy the triangle inequality (Ixx + Iyy >= Izz, ...)")


@dataclass(frozen=True)
class LegsConfig:
    """Each actuator's cylinder (hinged at the base) and piston rod (hinged at the platform)."""

    cylinder_mass_kg: float = num(0.0, 1e4, unit="kg", doc="mass of one cylinder (the part hinged at the base)")
    rod_mass_kg: float = num(0.0, 1e4, unit="kg", doc="mass of one piston rod (the part hinged at the platform)")
    cylinder_inertia_kgm2: float = num(
        0.0, 1e4, unit="kg·m²",
        doc="transverse inertia of a cylinder about its own centre of mass")
    rod_inertia_kgm2: float = num(
        0.0, 1e4, unit="kg·m²",
        doc="transverse inertia of a rod about its own centre of mass")
    cylinder_com_from_lower_joint_m: float = num(
        0.0, 20.0, unit="m",
        doc="distance of the cylinder's centre of mass from the lower joint")
    rod_com_from_upper_joint_m: float = num(
        0.0, 20.0, unit="m",
        doc="distance of the rod's centre of mass from the upper joint")


@dataclass(frozen=True)
class HydraulicsConfig:
    """Supply, oil and cylinder of each leg (the plant model and PDGC's feed-forward)."""

    supply_pressure_pa: float = num(1e5, 1e8, unit="Pa", doc="pump supply pressure p_s")
    return_pressure_pa: float = num(0.0, 1e7, unit="Pa", doc="tank return pressure p_r; below the supply")
    oil_density_kgpm3: float = num(100.0, 2000.0, unit="kg/m³", doc="oil density (orifice flow)")
    bulk_modulus_pa: float = num(1e7, 1e11, unit="Pa", doc="effective bulk modulus E of oil, hoses and cylinder")
    piston_area_m2: float = num(
        1e-6, 1.0, unit="m²",
        doc="effective piston area A of the symmetric cylinder (default: bore 63 mm, rod 45 mm)")
    total_volume_m3: float = num(1e-7, 1.0, unit="m³", doc="V_t: oil volume of both chambers and the lines")
    leakage_m3_per_s_pa: float = num(
        0.0, 1e-9, unit="m³/(s·Pa)",
        doc="C_te: total (internal) leakage coefficient per leg")
    viscous_friction_ns_per_m: float = num(0.0, 1e7, unit="N·s/m", doc="viscous friction of a leg")
    coulomb_friction_n: float = num(0.0, 1e6, unit="N", doc="Coulomb (sliding) friction of a leg")
    breakaway_friction_n: float = num(
        0.0, 1e6, unit="N",
        doc="static friction to break a leg loose; at least coulomb_friction_n")

    def validate(self, prefix: str) -> None:
        if self.return_pressure_pa >= self.supply_pressure_pa:
            raise ConfigError(_key(prefix, "return_pressure_pa"), "must be below supply_pressure_pa")
        if self.breakaway_friction_n < self.coulomb_friction_n:
            raise ConfigError(_key(prefix, "breakaway_friction_n"),
                              f"must be at least coulomb_friction_n ({self.coulomb_friction_n:g} N)")

    @property
    def hydraulic_stiffness_npm(self) -> float:
        """K_h = 4·E·A²/V_t per leg, N/m."""
        return 4.0 * self.bulk_modulus_pa * self.piston_area_m2**2 / self.total_volume_m3


@dataclass(frozen=True)
class ValveConfig:
    """The servovalves (MOOG-class two-stage by default)."""

    rated_current_ma: float = num(
        0.1, 1000.0, unit="mA",
        doc="servovalve rated current (full opening); the D/A spans ± this")
    rated_flow_m3ps: float = num(
        1e-7, 1.0, unit="m³/s",
        doc="flow at rated current and the rated valve drop (default: 38 L/min)")
    rated_drop_pa: float = num(1e5, 1e8, unit="Pa", doc="valve pressure drop at which rated_flow_m3ps is given")
    natural_frequency_hz: float = num(
        1.0, 2000.0, unit="Hz",
        doc="spool dynamics: natural frequency of the second-order model")
    damping_ratio: float = num(0.05, 5.0, doc="spool dynamics: damping ratio of the second-order model")
    flow_pressure_coeff_m3_per_s_pa: float = num(
        0.0, 1e-9, unit="m³/(s·Pa)",
        doc="K_c of eq. 16 at null (a critically lapped valve: 0)")

    @property
    def flow_per_ma_at_rated_drop(self) -> float:
        """Flow gain at the rated valve drop, m³/s per mA."""
        return self.rated_flow_m3ps / self.rated_current_ma


@dataclass(frozen=True)
class SensorsConfig:
    """What the A/D and D/A boards see: converter widths, ranges and noise."""

    length_adc_bits: int = num(
        8, 32,
        doc="width of the length A/D, over [length_min_m, length_max_m]; at most 16 on the bridges")
    length_min_m: float = num(0.0, 20.0, unit="m", doc="leg length at A/D code 0; at most the shortest leg")
    length_max_m: float = num(
        0.0, 20.0, unit="m",
        doc="leg length at the top of the A/D range; at least the longest leg")
    length_noise_m: float = num(
        0.0, 0.01, unit="m",
        doc="1-sigma noise of a length reading (the simulated sensors; the stuck-sensor test)")
    pressure_adc_bits: int = num(
        8, 32,
        doc="width of the load-pressure A/D, over ± pressure_full_scale_pa; at most 16 on the bridges")
    pressure_full_scale_pa: float = num(
        1e5, 1e9, unit="Pa",
        doc="load pressure at the top of the A/D range; at least the supply pressure")
    pressure_noise_pa: float = num(
        0.0, 1e7, unit="Pa",
        doc="1-sigma noise of a pressure reading (the simulated sensors)")
    dac_bits: int = num(8, 24, doc="width of the valve D/A, over ± rated current; at most 12 on the bridges")
    supply_full_scale_pa: float = num(
        1e5, 1e9, unit="Pa",
        doc="bridge protocol v2: supply pressure at the top of its A/D range (code 0 is 0 Pa; "
            "pressure_adc_bits wide); at least the relief pressure")
    oil_temperature_min_c: float = num(
        -100.0, 300.0, unit="°C", doc="bridge protocol v2: oil temperature at A/D code 0 (pressure_adc_bits wide)")
    oil_temperature_max_c: float = num(
        -100.0, 300.0, unit="°C", doc="bridge protocol v2: oil temperature at the top of its A/D range")

    def validate(self, prefix: str) -> None:
        if self.length_max_m <= self.length_min_m:
            raise ConfigError(_key(prefix, "length_max_m"), "must be above length_min_m")
        if self.oil_temperature_max_c <= self.oil_temperature_min_c:
            raise ConfigError(_key(prefix, "oil_temperature_max_c"), "must be above oil_temperature_min_c")


@dataclass(frozen=True)
class PdgcConfig:
    """PDGC, the paper's controller (rtctl/control/pdgc.py)."""

    position_gain_per_s: float = num(
        0.0, 200.0, lo_open=True, unit="1/s",
        doc="k_p: commanded leg velocity per m of length error")
    derivative_gain: float = num(0.0, 1.0, doc="k_d: commanded leg velocity per m/s of error rate")
    velocity_feedforward: bool = opt("eq. 20's A·s·L term (local velocity compensation)")
    leakage_compensation: bool = opt("eq. 20's (K_c + C_te)·F/A term, from G*")
    inverse_dynamics_feedforward: bool = opt(
        "beyond the paper: also the M* and V* terms, not only G*, and their compressibility flow")
    payload_estimation: bool = opt("beyond the paper: estimate the payload while at rest")
    derivative_filter_hz: float = num(
        0.1, 500.0, unit="Hz",
        doc="first-order filter of the measured leg velocity (the k_d term)")
    payload_time_constant_s: float = num(
        0.01, 1000.0, unit="s",
        doc="averaging time constant of the payload estimate")
    payload_speed_limit_mps: float = num(
        0.0, 1.0, lo_open=True, unit="m/s",
        doc="the payload estimate is updated only while every leg is slower than this")
    friction_feedforward: bool = opt(
        "beyond the paper: the nominal Coulomb friction along the desired leg velocity, fed like the "
        "gravity force (docs/tracking.md)")
    friction_velocity_mps: float = num(
        0.0, 1.0, lo_open=True, unit="m/s",
        doc="the friction feed-forward is F_c·tanh(v/this): a reversal ramps the force over about twice this")
    null_estimation: str = choice(
        "off", "warn", "correct",
        doc="online valve-null estimate while ENGAGED: off; warn (estimate, report, warn past "
            "null_drift_warning_ma); correct (also apply it, rate-limited and bounded)")
    null_estimation_time_constant_s: float = num(
        0.1, 1000.0, unit="s", doc="low-pass time constant of the null estimate")
    null_estimation_max_ma: float = num(
        0.0, 10.0, unit="mA", doc="the applied null correction is clamped to ± this")
    null_estimation_rate_ma_per_s: float = num(
        0.0, 1.0, unit="mA/s", doc="the applied null correction changes at most this fast")
    null_estimation_speed_mps: float = num(
        0.0, 1.0, lo_open=True, unit="m/s",
        doc="the null is estimated only while every desired leg speed is under this")
    null_drift_warning_ma: float = num(
        0.0, 40.0, lo_open=True, unit="mA",
        doc="an estimate past this from the calibrated null is a warning in the status (warn and correct)")


@dataclass(frozen=True)
class PidConfig:
    """The PID baseline of the paper's comparison (rtctl/control/pid.py)."""

    proportional_gain_per_s: float = num(
        0.0, 200.0, lo_open=True, unit="1/s",
        doc="k_p: commanded leg velocity per m of length error (same as PDGC's)")
    integral_gain_per_s2: float = num(
        0.0, 1e4, unit="1/s²",
        doc="k_i; at most proportional_gain_per_s²/4, else the loop oscillates")
    derivative_gain: float = num(0.0, 1.0, doc="k_d: commanded leg velocity per m/s of error rate")
    derivative_filter_hz: float = num(
        0.1, 500.0, unit="Hz",
        doc="first-order filter of the measured leg velocity (the k_d term)")
    integral_limit_ma: float = num(0.0, 1000.0, unit="mA", doc="anti-windup clamp of the integral term")


@dataclass(frozen=True)
class LimitsConfig:
    """Limits every reference is checked against before use (rtctl.control.limits)."""

    stroke_margin_m: float = num(0.0, 1.0, unit="m", doc="every reference keeps the legs this far inside the stroke")
    linear_velocity_mps: float = num(
        0.0, 10.0, lo_open=True, unit="m/s",
        doc="reference velocity limit per axis (surge, sway, heave)")
    angular_velocity_radps: float = num(
        0.0, 10.0, lo_open=True, unit="rad/s",
        doc="reference angular velocity limit per component of ω")
    linear_acceleration_mps2: float = num(
        0.0, 100.0, lo_open=True, unit="m/s²",
        doc="reference acceleration limit per axis")
    angular_acceleration_radps2: float = num(
        0.0, 1000.0, lo_open=True, unit="rad/s²",
        doc="reference angular acceleration limit per component")


#: The motion generator's bounds are at most this share of control.limits (checked in ControlConfig).
MOTION_SHARE = 0.9


@dataclass(frozen=True)
class MotionConfig:
    """The pose-space motion generator between every setpoint source and the limiters
    (rtctl.control.motion): jerk-limited, time-synchronised, bounded by what the valves deliver."""

    enabled: bool = opt("shape every source's targets into motion the rig can make; false: each source's "
                        "targets go to the limiters unshaped")
    linear_velocity_mps: float = num(0.0, 2.0, lo_open=True, unit="m/s",
                                     doc="nominal velocity bound per axis (surge, sway, heave)")
    angular_velocity_radps: float = num(0.0, 5.0, lo_open=True, unit="rad/s",
                                        doc="nominal rate bound per axis (roll, pitch, yaw)")
    linear_acceleration_mps2: float = num(0.0, 20.0, lo_open=True, unit="m/s²",
                                          doc="nominal acceleration bound per axis")
    angular_acceleration_radps2: float = num(0.0, 50.0, lo_open=True, unit="rad/s²",
                                             doc="nominal angular acceleration bound per axis")
    linear_jerk_mps3: float = num(0.0, 2000.0, lo_open=True, unit="m/s³", doc="jerk bound per axis")
    angular_jerk_radps3: float = num(0.0, 5000.0, lo_open=True, unit="rad/s³", doc="angular jerk bound per axis")
    leg_acceleration_mps2: float = num(0.0, 50.0, lo_open=True, unit="m/s²",
                                       doc="no leg is asked to accelerate faster than this")
    short_move_jerk_factor: float = num(1.0, 10.0, doc="a move from rest to rest of d ≤ short_move_m_rad "
                                                       "(its largest axis) gets min(this, short_move_m_rad / d) "
                                                       "× the jerk bounds (1: off)")
    short_move_m_rad: float = num(0.0, 1.0, unit="m|rad",
                                  doc="the largest move from rest that gets a raised jerk (0: none)")
    valve_margin: float = num(0.0, 1.0, lo_open=True,
                              doc="share of the leg speed the valve delivers at its load pressure (orifice law) "
                                  "that motion may use; the rest is the position loop's authority")
    envelope_action: str = choice("limit", "fault",
                                  doc="a target beyond the reachable workspace: limit (brought back along the "
                                      "path to the nearest reachable pose, counted) or fault (an ENVELOPE trip "
                                      "and the controlled settle, for rigs that want a bad host stopped)")


@dataclass(frozen=True)
class ControlConfig:
    """The position controller, its calibration and the shared pressure feedback."""

    controller: str = choice("pdgc", "pid", doc="the position controller: pdgc (the paper's) or pid (the baseline)")
    calibration_file: Optional[str] = opt("valve null calibration written by rtctl calibrate; null: none")
    pdgc: PdgcConfig
    pid: PidConfig
    limits: LimitsConfig
    motion: MotionConfig
    dac_noise_shaping: bool = opt("round valve currents to the D/A grid with error diffusion (both controllers)")
    pressure_feedback_m3_per_s_pa: float = num(
        0.0, 1e-9, unit="m³/(s·Pa)",
        doc="K_pf of the dynamic pressure feedback: flow -K_pf·(p_L - p_model - lowpass); damps the oil-"
            "column modes")
    pressure_feedback_hz: float = num(
        0.01, 100.0, unit="Hz",
        doc="corner of the high-pass of the pressure feedback (the static load is left alone)")

    def validate(self, prefix: str) -> None:
        m, lim = self.motion, self.limits
        for mine, theirs in (("linear_velocity_mps", "linear_velocity_mps"),
                             ("angular_velocity_radps", "angular_velocity_radps"),
                             ("linear_acceleration_mps2", "linear_acceleration_mps2"),
                             ("angular_acceleration_radps2", "angular_acceleration_radps2")):
            # the reference limiters downstream must pass the generated motion unchanged: a limiter
            # that chases the generator brakes the pose off its path
            if m.enabled and getattr(m, mine) > MOTION_SHARE * getattr(lim, theirs):
                raise ConfigError(_key(prefix, f"motion.{mine}"),
                                  f"{getattr(m, mine):g} is above {MOTION_SHARE:g} x limits.{theirs} = "
                                  f"{MOTION_SHARE * getattr(lim, theirs):g}: the limiters would chase the generator")
        p = self.pid
        # s² + k_p·s + k_i: an integral zero above k_p/2 makes the PI position loop oscillatory
        if p.integral_gain_per_s2 > p.proportional_gain_per_s ** 2 / 4.0:
            raise ConfigError(_key(prefix, "pid.integral_gain_per_s2"),
                              f"{p.integral_gain_per_s2:g} 1/s² makes the PI position loop oscillatory: at most "
                              f"proportional_gain_per_s²/4 = {p.proportional_gain_per_s ** 2 / 4.0:g} 1/s²")


@dataclass(frozen=True)
class FkConfig:
    """Forward kinematics (Newton iteration on the leg lengths)."""

    tolerance_m: float = num(1e-14, 1e-3, unit="m", doc="forward kinematics stops when max |Δl| is below this")
    max_iterations: int = num(1, 1000, doc="forward kinematics gives up after this many Newton steps")
    max_condition_number: float = num(
        10.0, 1e15,
        doc="a Jacobian condition number above this is near-singular: refused")


@dataclass(frozen=True)
class SimPowerUnitConfig:
    """The simulated hydraulic power unit (sim_backend/power_unit.py): a pressure-compensated pump
    behind a relief valve, a gas accumulator, the dump valve, the legs' blocking manifold with its
    descent orifices, and the oil's temperature. Only sim_backend reads it."""

    initial: str = choice(
        "pressurised", "depressurised",
        doc="the unit when the plant is built: pump running at the set pressure (the unit was started "
            "before the controller), or stopped with the accumulator at its precharge or below")
    initial_pressure_pa: float = num(
        0.0, 1e8, unit="Pa",
        doc="supply pressure at the start when depressurised (0: the line and accumulator empty)")
    pump_flow_m3ps: float = num(0.0, 1.0, lo_open=True, unit="m³/s", doc="pump delivery at full stroke and speed")
    compensator_band_pa: float = num(
        1e3, 1e8, unit="Pa",
        doc="the pump's compensator destrokes from full flow to none over this band below "
            "hydraulics.supply_pressure_pa")
    pump_spin_time_s: float = num(0.001, 100.0, unit="s", doc="time constant of the pump reaching or losing speed")
    relief_pressure_pa: float = num(1e5, 1e8, unit="Pa", doc="the relief valve cracks here; above the supply")
    relief_gain_m3_per_s_pa: float = num(
        1e-12, 1e-3, unit="m³/(s·Pa)",
        doc="relief flow per Pa above its cracking pressure")
    accumulator_volume_m3: float = num(0.0, 10.0, unit="m³", doc="accumulator gas volume at precharge; 0: none")
    precharge_pa: float = num(1e4, 1e8, unit="Pa", doc="accumulator gas precharge pressure (oil side empty)")
    gas_exponent: float = num(1.0, 1.67, unit="", doc="polytropic exponent n of p·V^n = const (1: isothermal, 1.4: adiabatic)")
    line_volume_m3: float = num(
        1e-6, 10.0, unit="m³",
        doc="oil in the pump, pipes and manifold (compliance V/E with hydraulics.bulk_modulus_pa)")
    dump_orifice_m3_per_s_sqrt_pa: float = num(
        1e-12, 1e-3, unit="m³/(s·√Pa)",
        doc="dump valve open: q = k·√p from the supply to tank")
    pilot_time_s: float = num(
        1e-4, 10.0, unit="s",
        doc="time constant of the blocking manifold's pilot (vented with the dump valve)")
    pilot_min_pa: float = num(
        0.0, 1e8, unit="Pa",
        doc="the blocking valves close below this supply pressure even with the dump valve closed")
    descent_flow_m3ps: float = num(
        0.0, 1.0, unit="m³/s",
        doc="each leg's descent flow regulator across the piston, open while the manifold blocks the valve: "
            "a pressure-compensated flow, the same at any load, so that the platform comes down level")
    descent_knee_pa: float = num(
        1e3, 1e8, unit="Pa",
        doc="below this load pressure the regulator's flow falls toward 0 (q = q_set·p/√(p² + p_knee²)); "
            "a leg that an offset descent unloads lags above ~2 bar, tilting the platform onto the others")
    oil_heat_capacity_j_per_k: float = num(1e2, 1e9, unit="J/K", doc="oil in the tank times its specific heat")
    cooler_w_per_k: float = num(0.0, 1e7, unit="W/K", doc="cooler: heat removed per kelvin above ambient")
    ambient_temperature_c: float = num(-40.0, 80.0, unit="°C", doc="cooling water / air temperature, and the oil's at the start")
    reference_temperature_c: float = num(
        -40.0, 120.0, unit="°C",
        doc="oil temperature at which the valve nulls are their calibrated (true) biases")
    valve_null_ma_per_k: float = num(
        0.0, 1.0, unit="mA/K",
        doc="how far a valve's null moves per kelvin of oil temperature (each valve ±, scattered 0.5–1.5×)")
    oil_switch_temperature_c: float = num(
        0.0, 150.0, unit="°C",
        doc="the tank thermostat opens its contact (oil over-temperature input) above this")
    supply_noise_pa: float = num(0.0, 1e7, unit="Pa", doc="1-sigma noise of the supply pressure reading")

    def validate(self, prefix: str) -> None:
        if self.pilot_min_pa >= self.precharge_pa and self.accumulator_volume_m3 > 0.0:
            raise ConfigError(_key(prefix, "pilot_min_pa"), "must be below precharge_pa")


@dataclass(frozen=True)
class SimConfig:
    """The simulated plant's hidden truths; only sim_backend reads them."""

    valve_null_bias_ma: Optional[tuple[float, ...]] = num(
        -1000.0, 1000.0, length=6, unit="mA",
        doc="simulated valves' true null biases, six values; null: seeded random within ± null_bias_fraction")
    null_bias_fraction: float = num(0.0, 0.5, doc="random null bias bound, as a fraction of rated current")
    valve_null_drift_ma_per_s: tuple[float, ...] = num(
        -1.0, 1.0, length=6, unit="mA/s",
        doc="the simulated valves' null biases move this fast (oil temperature), six values")
    payload_mass_factor: float = num(0.1, 10.0, doc="true payload mass / nominal (the robustness study uses 1.12)")
    payload_com_offset_m: Vec3 = num(
        -2.0, 2.0, length=3, unit="m",
        doc="true centre of mass minus nominal, body frame")
    friction_scatter: float = num(0.0, 0.5, doc="relative 1-sigma scatter of friction per simulated leg")
    leakage_scatter: float = num(0.0, 0.5, doc="relative 1-sigma scatter of leakage per simulated leg")
    length_offset_scatter_m: float = num(
        0.0, 0.01, unit="m",
        doc="1-sigma offset of each simulated length transducer")
    pressure_offset_scatter_pa: float = num(
        0.0, 1e6, unit="Pa",
        doc="1-sigma offset of each simulated pressure transducer")
    substep_s: float = num(
        1e-6, 1e-3, unit="s",
        doc="internal RK4 step of the plant (2 per 1 ms; stiffest mode ~1.7e3 1/s, so h·λ < 0.9)")
    settled_stroke_m: float = num(
        -10.0, 10.0, unit="m",
        doc="where the simulated rig rests (parked): every leg this far from neutral")
    end_stop_stiffness_npm: float = num(1e4, 1e10, unit="N/m", doc="stiffness of a leg's end cushions")
    end_stop_damping_nspm: float = num(0.0, 1e8, unit="N·s/m", doc="damping of a leg's end cushions")
    rotation_stop_rad: float = num(
        0.05, 1.5, unit="rad",
        doc="platform rotation from pose 0 (axis-angle magnitude) where the joints' angle limits act")
    rotation_stop_stiffness_nm_per_rad: float = num(
        1e3, 1e10, unit="N·m/rad",
        doc="stiffness of the joints' angle limits (~ end-stop stiffness × upper radius²)")
    rotation_stop_damping_nms_per_rad: float = num(
        0.0, 1e8, unit="N·m·s/rad",
        doc="damping of the joints' angle limits")
    power_unit: SimPowerUnitConfig


@dataclass(frozen=True)
class HostTemplateConfig:
    """An output-string host (FlyPT Mover, SimTools, SimHub; rtctl/service/hosts/template.py,
    docs/host-template.md), with ``service.host.protocol: template``."""

    preset: str = choice("custom", "flypt-binary16", "simtools-decimal", "simhub-binary16",
                         doc="a common profile (its format, bits, encoding and space), or custom: the four below")
    format: str = opt("literal text, <N> bytes (0..255) and <Axis1a>..<Axis6a> fields (SimHub's <Axis1b>: "
                      "one byte each)")
    bits: int = num(8, 24, doc="bits of each axis field (custom)")
    encoding: str = choice("binary", "decimal", "hex", doc="axis fields as MSB-first bytes or as text (custom)")
    space: str = choice("actuator", "pose", doc="actuator: each value a leg's stroke fraction; pose: "
                                                "x, y, z, roll, pitch, yaw across ±pose_range_m_rad (custom)")
    pose_range_m_rad: tuple[float, ...] = num(0.0, 1.0, lo_open=True, length=6, unit="m, rad",
                                              doc="pose space: the value at full scale per axis (0 maps to minus it)")
    start: str = opt("the tool's start string: ENGAGE (\"\": none)")
    stop: str = opt("the tool's stop string: PARK (\"\": none)")
    transport: str = choice("udp", "serial", doc="datagrams on service.host.port, or a serial line")
    serial_device: str = opt("the serial line (transport: serial), e.g. /dev/ttyUSB0")
    baud: int = num(1200, 4_000_000, unit="Bd", doc="serial line speed")

    def validate(self, prefix: str) -> None:
        from rtctl.service.hosts.template import TemplateError, parse_template

        if self.preset == "custom":
            try:
                parse_template(self.format, self.bits, self.encoding)
            except TemplateError as exc:
                raise ConfigError(_key(prefix, "format"), str(exc)) from None
            except UnicodeEncodeError:
                raise ConfigError(_key(prefix, "format"), "literal text must be Latin-1 (use <N> for a byte)") from None
        if self.transport == "serial" and not self.serial_device.startswith("/"):
            raise ConfigError(_key(prefix, "serial_device"), f"{self.serial_device!r} must be an absolute path")


@dataclass(frozen=True)
class HostStreamConfig:
    """The host interface (rtctl/service/hoststream.py and rtctl/service/hosts/; docs/host-protocol.md,
    docs/host-moog.md, docs/host-template.md)."""

    enabled: bool = opt("listen for a host (docs/host-protocol.md)")
    protocol: str = choice("rtctl", "moog-2000e", "template", "moog-mbe",
                           doc="what the host speaks: rtctl's RTCH datagram, the Moog 6DOF2000E interface, "
                               "an output-string template (FlyPT Mover, SimTools, SimHub), the Moog MB-E-6DOF "
                               "interface")
    bind_address: str = opt("address to receive the host on (loopback unless allowed_sources names the senders)")
    port: int = num(1, 65535, doc="UDP port of the host interface")
    source_address: str = opt("the only sender accepted when allowed_sources is empty")
    allowed_sources: tuple[str, ...] = opt(
        "addresses or networks (CIDR) commands are accepted from; needed on a non-loopback bind_address; "
        "anyone else is dropped, counted, never answered")
    reply_address: str = opt("send replies here (\"\": to the sender)")
    reply_port: int = num(0, 65535, doc="send replies to this port (0: the sender's)")
    moog_neutral_heave_m: float = num(-2.0, 2.0, unit="m",
                                      doc="moog-2000e, moog-mbe: the heave value (z down) of rtctl's neutral pose")
    template: HostTemplateConfig
    stream_timeout_s: float = num(
        0.01, 60.0, unit="s",
        doc="no valid pose for this long while ENGAGED: hold, then park")
    interpolation_delay_s: float = num(
        0.0, 1.0, unit="s",
        doc="render the poses this far behind the newest one (with adaptive_delay: at least this far)")
    adaptive_delay: bool = opt(
        "render as far behind as the stream needs: the 90th percentile of each pose's arrival after the "
        "one before (its period plus its lateness) over the last 100 poses, plus 2 ms")
    extrapolate: bool = opt(
        "render interpolation_delay_s behind (adaptive_delay is then not used) and carry the newest pose on "
        "along the host's velocity for up to one host period while the host moves within control.motion's "
        "accelerations; a step or a stop is held, never carried on")
    max_translation_m: float = num(
        0.0, 10.0, lo_open=True, unit="m",
        doc="coarse range check of a received pose per axis (the reference limits still apply)")
    max_rotation_rad: float = num(
        0.0, 3.2, lo_open=True, unit="rad",
        doc="coarse range check of a received rotation per axis")

    def validate(self, prefix: str) -> None:
        import ipaddress

        for name in ("bind_address", "source_address"):
            try:
                ipaddress.ip_address(getattr(self, name))
            except ValueError:
                raise ConfigError(_key(prefix, name),
                                  f"{getattr(self, name)!r} is not an IP address") from None
        if self.reply_address:
            try:
                ipaddress.ip_address(self.reply_address)
            except ValueError:
                raise ConfigError(_key(prefix, "reply_address"), f"{self.reply_address!r} is not an IP address") from None
        for i, entry in enumerate(self.allowed_sources):
            try:
                ipaddress.ip_network(entry, strict=False)
            except ValueError:
                raise ConfigError(f"{_key(prefix, 'allowed_sources')}[{i}]",
                                  f"{entry!r} is not an IP address or network") from None
        if not ipaddress.ip_address(self.bind_address).is_loopback and not self.allowed_sources:
            raise ConfigError(_key(prefix, "allowed_sources"),
                              f"bind_address {self.bind_address} is not loopback: name the host's addresses "
                              "(anyone who can send a datagram could engage the platform)")


@dataclass(frozen=True)
class HttpConfig:
    """The web dashboard (rtctl/service/web.py, docs/dashboard.md): off unless ``enabled``."""

    enabled: bool = opt("serve the dashboard (also: rtctl serve --http [ADDR:]PORT)")
    address: str = opt("IP to bind; on a loopback address reading needs no token, on any other it does")
    port: int = num(1, 65535, doc="TCP port of the dashboard")
    token_file: Optional[str] = opt("absolute path of the token commands need (header X-Rtctl-Token), written "
                                    "at start with mode 0640 and group service.socket_group; null: http-token in "
                                    "the runtime directory (docs/service.md)")
    stream_rate_hz: float = num(1.0, 100.0, unit="Hz", doc="frames per second on /api/stream (the page's update rate)")
    plot_rate_hz: float = num(10.0, 1000.0, unit="Hz", doc="ring rows per second sent in those frames for the plots")
    status_rate_hz: float = num(0.5, 50.0, unit="Hz",
                                doc="the full status (timing, counters, calibration) this often in the stream")
    max_clients: int = num(1, 64, doc="simultaneous /api/stream readers")
    send_timeout_s: float = num(0.1, 60.0, unit="s", doc="a stream reader that takes longer to accept a frame is dropped")

    def validate(self, prefix: str) -> None:
        import ipaddress

        try:
            ipaddress.ip_address(self.address)
        except ValueError:
            raise ConfigError(_key(prefix, "address"), f"{self.address!r} is not an IP address") from None
        if self.token_file is not None and not self.token_file.startswith("/"):
            raise ConfigError(_key(prefix, "token_file"), f"must be an absolute path, got {self.token_file!r}")
        if self.status_rate_hz > self.stream_rate_hz:
            raise ConfigError(_key(prefix, "status_rate_hz"),
                              f"{self.status_rate_hz:g} Hz must not exceed stream_rate_hz ({self.stream_rate_hz:g} Hz):"
                              " the status rides on stream frames")

    @property
    def loopback(self) -> bool:
        """Bound to a loopback address: reading is open (commands still need the token)."""
        import ipaddress

        return ipaddress.ip_address(self.address).is_loopback


@dataclass(frozen=True)
class ServiceConfig:
    """The daemon's operator interfaces (rtctl/service/)."""

    socket_path: Optional[str] = opt("the control socket (rtctl status, engage, park, ...); absolute, at most 107 "
                                     "bytes; null: control.sock in the runtime directory (docs/service.md)")
    socket_group: Optional[str] = opt("group owning the control socket (e.g. rtctl); null: the daemon's own")
    socket_mode: str = opt("octal mode of the control socket, e.g. \"0660\"; the owner must read and write")
    max_clients: int = num(1, 256, doc="simultaneous control-socket clients")
    max_line_bytes: int = num(64, 1 << 20, unit="B", doc="longest request line; longer: an error and disconnect")
    client_timeout_s: float = num(0.1, 3600.0, unit="s", doc="an idle or stalled client is disconnected after this")
    command_timeout_s: float = num(0.01, 60.0, unit="s", doc="the loop must answer a command within this")
    shutdown_timeout_s: float = num(
        0.1, 600.0, unit="s",
        doc="SIGTERM: park within this, else a fault settle and exit 3")
    status_period_s: float = num(0.01, 60.0, unit="s", doc="refresh of systemd's STATUS= and the status snapshot")
    host: HostStreamConfig
    http: HttpConfig

    def validate(self, prefix: str) -> None:
        if self.socket_path is not None and (not self.socket_path.startswith("/")
                                             or len(self.socket_path.encode()) > 107):
            raise ConfigError(_key(prefix, "socket_path"),
                              f"must be an absolute path of at most 107 bytes, got {self.socket_path!r}")
        try:
            mode = int(self.socket_mode, 8)
        except ValueError:
            mode = -1
        if not 0 <= mode <= 0o777 or not mode & 0o600 == 0o600:
            raise ConfigError(_key(prefix, "socket_mode"),
                              f"{self.socket_mode!r} must be an octal mode in [0600, 0777] that lets the owner "
                              "read and write")

    @property
    def socket_mode_bits(self) -> int:
        return int(self.socket_mode, 8)


@dataclass(frozen=True)
class DriverCanConfig:
    """CAN bridge transport (python-can); docs/bridge-protocol.md gives the frames."""

    interface: str = opt("python-can interface: socketcan on the rig, udp_multicast for the emulator, pcan, ...")
    channel: str = opt("CAN interface (can0); for udp_multicast the multicast group, e.g. 239.74.163.2")
    udp_port: int = num(1, 65535, doc="UDP port of the emulated bus (udp_multicast only)")
    bitrate: int = num(
        10_000, 1_000_000, unit="bit/s",
        doc="bus bitrate; on socketcan the interface must already run at it (deploy/80-rtctl-can.network)")
    fd: bool = opt("CAN FD: one command and one feedback frame per cycle")
    data_bitrate: int = num(1_000_000, 8_000_000, unit="bit/s", doc="CAN FD data-phase bitrate")

    def validate(self, prefix: str) -> None:
        if not self.interface or not self.channel:
            raise ConfigError(_key(prefix, "interface" if not self.interface else "channel"),
                              "must be a non-empty string")


@dataclass(frozen=True)
class DriverSerialConfig:
    """Serial bridge transport (pyserial): COBS frames with CRC-16."""

    port: str = opt("serial device of the bridge (a USB adapter, or a pty the emulator names)")
    baudrate: int = num(
        9600, 12_000_000, unit="baud",
        doc="line rate, 8N1; a cycle needs about 20 bytes out and 32 back")


@dataclass(frozen=True)
class DriverScalingConfig:
    """Per-channel corrections between the boards' codes and SI values, applied on the host."""

    length_offset_m: tuple[float, ...] = num(
        -0.1, 0.1, length=6, unit="m",
        doc="per leg, added to the decoded length (board correction)")
    pressure_offset_pa: tuple[float, ...] = num(
        -1e7, 1e7, length=6, unit="Pa",
        doc="per leg, added to the decoded load pressure (board correction)")
    valve_polarity: tuple[int, ...] = num(-1, 1, length=6, doc="per valve, 1, or -1 for a valve wired reversed")

    def validate(self, prefix: str) -> None:
        for i, v in enumerate(self.valve_polarity):
            if v not in (-1, 1):
                raise ConfigError(_key(prefix, f"valve_polarity[{i}]"), f"must be 1 or -1, got {v}")


@dataclass(frozen=True)
class DriverConfig:
    """Which backend drives the rig, and the hardware bridge's timing and error policy."""

    backend: str = choice(
        *BACKENDS,   # the names of rtctl/backends.py
        doc="the rig's I/O: sim (in-process simulated rig), can or serial (a hardware bridge)")
    read_budget_ms: float = num(
        0.05, 100.0, unit="ms",
        doc="longest a read may block waiting for feedback (80 % of the 1 ms period)")
    reply_timeout_ms: float = num(
        1.0, 5000.0, unit="ms",
        doc="the bridge must answer the first command within this at start-up")
    hardware_watchdog_ms: float = num(
        1.5, 1000.0, unit="ms",
        doc="the bridge nulls and disables the valves after this long without a command")
    error_limit: int = num(
        2, 1000,
        doc="leaky bucket of wire errors (+2 per error, -1 per good frame): fault at this level")
    link_probe_exchanges: int = num(
        0, 10000,
        doc="bridges: round trips measured at start-up (configure) and checked against read_budget_ms; 0: none")
    read_budget_policy: str = choice(
        "refuse", "raise",
        doc="a read budget below the start-up probe's p99 round trip: refuse to start, or raise it "
            "(to 1.25 x p99, at most 90 % of the period) with a warning")
    protocol_version: int = num(
        1, 2,
        doc="bridges: the bridge protocol version asked for at configure (docs/bridge-protocol.md); 2 carries "
            "the power unit's I/O (pump, dump valve, safety chain, supply pressure, oil temperature), 1 does not")
    can: DriverCanConfig
    serial: DriverSerialConfig
    scaling: DriverScalingConfig


@dataclass(frozen=True)
class CalibrationConfig:
    """Valve null calibration (``rtctl calibrate``, rtctl/control/null_calibration.py).

    Poses are (surge, sway, heave) in m and (roll, pitch, yaw) in rad. ``load_poses_m_rad`` are
    offsets from the hold pose at which the nulls are measured; poses that load the legs
    differently let the procedure separate each leg's leakage from its null.
    """

    max_age_s: float = num(
        60.0, 3.2e8, unit="s",
        doc="rtctl run refuses a calibration file older than this (default: 30 days)")
    hold_pose_m_rad: tuple[float, ...] = num(
        -1.0, 1.0, length=6, unit="m, rad",
        doc="pose held while the nulls are measured (surge, sway, heave m; roll, pitch, yaw rad)")
    load_poses_m_rad: tuple[tuple[float, ...], ...] = num(
        -1.0, 1.0, unit="m, rad",
        doc="1 to 8 offsets from the hold pose; loading legs differently separates each leg's leakage from "
            "its null")
    move_time_s: float = num(0.1, 60.0, unit="s", doc="S-curve time between poses")
    settle_s: float = num(0.0, 60.0, unit="s", doc="wait after each move before measuring")
    measure_s: float = num(0.2, 600.0, unit="s", doc="flow-balance averaging time per pose")
    block_s: float = num(
        0.02, 60.0, unit="s",
        doc="sub-window whose scatter gives the noise uncertainty; at most measure_s")
    window_m: float = num(
        1e-5, 0.1, unit="m",
        doc="a leg further than this from its reference length aborts the calibration")
    max_duration_s: float = num(
        1.0, 3600.0, unit="s",
        doc="bound on the whole procedure (moves, settles, measurements)")
    dither_dac_lsb: float = num(0.0, 100.0, doc="triangle dither amplitude in D/A steps, to average below one step")
    dither_hz: float = num(1.0, 400.0, unit="Hz", doc="triangle dither frequency")
    leakage_prior_uncertainty: float = num(
        0.0, 10.0, lo_open=True,
        doc="relative 1-sigma of hydraulics.leakage (+ valve K_c) per leg, before measuring")
    max_uncertainty_ma: float = num(
        0.0, 100.0, lo_open=True, unit="mA",
        doc="a null less certain than this (expanded, k = 2) is refused")
    reference_lengths_m: Optional[tuple[float, ...]] = num(
        0.01, 20.0, length=6, unit="m",
        doc="surveyed leg lengths when settled, to measure the transducer zeros there; null: not measured")
    sensor_zero_s: float = num(0.01, 60.0, unit="s", doc="averaging time for the transducer zeros")

    def validate(self, prefix: str) -> None:
        if not 1 <= len(self.load_poses_m_rad) <= 8:
            raise ConfigError(_key(prefix, "load_poses_m_rad"), f"expected 1 to 8 poses, got {len(self.load_poses_m_rad)}")
        for i, pose in enumerate(self.load_poses_m_rad):
            if len(pose) != 6:
                raise ConfigError(_key(prefix, f"load_poses_m_rad[{i}]"),
                                  f"expected 6 values (surge, sway, heave m; roll, pitch, yaw rad), got {len(pose)}")
        if self.block_s > self.measure_s:
            raise ConfigError(_key(prefix, "block_s"), f"must not exceed measure_s ({self.measure_s:g} s)")
        needed = (len(self.load_poses_m_rad) + 1) * self.move_time_s + len(self.load_poses_m_rad) * (
            self.settle_s + self.measure_s)
        if needed > self.max_duration_s:
            raise ConfigError(_key(prefix, "max_duration_s"),
                              f"{self.max_duration_s:g} s is shorter than the schedule of moves, settles and "
                              f"measurements ({needed:g} s)")


@dataclass(frozen=True)
class ExecutiveConfig:
    """The real-time loop (rtctl/executive/): period, sleep, real-time setup, state timeouts."""

    period_s: float = num(1e-4, 0.1, unit="s", doc="control period (1 kHz: the paper's sample time)")
    spin_margin_s: float = num(
        0.0, 0.01, unit="s",
        doc="sleep until this long before each deadline, then spin; 0: sleep only")
    overrun_fault_count: int = num(
        1, 100000,
        doc="consecutive overruns (a cycle ending past the next deadline) that fault the loop")
    rt_priority: int = num(0, 99, doc="SCHED_FIFO priority of the loop thread; 0: do not ask")
    helper_rt_priority: int = num(
        0, 98,
        doc="SCHED_FIFO priority of the process's other threads while the loop runs, on the loop's CPUs if it "
            "is pinned; 0: leave them (a thread holding the GIL must not wait behind other processes while "
            "the loop waits for the GIL)")
    cpu_affinity: Optional[tuple[int, ...]] = num(
        0, 4095,
        doc="CPUs to pin the loop thread to, e.g. [1]; null: leave as is")
    lock_memory: bool = opt("mlockall(MCL_CURRENT | MCL_FUTURE); a failure is a warning")
    freeze_gc: bool = opt("gc.freeze() and gc.disable() while the loop runs")
    timer_slack_ns: int = num(0, 10**9, unit="ns", doc="PR_SET_TIMERSLACK of the loop thread; 0: leave")
    switch_interval_s: float = num(
        1e-6, 0.1, unit="s",
        doc="GIL switch interval while the loop runs (Python's default: 5 ms)")
    cpu_latency_us: Optional[int] = num(
        0, 10**6, unit="µs",
        doc="PM QoS request on /dev/cpu_dma_latency while the loop runs: no slower CPU idle state; null: "
            "leave")
    powerup_frames: int = num(1, 10**6, doc="consecutive good frames before POWER_UP -> IDLE")
    powerup_timeout_s: float = num(0.01, 3600.0, unit="s", doc="POWER_UP must reach IDLE within this, else FAULT")
    engage_timeout_s: float = num(
        0.1, 3600.0, unit="s",
        doc="ENGAGING must reach the neutral pose within this, else FAULT")
    park_timeout_s: float = num(
        0.1, 3600.0, unit="s",
        doc="PARKING must reach the settled position within this, else FAULT")
    settled_tolerance_m: float = num(
        1e-6, 0.1, unit="m",
        doc="every leg this close to its settled length counts as settled")
    neutral_pose_m_rad: tuple[float, ...] = num(
        -1.0, 1.0, length=6, unit="m, rad",
        doc="where ENGAGE goes (surge, sway, heave m; roll, pitch, yaw rad)")
    park_stroke_m: float = num(
        -10.0, 10.0, unit="m",
        doc="where PARK and the fault settle go: every leg this far from neutral")
    estop_action: str = choice(
        "settle", "disable", "null",
        doc="on e-stop: settle (controlled descent on the accumulator, then the dump valve opens: stop "
            "category 1), disable (amplifiers off and the dump valve open at once: the platform comes down on "
            "its descent orifices, category 0) or null (valves held at their null, enabled, the dump valve "
            "kept closed until reset; the pump is stopped by the e-stop loop)")

    def validate(self, prefix: str) -> None:
        if self.helper_rt_priority and self.helper_rt_priority >= self.rt_priority:
            raise ConfigError(_key(prefix, "helper_rt_priority"),
                              f"must be below rt_priority ({self.rt_priority}) so that it never preempts the loop")
        if self.spin_margin_s >= self.period_s:
            raise ConfigError(_key(prefix, "spin_margin_s"), f"must be below period_s ({self.period_s:g} s)")


@dataclass(frozen=True)
class PressureModelConfig:
    """Model-based plausibility of the load-pressure channels (rtctl/executive/pressure_check.py):
    readings inside their range that disagree with the 13-body model, stay flat while it moves, or
    spike. Each is SENSOR_PRESSURE."""

    enabled: bool = opt("run the three checks (spikes in ENGAGING, ENGAGED and PARKING; the disagreement and the flat "
                        "reading in ENGAGED only)")
    filter_hz: float = num(
        0.1, 200.0, unit="Hz",
        doc="corner of the pose's velocity/acceleration filter and of the residual's low-pass")
    tolerance_pa: float = num(0.0, 1e8, unit="Pa", doc="disagreement: |reading − model| allowed, plus ...")
    tolerance_fraction: float = num(0.0, 10.0, unit="", doc="... this fraction of |model| (an unknown payload)")
    persist_s: float = num(0.001, 60.0, unit="s", doc="... for this long before it trips")
    window_s: float = num(0.01, 60.0, unit="s", doc="window of the flat and spike checks")
    flat_model_swing_pa: float = num(
        0.0, 1e8, lo_open=True, unit="Pa",
        doc="flat: judged only when the model's value moved more than this within the window ...")
    flat_fraction: float = num(
        0.0, 1.0, lo_open=True, unit="",
        doc="... and the reading moved less than this fraction of flat_model_swing_pa")
    spike_pa: float = num(
        0.0, 1e8, lo_open=True, unit="Pa",
        doc="spike: a second difference of the reading above this (the oil cannot make it in 1 ms) ...")
    spike_count: int = num(1, 10**6, doc="... this many times within the window")


@dataclass(frozen=True)
class SafetyConfig:
    """Safety supervisor (rtctl/executive/safety.py): commanded-leg limits, plausibility, watchdogs."""

    leg_velocity_max_mps: float = num(
        0.0, 10.0, lo_open=True, unit="m/s",
        doc="commanded leg speed limit (the valves give about 0.7 m/s unloaded)")
    leg_acceleration_max_mps2: float = num(
        0.0, 1000.0, lo_open=True, unit="m/s²",
        doc="commanded leg acceleration limit")
    engage_velocity_mps: float = num(0.0, 1.0, lo_open=True, unit="m/s", doc="leg speed in ENGAGING and PARKING")
    engage_acceleration_mps2: float = num(
        0.0, 100.0, lo_open=True, unit="m/s²",
        doc="leg acceleration in ENGAGING and PARKING")
    settle_velocity_mps: float = num(0.0, 1.0, lo_open=True, unit="m/s", doc="leg speed of the FAULT settle")
    settle_acceleration_mps2: float = num(
        0.0, 100.0, lo_open=True, unit="m/s²",
        doc="leg acceleration of the FAULT settle")
    settle_brake_time_s: float = num(
        0.0, 5.0, unit="s",
        doc="a fault while moving: all legs come to rest together on a raised-cosine velocity over at least "
            "this; 0: each at leg_acceleration_max_mps2")
    settle_brake_deceleration_mps2: float = num(
        0.0, 1000.0, lo_open=True, unit="m/s²",
        doc="... longer if the brake's peak deceleration would pass this")
    pressure_rail_time_s: float = num(
        0.0, 1.0, lo_open=True, unit="s",
        doc="a load pressure reading on a rail of its transducer (sensors.pressure_full_scale_pa) this long is a "
            "failed sensor: SENSOR_RANGE (a real pressure peak past the range lasts a few ms)")
    open_loop_settle_fraction: float = num(
        0.0, 1.0, lo_open=True, unit="",
        doc="open-loop settle (sensors not trusted): its retract current lets no leg's valve flow pass this "
            "fraction of settle_velocity_mps; the rest is left for the legs' coupling through the platform "
            "(the legs come down unsynchronised, and each one that lands jolts the others)")
    following_error_max_m: float = num(
        0.0, 1.0, lo_open=True, unit="m",
        doc="|commanded - measured| leg length allowed while engaged")
    length_rate_max_mps: float = num(
        0.0, 100.0, lo_open=True, unit="m/s",
        doc="a length reading moving faster than this is implausible")
    stuck_time_s: float = num(
        0.001, 60.0, unit="s",
        doc="a reading frozen this long while its valve is commanded at least stuck_current_ma: stuck sensor")
    stuck_current_ma: float = num(0.0, 1000.0, lo_open=True, unit="mA", doc="see stuck_time_s")
    stuck_quiet_time_max_s: float = num(
        0.0, 60.0, unit="s",
        doc="a reading frozen under any command longer than the noise allows a live sensor, if that is "
            "shorter than this: stuck; 0: off")
    stale_frames_max: int = num(1, 10**6, doc="consecutive reads without a fresh frame that fault the loop")
    max_current_ma: float = num(
        0.0, 1000.0, lo_open=True, unit="mA",
        doc="valve current clamp (the valve's rated current)")
    pose_limit_m_rad: tuple[float, ...] = num(
        0.0, 2.0, lo_open=True, length=6, unit="m, rad",
        doc="commanded pose kept within ± these per axis (m, m, m, rad, rad, rad)")
    soft_stroke_margin_m: float = num(
        0.0, 1.0, unit="m",
        doc="commanded legs stay this far inside the stroke (braking look-ahead)")
    hard_limit_overtravel_m: float = num(
        0.0, 0.05, unit="m",
        doc="a measured leg this little beyond the stroke is a compressed end cushion, not a hard-limit fault")
    pressure_model: PressureModelConfig

    def validate(self, prefix: str) -> None:
        if self.settle_velocity_mps > self.leg_velocity_max_mps:
            raise ConfigError(_key(prefix, "settle_velocity_mps"),
                              f"must not exceed leg_velocity_max_mps ({self.leg_velocity_max_mps:g} m/s)")
        if self.settle_brake_deceleration_mps2 > self.leg_acceleration_max_mps2:
            raise ConfigError(_key(prefix, "settle_brake_deceleration_mps2"),
                              f"must not exceed leg_acceleration_max_mps2 ({self.leg_acceleration_max_mps2:g} m/s²)")
        if self.engage_velocity_mps > self.leg_velocity_max_mps:
            raise ConfigError(_key(prefix, "engage_velocity_mps"),
                              f"must not exceed leg_velocity_max_mps ({self.leg_velocity_max_mps:g} m/s)")


@dataclass(frozen=True)
class PowerUnitConfig:
    """The hydraulic power unit and the safety chain as the executive sees them
    (rtctl/executive/power.py, docs/power-unit.md): pressure sequencing, the dump valve, the
    interlocks, and the checks of faults the valves alone cannot stop."""

    dump_valve: str = choice(
        "driver", "none",
        doc="driver: the backend's dump-valve output (held closed while energised) removes the energy on a "
            "fault; ENGAGE is refused on a backend without power-unit I/O. none: the rig has no dump valve "
            "(a stuck-open servovalve then runs its leg onto the cushion whatever the software does)")
    supply_ready_pa: float = num(
        0.0, 1e8, unit="Pa",
        doc="PRESSURISING ends, and ENGAGE is accepted, once the supply reads at least this")
    supply_low_pa: float = num(
        0.0, 1e8, unit="Pa",
        doc="the supply below this while the valves drive the platform: SUPPLY_LOSS (dump)")
    depressurised_pa: float = num(
        0.0, 1e8, unit="Pa",
        doc="DEPRESSURISING ends once the supply reads below this")
    pump_feedback_time_s: float = num(
        0.0, 10.0, unit="s",
        doc="the pump contactor's feedback must follow its command within this, else PUMP_TRIP")
    dump_close_delay_s: float = num(
        0.0, 10.0, unit="s",
        doc="PRESSURISING: the dump valve closes this long after the pump runs (unloaded start)")
    pressurise_timeout_s: float = num(0.1, 3600.0, unit="s", doc="PRESSURISING must reach supply_ready_pa within this")
    manifold_open_time_s: float = num(
        0.0, 10.0, unit="s",
        doc="PRESSURISING ends no sooner than this after the dump valve closed: the blocking manifold's "
            "pilot-operated checks open on the pilot pressure the closed dump valve lets through, and an "
            "ENGAGE on a half-open manifold starts against its throttling")
    depressurise_timeout_s: float = num(
        0.1, 3600.0, unit="s",
        doc="DEPRESSURISING must fall below depressurised_pa within this")
    depressurise_after_park: bool = opt("a PARK that reaches the settled position goes on to DEPRESSURISING")
    accumulator_check_from_pa: float = num(
        0.0, 1e8, unit="Pa",
        doc="the accumulator's precharge check: PRESSURISING times the supply from this pressure (just above "
            "the nitrogen precharge, where the gas starts to take oil) to supply_ready_pa, when it starts below it")
    accumulator_charge_min_s: float = num(
        0.0, 3600.0, unit="s",
        doc="... and that charge faster than this is ACCUMULATOR: the gas is low or lost, the supply has "
            "no reserve for a settle (a charged accumulator fills with oil there; without its gas only the "
            "lines' oil compresses); 0: no check")
    oil_temperature_max_c: float = num(
        0.0, 200.0, unit="°C",
        doc="the oil-temperature reading above this (or the thermostat input open): OVER_TEMPERATURE (dump)")
    runaway_speed_margin_mps: float = num(
        0.0, 10.0, lo_open=True, unit="m/s",
        doc="ACT_RUNAWAY: a leg faster than its valve command can explain (rated-flow law at twice the supply), "
            "or moving against it, by more than this ...")
    runaway_time_s: float = num(0.001, 10.0, unit="s", doc="... for this long (dump)")
    runaway_window_s: float = num(
        0.001, 1.0, unit="s",
        doc="the leg speed of the runaway check: the measured length's change over this window")

    def validate(self, prefix: str) -> None:
        if self.supply_low_pa >= self.supply_ready_pa:
            raise ConfigError(_key(prefix, "supply_low_pa"), f"must be below supply_ready_pa ({self.supply_ready_pa:g} Pa)")
        if self.depressurised_pa >= self.supply_low_pa:
            raise ConfigError(_key(prefix, "depressurised_pa"), f"must be below supply_low_pa ({self.supply_low_pa:g} Pa)")
        if self.accumulator_check_from_pa >= self.supply_ready_pa:
            raise ConfigError(_key(prefix, "accumulator_check_from_pa"),
                              f"must be below supply_ready_pa ({self.supply_ready_pa:g} Pa)")


@dataclass(frozen=True)
class TelemetryConfig:
    """Ring buffer, recordings, black box and the event log (rtctl/executive/telemetry.py)."""

    ring_s: float = num(0.1, 600.0, unit="s", doc="every cycle is kept this long in memory")
    blackbox_s: float = num(
        0.1, 600.0, unit="s",
        doc="the last this-many seconds are written on every fault; at most ring_s")
    blackbox_dir: str = opt("folder for black boxes, relative to the working directory")
    record_dir: Optional[str] = opt(
        "`record start NAME` from a client writes NAME.bin/.json here: plain names only, never "
        "overwritten, mode 0640 (rtctl/service/paths.py); null: the state directory ($STATE_DIRECTORY, "
        "else the working directory)")
    event_queue_size: int = num(16, 10**6, doc="loop -> logger hand-off; overflow is dropped and counted")
    log_json: bool = opt("structlog JSON events on stdout; false: key=value lines")
    max_file_mb: float = num(
        1.0, 10**6, unit="MB",
        doc="a recording part past this size (1 MB = 10^6 bytes) is closed and the next begins "
            "(NAME-1.parquet, ...)")
    max_files: int = num(1, 10**5, doc="parts of one recording kept (the oldest deleted); never black boxes")

    def validate(self, prefix: str) -> None:
        if self.blackbox_s > self.ring_s:
            raise ConfigError(_key(prefix, "blackbox_s"), f"must not exceed ring_s ({self.ring_s:g} s)")
        if not self.blackbox_dir:
            raise ConfigError(_key(prefix, "blackbox_dir"), "must be a non-empty path")
        if self.record_dir is not None and (not self.record_dir or "\0" in self.record_dir):
            raise ConfigError(_key(prefix, "record_dir"), "must be a non-empty path, or null for the state directory")


@dataclass(frozen=True)
class CueingConfig:
    """The classical washout of the MDA mode (rtctl/control/washout.py, docs/cueing.md): a vehicle's
    specific force and angular rate at the pilot reference point in, a pose out. Per-axis lists are
    (x, y, z) = (surge, sway, heave) or (roll, pitch, yaw), in the platform's axes (x forward, y left,
    z up). Defaults: `rtctl cueing tune` on the default rig."""

    translational_scale: tuple[float, ...] = num(
        0.0, 2.0, length=3, doc="gain on the specific force's deviation from 1 g, per axis (x, y, z)")
    translational_limit_mps2: tuple[float, ...] = num(
        0.0, 50.0, lo_open=True, length=3, unit="m/s²",
        doc="the scaled deviation bends over from half this and never passes it, per axis")
    translational_hp_omega_radps: tuple[float, ...] = num(
        0.0, 20.0, lo_open=True, length=3, unit="rad/s",
        doc="natural frequency of the second-order translational high-pass, per axis")
    translational_hp_zeta: tuple[float, ...] = num(
        0.1, 3.0, length=3, doc="damping of the second-order translational high-pass, per axis")
    translational_break_radps: tuple[float, ...] = num(
        0.0, 5.0, lo_open=True, length=3, unit="rad/s",
        doc="first-order break of the third-order high-pass: what brings a sustained cue back to neutral")
    tilt_lp_omega_radps: float = num(0.0, 30.0, lo_open=True, unit="rad/s",
                                     doc="natural frequency of the tilt-coordination low-pass")
    tilt_lp_zeta: float = num(1.0, 3.0, doc="damping of the tilt-coordination low-pass; at least 1, so that "
                                             "its output never turns faster than tilt_rate_max_radps")
    tilt_max_rad: float = num(0.0, 0.6, unit="rad", doc="largest tilt-coordination angle (0: no tilt)")
    tilt_rate_max_radps: float = num(
        0.0, 0.5, lo_open=True, unit="rad/s",
        doc="largest tilt-coordination rate: below the rotation threshold (3 °/s = 0.0524 rad/s)")
    rotational_scale: tuple[float, ...] = num(
        0.0, 2.0, length=3, doc="gain on the angular rate, per axis (roll, pitch, yaw)")
    rotational_limit_radps: tuple[float, ...] = num(
        0.0, 5.0, lo_open=True, length=3, unit="rad/s",
        doc="the scaled rate bends over from half this and never passes it, per axis")
    rotational_hp_omega_radps: tuple[float, ...] = num(
        0.0, 20.0, lo_open=True, length=3, unit="rad/s",
        doc="natural frequency of the second-order rotational high-pass (of the angle), per axis")
    rotational_hp_zeta: tuple[float, ...] = num(
        0.1, 3.0, length=3, doc="damping of the rotational high-pass, per axis")
    prp_m: tuple[float, ...] = num(
        -5.0, 5.0, length=3, unit="m",
        doc="the pilot reference point in the platform frame, from the centre of the upper joint plane")
    handover_s: float = num(0.0, 60.0, unit="s",
                            doc="a live parameter change slews the parameters over this long (0: at once; the "
                                "filters' states carry on, so the pose never jumps)")

    def validate(self, prefix: str) -> None:
        if self.tilt_max_rad > 0.0 and self.tilt_rate_max_radps <= 0.0:
            raise ConfigError(_key(prefix, "tilt_rate_max_radps"), "must be positive when tilt_max_rad is")


@dataclass(frozen=True)
class RigConfig:
    """A rig: every section below. A user file gives only what differs from the built-in default."""

    schema_version: int = num(1, 1, doc="version of this config format; only 1 exists")
    rig_id: str = opt("name of the rig; a calibration file must carry the same one")
    gravity_mps2: float = num(
        0.0, 100.0, unit="m/s²",
        doc="gravitational acceleration at the rig (standard gravity by default)")
    geometry: GeometryConfig
    platform: PlatformConfig
    legs: LegsConfig
    hydraulics: HydraulicsConfig
    valve: ValveConfig
    sensors: SensorsConfig
    control: ControlConfig
    fk: FkConfig
    sim: SimConfig
    calibration: CalibrationConfig
    service: ServiceConfig
    driver: DriverConfig
    executive: ExecutiveConfig
    safety: SafetyConfig
    telemetry: TelemetryConfig
    cueing: CueingConfig
    power_unit: PowerUnitConfig

    def validate(self, prefix: str) -> None:
        g = self.geometry
        if not self.rig_id:
            raise ConfigError(_key(prefix, "rig_id"), "must be a non-empty string")
        settled = g.neutral_leg_length_m + self.sim.settled_stroke_m
        if not g.length_min_m <= settled <= g.length_max_m:
            raise ConfigError("sim.settled_stroke_m",
                              f"{self.sim.settled_stroke_m:g} m is outside the stroke "
                              f"[{g.stroke_min_m:g}, {g.stroke_max_m:g}] m")
        s = self.sensors
        if s.length_min_m > g.length_min_m or s.length_max_m < g.length_max_m:
            raise ConfigError("sensors.length_min_m",
                              f"the transducer range [{s.length_min_m:g}, {s.length_max_m:g}] m must cover "
                              f"the stroke [{g.length_min_m:g}, {g.length_max_m:g}] m")
        lc = self.legs
        if lc.cylinder_com_from_lower_joint_m > g.length_max_m or lc.rod_com_from_upper_joint_m > g.length_max_m:
            raise ConfigError("legs.cylinder_com_from_lower_joint_m", "a leg's centre of mass must lie on the leg")
        pu, ps = self.power_unit, self.hydraulics.supply_pressure_pa
        if pu.supply_ready_pa > ps:
            raise ConfigError("power_unit.supply_ready_pa",
                              f"must not exceed hydraulics.supply_pressure_pa ({ps:g} Pa): the pump never gets there")
        if self.sim.power_unit.relief_pressure_pa <= ps:
            raise ConfigError("sim.power_unit.relief_pressure_pa", f"must be above hydraulics.supply_pressure_pa ({ps:g} Pa)")
        if s.pressure_full_scale_pa < self.hydraulics.supply_pressure_pa:
            raise ConfigError("sensors.pressure_full_scale_pa",
                              f"must cover the supply pressure ({self.hydraulics.supply_pressure_pa:g} Pa)")
