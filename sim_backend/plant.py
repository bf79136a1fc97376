"""The simulated hydraulic 6-DOF plant: the rig in software (issue 3).

``HydraulicPlant(config, seed=0)`` holds the true state of the rig — the 13-body platform of
:mod:`rtctl.model` on six servovalve-driven cylinders (hydraulics in
:mod:`sim_backend.hydraulics`, eq. 9–15) — and shows it only through its converter boards
(:mod:`sim_backend.sensors`): ``.step(currents_ma, dt_s)`` puts six valve currents through a 12-bit
D/A and holds them for dt; ``.measure()`` reads leg lengths and load pressures through 16-bit A/Ds
with noise and offsets. ``.truth`` is the real state, for tests and reports only.

What the controller must not know, drawn from ``seed`` (or given under ``sim:``), and only ever
read here: per-valve null bias (the current of zero flow), the true payload (mass factor, with
the inertia scaled alike, and CoM offset), per-leg scatter of friction and leakage, per-sensor
offsets. The same seed gives the identical trace.

Performance: one ``step()`` is a single call of the compiled sub-step loop
(:func:`sim_backend.kernel.step_into`) on preallocated arrays.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rtctl.driver import Measurement
from rtctl.model import kernels as mk
from rtctl.model.platform import Platform

from . import kernel as kn
from . import power_unit as pu
from .faults import Fault
from .sensors import CH_DROPPED_FULL, CH_DROPPED_ZERO, CH_OK, CH_SPIKING, CH_STUCK, measure_into

__all__ = ["HydraulicPlant", "PlantTruth", "EnergyBook", "Measurement", "Fault"]

_NOISE_BLOCK = 256    # measurement noise is drawn this many samples at a time (~40 µs per refill)


@dataclass(frozen=True)
class PlantTruth:
    """The true state of the simulated rig (copies; for tests and reports only)."""

    time_s: float
    pose: np.ndarray                 # m, rad
    velocity: np.ndarray             # (ċ, ω): m/s, rad/s (base frame)
    lengths_m: np.ndarray
    leg_velocities_mps: np.ndarray
    leg_forces_n: np.ndarray         # net force pushing each leg: A·p_L − friction + end stop
    load_pressures_pa: np.ndarray
    spool: np.ndarray                # normalised spool positions
    command_ma: np.ndarray           # what the D/A put out in the last step
    valve_null_bias_ma: np.ndarray   # the current of zero flow of each valve
    supply_pressure_pa: float
    oil_temperature_c: float = 0.0
    pump_speed: float = 0.0          # 0 stopped .. 1 at speed
    dump_closed: bool = False        # the dump valve's solenoid energised (closed)
    manifold_open: float = 0.0       # blocking manifold: 1 open, 0 blocked (legs on their descent orifices)
    accumulator_oil_m3: float = 0.0


@dataclass(frozen=True)
class EnergyBook:
    """Energy bookkeeping since the last reset, J. Power balance:
    hydraulic_in = Δ(kinetic + potential + oil) + friction + leakage − end_stop_work, where
    −end_stop_work = Δend_stop_spring + what the cushions' dampers dissipated."""

    hydraulic_in_j: float            # ∫ Σ p_L·q_L dt
    friction_j: float                # ∫ Σ f_friction·l̇ dt (≥ 0)
    leakage_j: float                 # ∫ Σ (C_te·p_L² + p_L·q_ext/2) dt
    end_stop_work_j: float           # ∫ (Σ f_end_stop·l̇ + τ_rot·ω) dt (work of the cushions)
    oil_j: float                     # Σ V_t/(8E)·p_L², now
    end_stop_spring_j: float         # Σ ½·k·(penetration)² of end stops and rotation stop, now
    kinetic_j: float                 # 13 bodies, now
    potential_j: float               # 13 bodies, now


def _true_config(config, mass_factor: float, com_offset_m) -> object:
    """The config with the true payload: mass and inertia scaled by mass_factor, CoM moved."""
    pc = config.platform
    platform = dataclasses.replace(
        pc, mass_kg=pc.mass_kg * mass_factor,
        inertia_kgm2=tuple(float(v) * mass_factor for v in pc.inertia_kgm2),
        com_m=tuple(float(c) + float(o) for c, o in zip(pc.com_m, com_offset_m)))
    return dataclasses.replace(config, platform=platform)


