"""Closed-loop runs of a controller against the simulated plant, in-process, faster than real time.

This is an offline harness (``rtctl sim``), not the executive: it steps the plant of
:mod:`sim_backend.plant` at the controller period, one ``measure → update → step`` per cycle, the
way the 1 kHz loop does, and records the plant's true pose for the reports.

The controllers read the valve nulls from a calibration file, written either by the calibration
procedure run on a simulated rig of the same seed (:func:`calibrate_by_procedure`, the default of
``rtctl sim``) or, faster, from the plant's seeded null bias (:func:`write_truth_calibration`, what
the tests use); the summary says which.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from rtctl.calibration import Calibration, load_calibration, save_calibration
from rtctl.config import RigConfig
from rtctl.control import make_controller
from rtctl.control.limits import ReferenceSamples
from rtctl.model import Platform
from rtctl.trajectory import Reference
from sim_backend.plant import HydraulicPlant

__all__ = ["VARIANTS", "Trace", "variant_config", "write_truth_calibration", "calibrate_by_procedure",
           "run_closed_loop"]

# Controller variants of the experiments: (controller kind, control.pdgc options switched on).
# Explicit, so that "pdgc" is the paper's PDGC whatever the config switches on.
_PAPER = {"inverse_dynamics_feedforward": False, "payload_estimation": False, "friction_feedforward": False,
          "null_estimation": "off"}
VARIANTS: dict[str, tuple[str, dict[str, bool | str]]] = {
    "pdgc": ("pdgc", _PAPER),
    "pid": ("pid", {}),
    "pdgc_id": ("pdgc", {**_PAPER, "inverse_dynamics_feedforward": True}),
    "pdgc_payload": ("pdgc", {**_PAPER, "payload_estimation": True}),
    "pdgc_id_payload": ("pdgc", {**_PAPER, "inverse_dynamics_feedforward": True, "payload_estimation": True}),
    "pdgc_friction": ("pdgc", {**_PAPER, "friction_feedforward": True}),
    # every feed-forward beyond the paper (docs/tracking.md): what the shipped config sets
    "pdgc_ff": ("pdgc", {**_PAPER, "inverse_dynamics_feedforward": True, "payload_estimation": True,
                         "friction_feedforward": True}),
    # the controller as the config sets it
    "default": ("pdgc", {}),
}

CALIBRATION_NOTE = ("valve nulls read from a calibration file written from the simulated plant's "
                    "seeded null bias (plant.truth.valve_null_bias_ma), not from a calibration run")
CALIBRATION_RUN_NOTE = ("valve nulls (and PDGC's per-leg leakage) read from a calibration file written by "
                        "the calibration procedure (rtctl calibrate's session in the executive) run on a "
                        "plant of the same seed")


@dataclass
class Trace:
    """One closed-loop run: times (N,), reference and true pose (N, 6), currents (N, 6) mA."""

    name: str
    variant: str
    times_s: np.ndarray
    reference: np.ndarray
    pose: np.ndarray
    currents_ma: np.ndarray
    faults: list[str] = field(default_factory=list)

    @property
    def error(self) -> np.ndarray:
        """True pose minus reference (N, 6), m and rad."""
        return self.pose - self.reference


def variant_config(config: RigConfig, variant: str) -> tuple[str, RigConfig]:
    """(controller kind, config with the variant's PDGC options switched on)."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown controller variant {variant!r}; known: {', '.join(VARIANTS)}")
    kind, options = VARIANTS[variant]
    pdgc = dataclasses.replace(config.control.pdgc, **options)
    return kind, dataclasses.replace(config, control=dataclasses.replace(config.control, pdgc=pdgc))


def write_truth_calibration(plant: HydraulicPlant, config: RigConfig, path: Path) -> np.ndarray:
    """Write a calibration file holding the plant's true valve nulls; return them as read back."""
    null = np.array(plant.truth.valve_null_bias_ma, dtype=float)
    cal = Calibration(rig_id=config.rig_id, created_utc=_dt.datetime.now(_dt.timezone.utc),
                      valve_null_ma=null, valve_null_uncertainty_ma=np.zeros(6),
                      method="simulation truth: " + CALIBRATION_NOTE, backend="sim")
    save_calibration(cal, path)
    return load_calibration(path, config).valve_null_ma


def calibrate_by_procedure(config: RigConfig, seed: int, path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Run the valve-null calibration session on a simulated rig of ``seed``; write its file to
    ``path`` and return (nulls, per-leg leakage or None) as read back. A failed session raises
    CalibrationError."""
    import io

    from rtctl.calibration import CalibrationError
    from rtctl.calibration_run import calibrate_in_executive
    from rtctl.backends import SIMULATED, backend_class

    driver = backend_class(SIMULATED)(config, seed=seed)   # a simulated rig, whatever driver.backend says
    res = calibrate_in_executive(config, driver, backend=SIMULATED, log_stream=io.StringIO())
    if not res.ok or res.calibration is None:
        raise CalibrationError(path, "", f"the calibration run on the simulated rig failed: {res.reason}")
    save_calibration(res.calibration, path)
    cal = load_calibration(path, config)
    return cal.valve_null_ma, cal.leakage_m3_per_s_pa


def run_closed_loop(config: RigConfig, plant_config: RigConfig, variant: str, samples: ReferenceSamples,
                    valve_null_ma: np.ndarray, seed: int, name: str = "",
                    progress: Callable[[int], None] | None = None,
                    leakage_m3_per_s_pa: np.ndarray | None = None) -> Trace:
    """Run ``variant`` against a fresh plant (``plant_config``, ``seed``) through ``samples``.

    The plant starts at rest at the first reference pose, its pressures at static equilibrium;
    the controller uses ``config`` (nominal model) and never sees ``plant_config.sim``.
    """
    kind, cfg = variant_config(config, variant)
    plant = HydraulicPlant(plant_config, seed=seed)
    start = samples.pose[0]
    plant.reset(start)
    ctrl = make_controller(cfg, kind, platform=Platform(cfg), valve_null_ma=valve_null_ma,
                           leakage_m3_per_s_pa=leakage_m3_per_s_pa)
    ctrl.reset(pose_guess=start)
    n = samples.times_s.size
    period = float(samples.times_s[1] - samples.times_s[0])
    pose = np.zeros((n, 6))
    cur = np.zeros((n, 6))
    faults: list[str] = []
    fk_failures = 0
    ref = Reference()
    lo, hi = plant_config.geometry.length_min_m, plant_config.geometry.length_max_m
    end_stop = False
    for k in range(n):
        m = plant.measure()
        ref.pose, ref.velocity, ref.acceleration = samples.pose[k], samples.velocity[k], samples.acceleration[k]
        out = ctrl.update(float(samples.times_s[k]), m.lengths_m, ref, m.load_pressures_pa)
        if ctrl.terms.fk_status != 0:
            if fk_failures == 0:
                faults.append(f"t = {samples.times_s[k]:.3f} s: forward kinematics failed (status {ctrl.terms.fk_status})")
            fk_failures += 1
        cur[k] = out
        truth = plant.truth
        pose[k] = truth.pose
        if not end_stop and (np.any(truth.lengths_m < lo) or np.any(truth.lengths_m > hi)):
            end_stop = True
            faults.append(f"t = {samples.times_s[k]:.3f} s: a leg reached its end stop")
        try:
            plant.step(out, period)
        except FloatingPointError as exc:
            faults.append(f"t = {samples.times_s[k]:.3f} s: {exc}")
            pose[k + 1:] = np.nan
            break
        if progress is not None and k % 500 == 499:
            progress(500)
    if progress is not None:
        progress(n % 500)
    if fk_failures > 1:
        faults.append(f"forward kinematics failed in {fk_failures} cycles")
    return Trace(name, variant, samples.times_s, samples.pose, pose, cur, faults)
