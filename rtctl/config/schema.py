"""Typed, frozen configuration of a rig. Defaults live in ``rtctl/defaults/rig.yaml``.

Each field's bounds are in its metadata (see ``loader.num``); cross-field checks are in the
``validate`` methods, which name the key path in any error. Units are in the key names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .loader import ConfigError, choice, num

Vec3 = tuple[float, float, float]
Joints = tuple[tuple[float, ...], ...]


def _key(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


@dataclass(frozen=True)
class GeometryConfig:
    upper_joint_radius_m: float = num(0.05, 10.0, unit="m")
    lower_joint_radius_m: float = num(0.05, 10.0, unit="m")
    upper_joint_spacing_m: float = num(0.0, 10.0, lo_open=True, unit="m")
    lower_joint_spacing_m: float = num(0.0, 10.0, lo_open=True, unit="m")
    neutral_leg_length_m: float = num(0.1, 20.0, unit="m")
    stroke_min_m: float = num(-10.0, 0.0, hi_open=True, unit="m")
    stroke_max_m: float = num(0.0, 10.0, lo_open=True, unit="m")
    upper_joints_m: Optional[Joints] = num(-20.0, 20.0, length=6, unit="m")
    lower_joints_m: Optional[Joints] = num(-20.0, 20.0, length=6, unit="m")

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
    mass_kg: float = num(1.0, 1e6, unit="kg")
    inertia_kgm2: Vec3 = num(1e-3, 1e7, length=3, unit="kg·m²")
    com_m: Vec3 = num(-5.0, 5.0, length=3, unit="m")

    def validate(self, prefix: str) -> None:
        ixx, iyy, izz = self.inertia_kgm2
        if ixx + iyy < izz or iyy + izz < ixx or ixx + izz < iyy:
            raise ConfigError(_key(prefix, "inertia_kgm2"),
                              "principal inertias must satisfy the triangle inequality (Ixx + Iyy >= Izz, ...)")


@dataclass(frozen=True)
class LegsConfig:
    cylinder_mass_kg: float = num(0.0, 1e4, unit="kg")
    rod_mass_kg: float = num(0.0, 1e4, unit="kg")
    cylinder_inertia_kgm2: float = num(0.0, 1e4, unit="kg·m²")
    rod_inertia_kgm2: float = num(0.0, 1e4, unit="kg·m²")
    cylinder_com_from_lower_joint_m: float = num(0.0, 20.0, unit="m")
    rod_com_from_upper_joint_m: float = num(0.0, 20.0, unit="m")


@dataclass(frozen=True)
class HydraulicsConfig:
    supply_pressure_pa: float = num(1e5, 1e8, unit="Pa")
    return_pressure_pa: float = num(0.0, 1e7, unit="Pa")
    oil_density_kgpm3: float = num(100.0, 2000.0, unit="kg/m³")
    bulk_modulus_pa: float = num(1e7, 1e11, unit="Pa")
    piston_area_m2: float = num(1e-6, 1.0, unit="m²")
    total_volume_m3: float = num(1e-7, 1.0, unit="m³")
    leakage_m3_per_s_pa: float = num(0.0, 1e-9, unit="m³/(s·Pa)")
    viscous_friction_ns_per_m: float = num(0.0, 1e7, unit="N·s/m")
    coulomb_friction_n: float = num(0.0, 1e6, unit="N")
    breakaway_friction_n: float = num(0.0, 1e6, unit="N")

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
    rated_current_ma: float = num(0.1, 1000.0, unit="mA")
    rated_flow_m3ps: float = num(1e-7, 1.0, unit="m³/s")
    rated_drop_pa: float = num(1e5, 1e8, unit="Pa")
    natural_frequency_hz: float = num(1.0, 2000.0, unit="Hz")
    damping_ratio: float = num(0.05, 5.0)
    flow_pressure_coeff_m3_per_s_pa: float = num(0.0, 1e-9, unit="m³/(s·Pa)")

    @property
    def flow_per_ma_at_rated_drop(self) -> float:
        """Flow gain at the rated valve drop, m³/s per mA."""
        return self.rated_flow_m3ps / self.rated_current_ma


@dataclass(frozen=True)
class SensorsConfig:
    length_adc_bits: int = num(8, 32)
    length_min_m: float = num(0.0, 20.0, unit="m")
    length_max_m: float = num(0.0, 20.0, unit="m")
    length_noise_m: float = num(0.0, 0.01, unit="m")
    pressure_adc_bits: int = num(8, 32)
    pressure_full_scale_pa: float = num(1e5, 1e9, unit="Pa")
    pressure_noise_pa: float = num(0.0, 1e7, unit="Pa")
    dac_bits: int = num(8, 24)

    def validate(self, prefix: str) -> None:
        if self.length_max_m <= self.length_min_m:
            raise ConfigError(_key(prefix, "length_max_m"), "must be above length_min_m")


@dataclass(frozen=True)
class PdgcConfig:
    position_gain_per_s: float = num(0.0, 200.0, lo_open=True, unit="1/s")
    derivative_gain: float = num(0.0, 1.0)
    velocity_feedforward: bool
    leakage_compensation: bool
    inverse_dynamics_feedforward: bool
    payload_estimation: bool
    derivative_filter_hz: float = num(0.1, 500.0, unit="Hz")
    payload_time_constant_s: float = num(0.01, 1000.0, unit="s")
    payload_speed_limit_mps: float = num(0.0, 1.0, lo_open=True, unit="m/s")


@dataclass(frozen=True)
class PidConfig:
    proportional_gain_per_s: float = num(0.0, 200.0, lo_open=True, unit="1/s")
    integral_gain_per_s2: float = num(0.0, 1e4, unit="1/s²")
    derivative_gain: float = num(0.0, 1.0)
    derivative_filter_hz: float = num(0.1, 500.0, unit="Hz")
    integral_limit_ma: float = num(0.0, 1000.0, unit="mA")


@dataclass(frozen=True)
class LimitsConfig:
    """Limits every reference is checked against before use (rtctl.control.limits)."""

    stroke_margin_m: float = num(0.0, 1.0, unit="m")
    linear_velocity_mps: float = num(0.0, 10.0, lo_open=True, unit="m/s")
    angular_velocity_radps: float = num(0.0, 10.0, lo_open=True, unit="rad/s")
    linear_acceleration_mps2: float = num(0.0, 100.0, lo_open=True, unit="m/s²")
    angular_acceleration_radps2: float = num(0.0, 1000.0, lo_open=True, unit="rad/s²")


@dataclass(frozen=True)
class ControlConfig:
    controller: str = choice("pdgc", "pid")
    calibration_file: Optional[str]
    pdgc: PdgcConfig
    pid: PidConfig
    limits: LimitsConfig
    dac_noise_shaping: bool
    pressure_feedback_m3_per_s_pa: float = num(0.0, 1e-9, unit="m³/(s·Pa)")
    pressure_feedback_hz: float = num(0.01, 100.0, unit="Hz")

    def validate(self, prefix: str) -> None:
        p = self.pid
        # s² + k_p·s + k_i: an integral zero above k_p/2 makes the PI position loop oscillatory
        if p.integral_gain_per_s2 > p.proportional_gain_per_s ** 2 / 4.0:
            raise ConfigError(_key(prefix, "pid.integral_gain_per_s2"),
                              f"{p.integral_gain_per_s2:g} 1/s² makes the PI position loop oscillatory: at most "
                              f"proportional_gain_per_s²/4 = {p.proportional_gain_per_s ** 2 / 4.0:g} 1/s²")


@dataclass(frozen=True)
class FkConfig:
    tolerance_m: float = num(1e-14, 1e-3, unit="m")
    max_iterations: int = num(1, 1000)
    max_condition_number: float = num(10.0, 1e15)


@dataclass(frozen=True)
class SimConfig:
    valve_null_bias_ma: Optional[tuple[float, ...]] = num(-1000.0, 1000.0, length=6, unit="mA")
    null_bias_fraction: float = num(0.0, 0.5)
    payload_mass_factor: float = num(0.1, 10.0)
    payload_com_offset_m: Vec3 = num(-2.0, 2.0, length=3, unit="m")
    friction_scatter: float = num(0.0, 0.5)
    leakage_scatter: float = num(0.0, 0.5)
    length_offset_scatter_m: float = num(0.0, 0.01, unit="m")
    pressure_offset_scatter_pa: float = num(0.0, 1e6, unit="Pa")
    substep_s: float = num(1e-6, 1e-3, unit="s")
    settled_stroke_m: float = num(-10.0, 10.0, unit="m")
    end_stop_stiffness_npm: float = num(1e4, 1e10, unit="N/m")
    end_stop_damping_nspm: float = num(0.0, 1e8, unit="N·s/m")
    rotation_stop_rad: float = num(0.05, 1.5, unit="rad")   # platform rotation where the joints bottom out
    rotation_stop_stiffness_nm_per_rad: float = num(1e3, 1e10, unit="N·m/rad")
    rotation_stop_damping_nms_per_rad: float = num(0.0, 1e8, unit="N·m·s/rad")


@dataclass(frozen=True)
class HostStreamConfig:
    """The host UDP pose stream (rtctl/service/hoststream.py, docs/host-protocol.md)."""

    enabled: bool
    bind_address: str
    port: int = num(1, 65535)
    source_address: str                        # the only sender accepted
    stream_timeout_s: float = num(0.01, 60.0, unit="s")    # silence while ENGAGED -> hold, then park
    interpolation_delay_s: float = num(0.0, 1.0, unit="s")  # render this far behind the newest pose
    max_translation_m: float = num(0.0, 10.0, lo_open=True, unit="m")
    max_rotation_rad: float = num(0.0, 3.2, lo_open=True, unit="rad")

    def validate(self, prefix: str) -> None:
        import ipaddress

        for name in ("bind_address", "source_address"):
            try:
                ipaddress.ip_address(getattr(self, name))
            except ValueError:
                raise ConfigError(_key(prefix, name),
                                  f"{getattr(self, name)!r} is not an IP address") from None


@dataclass(frozen=True)
class ServiceConfig:
    """The daemon's operator interfaces (rtctl/service/)."""

    socket_path: str
    socket_group: Optional[str]                # group owning the control socket; null: our own
    socket_mode: str                           # octal, e.g. "0660"
    max_clients: int = num(1, 256)
    max_line_bytes: int = num(64, 1 << 20, unit="B")
    client_timeout_s: float = num(0.1, 3600.0, unit="s")
    command_timeout_s: float = num(0.01, 60.0, unit="s")
    shutdown_timeout_s: float = num(0.1, 600.0, unit="s")   # SIGTERM: wait this long for the park
    status_period_s: float = num(0.01, 60.0, unit="s")      # STATUS= and snapshot refresh
    host: HostStreamConfig

    def validate(self, prefix: str) -> None:
        if not self.socket_path.startswith("/") or len(self.socket_path.encode()) > 107:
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

    interface: str                 # any python-can interface: socketcan, udp_multicast, pcan, ...
    channel: str                   # can0; for udp_multicast the multicast group address
    udp_port: int = num(1, 65535)  # udp_multicast only: UDP port of the emulated bus
    bitrate: int = num(10_000, 1_000_000, unit="bit/s")
    fd: bool
    data_bitrate: int = num(1_000_000, 8_000_000, unit="bit/s")   # CAN FD data phase

    def validate(self, prefix: str) -> None:
        if not self.interface or not self.channel:
            raise ConfigError(_key(prefix, "interface" if not self.interface else "channel"),
                              "must be a non-empty string")


