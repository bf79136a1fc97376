"""The plant's API: reset, converters, determinism, bad input, and every fault's effect."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl import config
from sim_backend.faults import Fault
from sim_backend.plant import HydraulicPlant

DT = 1e-3


@pytest.fixture(scope="module")
def cfg():
    return config.load()


def test_reset_default_is_settled_at_rest(cfg) -> None:
    plant = HydraulicPlant(cfg, seed=0)
    tr = plant.truth
    expect = cfg.geometry.neutral_leg_length_m + cfg.sim.settled_stroke_m
    assert np.allclose(tr.lengths_m, expect, atol=1e-9)
    assert np.all(tr.velocity == 0.0) and np.all(tr.spool == 0.0)
    # static equilibrium: net leg forces hold the weight (A·p = gravity force), no motion starts
    A = cfg.hydraulics.piston_area_m2
    assert np.allclose(tr.load_pressures_pa * A, plant.platform.gravity_forces(tr.pose), rtol=1e-9)
    plant.step(tr.valve_null_bias_ma, 0.01)
    assert np.max(np.abs(plant.truth.leg_velocities_mps)) < 1e-3


def test_null_bias_hidden_truth_seeded_or_given(cfg) -> None:
    rated = cfg.valve.rated_current_ma
    b1 = HydraulicPlant(cfg, seed=1).truth.valve_null_bias_ma
    b2 = HydraulicPlant(cfg, seed=2).truth.valve_null_bias_ma
    assert np.all(np.abs(b1) <= 0.02 * rated) and not np.allclose(b1, b2)
    given = [0.5, -0.4, 0.3, -0.2, 0.1, 0.0]
    plant = HydraulicPlant(config.load_dict({"sim": {"valve_null_bias_ma": given}}), seed=1)
    assert np.allclose(plant.truth.valve_null_bias_ma, given)
    # the bias is the current of zero flow: at 0 mA the leg drifts, at the bias it holds
    plant.reset(np.zeros(6))
    plant.step(np.zeros(6), 0.2)
    assert plant.truth.leg_velocities_mps[0] < -3e-3  # 0 mA is 0.5 mA below leg 0's null


def test_converters_quantise(cfg) -> None:
    plant = HydraulicPlant(config.load_dict({"sensors": {"length_noise_m": 0.0, "pressure_noise_pa": 0.0}}))
    plant.step(np.full(6, 1.2345), DT)
    lsb_dac = cfg.valve.rated_current_ma / 2 ** (cfg.sensors.dac_bits - 1)
    cmd = plant.truth.command_ma
    assert np.allclose(cmd / lsb_dac, np.round(cmd / lsb_dac), atol=1e-9)
    assert np.all(np.abs(cmd - 1.2345) <= lsb_dac / 2)
    m = plant.measure()
    s = cfg.sensors
    lsb_l = (s.length_max_m - s.length_min_m) / 2**s.length_adc_bits
    codes = (m.lengths_m - s.length_min_m) / lsb_l
    assert np.allclose(codes, np.round(codes), atol=1e-6)
    assert np.all(np.abs(m.lengths_m - plant.truth.lengths_m) <= lsb_l / 2 + 1e-12)
    lsb_p = 2 * s.pressure_full_scale_pa / 2**s.pressure_adc_bits
    assert np.all(np.abs(m.load_pressures_pa - plant.truth.load_pressures_pa) <= lsb_p / 2 + 1e-6)
    assert m.time_s == pytest.approx(DT)


def test_noise_and_offsets_appear_in_measurements() -> None:
    plant = HydraulicPlant(config.load_dict({"sim": {"length_offset_scatter_m": 1e-3}}), seed=3)
    samples = np.array([plant.measure().lengths_m.copy() for _ in range(400)])
    err = samples.mean(axis=0) - plant.truth.lengths_m
    assert np.max(np.abs(err)) > 2e-4                   # per-sensor offsets of ~1 mm
    assert np.all(samples.std(axis=0) > 1.5e-6)        # 3 µm noise, beyond the 12 µm LSB's rounding


def _trace(seed: int) -> np.ndarray:
    plant = HydraulicPlant(config.load(), seed=seed)
    out = []
    for k in range(300):
        m = plant.measure()
        plant.step(plant.truth.valve_null_bias_ma + 3.0 * math.sin(0.05 * k), DT)
        out.append(np.concatenate([m.lengths_m, m.load_pressures_pa]))
    return np.array(out)


def test_same_seed_same_trace() -> None:
    a, b, c = _trace(7), _trace(7), _trace(8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_bad_input_named(cfg) -> None:
    plant = HydraulicPlant(cfg)
    cur = np.zeros(6)
    cur[3] = np.nan
    with pytest.raises(ValueError, match=r"currents_ma\[3\] \(valve 3\)"):
        plant.step(cur, DT)
    with pytest.raises(ValueError, match="6 valve currents"):
        plant.step(np.zeros(5), DT)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step(np.zeros(6), -1e-3)
    with pytest.raises(ValueError, match="dt_s"):
        plant.step(np.zeros(6), float("inf"))
    with pytest.raises(ValueError, match="leg .* outside the stroke"):
        plant.reset([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="pose"):
        plant.reset([0.0, 0.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(TypeError, match="Fault"):
        plant.inject("supply_loss")
    assert plant.time_s == 0.0  # nothing advanced


def test_step_any_dt_advances_exactly(cfg) -> None:
    plant = HydraulicPlant(cfg)
    for dt in (1e-3, 3.3e-4, 0.0137, 0.0, 1e-13):
        plant.step(plant.truth.valve_null_bias_ma, dt)
    assert plant.time_s == pytest.approx(1e-3 + 3.3e-4 + 0.0137 + 1e-13)
    assert np.all(np.isfinite(plant.truth.pose))


# --- faults ------------------------------------------------------------------------------------

def _moving_plant(seed: int = 0) -> HydraulicPlant:
    plant = HydraulicPlant(config.load(), seed=seed)
    plant.reset(np.zeros(6))
    return plant


def _run(plant: HydraulicPlant, seconds: float, extra_ma: float = 0.0) -> list:
    out = []
    for _ in range(int(round(seconds / DT))):
        plant.step(plant.truth.valve_null_bias_ma + extra_ma, DT)
        out.append(plant.measure().copy())
    return out


def test_sensor_stuck_repeats_its_reading() -> None:
    plant = _moving_plant()
    plant.inject(Fault.sensor_stuck("length", 2))
    ms = _run(plant, 0.2, extra_ma=2.0)  # every leg extends ~6 mm
    stuck = np.array([m.lengths_m[2] for m in ms])
    other = np.array([m.lengths_m[1] for m in ms])
    assert np.all(stuck == stuck[0]) and other[-1] - other[0] > 3e-3
    plant.clear_faults()
    assert plant.measure().lengths_m[2] > stuck[0] + 3e-3


@pytest.mark.parametrize("channel,level", [("length", "zero"), ("length", "full"),
                                           ("pressure", "zero"), ("pressure", "full")])
def test_sensor_dropped_reads_an_end_of_range(channel: str, level: str, cfg) -> None:
    plant = _moving_plant()
    plant.inject(Fault.sensor_dropped(channel, 4, level))
    m = plant.measure()
    s = cfg.sensors
    if channel == "length":
        lo, hi, bits, value = s.length_min_m, s.length_max_m, s.length_adc_bits, m.lengths_m[4]
    else:
        lo, hi = -s.pressure_full_scale_pa, s.pressure_full_scale_pa
        bits, value = s.pressure_adc_bits, m.load_pressures_pa[4]
    expect = lo if level == "zero" else hi - (hi - lo) / 2**bits
    assert value == pytest.approx(expect)
    good = m.lengths_m[3] if channel == "length" else m.load_pressures_pa[3]
    assert lo < good < hi - (hi - lo) / 2**bits


def test_sensor_spiking_adds_spikes() -> None:
    plant = _moving_plant()
    plant.inject(Fault.sensor_spiking("pressure", 1, amplitude=5e6, probability=0.2))
    ms = _run(plant, 0.3)
    jumps = np.array([m.load_pressures_pa[1] for m in ms])
    n_spikes = int(np.sum(jumps > np.median(jumps) + 2.5e6))
    assert 30 < n_spikes < 100           # about 20 % of 300 samples
    assert np.sum(np.array([m.load_pressures_pa[0] for m in ms]) > np.median(jumps) + 2.5e6) == 0


def test_valve_stuck_open_runs_its_leg_away() -> None:
    plant = _moving_plant()
    plant.inject(Fault.valve_stuck_open(3, 0.5))
    _run(plant, 0.15)
    tr = plant.truth
    assert tr.spool[3] == 0.5 and abs(tr.spool[0]) < 0.05
    assert tr.leg_velocities_mps[3] > 0.1
    # ...until it ends on the cushion, stopped, not in a numerical explosion
    _run(plant, 1.5)
    tr = plant.truth
    lmax = config.load().geometry.length_max_m
    assert lmax < tr.lengths_m[3] < lmax + 0.01
    assert abs(tr.leg_velocities_mps[3]) < 0.01 and np.all(np.isfinite(tr.load_pressures_pa))


def test_supply_loss_lets_the_platform_sink_against_open_valves() -> None:
    plant = _moving_plant()
    _run(plant, 0.1, extra_ma=1.0)
    z_before = plant.truth.pose[2]
    assert plant.truth.velocity[2] > 0
    plant.inject(Fault.supply_loss(0.0))
    _run(plant, 0.3, extra_ma=1.0)  # valves still open to extend
    tr = plant.truth
    assert tr.supply_pressure_pa == 0.0
    assert tr.velocity[2] < -1e-3 and tr.pose[2] < z_before


def test_external_leak_sinks_its_leg() -> None:
    plant = _moving_plant()
    plant.inject(Fault.external_leak(4, 1e-11))
    _run(plant, 0.3)
    v = plant.truth.leg_velocities_mps
    assert v[4] < -0.01 and v[4] < 3 * np.min(np.delete(v, 4))


def test_payload_change_loads_the_legs(cfg) -> None:
    plant = _moving_plant()
    p0, z0 = plant.truth.load_pressures_pa, plant.truth.pose[2]
    plant.inject(Fault.payload_change(1.3))
    p = []
    for _ in range(500):
        plant.step(plant.truth.valve_null_bias_ma, DT)
        p.append(plant.truth.load_pressures_pa)
    ratio = np.mean(p[200:], axis=0) / p0
    assert np.all(ratio > 1.15) and np.all(ratio < 1.4)
    assert plant.truth.pose[2] < z0 - 1e-4   # the oil columns compress under the extra weight
    plant.clear_faults()
    assert plant.platform.params[1] == pytest.approx(cfg.platform.mass_kg * cfg.sim.payload_mass_factor)
