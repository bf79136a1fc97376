"""The ``plant`` target of ``rtctl bench``: the simulated plant's speed and its oil-column resonance.

:func:`run` returns a plain dict (JSON-ready):

- ``real_time_factor``: simulated seconds per wall second of a ``seconds``-long run driven by a
  1 kHz controller-rate ``step()`` followed by ``measure()`` (what the simulated driver does each
  cycle), commands precomputed; ``real_time_factor_step_only`` counts the ``step()`` calls alone,
  ``real_time_factor_median`` is 1 ms over the median step + measure and ``real_time_factor_cpu``
  simulated seconds per CPU second of the benchmarking thread (both robust to other load on the
  shared machine, which the wall figures are not); ``step_us`` / ``measure_us``: median and p99 of each call.
- ``natural_frequencies``: the oil-column formula (eigenvalues of M*⁻¹·Jᵀ·K_h·J, K_h = 4EA²/V_t)
  against the plant's own linearised equations, and the heave mode measured from a free
  response, at pose 0 with Coulomb and breakaway friction off (they overdamp small motions).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rtctl import config as rig_config

from . import analysis as an
from .plant import HydraulicPlant

__all__ = ["run", "format_report"]


def _speed(cfg, seconds: float, seed: int) -> dict:
    plant = HydraulicPlant(cfg, seed=seed)
    plant.reset(np.zeros(6))
    bias = plant.truth.valve_null_bias_ma
    n = int(round(seconds * 1000))
    t = np.arange(n) * 1e-3
    # a 1 Hz, 3 mA sine on every valve about its null: the platform heaves a few cm
    commands = bias[None, :] + 3.0 * np.sin(2 * math.pi * t)[:, None]
    plant.step(commands[0], 1e-3)  # compiled code loaded, caches warm
    plant.measure()
    plant.reset(np.zeros(6))
    step_s = np.empty(n)
    meas_s = np.empty(n)
    clock = time.perf_counter
    cpu_start = time.thread_time()
    t_start = clock()
    for k in range(n):
        t0 = clock()
        plant.step(commands[k], 1e-3)
        t1 = clock()
        plant.measure()
        step_s[k] = t1 - t0
        meas_s[k] = clock() - t1
    wall = clock() - t_start
    cpu = time.thread_time() - cpu_start
    return {
        "simulated_s": seconds,
        "wall_s": wall,
        "real_time_factor": seconds / wall,
        "real_time_factor_step_only": seconds / float(np.sum(step_s)),
        # from the medians: what a quiet machine gives (the wall figures include other load)
        "real_time_factor_median": 1e-3 / float(np.median(step_s) + np.median(meas_s)),
        "real_time_factor_cpu": seconds / cpu,   # per CPU second of this thread (load-independent)
        "step_us": {"median": float(np.median(step_s) * 1e6), "p99": float(np.percentile(step_s, 99) * 1e6)},
        "measure_us": {"median": float(np.median(meas_s) * 1e6), "p99": float(np.percentile(meas_s, 99) * 1e6)},
        "substeps_per_ms": math.ceil(1e-3 / cfg.sim.substep_s - 1e-9),
        "final_heave_m": float(plant.truth.pose[2]),
    }


def _frequencies(cfg, seed: int) -> dict:
    hyd = dataclasses.replace(cfg.hydraulics, coulomb_friction_n=0.0, breakaway_friction_n=0.0)
    cfg_nf = dataclasses.replace(cfg, hydraulics=hyd, sim=dataclasses.replace(cfg.sim, friction_scatter=0.0))
    plant = HydraulicPlant(cfg_nf, seed=seed)
    plant.reset(np.zeros(6))
    f_formula, modes = an.oil_column_frequencies_hz(plant)
    f_lin = an.mechanical_frequencies_hz(an.linearised_modes(plant), max_hz=60.0)
    heave = int(np.argmax(np.abs(modes[2])))
    bias = plant.truth.valve_null_bias_ma
    t, vz = [], []
    for k in range(1000):
        plant.step(bias + (3.0 if k < 10 else 0.0), 1e-3)
        tr = plant.truth
        t.append(tr.time_s)
        vz.append(tr.velocity[2])
    f_heave = an.oscillation_frequency_hz(np.array(t[20:]), np.array(vz[20:]))
    return {
        "formula_hz": [float(f) for f in f_formula],
        "linearised_hz": [float(f) for f in f_lin],
        "heave_formula_hz": float(f_formula[heave]),
        "heave_free_response_hz": f_heave,
        "max_relative_difference": float(np.max(np.abs(f_lin / f_formula - 1.0))) if f_lin.shape == f_formula.shape else None,
    }


def run(cfg=None, seconds: float = 10.0, seed: int = 0) -> dict:
    """Benchmark the plant of ``cfg`` (default: the built-in rig); see the module docstring."""
    base = rig_config.load() if cfg is None else cfg
    return {"target": "plant", "speed": _speed(base, seconds, seed), "natural_frequencies": _frequencies(base, seed)}


def format_report(result: dict) -> str:
    """A human-readable table of :func:`run`'s result."""
    s, f = result["speed"], result["natural_frequencies"]
    lines = [
        f"simulated plant: {s['simulated_s']:.0f} s at 1 kHz, {s['substeps_per_ms']} RK4 sub-steps per step",
        f"  real-time factor (step + measure)  {s['real_time_factor']:8.1f}",
        f"  real-time factor (step only)       {s['real_time_factor_step_only']:8.1f}",
        f"  real-time factor (from medians)    {s['real_time_factor_median']:8.1f}",
        f"  real-time factor (per CPU second)  {s['real_time_factor_cpu']:8.1f}",
        f"  step()     median {s['step_us']['median']:6.1f} us   p99 {s['step_us']['p99']:6.1f} us",
        f"  measure()  median {s['measure_us']['median']:6.1f} us   p99 {s['measure_us']['p99']:6.1f} us",
        "oil-column natural frequencies at pose 0 (Coulomb/breakaway friction off), Hz:",
        "  formula eig(M*^-1 J^T K_h J):  " + "  ".join(f"{x:6.2f}" for x in f["formula_hz"]),
        "  plant linearised:              " + "  ".join(f"{x:6.2f}" for x in f["linearised_hz"]),
        f"  heave: formula {f['heave_formula_hz']:.2f} Hz, free response {f['heave_free_response_hz']:.2f} Hz",
    ]
    return "\n".join(lines)
