"""Closed-loop runs of the experiments (``rtctl sim``) on the product's own path, in virtual time.

Each run is a session of the executive (:class:`rtctl.executive.loop.Executive`) over the in-process
simulated plant (:class:`sim_backend.driver.SimDriver`, each read advancing the plant one period),
its ``step()`` driven on a virtual clock as the tests drive it: power-up, ENGAGE from the park
position, then the experiment's reference as a sampled setpoint source through the shipped motion
generator, pose and leg limiters and supervisor, the controller's own fast path; the plant's true
pose is recorded every cycle for the reports. The tracking error is :mod:`rtctl.tracking`'s.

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
from typing import Callable, Sequence

import numpy as np

from rtctl.calibration import Calibration, load_calibration, save_calibration
from rtctl.config import RigConfig
from rtctl.control import make_controller
from rtctl.control.limits import ReferenceSamples
from rtctl.model import Platform
from rtctl import tracking
from sim_backend.plant import HydraulicPlant

__all__ = ["VARIANTS", "Trace", "variant_config", "write_truth_calibration", "calibrate_by_procedure",
           "run_closed_loop", "run_session", "VirtualSession", "HOLD_S"]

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
    """One closed-loop run, on the setpoint source's time (0: ENGAGED began, the source's first
    sample): times (N,); the source's target (``reference``), the executive's reference (the motion
    generator's output after the pose limiter, ``generator``), the plant's true pose and the FK of
    the measured legs (N, 6; m, rad); the valve currents (N, 6; mA)."""

    name: str
    variant: str
    times_s: np.ndarray
    reference: np.ndarray
    pose: np.ndarray
    currents_ma: np.ndarray
    faults: list[str] = field(default_factory=list)
    generator: np.ndarray | None = None
    pose_fk: np.ndarray | None = None

    @property
    def error(self) -> np.ndarray:
        """True pose minus the source's target (N, 6), m and rad (:mod:`rtctl.tracking`)."""
        return self.pose - self.reference

    def tracking(self, t0_s: float = 0.0, t1_s: float = float("inf")) -> dict:
        """:func:`rtctl.tracking.summarize` of this run over reference times [t0_s, t1_s) (default:
        all of it; the reference starts :data:`HOLD_S` into ENGAGED, after the definition's
        left-out start)."""
        return tracking.summarize(self.pose, self.reference, self.generator, tracking.source_window(
            self.times_s, t0_s, t1_s), tracking.BASIS_TRUE)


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


#: Virtual seconds a run may take to reach IDLE settled after power-up, and then ENGAGED.
_POWER_UP_S, _ENGAGE_S = 10.0, 20.0
#: After ENGAGED the source holds the reference's first pose this long before the reference starts,
#: as a host waits for ENGAGED and then starts: the payload estimate (control.pdgc.payload_estimation,
#: averaged in over τ = 1 s from the nominal mass) has taken the payload in by then (s). The trace
#: starts after it.
HOLD_S = 2.0


class VirtualSession:
    """The executive over an in-process plant, stepped in virtual time (one period per
    :meth:`step`, no sleeping): what every ``rtctl sim`` experiment runs on. ``config`` is the
    executive's and the controller's; the plant was built from its own config (its ``sim`` section)."""

    def __init__(self, config: RigConfig, plant: HydraulicPlant, controller, source, name: str = "",
                 **executive_options) -> None:
        import io
        import tempfile

        from rtctl.executive.loop import Executive
        from sim_backend.driver import SimDriver

        self.plant = plant
        self.period_s = config.executive.period_s
        self._bb = tempfile.TemporaryDirectory(prefix="rtctl-sim-")
        self.ex = Executive(config, SimDriver(config, plant), controller, Platform(config), source=source,
                            log_stream=io.StringIO(), blackbox_dir=self._bb.name, **executive_options)
        self.k = 0

    def step(self) -> None:
        self.ex.step(self.k * self.period_s)
        self.k += 1

    def run_until(self, done: Callable[[], bool], limit_s: float) -> bool:
        """Step until ``done()`` (True), a fault or ``limit_s`` of virtual time (False)."""
        from rtctl.executive.states import State

        end = self.k + int(round(limit_s / self.period_s))
        while not done() and self.k < end and self.ex.state is not State.FAULT:
            self.step()
        return done()

    def engage(self, hold_s: float = 0.0) -> str:
        """Power up, ENGAGE from park and run the source's first ``hold_s`` (s): "" once done, else
        why not."""
        from rtctl.executive.states import State

        ex = self.ex
        ex.start()
        ok = self.run_until(lambda: ex.state is State.IDLE and ex.settled, _POWER_UP_S)
        if ok:
            ex.request("engage")
            ok = self.run_until(lambda: ex.state is State.ENGAGED, _ENGAGE_S)
        if ok and hold_s > 0.0:
            ok = self.run_until(lambda: self.source_time_s >= hold_s - 0.5 * self.period_s, hold_s + 1.0)
        return "" if ok else f"the simulated rig did not engage: {ex.state.name} {ex.fault_cause}".rstrip()

    @property
    def source_time_s(self) -> float:
        """The setpoint source's time (s since ENGAGED began)."""
        return self.ex.t_s - self.ex._source_t0

    @property
    def engaged(self) -> bool:
        from rtctl.executive.states import State

        return self.ex.state is State.ENGAGED

    def faults(self) -> list[str]:
        return [f"executive fault at {t:.3f} s {f}: {c}" for t, f, c in self.ex.fault_log]

    def close(self) -> None:
        self.ex.shutdown()
        self._bb.cleanup()


def run_closed_loop(config: RigConfig, plant_config: RigConfig, variant: str, samples: ReferenceSamples,
                    valve_null_ma: np.ndarray, seed: int, name: str = "",
                    progress: Callable[[int], None] | None = None,
                    leakage_m3_per_s_pa: np.ndarray | None = None) -> Trace:
    """:func:`run_session` of one reference."""
    return run_session(config, plant_config, variant, [(name, samples)], valve_null_ma, seed, progress,
                       leakage_m3_per_s_pa)[0]


def run_session(config: RigConfig, plant_config: RigConfig, variant: str,
                runs: Sequence[tuple[str, ReferenceSamples]], valve_null_ma: np.ndarray, seed: int,
                progress: Callable[[int], None] | None = None,
                leakage_m3_per_s_pa: np.ndarray | None = None, source_derivatives: bool = False) -> list[Trace]:
    """Run ``variant`` through each reference of ``runs`` (name, samples), one after another in one
    session of the executive over a fresh plant (``plant_config``, ``seed``), in virtual time
    (:class:`VirtualSession`), as a host runs motions one after another in one session.

    The plant starts parked (at rest at its settled pose); the executive (``config`` with the
    variant's options: nominal model, the controller never sees ``plant_config.sim``) powers up and
    engages to the neutral pose. Its setpoint source then holds each reference's first pose for
    :data:`HOLD_S` (the generator takes the platform there from where the last one ended) and plays
    the reference, one sample per ``step()``. Each trace holds its reference's cycles, on the
    reference's own time; a fault ends the session, its traces NaN from there, and is named in the
    ``faults`` of the trace it happened in and of every later one.

    ``source_derivatives``: NOT the product's path (``rtctl sim decompose`` only): the controller is
    fed the references' own velocity and acceleration instead of the pose limiter's
    (:class:`rtctl.executive.loop.Executive`'s option of that name).
    """
    from rtctl.executive.setpoints import SampledSource

    kind, cfg = variant_config(config, variant)
    plant = HydraulicPlant(plant_config, seed=seed)
    plant.reset()
    ctrl = make_controller(cfg, kind, platform=Platform(cfg), valve_null_ma=valve_null_ma,
                           leakage_m3_per_s_pa=leakage_m3_per_s_pa)
    period = cfg.executive.period_s
    hold = int(round(HOLD_S / period))
    parts, segs, off = [], [], 0
    for _, smp in runs:
        parts.append([np.repeat(a[:1] * (0.0 if i else 1.0), hold, axis=0)   # held at rest at the start
                      for i, a in enumerate((smp.pose, smp.velocity, smp.acceleration))])
        parts.append([smp.pose, smp.velocity, smp.acceleration])
        segs.append((off + hold, smp.times_s.size))
        off += hold + smp.times_s.size
    played = ReferenceSamples(np.arange(off) * period, *(np.concatenate([q[i] for q in parts]) for i in range(3)))
    arrays = [[np.full((n, 6), np.nan) for _ in range(5)] for _, n in segs]   # pose, fk, target, gen, currents
    faults: list[list[str]] = [[] for _ in runs]
    lo, hi = plant_config.geometry.length_min_m, plant_config.geometry.length_max_m
    rig = VirtualSession(cfg, plant, ctrl, SampledSource(played, period, runs[0][0]),
                         source_derivatives=source_derivatives)
    ex = rig.ex
    i, end_stop, seen, done = 0, False, 0, 0
    try:
        why = rig.engage()
        if why:
            faults[0].append(why)
        while not why:
            rig.step()
            k = int(round(rig.source_time_s / period))
            while i < len(segs) - 1 and k >= segs[i][0] + segs[i][1]:
                i, end_stop = i + 1, False
            if len(ex.fault_log) > seen:
                faults[i] += [f"executive fault at {t:.3f} s {f}: {c}" for t, f, c in ex.fault_log[seen:]]
                seen = len(ex.fault_log)
            j = k - segs[i][0]
            if not rig.engaged:
                faults[i].append(f"t = {j * period:.3f} s: left ENGAGED for {ex.state.name}")
                break
            if 0 <= j < segs[i][1]:
                pose, pose_fk, target, gen, cur = arrays[i]
                pose[j] = plant.true_pose()
                pose_fk[j] = ex.pose
                target[j] = ex._raw_target
                gen[j] = ex.reference.pose
                cur[j] = ex.currents_ma
                if not end_stop:
                    legs, _ = plant.true_legs()
                    if np.any(legs < lo) or np.any(legs > hi):
                        end_stop = True
                        faults[i].append(f"t = {j * period:.3f} s: a leg reached its end stop")
                done += 1
                if progress is not None and done % 500 == 0:
                    progress(500)
            if k >= off - 1:
                break
        if progress is not None:
            progress(done % 500)
    finally:
        rig.close()
    for m in range(i + 1, len(runs)):
        if faults[i]:
            faults[m].append(f"not run: the session ended in {runs[i][0]}: {faults[i][-1]}")
    return [Trace(name, variant, smp.times_s.copy(), a[2], a[0], a[4], f, a[3], a[1])
            for (name, smp), a, f in zip(runs, arrays, faults)]
