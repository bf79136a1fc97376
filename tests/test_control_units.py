"""Controllers without the plant: inverse servo round trip, static balance, anti-windup, no kick."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl import config
from rtctl.config import ConfigError
from rtctl.control import ClassicalPID, PDGC, make_controller
from rtctl.trajectory import Reference

CFG = config.load()
RAW = {"control": {"dac_noise_shaping": False}}  # exact currents, no D/A rounding
A_M2 = CFG.hydraulics.piston_area_m2
NULL = np.array([0.3, -0.2, 0.5, -0.6, 0.1, 0.0])


def _valve_flow(current_ma, null_ma, p_load):
    """The rated-flow law written out here: q = Q_N·(i − i0)/i_N·√((p_s − sign·p_L)/Δp_N)."""
    v, h = CFG.valve, CFG.hydraulics
    x = (current_ma - null_ma) / v.rated_current_ma
    drop = h.supply_pressure_pa - h.return_pressure_pa - np.sign(x) * p_load
    return v.rated_flow_m3ps * x * np.sqrt(drop / v.rated_drop_pa)


def _rot(r, p, y):
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def test_pdgc_static_balance_and_inverse_servo_round_trip() -> None:
    cfg = config.load_dict({"legs": {"cylinder_mass_kg": 0.0, "rod_mass_kg": 0.0,
                                     "cylinder_inertia_kgm2": 0.0, "rod_inertia_kgm2": 0.0}, **RAW})
    c = PDGC(cfg, valve_null_ma=NULL)
    pose = np.array([0.01, -0.02, 0.05, 0.03, -0.02, 0.1])
    lengths = c.platform.inverse_kinematics(pose)
    ref = Reference(pose=pose + np.array([0, 0, 1e-4, 0, 0, 0]))
    c.reset(pose_guess=pose + 1e-3)
    out = c.update(0.0, lengths, ref)  # no measured pressure: the valve drop uses F/A
    # static balance, independent of the model: Σ F·n = m g ẑ and Σ (R a) × F n = r × m g ẑ
    a, b = cfg.geometry.joints()
    R = _rot(*pose[3:])
    ra = R @ a
    n = (ra + pose[:3, None] - b) / lengths
    f = c.terms.force_n
    mg = cfg.platform.mass_kg * cfg.gravity_mps2
    com = R @ np.array(cfg.platform.com_m)
    np.testing.assert_allclose((n * f).sum(axis=1), [0, 0, mg], atol=1e-6 * mg)
    np.testing.assert_allclose(np.cross(ra.T, (n * f).T).sum(axis=0), np.cross(com, [0, 0, mg]), atol=1e-6 * mg)
    # the current's flow through the valve law is the flow PDGC wanted: leakage + A·(k_p·e + A l̇)
    e = c.platform.inverse_kinematics(ref.pose) - lengths
    want = cfg.hydraulics.leakage_m3_per_s_pa * f / A_M2 + A_M2 * cfg.control.pdgc.position_gain_per_s * e
    np.testing.assert_allclose(_valve_flow(out, NULL, f / A_M2), want, rtol=1e-9)
    np.testing.assert_allclose(c.terms.bias_ma, NULL)
    np.testing.assert_allclose(c.terms.p_ma + c.terms.gravity_ma + c.terms.velocity_ma + NULL, out, rtol=1e-12)


def test_pdgc_velocity_compensation_is_the_flow_for_the_leg_rate() -> None:
    c = PDGC(config.load_dict(RAW))
    pose = np.zeros(6)
    lengths = c.platform.inverse_kinematics(pose)
    vel = np.array([0.0, 0.0, 0.05, 0.0, 0.1, 0.0])
    p = c.platform.gravity_forces(pose) / A_M2
    c.update(0.0, lengths, Reference(pose=pose, velocity=vel), p)
    h = 1e-6  # leg rate by finite difference of the IK along the motion (small-angle ω ≈ Euler rates here)
    ldot = (c.platform.inverse_kinematics(pose + h * vel) - c.platform.inverse_kinematics(pose - h * vel)) / (2 * h)
    np.testing.assert_allclose(_valve_flow(c.terms.velocity_ma, 0.0, p), A_M2 * ldot, rtol=1e-6)


def test_pid_windup_bounded_and_recovers_at_once() -> None:
    c = ClassicalPID(CFG, valve_null_ma=NULL)
    ref = Reference()
    l0 = c.platform.inverse_kinematics(np.zeros(6))
    far = l0 - 0.1  # 0.1 m short: saturates
    limit = CFG.control.pid.integral_limit_ma
    for k in range(20000):
        out = c.update(k * 1e-3, far, ref)
    assert np.all(out == CFG.valve.rated_current_ma)
    assert np.all(np.abs(c.terms.i_ma) <= limit + 1e-12)
    frozen = c.terms.i_ma.copy()
    assert np.all(frozen < limit)  # frozen by saturation before it reached the clamp
    # error reverses: the output leaves saturation in the same cycle (nothing to unwind)
    out = c.update(20.0, l0 + 0.001, ref)
    assert np.all(out < 0) and np.all(np.abs(c.terms.i_ma - frozen) < 1e-2)


def test_pid_integral_clamped_when_not_saturated() -> None:
    cfg = config.load_dict({"control": {"pid": {"integral_gain_per_s2": 50.0, "integral_limit_ma": 1.0},
                                        "dac_noise_shaping": False}})
    c = ClassicalPID(cfg)
    l0 = c.platform.inverse_kinematics(np.zeros(6))
    for k in range(5000):
        c.update(k * 1e-3, l0 - 2e-4, Reference())
    np.testing.assert_allclose(c.terms.i_ma, 1.0)
    assert not c.terms.saturated.any()


def test_pid_derivative_on_measurement_gives_no_kick() -> None:
    cfg = config.load_dict({"control": {"pid": {"derivative_gain": 0.5}}})
    c = ClassicalPID(cfg)
    l0 = c.platform.inverse_kinematics(np.zeros(6))
    c.update(0.0, l0, Reference())
    c.update(0.001, l0, Reference(pose=np.array([0, 0, 0.01, 0, 0, 0])))
    np.testing.assert_allclose(c.terms.d_ma, 0.0)
    c.update(0.002, l0 + 1e-5, Reference())  # the legs move: now the derivative acts, against it
    assert np.all(c.terms.d_ma < 0)


def test_controllers_share_interface_and_reject_bad_null() -> None:
    for kind in ("pdgc", "pid"):
        c = make_controller(CFG, kind)
        out = c.update(0.0, c.platform.inverse_kinematics(np.zeros(6)), Reference())
        assert out.shape == (6,) and np.all(np.isfinite(out))
    with pytest.raises(ConfigError, match=r"valve_null_ma\[2\].*rated_current_ma"):
        PDGC(CFG, valve_null_ma=[0, 0, 99, 0, 0, 0])
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller(CFG, "lqr")


def test_dac_noise_shaping_keeps_the_mean_current() -> None:
    """On the D/A grid every cycle, yet the mean over many cycles is the unrounded current."""
    raw = ClassicalPID(config.load_dict({"control": {"dac_noise_shaping": False, "pid": {"integral_gain_per_s2": 0.0}}}))
    shaped = ClassicalPID(config.load_dict({"control": {"pid": {"integral_gain_per_s2": 0.0}}}))
    lsb = CFG.valve.rated_current_ma / 2 ** (CFG.sensors.dac_bits - 1)
    l0 = shaped.platform.inverse_kinematics(np.zeros(6)) - np.linspace(1e-6, 3e-5, 6)
    total = np.zeros(6)
    for k in range(1000):
        out = shaped.update(k * 1e-3, l0, Reference())
        np.testing.assert_allclose(out / lsb, np.round(out / lsb), atol=1e-9)
        total += out
    want = raw.update(0.0, l0, Reference())
    assert np.max(np.abs(want / lsb - np.round(want / lsb))) > 0.1  # plain rounding would be off
    np.testing.assert_allclose(total / 1000, want, atol=lsb / 500)


def test_unstable_loop_gain_is_refused_naming_the_key() -> None:
    no_pf = {"control": {"pressure_feedback_m3_per_s_pa": 0.0}}
    with pytest.raises(ConfigError, match=r"^control.pdgc.position_gain_per_s: 25 1/s would make"):
        PDGC(config.load_dict(no_pf))
    with pytest.raises(ConfigError, match=r"^control.pid.proportional_gain_per_s"):
        ClassicalPID(config.load_dict(no_pf))
    slow = {"control": {"pressure_feedback_m3_per_s_pa": 0.0, "pdgc": {"position_gain_per_s": 2.0}}}
    PDGC(config.load_dict(slow))
    with pytest.raises(ConfigError, match="would make the position loop unstable"):
        PDGC(config.load_dict({"control": {"pdgc": {"position_gain_per_s": 60.0}}}))
    with pytest.raises(ConfigError, match="control.pid.integral_gain_per_s2"):
        config.load_dict({"control": {"pid": {"integral_gain_per_s2": 200.0}}})
    with pytest.raises(ConfigError, match=r"control.pdgc.position_gain_per_s.*\(0, 200\]"):
        config.load_dict({"control": {"pdgc": {"position_gain_per_s": -5.0}}})


def test_loop_gain_limit_formula_matches_the_hydraulic_mode() -> None:
    """The lowest mode against the notes' 14 Hz heave estimate and the 4.7 Hz surge/pitch mode."""
    from rtctl.control.base import loop_gain_limit_per_s
    from rtctl.model import Platform

    limit, f_hz, zeta = loop_gain_limit_per_s(CFG, Platform(CFG))
    assert 4.0 < f_hz < 5.5 and 0.5 < zeta < 1.0
    assert CFG.control.pdgc.position_gain_per_s < limit < 45.0