@dataclass(frozen=True)
class DriverSerialConfig:
    """Serial bridge transport (pyserial): COBS frames with CRC-16."""

    port: str                      # /dev/ttyUSB0, or a pty the emulator names
    baudrate: int = num(9600, 12_000_000, unit="baud")


@dataclass(frozen=True)
class DriverScalingConfig:
    """Per-channel corrections between the boards' codes and SI values, applied on the host."""

    length_offset_m: tuple[float, ...] = num(-0.1, 0.1, length=6, unit="m")     # added after decoding
    pressure_offset_pa: tuple[float, ...] = num(-1e7, 1e7, length=6, unit="Pa")
    valve_polarity: tuple[int, ...] = num(-1, 1, length=6)                      # +1, or -1: valve wired reversed

    def validate(self, prefix: str) -> None:
        for i, v in enumerate(self.valve_polarity):
            if v not in (-1, 1):
                raise ConfigError(_key(prefix, f"valve_polarity[{i}]"), f"must be 1 or -1, got {v}")


@dataclass(frozen=True)
class DriverConfig:
    """Which backend drives the rig, and the hardware bridge's timing and error policy."""

    backend: str = choice("sim", "can", "serial")
    read_budget_ms: float = num(0.05, 100.0, unit="ms")       # longest a read may block
    reply_timeout_ms: float = num(1.0, 5000.0, unit="ms")     # bridge must answer at start-up within this
    hardware_watchdog_ms: float = num(1.5, 1000.0, unit="ms")  # bridge nulls valves after this long without commands
    error_limit: int = num(2, 1000)                           # leaky bucket: +2 per error, -1 per good frame
    # bridges: round trips measured at start-up (configure) and checked against read_budget_ms; 0: none
    link_probe_exchanges: int = num(0, 10000)
    # a budget below the probe's p99 round trip: refuse to start, or raise it (at most 90 % of the period)
    read_budget_policy: str = choice("refuse", "raise")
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

    max_age_s: float = num(60.0, 3.2e8, unit="s")              # rtctl run refuses older files
    hold_pose_m_rad: tuple[float, ...] = num(-1.0, 1.0, length=6, unit="m, rad")
    load_poses_m_rad: tuple[tuple[float, ...], ...] = num(-1.0, 1.0, unit="m, rad")
    move_time_s: float = num(0.1, 60.0, unit="s")              # S-curve between poses
    settle_s: float = num(0.0, 60.0, unit="s")                 # wait after a move before measuring
    measure_s: float = num(0.2, 600.0, unit="s")               # averaging time per pose
    block_s: float = num(0.02, 60.0, unit="s")                 # sub-window for the noise estimate
    window_m: float = num(1e-5, 0.1, unit="m")                 # |leg - its reference| above: abort
    max_duration_s: float = num(1.0, 3600.0, unit="s")         # bound on the whole procedure
    dither_dac_lsb: float = num(0.0, 100.0)                    # triangle dither amplitude, D/A steps
    dither_hz: float = num(1.0, 400.0, unit="Hz")
    leakage_prior_uncertainty: float = num(0.0, 10.0, lo_open=True)   # relative 1-sigma of C_te
    max_uncertainty_ma: float = num(0.0, 100.0, lo_open=True, unit="mA")   # worse: refused
    reference_lengths_m: Optional[tuple[float, ...]] = num(0.01, 20.0, length=6, unit="m")
    sensor_zero_s: float = num(0.01, 60.0, unit="s")           # averaging at the reference position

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

    period_s: float = num(1e-4, 0.1, unit="s")
    spin_margin_s: float = num(0.0, 0.01, unit="s")        # sleep to this before the deadline, then spin
    overrun_fault_count: int = num(1, 100000)              # consecutive overruns that fault the loop
    rt_priority: int = num(0, 99)                          # SCHED_FIFO priority; 0: do not ask
    # SCHED_FIFO priority of the process's other threads while the loop runs, on the loop's CPUs if it
    # is pinned (0: leave them): a thread holding the GIL must not wait behind other processes while
    # the loop waits for the GIL (a priority inversion of tens of ms on a loaded machine)
    helper_rt_priority: int = num(0, 98)
    cpu_affinity: Optional[tuple[int, ...]] = num(0, 4095) # CPUs of the loop thread; null: leave
    lock_memory: bool                                      # mlockall(MCL_CURRENT | MCL_FUTURE)
    freeze_gc: bool                                        # gc.freeze() + gc.disable() while the loop runs
    timer_slack_ns: int = num(0, 10**9, unit="ns")         # PR_SET_TIMERSLACK; 0: leave
    switch_interval_s: float = num(1e-6, 0.1, unit="s")    # GIL switch interval while the loop runs
    cpu_latency_us: Optional[int] = num(0, 10**6, unit="µs")  # PM QoS /dev/cpu_dma_latency; null: leave
    powerup_frames: int = num(1, 10**6)                    # good frames before POWER_UP -> IDLE
    powerup_timeout_s: float = num(0.01, 3600.0, unit="s")
    engage_timeout_s: float = num(0.1, 3600.0, unit="s")
    park_timeout_s: float = num(0.1, 3600.0, unit="s")
    settled_tolerance_m: float = num(1e-6, 0.1, unit="m")  # every leg this close to settled: "settled"
    neutral_pose_m_rad: tuple[float, ...] = num(-1.0, 1.0, length=6, unit="m, rad")   # ENGAGE goes here
    park_stroke_m: float = num(-10.0, 10.0, unit="m")      # PARK and the fault settle go here (every leg)
    estop_action: str = choice("settle", "disable", "null")

    def validate(self, prefix: str) -> None:
        if self.helper_rt_priority and self.helper_rt_priority >= self.rt_priority:
            raise ConfigError(_key(prefix, "helper_rt_priority"),
                              f"must be below rt_priority ({self.rt_priority}) so that it never preempts the loop")
        if self.spin_margin_s >= self.period_s:
            raise ConfigError(_key(prefix, "spin_margin_s"), f"must be below period_s ({self.period_s:g} s)")


