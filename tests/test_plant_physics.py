"""The simulated plant against independent physics: statics, flow continuity, oil-column
resonance, the power balance and the integrator's convergence (issue 3, items 6-7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl import config
from sim_backend import analysis as an
from sim_backend.faults import Fault
from sim_backend.plant import HydraulicPlant

DT = 1e-3


def _hold_loop(plant: HydraulicPlant, lengths_ref: np.ndarray, seconds: float, gain_ma_per_m: float = 1500.0,
               record: bool = False):
    """A plain proportional leg-length loop on the *measured* lengths, with the (true) valve null
    bias compensated: the test's own controller. Returns the truth record when asked."""
    bias = plant.truth.valve_null_bias_ma
    rec = []
    for _ in range(int(round(seconds / DT))):
        m = plant.measure()
        plant.step(bias + gain_ma_per_m * (lengths_ref - m.lengths_m), DT)
        if record:
            rec.append(plant.truth)
    return rec


def test_static_pressures_equal_gravity_forces_over_area() -> None:
    # a heavier, off-centre true payload, a tilted pose: the plant must settle under a position
    # loop with the load pressures that the model's statics ask for
    cfg = config.load()
    plant = HydraulicPlant(cfg, seed=5)
    pose = np.array([0.03, -0.02, 0.05, math.radians(3.0), math.radians(-2.0), math.radians(4.0)])
    plant.reset(pose)
    ref = plant.truth.lengths_m
    p_before = plant.truth.load_pressures_pa
    plant.inject(Fault.payload_change(1.12, (0.05, -0.03, 0.02)))  # pressures now wrong by 12 %
    rec = _hold_loop(plant, ref, 2.5, record=True)
    p_mean = np.mean([r.load_pressures_pa for r in rec[-300:]], axis=0)
    pose_now = rec[-1].pose
    expect = plant.platform.gravity_forces(pose_now) / cfg.hydraulics.piston_area_m2
    assert np.max(np.abs(p_mean / expect - 1.0)) < 0.01
    # the check can fail: the pressures before the payload change are more than 5 % off
    assert np.min(np.abs(p_before / expect - 1.0)) > 0.05


def test_small_valve_step_gives_flow_over_area() -> None:
    cfg = config.load_dict({"sim": {"leakage_scatter": 0.0}})
    plant = HydraulicPlant(cfg, seed=2)
    plant.reset(np.zeros(6))
    bias = plant.truth.valve_null_bias_ma
    cmd = bias.copy()
    cmd[0] += 2.0
    hyd, valve = cfg.hydraulics, cfg.valve
    v, v_expect, others = [], [], []
    for k in range(600):
        plant.step(cmd, DT)
        if k < 300:  # let the oil-column transient of the start decay
            continue
        tr = plant.truth
        x = (tr.command_ma[0] - bias[0]) / valve.rated_current_ma
        p0 = tr.load_pressures_pa[0]
        q = valve.rated_flow_m3ps * x * math.sqrt((hyd.supply_pressure_pa - p0) / valve.rated_drop_pa)
        v_expect.append((q - hyd.leakage_m3_per_s_pa * p0) / hyd.piston_area_m2)
        v.append(tr.leg_velocities_mps[0])
        others.append(np.max(np.abs(tr.leg_velocities_mps[1:])))
    v_expect = float(np.mean(v_expect))
    assert np.mean(v) == pytest.approx(v_expect, rel=0.02)
    assert v_expect > 0.02
    # the other legs are held by their closed valves (only leakage and compressibility)
    assert np.mean(others) < 0.15 * v_expect


def _frictionless_coulomb():
    return config.load_dict({"hydraulics": {"coulomb_friction_n": 0.0, "breakaway_friction_n": 0.0},
                             "sim": {"friction_scatter": 0.0}})