def _scatter(rng: np.random.Generator, sigma: float) -> np.ndarray:
    """Six positive relative factors 1 + σ·N(0, 1), kept within [0.2, 5]."""
    return np.clip(1.0 + sigma * rng.standard_normal(6), 0.2, 5.0)


class HydraulicPlant:
    """The simulated rig. See the module docstring; all units SI, currents in mA."""

    def __init__(self, config, seed: int = 0) -> None:
        self.config = config
        self.seed = int(seed)
        sim, hyd, valve, geo, sen = config.sim, config.hydraulics, config.valve, config.geometry, config.sensors
        truths_seq, noise_seq = np.random.SeedSequence(self.seed).spawn(2)
        rng = np.random.default_rng(truths_seq)
        self._noise_rng = np.random.default_rng(noise_seq)

        # --- hidden truths (drawn in a fixed order: the same seed gives the same rig) ---
        if sim.valve_null_bias_ma is not None:
            bias = np.array(sim.valve_null_bias_ma, dtype=float)
            rng.uniform(size=6)  # keep the draws that follow independent of this choice
        else:
            bias = rng.uniform(-1.0, 1.0, 6) * sim.null_bias_fraction * valve.rated_current_ma
        friction_k = _scatter(rng, sim.friction_scatter)
        leakage_k = _scatter(rng, sim.leakage_scatter)
        offsets = np.concatenate([rng.standard_normal(6) * sim.length_offset_scatter_m,
                                  rng.standard_normal(6) * sim.pressure_offset_scatter_pa])

        hp = np.zeros((6, kn.N_HP))
        hp[:, kn.H_AREA] = hyd.piston_area_m2
        hp[:, kn.H_STIFF] = 4.0 * hyd.bulk_modulus_pa / hyd.total_volume_m3
        hp[:, kn.H_CTE] = hyd.leakage_m3_per_s_pa * leakage_k
        hp[:, kn.H_VISC] = hyd.viscous_friction_ns_per_m * friction_k
        hp[:, kn.H_COUL] = hyd.coulomb_friction_n * friction_k
        hp[:, kn.H_BREAK] = hyd.breakaway_friction_n * friction_k
        hp[:, kn.H_QN] = valve.rated_flow_m3ps
        hp[:, kn.H_DPN] = valve.rated_drop_pa
        hp[:, kn.H_WN] = 2.0 * math.pi * valve.natural_frequency_hz
        hp[:, kn.H_ZETA] = valve.damping_ratio
        hp[:, kn.H_KC] = valve.flow_pressure_coeff_m3_per_s_pa   # valve leakage, in every opening
        hp[:, kn.H_DESC] = sim.power_unit.descent_flow_m3ps
        hp[:, kn.H_DKNEE] = sim.power_unit.descent_knee_pa
        hp[:, kn.H_IRATED] = valve.rated_current_ma
        hp[:, kn.H_BIAS] = bias
        hp[:, kn.H_LMIN] = geo.length_min_m
        hp[:, kn.H_LMAX] = geo.length_max_m
        hp[:, kn.H_KSTOP] = sim.end_stop_stiffness_npm
        hp[:, kn.H_CSTOP] = sim.end_stop_damping_nspm
        self._hp_base = hp
        self._hp = hp.copy()
        self._null_drift_ma_per_s = np.array(sim.valve_null_drift_ma_per_s, dtype=float)
        self._drifting = bool(np.any(self._null_drift_ma_per_s != 0.0))
        self._gp = np.zeros(kn.N_GP)
        self._gp[kn.G_PS] = hyd.supply_pressure_pa
        self._gp[kn.G_PR] = hyd.return_pressure_pa
        self._gp[kn.G_DAC_BITS] = sen.dac_bits
        self._gp[kn.G_ROT] = sim.rotation_stop_rad
        self._gp[kn.G_KROT] = sim.rotation_stop_stiffness_nm_per_rad
        self._gp[kn.G_CROT] = sim.rotation_stop_damping_nms_per_rad
        self._gp[kn.G_BLOCK] = 1.0

        # --- the hydraulic power unit (sim_backend.power_unit); drawn after every other truth ---
        self._pu_p = pu.params_from_config(config)
        self._pu_p_base = self._pu_p.copy()
        self._pu_y = pu.initial_state(config)
        self._pu_work = np.zeros(16)
        self._null_per_k = sim.power_unit.valve_null_ma_per_k * rng.choice((-1.0, 1.0), 6) * rng.uniform(0.5, 1.5, 6)
        self._t_ref_c = sim.power_unit.reference_temperature_c
        self._thermal_ma = np.zeros(6)     # the null shift of the oil temperature now in H_BIAS
        self._supply_cap_pa = math.inf     # a supply-loss fault pins the supply at most here
        self.pump_run = self._pu_y[pu.Y_SPEED] > 0.5   # the outputs as the plant was built (initial)
        self.dump_closed = self.pump_run
        self.pump_tripped = False          # the motor protection dropped the contactor (a fault)
        self.estop_loop_open = False       # the hard-wired e-stop loop cuts the contactor's coil
        self.dump_stuck_closed = False     # the dump valve does not open (a fault)
        self.oil_switch_c = sim.power_unit.oil_switch_temperature_c
        self._supply_noise = sim.power_unit.supply_noise_pa

        self._true_payload = (sim.payload_mass_factor, tuple(sim.payload_com_offset_m))
        self._set_payload(*self._true_payload)
        self.substep_s = sim.substep_s

        # --- sensors: 6 lengths then 6 pressures ---
        self._offsets = offsets
        self._noise_sigma = np.concatenate([np.full(6, sen.length_noise_m), np.full(6, sen.pressure_noise_pa)])
        self._ranges = np.zeros((12, 2))
        self._ranges[:6] = (sen.length_min_m, sen.length_max_m)
        self._ranges[6:] = (-sen.pressure_full_scale_pa, sen.pressure_full_scale_pa)
        self._bits = np.array([sen.length_adc_bits] * 6 + [sen.pressure_adc_bits] * 6, dtype=np.int64)
        self._channel_state = np.zeros(12, dtype=np.int64)
        self._spike = np.zeros((12, 2))
        self._codes = np.zeros(12, dtype=np.int64)
        self._reading = np.zeros(12)
        self._normals = np.zeros((_NOISE_BLOCK, 12))
        self._uniforms = np.zeros((_NOISE_BLOCK, 12))
        self._noise_i = _NOISE_BLOCK
        self._supply_normals = np.zeros(_NOISE_BLOCK)

        self._y = np.zeros(kn.N_STATE)
        self._w = kn.new_scratch()
        self._command = np.zeros(6)
        self._kin = np.zeros((2, 6))       # leg lengths, leg velocities: kept current by step()
        self._kin_lengths = self._kin[0]
        self._pressures = self._y[kn.S_P:kn.S_P + 6]
        self._legs = np.zeros((3, 6))      # truth's scratch: lengths, velocities, forces
        self._meas = Measurement()
        self.time_s = 0.0
        self.faults: list[Fault] = []
        self.reset()
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load from the cache) every kernel now, on copies of the state, so that the
        first real step() on a 1 kHz loop does not pay for it."""
        y, w, kin = self._y.copy(), kn.new_scratch(), self._kin.copy()
        kn.step_into(y, self._command.copy(), np.zeros(6), self._hp, self._gp, self._dyn, self._A, self._B,
                     1e-3, 1, w, kin)
        measure_into(kin[0], y[kn.S_P:kn.S_P + 6], self._offsets, self._noise_sigma, self._normals,
                     self._uniforms, 0, self._ranges, self._bits, self._channel_state, self._spike,
                     self._codes.copy(), np.zeros(12))

    # --- set-up -----------------------------------------------------------------------------
    def _set_payload(self, mass_factor: float, com_offset_m) -> None:
        true_cfg = _true_config(self.config, mass_factor, com_offset_m)
        self.platform = Platform(true_cfg)   # the true rigid body (hidden payload)
        self._dyn = self.platform.params
        self._A = self.platform.A
        self._B = self.platform.B

    def settled_pose(self) -> np.ndarray:
        """The pose with every leg at neutral + ``sim.settled_stroke_m`` (the parked rig)."""
        g = self.config.geometry
        lengths = np.full(6, g.neutral_leg_length_m + self.config.sim.settled_stroke_m)
        fk = self.platform.forward_kinematics(lengths)
        if not fk.converged:  # the config validated the stroke; a failure here is a geometry bug
            raise ValueError(f"sim.settled_stroke_m: no pose has every leg at {lengths[0]:g} m ({fk.message})")
        return fk.pose

    def reset(self, pose=None) -> None:
        """At rest at ``pose`` (default: the settled pose), valves at null, load pressures at the
        static equilibrium A·p_L = gravity force of the true payload. Faults are cleared."""
        self.clear_faults()
        if pose is None:
            p = self.settled_pose()
        else:
            p = np.array(pose, dtype=float)
            if p.shape != (6,):
                raise ValueError(f"reset pose: expected 6 values (surge, sway, heave m; roll, pitch, yaw rad), "
                                 f"got shape {p.shape}")
            lengths = self.platform.inverse_kinematics(p)  # raises ModelInputError naming a non-finite axis
            g = self.config.geometry
            bad = np.flatnonzero((lengths < g.length_min_m) | (lengths > g.length_max_m))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"reset pose {p.tolist()}: leg {i} would be {lengths[i]:.4f} m, outside the "
                                 f"stroke [{g.length_min_m:g}, {g.length_max_m:g}] m")
        y = self._y
        y[:] = 0.0
        y[kn.S_POSE:kn.S_POSE + 6] = p
        y[kn.S_P:kn.S_P + 6] = self.platform.gravity_forces(p) / self._hp[:, kn.H_AREA]
        self._command[:] = self._hp[:, kn.H_BIAS]
        self.time_s = 0.0
        self._codes[:] = 0
        kn.legs_kinematics_into(self._y, self._A, self._B, self._w, self._kin)
        self._energy0 = self._stored_energy()

    # --- the fast path ----------------------------------------------------------------------
    def step(self, currents_ma, dt_s: float) -> None:
        """Advance dt_s seconds holding the six valve currents (mA, through the D/A)."""
        if not dt_s >= 0.0 or not math.isfinite(dt_s):
            raise ValueError(f"dt_s must be a finite number >= 0, got {dt_s!r}")
        if dt_s == 0.0:
            return
        cur = currents_ma if type(currents_ma) is np.ndarray and currents_ma.dtype == np.float64 \
            else np.asarray(currents_ma, dtype=float)
        if cur.shape != (6,):
            raise ValueError(f"currents_ma: expected 6 valve currents in mA, got shape {cur.shape}")
        n = max(1, math.ceil(dt_s / self.substep_s - 1e-9))  # sub-steps of at most substep_s
        py = self._pu_y
        gp = self._gp
        gp[kn.G_PS] = min(py[pu.Y_P], self._supply_cap_pa)
        gp[kn.G_BLOCK] = py[pu.Y_PILOT]
        qs0 = self._y[kn.S_QS]
        status = kn.step_into(self._y, cur, self._command, self._hp, self._gp, self._dyn, self._A, self._B,
                              dt_s, n, self._w, self._kin)
        if status > 0:
            raise ValueError(f"currents_ma[{status - 1}] (valve {status - 1}) is {cur[status - 1]!r}: must be finite")
        if status < 0:
            raise FloatingPointError(f"plant state became non-finite at t = {self.time_s:.6f} s (a bug or an "
                                     "unstable configuration: try a smaller sim.substep_s)")
        self.time_s += dt_s
        pu.power_unit_step(py, self._pu_p, self.pump_contactor, self.dump_closed or self.dump_stuck_closed,
                           (self._y[kn.S_QS] - qs0) / dt_s, dt_s, self._pu_work)
        if self._supply_cap_pa < py[pu.Y_P]:
            py[pu.Y_P] = self._supply_cap_pa
        if self._null_per_k[0] != 0.0:   # the valve nulls move with the oil temperature
            th = self._null_per_k * (py[pu.Y_T] - self._t_ref_c)
            self._hp[:, kn.H_BIAS] += th - self._thermal_ma
            self._thermal_ma[:] = th
        if self._drifting:  # the valve nulls move with the oil temperature (sim.valve_null_drift_ma_per_s)
            self._hp[:, kn.H_BIAS] += self._null_drift_ma_per_s * dt_s

    def measure(self) -> Measurement:
        """Leg lengths and load pressures as the A/D boards read them now. The returned object is
        the plant's own, overwritten by the next call: copy what you keep."""
        i = self._noise_i
        if i >= _NOISE_BLOCK:
            self._noise_rng.standard_normal(out=self._normals)
            self._noise_rng.random(out=self._uniforms)
            self._noise_rng.standard_normal(out=self._supply_normals)
            i = 0
        self._noise_i = i + 1
        measure_into(self._kin_lengths, self._pressures, self._offsets, self._noise_sigma,
                     self._normals, self._uniforms, i, self._ranges, self._bits, self._channel_state,
                     self._spike, self._codes, self._reading)
        m = self._meas
        m.lengths_m[:] = self._reading[:6]
        m.load_pressures_pa[:] = self._reading[6:]
        m.time_s = self.time_s
        m.fresh = True
        py = self._pu_y
        m.supply_pressure_pa = float(max(0.0, py[pu.Y_P] if py[pu.Y_P] < self._supply_cap_pa else self._supply_cap_pa)
                                     + self._supply_noise * self._supply_normals[i])
        m.oil_temperature_c = round(float(py[pu.Y_T]), 1)   # 0.1 K steps
        return m

    # --- the power unit ---------------------------------------------------------------------
    def set_power_outputs(self, pump_run: bool, dump_closed: bool) -> None:
        """The power unit's two outputs: the pump contactor's coil and the dump valve's solenoid
        (energised: closed). Held until changed."""
        self.pump_run, self.dump_closed = bool(pump_run), bool(dump_closed)

    @property
    def pump_contactor(self) -> bool:
        """The pump contactor is pulled in (its auxiliary contact: the feedback input)."""
        return self.pump_run and not self.pump_tripped and not self.estop_loop_open

    @property
    def oil_temperature_ok(self) -> bool:
        """The tank thermostat's contact (closed below its switch temperature)."""
        return self._pu_y[pu.Y_T] < self.oil_switch_c

    @property
    def supply_pressure_pa(self) -> float:
        return float(min(self._pu_y[pu.Y_P], self._supply_cap_pa))

    def power_unit_state(self) -> np.ndarray:
        """The power unit's state (``sim_backend.power_unit`` Y_* layout), a view (tests, reports)."""
        return self._pu_y

    def power_unit_params(self) -> np.ndarray:
        return self._pu_p

    # --- truth and energy -------------------------------------------------------------------
    def true_legs(self) -> tuple[np.ndarray, np.ndarray]:
        """The true leg lengths (m) and velocities (m/s) now, as views that the next call overwrites
        (cheaper than :attr:`truth` for a per-cycle check)."""
        kn.legs_into(self._y, self._hp, self._gp, self._dyn, self._A, self._B, self._w,
                     self._legs[0], self._legs[1], self._legs[2])
        return self._legs[0], self._legs[1]

    def set_null_drift(self, ma_per_s: np.ndarray) -> None:
        """The valve nulls' drift rate from now on (mA/s per valve; sim.valve_null_drift_ma_per_s's)."""
        self._null_drift_ma_per_s[:] = ma_per_s
        self._drifting = bool(np.any(self._null_drift_ma_per_s != 0.0))

    def true_pose(self) -> np.ndarray:
        """The true pose now (m, rad), a view of the state (cheaper than :attr:`truth` per cycle)."""
        return self._y[kn.S_POSE:kn.S_POSE + 6]

    @property
    def truth(self) -> PlantTruth:
        kn.legs_into(self._y, self._hp, self._gp, self._dyn, self._A, self._B, self._w,
                     self._legs[0], self._legs[1], self._legs[2])
        y = self._y
        return PlantTruth(
            time_s=self.time_s, pose=y[kn.S_POSE:kn.S_POSE + 6].copy(), velocity=y[kn.S_VEL:kn.S_VEL + 6].copy(),
            lengths_m=self._legs[0].copy(), leg_velocities_mps=self._legs[1].copy(),
            leg_forces_n=self._legs[2].copy(), load_pressures_pa=y[kn.S_P:kn.S_P + 6].copy(),
            spool=y[kn.S_X:kn.S_X + 6].copy(), command_ma=self._command.copy(),
            valve_null_bias_ma=self._hp[:, kn.H_BIAS].copy(), supply_pressure_pa=self.supply_pressure_pa,
            oil_temperature_c=float(self._pu_y[pu.Y_T]), pump_speed=float(self._pu_y[pu.Y_SPEED]),
            dump_closed=bool(self.dump_closed or self.dump_stuck_closed), manifold_open=float(self._pu_y[pu.Y_PILOT]),
            accumulator_oil_m3=float(pu.accumulator_oil_m3(self._pu_y[pu.Y_P], self._pu_p)))

    def _stored_energy(self) -> tuple[float, float, float, float]:
        y = self._y
        pose, vel = y[kn.S_POSE:kn.S_POSE + 6], y[kn.S_VEL:kn.S_VEL + 6]
        oil = float(np.sum(y[kn.S_P:kn.S_P + 6] ** 2 / (2.0 * self._hp[:, kn.H_STIFF])))
        l = self._kin[0]
        pen = np.maximum(l - self._hp[:, kn.H_LMAX], 0.0) + np.maximum(self._hp[:, kn.H_LMIN] - l, 0.0)
        spring = float(np.sum(0.5 * self._hp[:, kn.H_KSTOP] * pen**2))
        _, rot_pen, _ = kn.rotation_stop(np.ascontiguousarray(pose), self._gp, np.zeros((3, 3)))
        spring += 0.5 * self._gp[kn.G_KROT] * rot_pen**2
        kin, pot = mk.energies(self._dyn, self._A, self._B, np.ascontiguousarray(pose), np.ascontiguousarray(vel))
        return oil, spring, float(kin), float(pot)

    def energy(self) -> EnergyBook:
        """Energy bookkeeping since the last reset (see :class:`EnergyBook`)."""
        oil, spring, kin, pot = self._stored_energy()
        y = self._y
        return EnergyBook(hydraulic_in_j=float(y[kn.E_IN]), friction_j=float(y[kn.E_FRICTION]),
                          leakage_j=float(y[kn.E_LEAK]), end_stop_work_j=float(y[kn.E_STOP]),
                          oil_j=oil, end_stop_spring_j=spring, kinetic_j=kin, potential_j=pot)

    @property
    def initial_energy(self) -> EnergyBook:
        """Stored energies at the last reset (the flows are zero there)."""
        oil, spring, kin, pot = self._energy0
        return EnergyBook(0.0, 0.0, 0.0, 0.0, oil, spring, kin, pot)

    # --- faults -----------------------------------------------------------------------------
    def inject(self, fault: Fault) -> None:
        """Apply ``fault`` from now on (see :mod:`sim_backend.faults`)."""
        if not isinstance(fault, Fault):
            raise TypeError(f"inject: expected a sim_backend.faults.Fault, got {type(fault).__name__}")
        k = fault.kind
        ch = fault.index + (6 if fault.channel == "pressure" else 0)
        if k == "sensor_stuck":
            if self._codes[ch] == 0 and self._channel_state[ch] == CH_OK:
                self.measure()  # a channel never read yet: stick at what it reads now
            self._channel_state[ch] = CH_STUCK
        elif k == "sensor_dropped":
            self._channel_state[ch] = CH_DROPPED_FULL if fault.level == "full" else CH_DROPPED_ZERO
        elif k == "sensor_spiking":
            self._channel_state[ch] = CH_SPIKING
            self._spike[ch] = (fault.value, fault.probability)
        elif k == "valve_stuck_open":
            self._hp[fault.index, kn.H_STUCK] = 1.0
            self._hp[fault.index, kn.H_STUCK_POS] = fault.value
        elif k == "supply_loss":
            self._supply_cap_pa = self.config.hydraulics.supply_pressure_pa * fault.value
        elif k == "pump_trip":
            self.pump_tripped = True
        elif k == "dump_stuck_closed":
            self.dump_stuck_closed = True
        elif k == "oil_temperature":
            self._pu_y[pu.Y_T] = fault.value
        elif k == "supply_burst":
            self._pu_p[pu.P_LEAK] = fault.value
        elif k == "precharge_lost":
            pre = self._pu_p_base[pu.P_PRE] * fault.value
            if self._pu_y[pu.Y_P] > pre:
                raise ValueError(f"inject precharge_lost: the supply ({self._pu_y[pu.Y_P] / 1e5:.1f} bar) is above "
                                 f"the lowered precharge ({pre / 1e5:.1f} bar): the accumulator holds oil; inject "
                                 "it depressurised")
            self._pu_p[pu.P_PRE] = pre
        elif k == "external_leak":
            self._hp[fault.index, kn.H_LEAK_EXT] = fault.value
        elif k == "payload_change":
            self._set_payload(fault.value, fault.com_offset_m)
        else:  # pragma: no cover - Fault's constructors admit only the kinds above
            raise ValueError(f"inject: unknown fault kind {k!r}")
        self.faults.append(fault)

    def clear_faults(self) -> None:
        """Remove every fault; the payload returns to the one the plant was built with."""
        self._hp[:] = self._hp_base
        self._gp[kn.G_PS] = self.config.hydraulics.supply_pressure_pa
        self._supply_cap_pa = math.inf
        self.pump_tripped = self.dump_stuck_closed = False
        self._pu_p[:] = self._pu_p_base
        self._thermal_ma[:] = 0.0
        self._channel_state[:] = CH_OK
        self._spike[:] = 0.0
        if any(f.kind == "payload_change" for f in self.faults):
            self._set_payload(*self._true_payload)
        self.faults = []