@dataclass(frozen=True)
class SafetyConfig:
    """Safety supervisor (rtctl/executive/safety.py): commanded-leg limits, plausibility, watchdogs."""

    leg_velocity_max_mps: float = num(0.0, 10.0, lo_open=True, unit="m/s")
    leg_acceleration_max_mps2: float = num(0.0, 1000.0, lo_open=True, unit="m/s²")
    engage_velocity_mps: float = num(0.0, 1.0, lo_open=True, unit="m/s")        # ENGAGING / PARKING
    engage_acceleration_mps2: float = num(0.0, 100.0, lo_open=True, unit="m/s²")
    settle_velocity_mps: float = num(0.0, 1.0, lo_open=True, unit="m/s")        # FAULT settle, per leg
    settle_acceleration_mps2: float = num(0.0, 100.0, lo_open=True, unit="m/s²")
    # a fault while the legs move: they first come to rest together on a raised-cosine velocity over
    # at least this time, longer if its peak deceleration would pass settle_brake_deceleration_mps2;
    # 0: each leg at leg_acceleration_max_mps2 (an abrupt stop rings the platform's lowest mode)
    settle_brake_time_s: float = num(0.0, 5.0, unit="s")
    settle_brake_deceleration_mps2: float = num(0.0, 1000.0, lo_open=True, unit="m/s²")
    following_error_max_m: float = num(0.0, 1.0, lo_open=True, unit="m")
    length_rate_max_mps: float = num(0.0, 100.0, lo_open=True, unit="m/s")      # faster: implausible
    stuck_time_s: float = num(0.001, 60.0, unit="s")       # reading frozen this long under command
    stuck_current_ma: float = num(0.0, 1000.0, lo_open=True, unit="mA")
    # a reading frozen (any command) longer than the noise model allows a live sensor, if that is shorter
    # than this: stuck; 0 turns the check off
    stuck_quiet_time_max_s: float = num(0.0, 60.0, unit="s")
    stale_frames_max: int = num(1, 10**6)                  # consecutive reads without a fresh frame
    max_current_ma: float = num(0.0, 1000.0, lo_open=True, unit="mA")   # output clamp
    pose_limit_m_rad: tuple[float, ...] = num(0.0, 2.0, lo_open=True, length=6, unit="m, rad")  # ± per axis
    soft_stroke_margin_m: float = num(0.0, 1.0, unit="m")  # commanded legs kept this far inside the stroke
    # a measured leg this far beyond the stroke is still no hard-limit fault: the end cushion's
    # compression under the platform's weight (resting on the bottom stops), not a runaway
    hard_limit_overtravel_m: float = num(0.0, 0.05, unit="m")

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
class TelemetryConfig:
    """Ring buffer, recordings, black box and the event log (rtctl/executive/telemetry.py)."""

    ring_s: float = num(0.1, 600.0, unit="s")              # every cycle is kept this long
    blackbox_s: float = num(0.1, 600.0, unit="s")          # written on every fault
    blackbox_dir: str
    event_queue_size: int = num(16, 10**6)                 # loop -> logger hand-off; drops are counted
    log_json: bool                                         # structlog JSON on stdout; false: key=value

    def validate(self, prefix: str) -> None:
        if self.blackbox_s > self.ring_s:
            raise ConfigError(_key(prefix, "blackbox_s"), f"must not exceed ring_s ({self.ring_s:g} s)")
        if not self.blackbox_dir:
            raise ConfigError(_key(prefix, "blackbox_dir"), "must be a non-empty path")


@dataclass(frozen=True)
class RigConfig:
    schema_version: int = num(1, 1)
    rig_id: str
    gravity_mps2: float = num(0.0, 100.0, unit="m/s²")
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
        if s.pressure_full_scale_pa < self.hydraulics.supply_pressure_pa:
            raise ConfigError("sensors.pressure_full_scale_pa",
                              f"must cover the supply pressure ({self.hydraulics.supply_pressure_pa:g} Pa)")