def test_linearised_natural_frequencies_match_oil_column_formula() -> None:
    plant = HydraulicPlant(_frictionless_coulomb(), seed=3)
    pose = np.array([0.02, 0.0, -0.05, 0.0, math.radians(2.0), 0.0])
    plant.reset(pose)
    f_formula, _ = an.oil_column_frequencies_hz(plant)
    f_lin = an.mechanical_frequencies_hz(an.linearised_modes(plant), max_hz=60.0)
    assert f_lin.shape == (6,)
    assert np.allclose(f_lin, f_formula, rtol=0.03)  # measured 0.31 % (seed 3)
    # plausibility of the formula itself: a 3-tonne platform on ~5 MN/m legs, 4-20 Hz
    assert 3.0 < f_formula[0] and f_formula[-1] < 25.0


def test_free_heave_oscillation_matches_oil_column_formula() -> None:
    plant = HydraulicPlant(_frictionless_coulomb(), seed=3)
    plant.reset(np.zeros(6))
    f_formula, modes = an.oil_column_frequencies_hz(plant)
    f_heave = f_formula[np.argmax(np.abs(modes[2]))]
    bias = plant.truth.valve_null_bias_ma
    t, vz = [], []
    for k in range(600):  # a 10 ms kick on every valve, then closed valves: free oscillation
        plant.step(bias + (3.0 if k < 10 else 0.0), DT)
        tr = plant.truth
        t.append(tr.time_s)
        vz.append(tr.velocity[2])
    f_meas = an.oscillation_frequency_hz(np.array(t[20:]), np.array(vz[20:]))
    assert f_meas == pytest.approx(f_heave, rel=0.02)  # measured 0.21 % (seed 3)


def test_power_balance_over_one_second() -> None:
    cfg = config.load()
    plant = HydraulicPlant(cfg, seed=4)
    plant.reset(np.zeros(6))
    bias = plant.truth.valve_null_bias_ma
    e0 = plant.initial_energy
    phase = np.arange(6) * 1.1
    for k in range(1000):
        t = k * DT
        plant.step(bias + 4.0 * np.sin(2 * math.pi * 1.5 * t + phase) + 1.0, DT)
    e = plant.energy()
    assert e.end_stop_work_j == 0.0  # stayed inside the stroke
    stored = (e.kinetic_j - e0.kinetic_j) + (e.potential_j - e0.potential_j) + (e.oil_j - e0.oil_j)
    out = stored + e.friction_j + e.leakage_j - e.end_stop_work_j
    assert e.friction_j > 0.0 and e.leakage_j > 0.0 and abs(e.potential_j - e0.potential_j) > 10.0
    assert abs(e.hydraulic_in_j - out) < 1e-7 * (abs(e.hydraulic_in_j) + e.friction_j)  # measured 1.1e-8


def test_power_balance_with_end_stop_impact() -> None:
    plant = HydraulicPlant(config.load(), seed=4)
    plant.reset()  # settled, 20 mm above the lower stops
    e0 = plant.initial_energy
    plant.inject(Fault.valve_stuck_open(1, -1.0))   # leg 1 runs into its lower cushion
    for _ in range(400):
        plant.step(plant.truth.valve_null_bias_ma, DT)
    e = plant.energy()
    assert plant.truth.lengths_m[1] < config.load().geometry.length_min_m  # on the cushion
    assert e.end_stop_work_j != 0.0
    stored = sum(getattr(e, f) - getattr(e0, f) for f in ("kinetic_j", "potential_j", "oil_j"))
    out = stored + e.friction_j + e.leakage_j - e.end_stop_work_j
    scale = abs(e.hydraulic_in_j) + e.friction_j + abs(e.potential_j - e0.potential_j)
    assert abs(e.hydraulic_in_j - out) < 7e-4 * scale  # measured 6.9e-5 (the cushion impact)
    # the cushion's work is its stored spring energy plus what its damper dissipated
    assert -e.end_stop_work_j > e.end_stop_spring_j - e0.end_stop_spring_j > 0.0


def _step_response(substep_s: float) -> np.ndarray:
    cfg = config.load_dict({"sim": {"substep_s": substep_s}})
    plant = HydraulicPlant(cfg, seed=9)
    plant.reset(np.zeros(6))
    ref = plant.platform.inverse_kinematics(np.array([0.0, 0.0, 0.02, 0.0, 0.0, math.radians(1.0)]))
    rec = _hold_loop(plant, ref, 1.0, record=True)
    return np.array([r.lengths_m for r in rec])


