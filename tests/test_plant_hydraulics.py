"""Per-actuator hydraulics of the plant (eq. 9–15): each law against its own physics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_backend import hydraulics as hy
from sim_backend.faults import Fault
from sim_backend.sensors import adc_code, adc_value, dac_quantise_ma

QN, DPN, PS, PR = 6.3333e-4, 7.0e6, 21.0e6, 0.0


def test_rated_flow_at_rated_drop() -> None:
    # full opening, p_L chosen so that the valve drop is exactly the rated drop
    assert hy.valve_flow(1.0, PS - DPN, PS, PR, QN, DPN) == pytest.approx(QN, rel=1e-12)
    assert hy.valve_flow(-1.0, -(PS - DPN), PS, PR, QN, DPN) == pytest.approx(-QN, rel=1e-12)


def test_flow_scales_with_opening_and_root_of_drop() -> None:
    for x in (0.1, 0.5, -0.3):
        for pl in (-5e6, 0.0, 4e6):
            drop = PS - PR - math.copysign(1.0, x) * pl
            expect = QN * x * math.sqrt(drop / DPN)
            assert hy.valve_flow(x, pl, PS, PR, QN, DPN) == pytest.approx(expect, rel=1e-12)


def test_four_quadrants_and_reverse_flow_above_supply() -> None:
    assert hy.valve_flow(0.5, 1e6, PS, PR, QN, DPN) > 0          # extending against a load
    assert hy.valve_flow(-0.5, 1e6, PS, PR, QN, DPN) < 0         # retracting, load assists
    assert hy.valve_flow(0.5, -1e6, PS, PR, QN, DPN) > 0
    assert hy.valve_flow(-0.5, -1e6, PS, PR, QN, DPN) < 0
    # over-running load above supply pushes oil back into the supply line
    assert hy.valve_flow(0.5, PS + 2e6, PS, PR, QN, DPN) < 0
    assert hy.valve_flow(-0.5, -(PS + 2e6), PS, PR, QN, DPN) > 0


def test_flow_continuous_as_load_pressure_reaches_supply() -> None:
    pl = np.linspace(PS - 5 * hy.LAMINAR_DROP_PA, PS + 5 * hy.LAMINAR_DROP_PA, 2001)
    q = np.array([hy.valve_flow(0.7, p, PS, PR, QN, DPN) for p in pl])
    assert q[1000] == pytest.approx(0.0, abs=1e-15)       # zero drop, zero flow
    assert np.max(np.abs(np.diff(q))) < 1e-3 * QN          # no jump anywhere
    assert np.all(np.diff(q) < 0)                           # monotone: more load, less flow
    # and continuous through x_v = 0 at any load
    for p in (-1e7, 0.0, 1e7):
        assert abs(hy.valve_flow(1e-9, p, PS, PR, QN, DPN)) < 1e-11
        assert abs(hy.valve_flow(-1e-9, p, PS, PR, QN, DPN)) < 1e-11


def test_friction_limits_and_dissipation() -> None:
    b, fc, fs = 4000.0, 400.0, 600.0
    assert hy.friction_force(0.0, b, fc, fs) == 0.0
    for v in (1e-5, 1e-3, 0.05, 0.3):
        assert hy.friction_force(-v, b, fc, fs) == pytest.approx(-hy.friction_force(v, b, fc, fs))
        assert hy.friction_force(v, b, fc, fs) * v > 0          # always dissipates
    # well above the Stribeck velocity: viscous plus Coulomb (eq. 13-14)
    v = 0.2
    assert hy.friction_force(v, b, fc, fs) == pytest.approx(b * v + fc, rel=1e-6)
    # breakaway: the peak just above v_eps reaches (nearly) the static friction
    vs = np.linspace(1e-4, 0.05, 5000)
    peak = max(hy.friction_force(x, 0.0, fc, fs) for x in vs)
    assert 0.9 * fs < peak <= fs


def test_end_stop_cushion_pushes_back_and_never_pulls() -> None:
    lo, hi, k, c = 1.46, 2.2, 5e7, 2e5
    assert hy.end_stop_force(1.8, 0.5, lo, hi, k, c) == 0.0
    assert hy.end_stop_force(hi + 1e-3, 0.0, lo, hi, k, c) == pytest.approx(-k * 1e-3)
    assert hy.end_stop_force(lo - 1e-3, 0.0, lo, hi, k, c) == pytest.approx(k * 1e-3)
    assert hy.end_stop_force(hi + 1e-3, 0.1, lo, hi, k, c) == pytest.approx(-k * 1e-3 - c * 0.1)
    # leaving the stop fast: damping would pull, the cushion gives zero instead
    assert hy.end_stop_force(hi + 1e-4, -1.0, lo, hi, k, c) == 0.0
    assert hy.end_stop_force(lo - 1e-4, 1.0, lo, hi, k, c) == 0.0


def test_spool_second_order_step_response() -> None:
    wn, zeta, h = 2 * math.pi * 120.0, 0.7, 1e-5
    x, xd, t, peak = 0.0, 0.0, 0.0, 0.0
    t_peak = 0.0
    while t < 0.05:  # semi-implicit Euler, fine step: an independent integration
        xd += h * hy.spool_acceleration(x, xd, 0.5, wn, zeta)
        x += h * xd
        t += h
        if x > peak:
            peak, t_peak = x, t
    assert x == pytest.approx(0.5, rel=1e-4)
    overshoot = math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert peak / 0.5 - 1 == pytest.approx(overshoot, rel=0.02)
    assert t_peak == pytest.approx(math.pi / (wn * math.sqrt(1 - zeta**2)), rel=0.01)
    # the command saturates at +-1
    assert hy.spool_acceleration(0.0, 0.0, 3.0, wn, zeta) == pytest.approx(wn**2)


def test_dac_is_12_bit_bipolar_with_exact_null() -> None:
    lsb = 40.0 / 2048
    assert dac_quantise_ma(0.0, 40.0, 12) == 0.0
    assert dac_quantise_ma(0.4 * lsb, 40.0, 12) == 0.0
    assert dac_quantise_ma(0.6 * lsb, 40.0, 12) == pytest.approx(lsb)
    assert dac_quantise_ma(100.0, 40.0, 12) == pytest.approx(40.0 - lsb)
    assert dac_quantise_ma(-100.0, 40.0, 12) == pytest.approx(-40.0)
    vals = np.array([dac_quantise_ma(x, 40.0, 12) for x in np.linspace(-39, 39, 7777)])
    assert len(np.unique(vals)) < 4096 and np.max(np.abs(np.diff(np.unique(vals)) - lsb)) < 1e-12


def test_adc_round_trip_within_half_lsb() -> None:
    lo, hi, bits = 1.44, 2.22, 16
    lsb = (hi - lo) / 2**bits
    for v in np.linspace(lo, hi - lsb, 1001):
        c = adc_code(v, lo, hi, bits)
        assert abs(adc_value(c, lo, hi, bits) - v) <= 0.5 * lsb + 1e-15
    assert adc_code(lo - 1.0, lo, hi, bits) == 0
    assert adc_code(hi + 1.0, lo, hi, bits) == 2**bits - 1


def test_fault_constructors_name_bad_arguments() -> None:
    with pytest.raises(ValueError, match="index"):
        Fault.sensor_stuck("length", 6)
    with pytest.raises(ValueError, match="channel"):
        Fault.sensor_dropped("speed", 0)
    with pytest.raises(ValueError, match="level"):
        Fault.sensor_dropped("length", 0, "half")
    with pytest.raises(ValueError, match="opening"):
        Fault.valve_stuck_open(0, 2.0)
    with pytest.raises(ValueError, match="remaining_fraction"):
        Fault.supply_loss(float("nan"))
    with pytest.raises(ValueError, match="mass_factor"):
        Fault.payload_change(0.0)
