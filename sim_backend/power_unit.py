"""The simulated hydraulic power unit (issue 24): pump, relief valve, accumulator, dump valve, the
legs' blocking manifold and the oil's temperature. One compiled call per plant step.

Supply node (the accumulator, the pump's outlet, the manifold), pressure p ≥ 0::

    C(p)·ṗ = Q_pump − q_relief − q_dump − q_draw

* Pump: pressure-compensated, ``Q_pump = s·Q_max·clip((p_set − p)/band, 0, 1)`` with the speed s
  following its contactor on a first-order lag (``pump_spin_time_s``); p_set is the rig's
  ``hydraulics.supply_pressure_pa``, so at no draw the supply sits there.
* Relief valve: ``q_relief = k_r·max(0, p − p_relief)``.
* Dump valve (de-energised = open): ``q_dump = k_d·√p`` (an orifice to tank, laminar below 10 kPa).
* q_draw: what the servovalves take from the supply (the plant's kernel integrates it).
* Compliance: the line oil ``V_line/E`` plus, above the precharge p₀, the accumulator's gas by the
  polytropic law ``p·V_g^n = p₀·V₀^n``: ``V_g(p) = V₀·(p₀/p)^(1/n)``, ``dV_oil/dp = V_g/(n·p)``.
  Below p₀ the accumulator holds no oil (its bladder rests on the poppet).

Blocking manifold: each leg's ports pass through pilot-operated check valves whose pilot comes
through the dump valve: with the dump valve closed and the supply above ``pilot_min_pa`` the pilot
opens them (state → 1 on ``pilot_time_s``); once the dump valve opens the pilot vents, they close
(→ 0) and each leg comes down through its descent flow regulator (in the plant's kernel,
``H_DESC``: a pressure-compensated flow, the same at any load, so that the platform stays level;
plain orifices let the most loaded leg sink fastest, which tilts the platform further onto it; one
way, from the loaded chamber, so that a leg pulled in tension stays blocked). This is
why a dump valve stops a stuck-open servovalve: it is cut off from its cylinder.

Oil temperature: ``C_th·Ṫ = p·Q_pump − h·(T − T_amb)`` (every watt the pump delivers ends as
heat in the oil, in the valves' throttling, friction and the relief valve).

State ``y`` (N_PU): supply pressure Pa, pump speed 0–1, pilot 0–1, oil temperature °C, and the
integrals of the flows (m³) and of the work delivered at the supply node (J), for the energy and
volume balances of the tests. Parameters ``p`` (N_PP): the P_* layout.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["N_PU", "N_PP", "params_from_config", "initial_state", "power_unit_step", "gas_volume_m3",
           "accumulator_oil_m3", "compliance_m3_per_pa", "gas_energy_j", "SUB_STEPS"]

Y_P, Y_SPEED, Y_PILOT, Y_T, Y_V_PUMP, Y_V_RELIEF, Y_V_DUMP, Y_V_DRAW, Y_E_PUMP, Y_E_RELIEF, Y_E_DUMP, Y_E_DRAW = range(12)
N_PU = 12
(P_Q, P_SET, P_BAND, P_SPIN, P_RELIEF, P_KR, P_VACC, P_PRE, P_N, P_CLINE, P_KD, P_PILOT_T, P_PILOT_MIN, P_HEAT,
 P_COOL, P_TAMB, P_LEAK) = range(17)
N_PP = 17
#: sub-steps per plant step (the empty accumulator's line compliance against the relief valve's
#: gain is a ~1.6e3 1/s mode; 10 sub-steps of 0.1 ms keep h·λ ≤ 0.16 at the 1 ms step)
SUB_STEPS = 10
_LAMINAR_PA = 1.0e4


def params_from_config(config) -> np.ndarray:
    """The P_* parameter vector of ``config.sim.power_unit`` (and the supply set point, E)."""
    pu, h = config.sim.power_unit, config.hydraulics
    p = np.zeros(N_PP)
    p[P_Q], p[P_SET], p[P_BAND], p[P_SPIN] = pu.pump_flow_m3ps, h.supply_pressure_pa, pu.compensator_band_pa, \
        pu.pump_spin_time_s
    p[P_RELIEF], p[P_KR] = pu.relief_pressure_pa, pu.relief_gain_m3_per_s_pa
    p[P_VACC], p[P_PRE], p[P_N] = pu.accumulator_volume_m3, pu.precharge_pa, pu.gas_exponent
    p[P_CLINE] = pu.line_volume_m3 / h.bulk_modulus_pa
    p[P_KD], p[P_PILOT_T], p[P_PILOT_MIN] = pu.dump_orifice_m3_per_s_sqrt_pa, pu.pilot_time_s, pu.pilot_min_pa
    p[P_HEAT], p[P_COOL], p[P_TAMB] = pu.oil_heat_capacity_j_per_k, pu.cooler_w_per_k, pu.ambient_temperature_c
    p[P_LEAK] = 0.0   # a burst line's orifice (a fault), m³/(s·√Pa)
    return p


def initial_state(config) -> np.ndarray:
    """Pressurised (pump at speed, pilot open, supply at its set point) or depressurised (pump
    stopped, supply at ``initial_pressure_pa``), oil at ambient temperature."""
    pu = config.sim.power_unit
    y = np.zeros(N_PU)
    if pu.initial == "pressurised":
        y[Y_P], y[Y_SPEED], y[Y_PILOT] = config.hydraulics.supply_pressure_pa, 1.0, 1.0
    else:
        y[Y_P] = pu.initial_pressure_pa
    y[Y_T] = pu.ambient_temperature_c
    return y


@njit(cache=True)
def gas_volume_m3(p_pa, p):
    """Gas volume of the accumulator at supply pressure ``p_pa`` (its precharge volume below p₀)."""
    if p[P_VACC] <= 0.0:
        return 0.0
    if p_pa <= p[P_PRE]:
        return p[P_VACC]
    return p[P_VACC] * (p[P_PRE] / p_pa) ** (1.0 / p[P_N])


@njit(cache=True)
def accumulator_oil_m3(p_pa, p):
    """Oil held in the accumulator at ``p_pa``."""
    return p[P_VACC] - gas_volume_m3(p_pa, p)


@njit(cache=True)
def compliance_m3_per_pa(p_pa, p):
    """dV/dp of the supply node: line oil plus, above the precharge, the gas (V_g/(n·p))."""
    c = p[P_CLINE]
    if p[P_VACC] > 0.0 and p_pa > p[P_PRE]:
        c += gas_volume_m3(p_pa, p) / (p[P_N] * p_pa)
    return c


@njit(cache=True)
def gas_energy_j(p_pa, p):
    """Work done on the gas from the precharge to ``p_pa``: ∫ p dV_oil = (p·V_g − p₀·V₀)/(n − 1)
    (n > 1), p₀·V₀·ln(V₀/V_g) (n = 1); 0 at or below the precharge."""
    if p[P_VACC] <= 0.0 or p_pa <= p[P_PRE]:
        return 0.0
    vg = gas_volume_m3(p_pa, p)
    n = p[P_N]
    if abs(n - 1.0) < 1e-9:
        return p[P_PRE] * p[P_VACC] * math.log(p[P_VACC] / vg)
    return (p_pa * vg - p[P_PRE] * p[P_VACC]) / (n - 1.0)


@njit(cache=True)
def _sqrt_flow(k, dp):
    """k·sign(dp)·√|dp|, linear below _LAMINAR_PA (continuous there)."""
    a = abs(dp)
    r = math.sqrt(a) if a >= _LAMINAR_PA else a / math.sqrt(_LAMINAR_PA)
    return k * r if dp >= 0.0 else -k * r


@njit(cache=True)
def _rates(y, p, pump_on, dump_closed, q_draw, out):
    """out[0:4] = (ṗ, ṡ, pilot', Ṫ); out[4:8] = (Q_pump, q_relief, q_dump, q_draw) at state y."""
    ps = y[Y_P]
    if ps < 0.0:
        ps = 0.0
    frac = (p[P_SET] - ps) / p[P_BAND]
    frac = 0.0 if frac < 0.0 else (1.0 if frac > 1.0 else frac)
    q_pump = y[Y_SPEED] * p[P_Q] * frac
    q_rel = p[P_KR] * (ps - p[P_RELIEF]) if ps > p[P_RELIEF] else 0.0
    q_dump = (0.0 if dump_closed else _sqrt_flow(p[P_KD], ps)) + _sqrt_flow(p[P_LEAK], ps)
    out[0] = (q_pump - q_rel - q_dump - q_draw) / compliance_m3_per_pa(ps, p)
    out[1] = ((1.0 if pump_on else 0.0) - y[Y_SPEED]) / p[P_SPIN]
    target = 1.0 if (dump_closed and ps > p[P_PILOT_MIN]) else 0.0
    out[2] = (target - y[Y_PILOT]) / p[P_PILOT_T]
    out[3] = (ps * q_pump - p[P_COOL] * (y[Y_T] - p[P_TAMB])) / p[P_HEAT]
    out[4], out[5], out[6], out[7] = q_pump, q_rel, q_dump, q_draw


@njit(cache=True)
def power_unit_step(y, p, pump_on, dump_closed, q_draw, dt_s, work):
    """Advance the power unit ``dt_s`` (midpoint rule, SUB_STEPS sub-steps), holding the pump's
    contactor, the dump valve and the servovalves' draw q_draw (m³/s). ``work``: (16,) scratch."""
    h = dt_s / SUB_STEPS
    k1 = work[0:8]
    k2 = work[8:16]
    for _ in range(SUB_STEPS):
        _rates(y, p, pump_on, dump_closed, q_draw, k1)
        p0, s0, pl0, t0 = y[Y_P], y[Y_SPEED], y[Y_PILOT], y[Y_T]
        y[Y_P] = max(p0 + 0.5 * h * k1[0], 0.0)
        y[Y_SPEED] = s0 + 0.5 * h * k1[1]
        y[Y_PILOT] = pl0 + 0.5 * h * k1[2]
        y[Y_T] = t0 + 0.5 * h * k1[3]
        _rates(y, p, pump_on, dump_closed, q_draw, k2)
        pm = y[Y_P]
        y[Y_P] = max(p0 + h * k2[0], 0.0)
        y[Y_SPEED] = s0 + h * k2[1]
        pilot = pl0 + h * k2[2]
        y[Y_PILOT] = 0.0 if pilot < 0.0 else (1.0 if pilot > 1.0 else pilot)
        y[Y_T] = t0 + h * k2[3]
        # volumes and work at the supply node (midpoint pressure)
        y[Y_V_PUMP] += h * k2[4]
        y[Y_V_RELIEF] += h * k2[5]
        y[Y_V_DUMP] += h * k2[6]
        y[Y_V_DRAW] += h * k2[7]
        y[Y_E_PUMP] += h * k2[4] * pm
        y[Y_E_RELIEF] += h * k2[5] * pm
        y[Y_E_DUMP] += h * k2[6] * pm
        y[Y_E_DRAW] += h * k2[7] * pm
