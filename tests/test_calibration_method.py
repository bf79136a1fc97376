"""The null-finding method against an independent toy plant with known truth (issue 8, item 1).

The toy plant is written here from eq. 9-11 directly, independently of sim_backend: six legs, each
a mass on its oil column carrying the static load of the platform at the reference pose, with a
servovalve of known null, a leakage of known (scattered) coefficient, D/A quantisation and sensor
noise/quantisation. The real plant is exercised in test_calibration_plant.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl import config
from rtctl.control.null_calibration import (
    NullCalibrationError,
    NullCalibrator,
    Phase,
    SensorZeroEstimator,
    flow_gain_into,
)
from rtctl.model import Platform

DT = 1e-3
SUB = 5


class ToyLegs:
    """Six independent hydraulic legs: m·v̇ = A·p − F_load − B·v, (V/4E)·ṗ = q − A·v − C·p."""

    def __init__(self, cfg, null_ma, leakage, seed=0, mass_kg=800.0, damping=1.0e5):
        self.cfg, self.null, self.leak = cfg, np.asarray(null_ma, float), np.asarray(leakage, float)
        self.m, self.b = mass_kg, damping
        self.rng = np.random.default_rng(seed)
        h, v, s = cfg.hydraulics, cfg.valve, cfg.sensors
        self.area, self.cap = h.piston_area_m2, h.total_volume_m3 / (4 * h.bulk_modulus_pa)
        self.ps, self.pr = h.supply_pressure_pa, h.return_pressure_pa
        self.qn, self.inn, self.dpn = v.rated_flow_m3ps, v.rated_current_ma, v.rated_drop_pa
        self.dac = 2 * v.rated_current_ma / 2**s.dac_bits
        self.adc = (s.length_max_m - s.length_min_m) / 2**s.length_adc_bits
        self.lmin = s.length_min_m
        self.noise_l, self.noise_p = s.length_noise_m, s.pressure_noise_pa

    def reset(self, lengths, load_n):
        self.l = np.array(lengths, float)
        self.v = np.zeros(6)
        self.p = np.asarray(load_n, float) / self.area
        self.p = self.p + 0.0

    def step(self, currents_ma, load_n):
        i = np.clip(np.round(np.asarray(currents_ma) / self.dac) * self.dac, -self.inn, self.inn)
        x = (i - self.null) / self.inn
        h = DT / SUB
        for _ in range(SUB):
            drop = self.ps - self.pr - np.sign(x) * self.p
            q = self.qn * x * np.sqrt(np.maximum(drop, 0.0) / self.dpn)
            self.p += h * (q - self.area * self.v - self.leak * self.p) / self.cap
            self.v += h * (self.area * self.p - load_n - self.b * self.v) / self.m
            self.l += h * self.v

    def measure(self):
        l = self.l + self.rng.normal(0, self.noise_l, 6)
        l = self.lmin + np.round((l - self.lmin) / self.adc) * self.adc
        p = self.p + self.rng.normal(0, self.noise_p, 6)
        return l, p


def run_toy(cfg, null_ma, leakage, *, seed=0, disturb=None):
    """Calibrate the toy plant with a P + feed-forward hold loop; returns (calibrator, plant)."""
    plat = Platform(cfg)
    cal = NullCalibrator(cfg)
    n = int(round(cal.duration_s / DT)) + 2
    t = np.arange(n) * DT
    q, vel, _ = cal.trajectory.sample_many(t)
    loads = np.array([plat.gravity_forces(q[k]) for k in range(0, n, 10)])
    ref_l = np.array([plat.inverse_kinematics(q[k]) for k in range(n)])
    ref_v = np.gradient(ref_l, DT, axis=0)
    toy = ToyLegs(cfg, null_ma, leakage, seed=seed)
    toy.reset(ref_l[0], loads[0])
    kq, i_cmd, lref = np.zeros(6), np.zeros(6), np.zeros(6)
    gain_ma_per_m = 25.0 * cfg.hydraulics.piston_area_m2 / (cfg.valve.rated_flow_m3ps / cfg.valve.rated_current_ma)
    prev_i = np.zeros(6)
    for k in range(n):
        lm, pm = toy.measure()
        cal.observe(t[k], lm, pm, prev_i)
        if cal.finished:
            break
        cal.reference_lengths_into(t[k], lref)
        flow_gain_into(pm, cfg, kq)
        # P on length error + leakage at the measured load + the flow of the reference velocity
        i_cmd[:] = gain_ma_per_m * (lref - lm) + (cal.leakage_prior * pm + toy.area * ref_v[k]) / kq
        cal.add_dither_into(t[k], i_cmd)
        prev_i[:] = i_cmd
        applied = i_cmd if disturb is None else disturb(t[k], i_cmd)
        toy.step(applied, loads[min(k // 10, len(loads) - 1)])
    return cal, toy


@pytest.fixture(scope="module")
def cfg():
    return config.load()


def _truth(seed, cfg, leak_scatter=0.1):
    rng = np.random.default_rng(seed)
    rated = cfg.valve.rated_current_ma
    null = rng.uniform(-0.02, 0.02, 6) * rated
    leak = cfg.hydraulics.leakage_m3_per_s_pa * (1 + leak_scatter * rng.standard_normal(6))
    return null, leak


def test_flow_gain_matches_orifice_law(cfg) -> None:
    p = np.array([0.0, 3.5e6, -3.5e6, 14e6, 21e6, 30e6])
    out = flow_gain_into(p, cfg, np.empty(6))
    v, h = cfg.valve, cfg.hydraulics
    expect = v.rated_flow_m3ps / v.rated_current_ma * np.sqrt(np.maximum(h.supply_pressure_pa - np.abs(p), 0) / v.rated_drop_pa)
    np.testing.assert_allclose(out, expect)
    assert out[1] == pytest.approx(1.58333e-5 * math.sqrt(17.5 / 7.0), rel=1e-4)
    assert out[4] == 0.0 and out[5] == 0.0


def test_recovers_null_and_leakage_of_toy_plant(cfg) -> None:
    null, leak = _truth(3, cfg, leak_scatter=0.3)
    cal, _ = run_toy(cfg, null, leak, seed=3)
    assert cal.done, cal.abort_reason
    est = cal.estimate()
    err = est.valve_null_ma - null
    assert np.max(np.abs(err)) < 0.01, err                 # 0.025 % of rated
    assert np.all(np.abs(err) <= est.valve_null_uncertainty_ma + 0.002), (err, est.valve_null_uncertainty_ma)
    assert np.max(est.valve_null_uncertainty_ma) < cfg.calibration.max_uncertainty_ma
    # the leakage is identified per leg (30 % scatter here), not taken from the config
    np.testing.assert_allclose(est.leakage_m3_per_s_pa, leak, rtol=0.1)
    # the load poses did load the legs differently (the identifiability the method relies on)
    ratio = est.load_pressure_pa.max(axis=0) / est.load_pressure_pa.min(axis=0)
    assert np.all(ratio > 1.5)


def test_hold_current_is_not_the_null(cfg) -> None:
    """The naive estimate (mean hold current) is off by the leakage current; the balance is not."""
    null, leak = _truth(5, cfg)
    cal, _ = run_toy(cfg, null, leak, seed=5)
    est = cal.estimate()
    naive_err = est.hold_current_ma.mean(axis=0) - null
    assert np.min(naive_err) > 0.08                        # about C·p_L/K_q = 0.14 mA for every leg
    assert np.max(np.abs(est.valve_null_ma - null)) < 0.01


def test_single_pose_reports_the_leakage_model_uncertainty(cfg) -> None:
    one = config.load_dict({"calibration": {"load_poses_m_rad": [[0, 0, 0, 0, 0, 0]]}})
    null, leak = _truth(7, one, leak_scatter=0.0)
    leak = leak * 1.3                                      # the config's leakage is 30 % low
    cal, _ = run_toy(one, null, leak, seed=7)
    est = cal.estimate()
    err = est.valve_null_ma - null
    assert np.all(np.abs(err) > 0.02)                      # the leakage error shows...
    assert np.all(np.abs(err) < est.valve_null_uncertainty_ma)   # ...and is covered by the uncertainty
    assert np.all(est.valve_null_uncertainty_ma > cfg.calibration.max_uncertainty_ma)


def test_leaving_the_window_aborts_naming_the_leg(cfg) -> None:
    null, leak = _truth(1, cfg)

    def stuck(t, currents):
        out = currents.copy()
        if t > 4.0:
            out[2] = 5.0  # leg 2's valve sticks open: the loop cannot hold it
        return out

    cal, _ = run_toy(cfg, null, leak, disturb=stuck)
    assert cal.aborted and cal.phase == Phase.ABORTED
    assert "leg 2 left the window" in cal.abort_reason and "calibration.window_m" in cal.abort_reason
    assert 4.0 < cal.t_s < 4.2
    with pytest.raises(NullCalibrationError, match="aborted: leg 2"):
        cal.estimate()


def test_time_bound_and_bad_input_abort(cfg) -> None:
    cal = NullCalibrator(cfg)
    ref = np.empty(6)
    cal.reference_lengths_into(0.0, ref)
    p = np.full(6, 3.5e6)
    assert cal.observe(0.0, ref, p, np.zeros(6)) == Phase.MOVE
    with pytest.raises(NullCalibrationError, match="not finished"):
        cal.estimate()
    assert cal.observe(cfg.calibration.max_duration_s + 0.001, ref, p, np.zeros(6)) == Phase.ABORTED
    assert "calibration.max_duration_s" in cal.abort_reason
    cal2 = NullCalibrator(cfg)
    bad = ref.copy()
    bad[4] = np.nan
    assert cal2.observe(0.0, bad, p, np.zeros(6)) == Phase.ABORTED and "non-finite" in cal2.abort_reason
    cal3 = NullCalibrator(cfg)
    cal3.abort("fault: e-stop")
    cal3.abort("second reason")
    assert cal3.abort_reason == "fault: e-stop"


def test_schedule_and_dither(cfg) -> None:
    cal = NullCalibrator(cfg)
    c = cfg.calibration
    assert cal.duration_s == pytest.approx(3 * c.move_time_s + 2 * (c.settle_s + c.measure_s))
    assert cal.duration_s <= c.max_duration_s
    t = np.append(np.arange(0.0, cal.duration_s, 0.01), cal.duration_s)
    q, v, _ = cal.trajectory.sample_many(t)
    np.testing.assert_allclose(q[0], c.hold_pose_m_rad)
    np.testing.assert_allclose(q[-1], c.hold_pose_m_rad, atol=1e-9)
    t0, t1 = cal.windows[0]
    inside = (t >= t0) & (t < t1)
    np.testing.assert_allclose(q[inside, 5], 0.2)          # held still while measuring
    assert np.max(np.abs(v[inside])) == 0.0
    # reference lengths: interpolated IK of the reference pose
    plat = Platform(cfg)
    out = np.empty(6)
    for tk in (0.7, 1.234, t0 + 1.0, cal.duration_s - 0.3):
        np.testing.assert_allclose(cal.reference_lengths_into(tk, out),
                                   plat.inverse_kinematics(cal.trajectory.sample(tk).pose), atol=1e-6)
    # dither: zero mean over a period, amplitude dither_dac_lsb D/A steps, legs out of phase
    lsb = 2 * cfg.valve.rated_current_ma / 2**cfg.sensors.dac_bits
    period = 1.0 / c.dither_hz
    ts = np.arange(0.0, period, period / 1000)
    d = np.array([cal.add_dither_into(tk, np.zeros(6)) for tk in ts])
    np.testing.assert_allclose(d.mean(axis=0), 0.0, atol=1e-3 * lsb)
    np.testing.assert_allclose(d.max(axis=0), c.dither_dac_lsb * lsb, rtol=1e-2)
    assert np.std(d.sum(axis=1)) < 0.5 * np.std(d[:, 0])  # the legs' dithers largely cancel
    # never beyond rated current
    big = np.full(6, 45.0)
    assert np.max(cal.add_dither_into(0.0, big)) == cfg.valve.rated_current_ma


def test_load_pose_outside_stroke_is_a_config_error() -> None:
    far = config.load_dict({"calibration": {"load_poses_m_rad": [[0, 0, 0.5, 0, 0, 0]]}})
    with pytest.raises(config.ConfigError) as info:
        NullCalibrator(far)
    assert info.value.key == "calibration.load_poses_m_rad[0]"


def test_sensor_zero_estimator(cfg) -> None:
    ref = np.full(6, cfg.geometry.neutral_leg_length_m - 0.35)
    zc = config.load_dict({"calibration": {"reference_lengths_m": ref.tolist()}})
    offsets = np.array([2e-4, -1e-4, 0.0, 5e-5, -3e-4, 1.2e-4])
    toy = ToyLegs(zc, np.zeros(6), np.zeros(6), seed=11)
    toy.reset(ref + offsets, np.zeros(6))  # the toy's "truth" sits where the sensor offset puts it
    est = SensorZeroEstimator(zc)
    for _ in range(1000):
        est.observe(toy.measure()[0])
    z = est.result()
    np.testing.assert_allclose(z.length_offsets_m, offsets, atol=8e-6)
    assert np.all(np.abs(z.length_offsets_m - offsets) < z.length_offsets_uncertainty_m + 1e-6)
    with pytest.raises(config.ConfigError, match="reference_lengths_m"):
        SensorZeroEstimator(cfg)


def test_schedule_faster_than_the_reference_limits_is_a_config_error() -> None:
    fast = config.load_dict({"calibration": {"move_time_s": 1.0}})  # 0.4 rad of yaw in 1 s: 0.8 rad/s peak
    with pytest.raises(config.ConfigError) as info:
        NullCalibrator(fast)
    assert info.value.key == "calibration.move_time_s"
    assert "control.limits.angular_velocity_radps" in str(info.value) and "yaw" in str(info.value)