def test_pdgc_uses_the_calibrated_per_leg_leakage() -> None:
    leak = np.array([0.8, 0.9, 1.0, 1.1, 1.2, 1.3]) * 1e-12
    c = PDGC(config.load_dict(RAW), leakage_m3_per_s_pa=leak)
    pose = np.zeros(6)
    lengths = c.platform.inverse_kinematics(pose)
    c.update(0.0, lengths, Reference(pose=pose))
    p_model = c.terms.force_n / A_M2
    np.testing.assert_allclose(_valve_flow(c.terms.gravity_ma, 0.0, p_model), leak * p_model, rtol=1e-9)
    with pytest.raises(ConfigError, match=r"leakage_m3_per_s_pa\[1\]"):
        PDGC(CFG, leakage_m3_per_s_pa=[0, -1e-12, 0, 0, 0, 0])


def test_pdgc_given_the_fk_pose_gives_the_currents_it_would_solve_for() -> None:
    """The executive hands PDGC this cycle's FK pose (``pose_m_rad``) so it is not solved twice: along
    a moving trajectory the currents match PDGC solving the FK itself, and the given pose is used."""
    solving, given = PDGC(CFG, valve_null_ma=NULL), PDGC(CFG, valve_null_ma=NULL)
    for c in (solving, given):
        c.reset(pose_guess=np.array(CFG.executive.neutral_pose_m_rad))
    t = np.arange(200) * 1e-3
    for k, tk in enumerate(t):
        pose = np.array([0.05 * math.sin(6 * tk), 0.0, 0.03 * math.sin(9 * tk), 0.02 * math.sin(5 * tk), 0.0, 0.0])
        lengths = solving.platform.inverse_kinematics(pose)
        meas = lengths + 2e-4 * math.sin(40 * tk)  # not exactly on the reference
        fk = solving.platform.forward_kinematics(meas, guess=pose)
        assert fk.converged
        ref = Reference(pose=pose, velocity=np.zeros(6), acceleration=np.zeros(6))
        p = np.full(6, 3.5e6)
        a = solving.update(tk, meas, ref, p).copy()
        b = given.update(tk, meas, ref, p, pose_m_rad=fk.pose).copy()
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-7, err_msg=f"cycle {k}")
        assert given.terms.fk_status == 0
    # a different pose changes the gravity term: the given pose is really what PDGC uses
    tilted = fk.pose + np.array([0, 0, 0, 0.1, 0, 0])
    given.update(t[-1] + 1e-3, meas, ref, p, pose_m_rad=tilted)
    g_tilted = given.terms.gravity_ma.copy()
    given.update(t[-1] + 2e-3, meas, ref, p, pose_m_rad=fk.pose)
    assert np.max(np.abs(g_tilted - given.terms.gravity_ma)) > 1e-3


def test_pid_ignores_a_given_pose() -> None:
    c1, c2 = ClassicalPID(CFG, valve_null_ma=NULL), ClassicalPID(CFG, valve_null_ma=NULL)
    pose = np.array([0.01, 0.0, 0.02, 0.0, 0.01, 0.0])
    lengths = c1.platform.inverse_kinematics(pose) + 1e-3
    ref = Reference(pose=pose)
    np.testing.assert_array_equal(c1.update(0.0, lengths, ref), c2.update(0.0, lengths, ref, pose_m_rad=pose + 0.1))