def test_halving_the_substep_changes_a_step_response_by_under_one_percent() -> None:
    base = _step_response(config.load().sim.substep_s)
    fine = _step_response(config.load().sim.substep_s / 2)
    travel = np.max(np.abs(base - base[0]), axis=0)
    assert np.min(travel) > 0.005
    assert np.max(np.abs(fine - base) / travel) < 0.01


def test_runaway_ends_on_the_cushions_with_the_energy_accounted() -> None:
    # full currents, even legs out and odd legs in (a yaw runaway), then reversed, then random:
    # legs and the platform's rotation end on their cushioned stops, the state stays finite and
    # the power balance still closes
    cfg = config.load()
    plant = HydraulicPlant(cfg, seed=6)
    e0 = plant.initial_energy
    rng = np.random.default_rng(0)
    g, rated = cfg.geometry, cfg.valve.rated_current_ma
    worst_angle, lmin, lmax = 0.0, np.inf, -np.inf
    twist = rated * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    for k in range(3000):
        if k < 1500:
            cmd = twist if k < 1000 else -twist
        elif k % 150 == 0:
            cmd = rng.choice([-rated, rated], 6)
        plant.step(cmd, DT)
        if k % 10 == 0:
            tr = plant.truth
            R = plant.platform.rotation(tr.pose)
            worst_angle = max(worst_angle, math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
            lmin, lmax = min(lmin, tr.lengths_m.min()), max(lmax, tr.lengths_m.max())
    tr = plant.truth
    assert np.all(np.isfinite(tr.pose)) and np.all(np.isfinite(tr.load_pressures_pa))
    assert g.length_min_m - 0.01 < lmin and lmax < g.length_max_m + 0.01
    assert cfg.sim.rotation_stop_rad < worst_angle < cfg.sim.rotation_stop_rad + 0.1
    e = plant.energy()
    stored = sum(getattr(e, f) - getattr(e0, f) for f in ("kinetic_j", "potential_j", "oil_j"))
    out = stored + e.friction_j + e.leakage_j - e.end_stop_work_j
    # measured 3.6e-5 (1.79 J of 49.5 kJ in a clean-clone run: the cushion impacts, as in the test above)
    assert abs(e.hydraulic_in_j - out) < 4e-4 * (abs(e.hydraulic_in_j) + e.friction_j)


@pytest.mark.parametrize("kc", [0.0, 2e-12])
def test_closed_valves_sink_at_the_leakage_rate(kc: float) -> None:
    # eq. 10 with the spool near null (the D/A cannot hit the null exactly):
    # A·l̇ = q(x_v) − (C_te + K_c)·p_L − V_t/(4E)·ṗ_L, ṗ_L from finite differences
    cfg = config.load_dict({"sim": {"leakage_scatter": 0.0},
                            "valve": {"flow_pressure_coeff_m3_per_s_pa": kc}})
    hyd = cfg.hydraulics
    plant = HydraulicPlant(cfg, seed=1)
    plant.reset(np.zeros(6))
    valve = cfg.valve
    v, p, x = [], [], []
    for _ in range(800):
        plant.step(plant.truth.valve_null_bias_ma, DT)
        tr = plant.truth
        v.append(tr.leg_velocities_mps)
        p.append(tr.load_pressures_pa)
        x.append(tr.spool)
    v, p, x = np.array(v[401:-1]), np.array(p), np.array(x[401:-1])
    pdot = (p[402:] - p[400:-2]) / (2 * DT)
    p = p[401:-1]
    q = valve.rated_flow_m3ps * x * np.sqrt((hyd.supply_pressure_pa - np.sign(x) * p) / valve.rated_drop_pa)
    expect = (q - (hyd.leakage_m3_per_s_pa + kc) * p - hyd.total_volume_m3 / (4 * hyd.bulk_modulus_pa) * pdot) \
        / hyd.piston_area_m2
    assert np.allclose(np.mean(v, axis=0), np.mean(expect, axis=0), rtol=0.01)
    # leakage explains most of it: the sink rate is set by C_te + K_c
    sink = -(hyd.leakage_m3_per_s_pa + kc) * np.mean(p) / hyd.piston_area_m2
    assert np.mean(v) == pytest.approx(sink, rel=0.1)
