"""The simulated power unit (sim_backend/power_unit.py) against independent physics: the
accumulator's gas law (its volume and energy balance), the dump valve's discharge against the
closed-form solutions, the pump's compensator and relief valve in equilibrium, the blocking
manifold and the descent regulators in the plant, the oil's heating and the null it moves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from rtctl import config
from sim_backend import descent_sweep
from sim_backend import power_unit as pu
from sim_backend.faults import Fault
from sim_backend.plant import HydraulicPlant


@pytest.fixture(scope="module")
def cfg():
    return config.load_dict({})


def _params(cfg, **over):
    p = pu.params_from_config(cfg)
    for k, v in over.items():
        p[getattr(pu, k)] = v
    return p


def _run(y, p, pump, dump_closed, q_draw, t_s, dt=1e-3):
    w = np.zeros(16)
    for _ in range(int(round(t_s / dt))):
        pu.power_unit_step(y, p, pump, dump_closed, q_draw, dt, w)


def test_gas_energy_is_the_integral_of_p_dv(cfg) -> None:
    """gas_energy_j (closed form) = ∫ p dV_oil along the polytropic law, by quadrature."""
    for n in (1.0, 1.4):
        p = _params(cfg, P_N=n)
        p0, v0 = p[pu.P_PRE], p[pu.P_VACC]
        # dV_oil/dp = V_g/(n p) with V_g = V0 (p0/p)^(1/n): ∫ p · dV_oil/dp dp from p0 to p1
        p1 = 2.1e7
        num, _ = integrate.quad(lambda x: x * v0 * (p0 / x) ** (1 / n) / (n * x), p0, p1)
        assert pu.gas_energy_j(p1, p) == pytest.approx(num, rel=1e-9)
        # the oil held is the volume the gas gave up: p0 V0^n = p1 V_g^n
        vg = v0 - pu.accumulator_oil_m3(p1, p)
        assert p1 * vg ** n == pytest.approx(p0 * v0 ** n, rel=1e-12)


def test_discharge_balances_volume_and_energy(cfg) -> None:
    """Pump off, dump valve open, 150 → ~100 bar: the oil through the dump is what the accumulator
    and the line gave up, and the work p·q through it is the gas's and the line's stored energy."""
    p = _params(cfg)
    y = np.zeros(pu.N_PU)
    y[pu.Y_P] = 1.5e7
    p_start = y[pu.Y_P]
    _run(y, p, False, False, 0.0, 0.6)
    p_end = y[pu.Y_P]
    assert 1.1e7 < p_end < 1.45e7   # still above the precharge: the gas did the work
    c_line = p[pu.P_CLINE]
    dv = pu.accumulator_oil_m3(p_start, p) - pu.accumulator_oil_m3(p_end, p) + c_line * (p_start - p_end)
    assert y[pu.Y_V_DUMP] == pytest.approx(dv, rel=2e-4)
    de = pu.gas_energy_j(p_start, p) - pu.gas_energy_j(p_end, p) + 0.5 * c_line * (p_start ** 2 - p_end ** 2)
    assert y[pu.Y_E_DUMP] == pytest.approx(de, rel=2e-4)


def test_dump_decay_of_the_line_alone_is_the_orifice_law(cfg) -> None:
    """No accumulator: C·ṗ = −k·√p, so √p(t) = √p0 − k·t/(2C) until the laminar end."""
    p = _params(cfg, P_VACC=0.0)
    y = np.zeros(pu.N_PU)
    y[pu.Y_P] = 2.1e7
    c, k = p[pu.P_CLINE], p[pu.P_KD]
    t, dt = 0.0, 1e-4
    w = np.zeros(16)
    for t_check in (0.005, 0.010, 0.015):
        while t < t_check - 1e-12:
            pu.power_unit_step(y, p, False, False, 0.0, dt, w)
            t += dt
        want = (math.sqrt(2.1e7) - k * t / (2 * c)) ** 2
        assert want > 2e6
        assert y[pu.Y_P] == pytest.approx(want, rel=1e-3), t


def test_dump_decay_of_an_isothermal_accumulator(cfg) -> None:
    """n = 1, the line negligible: (p0 V0/p²)·ṗ = −k√p, so p^(−3/2) = p_i^(−3/2) + 3k·t/(2 p0 V0)."""
    p = _params(cfg, P_N=1.0, P_CLINE=1e-18)
    y = np.zeros(pu.N_PU)
    pi = y[pu.Y_P] = 2.0e7
    k, p0, v0 = p[pu.P_KD], p[pu.P_PRE], p[pu.P_VACC]
    _run(y, p, False, False, 0.0, 0.4)
    want = (pi ** -1.5 + 1.5 * k * 0.4 / (p0 * v0)) ** (-2.0 / 3.0)
    assert want > p0
    assert y[pu.Y_P] == pytest.approx(want, rel=1e-4)


def test_compensator_and_relief_equilibria(cfg) -> None:
    p = _params(cfg)
    q_set, band, p_set = p[pu.P_Q], p[pu.P_BAND], p[pu.P_SET]
    y = pu.initial_state(cfg)
    _run(y, p, True, True, 0.0, 3.0)
    assert y[pu.Y_P] == pytest.approx(p_set, abs=1e3)     # no draw: the compensator's set point
    q = 0.4 * q_set
    _run(y, p, True, True, q, 3.0)
    assert y[pu.Y_P] == pytest.approx(p_set - band * q / q_set, abs=1e3)   # the compensator's droop
    # a relief valve set below the compensator: the pump's flow goes over it
    p2 = _params(cfg, P_RELIEF=2.05e7)
    y = pu.initial_state(cfg)
    _run(y, p2, True, True, 0.0, 3.0)
    kr = p2[pu.P_KR]
    # q_set·(p_set − p)/band = k_r·(p − p_relief)
    want = (q_set * p_set / band + kr * 2.05e7) / (q_set / band + kr)
    assert y[pu.Y_P] == pytest.approx(want, abs=1e3)
    w = np.zeros(16)
    v0 = y[pu.Y_V_RELIEF]
    pu.power_unit_step(y, p2, True, True, 0.0, 1e-3, w)
    assert (y[pu.Y_V_RELIEF] - v0) / 1e-3 == pytest.approx(kr * (want - 2.05e7), rel=1e-3)


def test_dump_valve_in_the_plant_brings_the_legs_down_on_the_regulators() -> None:
    """The dump valve opens: the manifold blocks within ~5 pilot time constants, the supply
    discharges, and every leg comes down at the regulator's flow (plus its leakage, C_te·p_L) over
    the piston area, level; a stuck-open valve is cut off from its cylinder."""
    cfg = config.load_dict({"sim": {"leakage_scatter": 0.0}})
    plant = HydraulicPlant(cfg, seed=2)
    plant.reset(np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
    null = plant.truth.valve_null_bias_ma
    for _ in range(200):
        plant.step(null, 1e-3)
    plant.inject(Fault.valve_stuck_open(2, 1.0))
    plant.set_power_outputs(False, False)
    for _ in range(int(8 * cfg.sim.power_unit.pilot_time_s / 1e-3)):
        plant.step(null, 1e-3)
    tr = plant.truth
    assert tr.manifold_open < 1e-3 and not tr.dump_closed and tr.pump_speed < 0.1
    spu, h = cfg.sim.power_unit, cfg.hydraulics
    speeds, want, press = [], [], []
    for _ in range(500):
        plant.step(null, 1e-3)
        tr = plant.truth
        pl = tr.load_pressures_pa
        q = spu.descent_flow_m3ps * pl / np.sqrt(pl ** 2 + spu.descent_knee_pa ** 2) + h.leakage_m3_per_s_pa * pl
        speeds.append(tr.leg_velocities_mps.copy())
        want.append(-q / h.piston_area_m2)
        press.append(pl.copy())
    # continuity over the last 200 ms: A·v̄ = −q̄ − V_t/(4E)·Δp_L/T (the oil column's own share)
    pr = np.array(press)
    dpdt = (pr[-1] - pr[-201]) / 0.2
    v = np.array(speeds)[-200:].mean(axis=0)
    w = np.array(want)[-200:].mean(axis=0) - h.total_volume_m3 / (4 * h.bulk_modulus_pa) * dpdt / h.piston_area_m2
    assert np.all(w < -0.02)
    np.testing.assert_allclose(v, w, rtol=0.01)   # down, all six at the regulator's speed
    assert plant.supply_pressure_pa < 0.9 * cfg.hydraulics.supply_pressure_pa


def test_no_dump_keeps_the_stuck_leg_running(cfg) -> None:
    """The same stuck-open valve with the dump valve closed runs its leg out (why the dump is needed)."""
    plant = HydraulicPlant(cfg, seed=2)
    plant.reset(np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
    null = plant.truth.valve_null_bias_ma
    plant.inject(Fault.valve_stuck_open(2, 1.0))
    for _ in range(150):
        plant.step(null, 1e-3)
    assert plant.truth.leg_velocities_mps[2] > 0.2


def test_oil_heats_with_the_pump_work_and_moves_the_nulls(cfg) -> None:
    c = config.load_dict({"sim": {"power_unit": {"cooler_w_per_k": 0.0, "oil_heat_capacity_j_per_k": 1e4,
                                                 "valve_null_ma_per_k": 0.01}}})
    plant = HydraulicPlant(c, seed=1)
    b0 = plant.truth.valve_null_bias_ma
    y = plant.power_unit_state()
    plant.set_power_outputs(True, False)   # the pump runs into the open dump valve: all its work is heat
    e0, t0 = y[pu.Y_E_PUMP], y[pu.Y_T]
    for _ in range(500):
        plant.step(b0, 1e-3)
    tr = plant.truth
    heat = y[pu.Y_E_PUMP] - e0
    assert heat > 1e4
    assert tr.oil_temperature_c - t0 == pytest.approx(heat / 1e4, rel=1e-6)
    shift = tr.valve_null_bias_ma - b0
    k = c.sim.power_unit.valve_null_ma_per_k
    assert k > 0.0 and tr.oil_temperature_c - t0 > 0.5
    assert np.all(np.abs(shift) >= 0.5 * k * (tr.oil_temperature_c - t0) * 0.999)
    assert np.all(np.abs(shift) <= 1.5 * k * (tr.oil_temperature_c - t0) * 1.001)


def test_a_blocked_leg_in_tension_stays_blocked(cfg) -> None:
    """The descent regulator is one way, from the loaded chamber to tank: with the manifold closed
    a leg whose load pressure is negative (pulled, as a tilting platform pulls its high legs) gets
    no flow through it, only its leakage, while a compressed one goes down at the regulator's flow.
    (A two-way regulator let the bridge-watchdog case's high legs rise at 20 mm/s, 34° of tilt.)"""
    from sim_backend import kernel as kn

    plant = HydraulicPlant(config.load_dict({"sim": {"leakage_scatter": 0.0}}), seed=2)
    plant.reset(np.array([0.0, 0.0, 0.05, 0.0, 0.0, 0.0]))
    gp = plant._gp.copy()
    gp[kn.G_BLOCK] = 0.0                           # the manifold blocks every valve
    y = plant._y.copy()
    y[kn.S_VEL:kn.S_VEL + 6] = 0.0                 # the platform at rest: only the oil flows count
    p_l = 50e5
    y[kn.S_P:kn.S_P + 6] = [p_l, -p_l, p_l, -p_l, p_l, -p_l]
    dy, w = np.zeros(kn.N_STATE), kn.new_scratch()
    kn.rhs_into(y, np.zeros(6), plant._hp, gp, plant._dyn, plant._A, plant._B, w, dy)
    hp, spu = plant._hp, cfg.sim.power_unit
    # dp/dt = stiffness·(q − leak) at rest; leak = C_te·p + half the external leak (blocked: of p⁺)
    q_leak = hp[:, kn.H_CTE] * y[kn.S_P:kn.S_P + 6] + 0.5 * hp[:, kn.H_LEAK_EXT] * np.maximum(y[kn.S_P:kn.S_P + 6], 0.0)
    q = dy[kn.S_P:kn.S_P + 6] / hp[:, kn.H_STIFF] + q_leak
    reg = spu.descent_flow_m3ps * p_l / math.hypot(p_l, spu.descent_knee_pa)
    np.testing.assert_allclose(q[0::2], -reg, rtol=1e-9)      # compressed: down through the regulator
    np.testing.assert_allclose(q[1::2], 0.0, atol=1e-15)      # pulled: blocked


#: the leg lengths (m) of the emulated CAN rig 0.3 s after the bridge's watchdog dumped it in the
#: bridge-watchdog campaign run that failed (2026-12-24): pose (0.092, 0.085, −0.032) m,
#: (5.8, −4.6, 3.1)°; legs 1 and 4 carried 26-28 bar against 35-46 on the others
_OFFSET_DUMP_LENGTHS_M = (1.871, 1.799, 1.799, 1.849, 1.79, 1.736)


@pytest.mark.parametrize("seed", [0, 4, 5])
def test_a_descent_from_an_offset_pose_comes_down_level(seed) -> None:
    """The dump valve opens with the platform offset and tilted: every leg must reach its bottom
    cushion, the platform level, no leg faster than the campaign's 50 mm/s settle limit. A leg that
    the descent unloads must keep up with the regulators' flow; with regulators that stop
    regulating at 5 bar (the old knee) legs 1 and 4 lagged, went into tension as the platform
    tilted onto the others and crept out on their leakage: on every seed here the platform hung on
    them, the other four on their cushions, 55-70 mm/s at the end (the next test)."""
    cfg = config.load_dict({})
    plant = HydraulicPlant(cfg, seed=seed)
    run = descent_sweep.run_descent(plant, plant.platform.forward_kinematics(np.array(_OFFSET_DUMP_LENGTHS_M)).pose)
    lengths = np.array(run.end_lengths_m)
    assert np.all(np.abs(lengths - cfg.geometry.length_min_m) < 3e-3), lengths   # on the bottom cushions
    assert run.level and run.end_tilt_deg < 0.5
    assert run.worst_speed_mps < cfg.safety.settle_velocity_mps


def test_the_sweep_sees_a_platform_hung_on_legs_in_tension() -> None:
    """The same descent with the regulators' knee at 5 bar hangs: the sweep must say so (not level,
    the tension that holds it, the creep over the limit), or its counts of level descents prove nothing."""
    cfg = config.load_dict({"sim": {"power_unit": {"descent_knee_pa": 5.0e5}}})
    plant = HydraulicPlant(cfg, seed=0)
    run = descent_sweep.run_descent(plant, plant.platform.forward_kinematics(np.array(_OFFSET_DUMP_LENGTHS_M)).pose)
    lengths = np.array(run.end_lengths_m)
    assert not run.level
    assert lengths[0] - cfg.geometry.length_min_m > 0.1 and lengths[3] - cfg.geometry.length_min_m > 0.1
    assert run.min_load_pressure_pa < -50e5
    assert run.end_tilt_deg > 5.0
    assert run.worst_speed_mps > cfg.safety.settle_velocity_mps
