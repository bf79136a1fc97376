"""The experiments of the paper's section 4, in simulation: step, sine, robustness, trajectory.

Each returns an :class:`ExperimentResult` with the summary (the content of ``summary.json``) and
the traces. One DOF at a time, from the neutral pose 0; each controller's runs one after another in
one session of the executive (:func:`rtctl.experiments.runner.run_session`, virtual time) on a plant
of the seed (so the same hidden null bias, friction and leakage scatter for every controller).

Steps are S-curve moves at the reference limits of ``control.limits`` (a 20 mm step takes about
90 ms at 10 m/s², a 2° step about 210 ms at 5 rad/s²): an ideal step would break the acceleration
limit every reference is checked against. The steady-state error is measured, as in the issue,
over 2–3 s after the step starts.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from rtctl.config import RigConfig
from rtctl.control.limits import sample_and_check
from rtctl.model import Platform
from rtctl.trajectory import AXES, SCurveMove, SineComponent, SumOfSines, Trajectory
from sim_backend.plant import HydraulicPlant

from . import metrics as mt
from .runner import (CALIBRATION_NOTE, CALIBRATION_RUN_NOTE, Trace, calibrate_by_procedure, run_session,
                     write_truth_calibration)

__all__ = ["ExperimentResult", "STEP_AMPLITUDES", "SINES", "ROBUST_PAYLOAD_FACTOR", "Experiment"]

STEP_AMPLITUDES = (0.02, 0.02, 0.02, math.radians(2.0), math.radians(2.0), math.radians(2.0))
# (amplitude in m or rad, frequency in Hz) per DOF, as in the paper's Fig. 7
SINES = ((0.01, 1.0), (0.01, 2.0), (0.01, 1.0), (math.radians(1.0), 1.0), (math.radians(1.0), 2.0),
         (math.radians(1.0), 1.0))
ROBUST_PAYLOAD_FACTOR = 1.12

#: How every run goes (the summaries' notes).
PATH_NOTE = ("every run through the executive in virtual time, one session per controller and plant "
             "(power-up, ENGAGE from park, then each reference after a 2 s hold at its start, as the setpoint "
             "source, through the motion generator, limiters and supervisor); tracking error (rtctl.tracking, "
             "docs/tracking.md): the plant's true pose minus the source's target")

STEP_AT_S = 0.5        # hold before the step
SINE_RAMP_S = 0.5      # raised-cosine fade-in of the sines
SINE_SETTLE_S = 0.5    # after the ramp, before the analysis window


@dataclass
class ExperimentResult:
    name: str
    summary: dict
    traces: list[Trace] = field(default_factory=list)


class Experiment:
    """Runs the experiments for a set of controller variants on one seed.

    ``hold_s``: time after each step start (the window is [2, 3) s after it, clipped to the run);
    ``sine_window_s``: length of the sine analysis window; ``dofs``: which DOFs to run;
    ``calibration``: "run" (the calibration procedure on a plant of the seed writes the nulls'
    file) or "truth" (the file is written from the plant's seeded null bias).
    """

    def __init__(self, config: RigConfig, variants: Sequence[str], seed: int = 0, *,
                 calibration_path: Path, hold_s: float = 3.0, sine_window_s: float = 2.0,
                 dofs: Sequence[int] = range(6), ss_window_s: tuple[float, float] = (2.0, 3.0),
                 progress: Callable[[int], None] | None = None, calibration: str = "truth") -> None:
        self.config = config
        self.variants = list(variants)
        self.seed = int(seed)
        self.hold_s = hold_s
        self.sine_window_s = sine_window_s
        self.dofs = list(dofs)
        self.ss_window_s = ss_window_s
        self.progress = progress
        self.platform = Platform(config)
        self.period_s = config.executive.period_s
        self.leakage_m3_per_s_pa = None
        if calibration == "run":
            self.valve_null_ma, self.leakage_m3_per_s_pa = calibrate_by_procedure(config, self.seed, calibration_path)
            self.calibration_note = CALIBRATION_RUN_NOTE
        elif calibration == "truth":
            self.valve_null_ma = write_truth_calibration(HydraulicPlant(config, seed=self.seed), config,
                                                         calibration_path)
            self.calibration_note = CALIBRATION_NOTE
        else:
            raise ValueError(f"calibration must be 'run' or 'truth', got {calibration!r}")

    # --- planning (also used to size the progress bar) -----------------------------------------
    def step_trajectory(self, dof: int) -> Trajectory:
        end = np.zeros(6)
        end[dof] = STEP_AMPLITUDES[dof]
        lim = self.config.control.limits
        return SCurveMove(None, end, STEP_AT_S, max_velocity=(lim.linear_velocity_mps, lim.angular_velocity_radps),
                          max_acceleration=(lim.linear_acceleration_mps2, lim.angular_acceleration_radps2),
                          hold_after_s=self.hold_s)

    def step_duration_s(self) -> float:
        return STEP_AT_S + self.hold_s

    def sine_trajectory(self, dof: int) -> SumOfSines:
        amp, f = SINES[dof]
        return SumOfSines([SineComponent(dof, amp, f)], self.sine_duration_s(), ramp_s=SINE_RAMP_S)

    def sine_duration_s(self) -> float:
        return SINE_RAMP_S + SINE_SETTLE_S + self.sine_window_s

    def cycles(self, name: str) -> int:
        """Controller cycles the experiment ``name`` will run (for the progress bar)."""
        per = {"step": self.step_duration_s(), "sine": self.sine_duration_s(),
               "robustness": 2 * self.sine_duration_s() + self.step_duration_s()}[name]
        return int(round(per / self.period_s + 1)) * len(self.dofs) * len(self.variants)

    def _run(self, traj: Trajectory, variant: str, name: str, plant_config: RigConfig | None = None) -> Trace:
        return self._run_many([(traj, name)], variant, plant_config)[0]

    def _run_many(self, items: Sequence[tuple[Trajectory, str]], variant: str,
                  plant_config: RigConfig | None = None, source_derivatives: bool = False) -> list[Trace]:
        """The trajectories one after another in one session of the executive (:func:`run_session`)."""
        runs = [(name, sample_and_check(traj, self.platform, self.config.geometry, self.config.control.limits,
                                        self.period_s)) for traj, name in items]
        return run_session(self.config, plant_config or self.config, variant, runs, self.valve_null_ma, self.seed,
                           self.progress, self.leakage_m3_per_s_pa, source_derivatives)

    def _notes(self) -> list[str]:
        return [self.calibration_note, PATH_NOTE]

    def _summary(self, name: str, per_variant: dict[str, dict]) -> dict:
        return {"experiment": name, "seed": self.seed, "period_s": self.period_s, "notes": self._notes(),
                "controllers": per_variant}

    # --- the experiments ----------------------------------------------------------------------
    def _steps(self, variant: str, plant_config: RigConfig | None, tag: str) -> tuple[dict, list[Trace]]:
        sse = np.full(6, np.nan)
        rms = np.full(6, np.nan)
        mx = np.full(6, np.nan)
        traces, faults = [], []
        t0, t1 = (STEP_AT_S + w for w in self.ss_window_s)
        runs = self._run_many([(self.step_trajectory(d), f"{tag}{AXES[d]}") for d in self.dofs], variant, plant_config)
        for d, tr in zip(self.dofs, runs):
            traces.append(tr)
            faults += [f"{tr.name}: {f}" for f in tr.faults]
            sse[d] = mt.steady_state_error(tr.times_s, tr.error, t0, t1)[d]
            r, m = mt.tracking(tr.times_s, tr.error, t0, t1)
            rms[d], mx[d] = r[d], m[d]
        return {"steady_state_error": mt.keyed(sse), "tracking": {"rms": mt.keyed(rms), "max": mt.keyed(mx)},
                "faults": faults}, traces

    def _sines(self, variant: str, plant_config: RigConfig | None, tag: str) -> tuple[dict, list[Trace]]:
        rms, mx, db, ph = (np.full(6, np.nan) for _ in range(4))
        traces, faults = [], []
        t1 = self.sine_duration_s()
        t0 = t1 - self.sine_window_s
        runs = self._run_many([(self.sine_trajectory(d), f"{tag}{AXES[d]}") for d in self.dofs], variant, plant_config)
        for d, tr in zip(self.dofs, runs):
            traces.append(tr)
            faults += [f"{tr.name}: {f}" for f in tr.faults]
            r, m = mt.tracking(tr.times_s, tr.error, t0, t1)
            rms[d], mx[d] = r[d], m[d]
            db[d], ph[d] = mt.sine_response(tr.times_s, tr.reference[:, d], tr.pose[:, d], SINES[d][1], t0, t1)
        return {"steady_state_error": None,
                "tracking": {"rms": mt.keyed(rms), "max": mt.keyed(mx), "amplitude_db": mt.keyed(db),
                             "phase_rad": mt.keyed(ph)},
                "faults": faults}, traces

    def _each_variant(self, name: str, runs: Callable[[str, RigConfig | None, str], tuple[dict, list[Trace]]]
                      ) -> ExperimentResult:
        out, traces = {}, []
        for v in self.variants:
            out[v], tr = runs(v, None, f"{name} ")
            traces += tr
        return ExperimentResult(name, self._summary(name, out), traces)

    def step(self) -> ExperimentResult:
        return self._each_variant("step", self._steps)

    def sine(self) -> ExperimentResult:
        return self._each_variant("sine", self._sines)

    def robustness(self, factor: float = ROBUST_PAYLOAD_FACTOR) -> ExperimentResult:
        """Sines at 100 % and ``factor`` of the nominal payload (the controller keeps the nominal
        model), and the steps at ``factor`` for the steady-state error."""
        heavy = dataclasses.replace(self.config, sim=dataclasses.replace(self.config.sim, payload_mass_factor=factor))
        out, traces = {}, []
        for v in self.variants:
            nominal, tr_n = self._sines(v, None, "sine 100% ")
            loaded, tr_h = self._sines(v, heavy, f"sine {factor:.0%} ")
            steps, tr_s = self._steps(v, heavy, f"step {factor:.0%} ")
            traces += tr_n + tr_h + tr_s
            ddb = {k: _diff(loaded["tracking"]["amplitude_db"][k], nominal["tracking"]["amplitude_db"][k])
                   for k in mt.axis_keys()}
            dph = {k: _diff(loaded["tracking"]["phase_rad"][k], nominal["tracking"]["phase_rad"][k])
                   for k in mt.axis_keys()}
            out[v] = {"steady_state_error": steps["steady_state_error"], "tracking": nominal["tracking"],
                      "robustness": {"payload_factor": factor, "tracking_loaded": loaded["tracking"],
                                     "amplitude_change_db": ddb, "phase_change_rad": dph},
                      "faults": nominal["faults"] + loaded["faults"] + steps["faults"]}
        summary = self._summary("robustness", out)
        summary["notes"].append(f"steady_state_error: the steps at {factor:.0%} payload; tracking: the sines at "
                                f"100 %; robustness: the sines at {factor:.0%} and the change against 100 %")
        return ExperimentResult("robustness", summary, traces)

    def trajectory(self, traj: Trajectory, source: str) -> ExperimentResult:
        out, traces = {}, []
        for v in self.variants:
            tr = self._run(traj, v, f"trajectory {Path(source).name}")
            traces.append(tr)
            d = tr.tracking()
            out[v] = {"steady_state_error": None, "tracking": dict(d["target"]), "tracking_definition": d,
                      "faults": list(tr.faults)}
        summary = self._summary("trajectory", out)
        summary["source"] = str(source)
        return ExperimentResult("trajectory", summary, traces)


    def motion(self, shapes: Sequence[str] = ("sines", "moves", "chirp"), seeds: Sequence[int] = (1, 2, 3),
               speed: float = 1.0, duration_s: float = 12.0, f_max_hz: float = 1.5) -> ExperimentResult:
        """The generated multi-axis test motions (:mod:`rtctl.experiments.motions`): rms and max of
        |true pose − reference| per DOF over each whole run, and the worst over all of them."""
        from .motions import make_motion

        out, traces = {}, []
        for v in self.variants:
            runs, faults = {}, []
            worst_rms, worst_max = np.zeros(6), np.zeros(6)
            names = [f"{shape} seed {seed}" for shape in shapes for seed in seeds]
            done = self._run_many([(make_motion(shape, seed, duration_s=duration_s, f_max_hz=f_max_hz, speed=speed),
                                    f"motion {shape} seed {seed}") for shape in shapes for seed in seeds], v)
            for name, tr in zip(names, done):
                traces.append(tr)
                faults += [f"{name}: {f}" for f in tr.faults]
                d = tr.tracking()
                r, m = (np.array([np.nan if x is None else x for x in d["target"][k].values()])
                        for k in ("rms", "max"))
                worst_rms, worst_max = np.maximum(worst_rms, r), np.maximum(worst_max, m)
                runs[name] = {"rms": d["target"]["rms"], "max": d["target"]["max"], "generator": d["generator"]}
            out[v] = {"steady_state_error": None, "tracking": {"rms": mt.keyed(worst_rms), "max": mt.keyed(worst_max)},
                      "runs": runs, "faults": faults}
        summary = self._summary("motion", out)
        summary["notes"].append(f"tracking: the worst rms and max over {len(shapes) * len(seeds)} motions "
                                f"({', '.join(shapes)}; seeds {', '.join(map(str, seeds))}; speed {speed:g}, "
                                f"to {f_max_hz:g} Hz)")
        return ExperimentResult("motion", summary, traces)

    def sweep(self, frequencies_hz: Sequence[float] | None = None, amplitude_fraction: float = 0.5
              ) -> ExperimentResult:
        """Frequency response per DOF: a sine at each frequency (the DOF's paper amplitude times
        ``amplitude_fraction``), amplitude (dB) and phase delay (rad) of the true pose against the
        reference, fitted over the analysis window."""
        from .motions import sweep_frequencies_hz

        freqs = list(frequencies_hz) if frequencies_hz is not None else list(sweep_frequencies_hz())
        out, traces = {}, []
        t1 = self.sine_duration_s()
        t0 = t1 - self.sine_window_s
        for v in self.variants:
            resp, faults = {}, []
            for d in self.dofs:
                db, ph = [], []
                done = self._run_many([(SumOfSines([SineComponent(d, SINES[d][0] * amplitude_fraction, f)], t1,
                                                   ramp_s=SINE_RAMP_S), f"sweep {AXES[d]} {f:g} Hz") for f in freqs], v)
                for f, tr in zip(freqs, done):
                    traces.append(tr)
                    faults += [f"{tr.name}: {x}" for x in tr.faults]
                    a, p = mt.sine_response(tr.times_s, tr.reference[:, d], tr.pose[:, d], f, t0, t1)
                    db.append(a)
                    ph.append(p)
                resp[mt.axis_keys()[d]] = {"amplitude_db": db, "phase_rad": ph, "peak_db": float(max(db))}
            out[v] = {"steady_state_error": None, "tracking": None, "sweep": resp, "faults": faults}
        summary = self._summary("sweep", out)
        summary["frequencies_hz"] = freqs
        return ExperimentResult("sweep", summary, traces)


    def decompose(self, seed: int = 1) -> ExperimentResult:
        """Where the motion error comes from: the paper's PDGC on the 2 Hz sway sine and on one
        generated multi-axis motion, with one effect of the simulated rig idealised at a time (the
        controller keeps the nominal model), then with each feed-forward term added. Rows: 2 Hz sway
        amplitude (dB) and phase delay (rad), the motion's worst rms and max over the linear DOFs."""
        from .motions import make_motion

        ideal = DECOMPOSITION_PLANTS
        out, traces = {}, []
        sway = SumOfSines([SineComponent(1, SINES[1][0], SINES[1][1])], self.sine_duration_s(), ramp_s=SINE_RAMP_S)
        motion = make_motion("sines", seed)
        t1 = self.sine_duration_s()
        cases = [(name, "pdgc", over, False) for name, over in ideal.items()] + \
                [(f"controller: {v}", v, {}, False) for v in DECOMPOSITION_VARIANTS] + \
                [(IDEAL_DERIVATIVES_CASE, DECOMPOSITION_VARIANTS[-1], {}, True)]
        for name, variant, over, derivs in cases:
            plant = _merged(self.config, over) if over else None
            tr_s, tr_m = self._run_many([(sway, f"decompose sway {name}"), (motion, f"decompose motion {name}")],
                                        variant, plant, derivs)
            db, ph = mt.sine_response(tr_s.times_s, tr_s.reference[:, 1], tr_s.pose[:, 1], SINES[1][1],
                                      t1 - self.sine_window_s, t1)
            r, m = mt.tracking(tr_m.times_s, tr_m.error, 0.0, tr_m.times_s[-1] + 1.0)
            traces += [tr_s, tr_m]
            out[name] = {"variant": variant, "plant": over, "sway_2hz_db": db, "sway_2hz_phase_rad": ph,
                         "motion_rms_m": float(np.max(r[:3])), "motion_max_m": float(np.max(m[:3])),
                         "motion_rms_rad": float(np.max(r[3:])), "motion_max_rad": float(np.max(m[3:])),
                         "faults": tr_s.faults + tr_m.faults}
        summary = {"experiment": "decompose", "seed": self.seed, "period_s": self.period_s,
                   "notes": self._notes() + [f"motion: sines seed {seed}"], "cases": out}
        return ExperimentResult("decompose", summary, traces)


#: The simulated rig with one effect idealised (plant config overrides; the sub-step shrinks where
#: the idealised part is stiffer, to keep RK4 stable).
DECOMPOSITION_PLANTS: dict[str, dict] = {
    "as simulated": {},
    "valve 10x faster (1.2 kHz)": {"valve": {"natural_frequency_hz": 1200.0}, "sim": {"substep_s": 5e-5}},
    "oil 10x stiffer": {"hydraulics": {"bulk_modulus_pa": 8.0e9}, "sim": {"substep_s": 1e-4}},
    "no Coulomb/static friction": {"hydraulics": {"coulomb_friction_n": 0.0, "breakaway_friction_n": 0.0}},
    "no friction at all": {"hydraulics": {"coulomb_friction_n": 0.0, "breakaway_friction_n": 0.0,
                                          "viscous_friction_ns_per_m": 0.0}},
    "no quantisation, no noise": {"sensors": {"length_adc_bits": 24, "pressure_adc_bits": 24, "dac_bits": 24,
                                              "length_noise_m": 0.0, "pressure_noise_pa": 0.0}},
    "no leakage scatter": {"sim": {"leakage_scatter": 0.0, "friction_scatter": 0.0}},
}
DECOMPOSITION_VARIANTS = ("pdgc_id", "pdgc_friction", "pdgc_ff")
#: The decomposition's one case off the product's path: pdgc_ff fed the reference's own velocity and
#: acceleration instead of the pose limiter's (the executive's ``source_derivatives`` option): what
#: the limiter's differencing of the generated pose costs.
IDEAL_DERIVATIVES_CASE = "controller: pdgc_ff, the reference's own derivatives (not the product's path)"


def _merged(config: RigConfig, over: dict) -> RigConfig:
    """``config`` with the sections of ``over`` replaced field by field."""
    changes = {}
    for section, fields in over.items():
        changes[section] = dataclasses.replace(getattr(config, section), **fields)
    return dataclasses.replace(config, **changes)


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b
