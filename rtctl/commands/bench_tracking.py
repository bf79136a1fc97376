"""``rtctl bench tracking``: tracking on the product's path, in virtual time, in real time on the
embedded rig and over the emulated bridges, on generated motions (issue 23).

Every run is the shipped executive as ``rtctl run`` builds it (:func:`rtctl.build.build_executive`:
the motion generator, the limiters, the supervisor, the calibrated valve nulls), engaged, playing
one motion of :mod:`rtctl.experiments.motions`, parked:

- ``virtual``: the embedded simulated rig, ``step()`` driven on a virtual clock (as the tests do);
- ``realtime``: the embedded rig in real time (``Executive.run``: SCHED_FIFO, the period timer);
- ``can``, ``serial``: ``rtctl bridge-sim`` in its own process (its plant's true pose recorded every
  millisecond on CLOCK_MONOTONIC, ``--truth``), the executive in this one through the real
  python-can / pyserial stacks, on a private multicast port or pty.

The error is the one of :mod:`rtctl.tracking` (docs/tracking.md, "The tracking error"): the plant's
true pose against the generator's output (the reference the controller is fed) and against the
source's target, while ENGAGED, its first ``rtctl.tracking.LEAVE_OUT_S`` left out. Bounds: issue 23's (RMS ≤ 0.5 mm
and 0.02° on every axis, max ≤ 1.5 mm and 0.06°).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BOUNDS", "SKIP_S", "WHERE", "TrackingRun", "run_embedded", "run_bridge", "errors", "misses",
           "register_bench"]

#: RMS and max bounds, per linear (m) and angular (rad) axis.
BOUNDS = {"rms_m": 0.5e-3, "rms_rad": math.radians(0.02), "max_m": 1.5e-3, "max_rad": math.radians(0.06)}
#: Seconds after ENGAGED began that the errors leave out.
SKIP_S = 0.5   # the payload figure's instant after ENGAGED (the errors' window: rtctl.tracking)
WHERE = ("virtual", "realtime", "can", "serial")
AXES = ("surge", "sway", "heave", "roll", "pitch", "yaw")
#: Where a run's fault writes its black box (not the working directory).
BLACKBOX_DIR = str(Path(tempfile.gettempdir()) / "rtctl-bench-tracking-blackbox")
_SCALE = np.array([1e3] * 3 + [math.degrees(1.0)] * 3)   # m → mm, rad → °


@dataclass
class TrackingRun:
    """One run: per cycle the loop time (s), the state, the generator's output and the source's
    target (m, rad), the true pose (NaN where unknown); faults and timing."""

    where: str
    t_s: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    target: np.ndarray
    true: np.ndarray
    sample_t_s: np.ndarray   # the newest fresh frame's sample time, on the driver's clock
    faults: list[str] = field(default_factory=list)
    timing: dict[str, Any] = field(default_factory=dict)
    notes: dict[str, Any] = field(default_factory=dict)


class _Recorder:
    """Wraps ``ex.step``: after each cycle its time, state and reference, and the in-process plant's
    true pose (the state the cycle's frame sampled), into preallocated arrays."""

    def __init__(self, ex: Any, plant: Any, n: int) -> None:
        self.ex, self.n, self.k = ex, n, 0
        self.rows = np.full((n, 17), np.nan)
        self._payload = getattr(ex.controller, "_state", None)
        self._pose = None if plant is None else plant._y[0:6]   # the plant's state vector: pose first
        self._step = ex.step
        ex.step = self

    def __call__(self, t_s: float, lateness_s: float = 0.0) -> None:
        ex = self.ex
        self._step(t_s, lateness_s)
        k = self.k
        if k < self.n:
            r = self.rows[k]
            r[0], r[1] = ex._t_loop_s, int(ex.state)
            r[2:8] = ex.reference.pose
            if self._pose is not None:
                r[8:14] = self._pose
            r[14] = ex.meas_time_s
            r[15] = ex.t_s   # the executive's own time: the loop's less what the rig stood still for so far
            if self._payload is not None:
                r[16] = self._payload[2]   # the controller's payload estimate (PDGC: state S_PAYLOAD)
            self.k = k + 1


def _motion(shape: str, seed: int, duration_s: float) -> Any:
    from rtctl.experiments.motions import make_motion

    return make_motion(shape, seed, duration_s=duration_s, f_max_hz=1.5)


def _prepare(ex: Any, cfg: Any, motion: Any) -> Any:
    """The motion as the executive's setpoint source (sampled and checked like a CSV), a script that
    engages, plays it and parks."""
    from rtctl.executive.setpoints import Script, sequence_source
    from rtctl.model import Platform

    ex.source = sequence_source([motion], cfg, Platform(cfg), "generated motion")
    ex.script = Script()
    return ex.source


def _finish(where: str, ex: Any, rec: _Recorder, motion: Any) -> TrackingRun:
    from rtctl.executive.states import State

    rows = rec.rows[:rec.k]
    t, state = rows[:, 0], rows[:, 1].astype(int)
    target = np.full((rows.shape[0], 6), np.nan)
    eng = state == int(State.ENGAGED)
    if eng.any():
        ts = np.clip(rows[eng, 15] - ex._source_t0, 0.0, motion.duration_s)
        target[eng] = motion.sample_many(ts)[0]
    return TrackingRun(where, t, state, rows[:, 2:8], target, rows[:, 8:14], rows[:, 14],
                       [f"{tt:.3f} s {f}: {c}" for tt, f, c in ex.fault_log], ex.timing_summary(),
                       {"t0_monotonic_s": ex.t0_monotonic_s, "paused_s": ex.paused_s,
                        "motion": ex.motion_status(), "warnings": list(ex.warnings),
                        "health": ex.driver.health.as_dict(),
                        "payload_factor": float(getattr(ex.controller, "payload_factor", 1.0)),
                        # the estimate the motion was played with (the first engaged cycle's after the skip)
                        "payload_in_motion": float(rows[eng, 16][min(int(SKIP_S / ex.period_s), max(int(eng.sum()) - 1, 0))])
                        if eng.any() else float("nan")})


def _limit_s(motion: Any) -> float:
    return motion.duration_s + 30.0


def _until(park: bool) -> Any:
    """When a run ends: the script parked (``park``), or the motion has been played (a test's
    shorter run: the executive's shutdown then disables the valves of the simulated rig)."""
    return (lambda e: e.script.finished) if park else (lambda e: e.script.finished or e.source_done())


def run_embedded(cfg: Any, motion: Any, *, realtime: bool, seed: int = 0, park: bool = True) -> TrackingRun:
    """``motion`` on the embedded simulated rig (plant ``seed``; its seeded nulls stand in for the
    calibration), in real time or on a virtual clock."""
    from rtctl.build import build_executive

    ex, plant, _ = build_executive(cfg, seed=seed, realtime=realtime, sequence=False, log_stream=open(os.devnull, "w"),
                                   blackbox_dir=BLACKBOX_DIR)
    _prepare(ex, cfg, motion)
    rec = _Recorder(ex, plant, int(_limit_s(motion) / ex.period_s))
    try:
        ex.start()
        until = _until(park)
        if realtime:
            ex.run(duration_s=_limit_s(motion), until=until)
        else:
            k = 0
            while not until(ex) and k < rec.n:
                ex.step(k * ex.period_s)
                k += 1
    finally:
        ex.shutdown()
    return _finish("realtime" if realtime else "virtual", ex, rec, motion)


def bridge_config(transport: str, folder: Path, extra: dict[str, Any] | None = None) -> Path:
    """deploy/examples/hil-``transport``.yaml on a private bus port or pty (in ``folder``), merged
    with ``extra``: the config file both processes read."""
    import random

    import yaml

    example = Path(__file__).resolve().parents[2] / "deploy" / "examples" / f"hil-{transport}.yaml"
    cfg = yaml.safe_load(example.read_text())
    if transport == "can":
        cfg["driver"]["can"]["udp_port"] = random.randint(44000, 60000)
    else:
        cfg["driver"]["serial"]["port"] = str(folder / "bridge.pty")
    for key, value in (extra or {}).items():
        cfg[key] = {**cfg.get(key, {}), **value} if isinstance(value, dict) else value
    path = folder / f"hil-{transport}.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _wait_ready(proc: subprocess.Popen, timeout_s: float) -> dict[str, Any]:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if select.select([proc.stdout], [], [], 0.5)[0]:
            line = proc.stdout.readline()
            if '"ready"' in line:
                return json.loads(line)
            if not line and proc.poll() is not None:
                break
    raise RuntimeError(f"rtctl bridge-sim did not get ready within {timeout_s:g} s (exit {proc.poll()}): "
                       f"{proc.stderr.read() if proc.poll() is not None else ''}")


def run_bridge(cfg_path: Path, transport: str, motion: Any, calibration: str, *, firmware: str | None = None,
               seed: int = 0, park: bool = True) -> TrackingRun:
    """``motion`` over the emulated bridge of ``transport`` (``rtctl bridge-sim``, its plant ``seed``,
    or the firmware's linux build at ``firmware``), with the valve nulls of ``calibration``; the true
    pose from bridge-sim's record, lined up on CLOCK_MONOTONIC."""
    from rtctl import config as rconfig
    from rtctl.build import build_executive

    cfg = rconfig.load(str(cfg_path))
    with tempfile.TemporaryDirectory(prefix="rtctl-track-") as tmp:
        truth = Path(tmp) / "truth.npz"
        cmd = [sys.executable, "-c", "import sys; from rtctl.cli import main; sys.exit(main(sys.argv[1:]))",
               "bridge-sim", "--transport", transport, "--config", str(cfg_path), "--seed", str(seed),
               "--truth", str(truth), "--duration", str(_limit_s(motion) + 60.0)]
        if firmware:
            cmd += ["--firmware", firmware]
        bridge = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_ready(bridge, 60.0)
            ex, _, _ = build_executive(cfg, seed=seed, calibration=calibration, sequence=False,
                                       log_stream=open(os.devnull, "w"), blackbox_dir=BLACKBOX_DIR)
            _prepare(ex, cfg, motion)
            rec = _Recorder(ex, None, int(_limit_s(motion) / ex.period_s))
            try:
                ex.start()
                ex.run(duration_s=_limit_s(motion), until=_until(park))
            finally:
                ex.shutdown()
        finally:
            bridge.send_signal(2)
            b_out, _ = bridge.communicate(timeout=30)
        run = _finish(transport, ex, rec, motion)
        stopped = [json.loads(x) for x in b_out.splitlines() if '"stopped"' in x]
        run.notes["emulator_stalls"] = [(t, ms * 1e-3) for t, ms in stopped[0]["stall_log"]] if stopped else []
        run.notes["link"] = dict(getattr(ex.driver, "link", {}))
        if truth.exists():
            tr = np.load(truth)
            tm, tp = tr["t_monotonic_s"], tr["pose_m_rad"]
            t_mono = ex.t0_monotonic_s + run.t_s
            inside = (t_mono >= tm[0]) & (t_mono <= tm[-1]) if tm.size else np.zeros(t_mono.shape, bool)
            for j in range(6):
                run.true[inside, j] = np.interp(t_mono[inside], tm, tp[:, j])
    return run


def errors(run: TrackingRun, skip_s: float | None = None) -> dict[str, Any]:
    """RMS and max |reference − true pose| per axis (m, rad) over the tracking error's window
    (:mod:`rtctl.tracking`: ENGAGED less its first ``skip_s``, by default the definition's
    LEAVE_OUT_S), against the generator's output and against the source's target; ``cycles``
    measured, and when each max was."""
    from rtctl import tracking

    leave = tracking.LEAVE_OUT_S if skip_s is None else skip_s
    m = tracking.engaged_window(run.t_s, run.state, leave_out_s=leave) & np.all(np.isfinite(run.true), axis=1)
    if not m.any():
        return {"cycles": 0}
    out: dict[str, Any] = {"cycles": int(m.sum())}
    for name, ref in (("generator", run.reference), ("source", run.target)):
        rms, mx = tracking.rms_max(run.true - ref, m)
        out[name] = {"rms": rms, "max": mx,
                     "t_max_s": run.t_s[m][np.argmax(np.abs(run.true[m] - ref[m]), axis=0)]}
    return out


def misses(err: dict[str, Any]) -> list[str]:
    """The bounds an error set misses, each named with the axis and the figure (empty: all kept)."""
    out = []
    for name in ("generator", "source"):
        e = err.get(name)
        if e is None:
            out.append(f"{name}: no cycles measured")
            continue
        for kind in ("rms", "max"):
            for j, ax in enumerate(AXES):
                bound = BOUNDS[f"{kind}_{'m' if j < 3 else 'rad'}"]
                if not e[kind][j] <= bound:
                    unit = "mm" if j < 3 else "°"
                    out.append(f"{name} {ax} {kind} {e[kind][j] * _SCALE[j]:.4f} {unit} > {bound * _SCALE[j]:g} {unit}")
    return out


#: Real time against virtual time, and each bridge against the embedded rig: RMS within this factor.
RATIO = 1.5


def ratio_misses(err: dict[str, Any], base: dict[str, Any] | None, what: str) -> list[str]:
    """The axes whose RMS (against the generator's output) is beyond ``RATIO`` × ``base``'s."""
    if base is None or "generator" not in err or "generator" not in base:
        return []
    e, b = err["generator"]["rms"], base["generator"]["rms"]
    return [f"{what}: {ax} rms {e[j] * _SCALE[j]:.4f} > {RATIO:g} x {b[j] * _SCALE[j]:.4f}"
            for j, ax in enumerate(AXES) if not e[j] <= RATIO * b[j]]


def row(label: str, err: dict[str, Any], which: str = "generator") -> str:
    """A markdown table row: RMS and max per axis (mm, °)."""
    e = err.get(which)
    if e is None:
        return f"| {label} | - | - |"
    rms = ", ".join(f"{v:.3f}" if j < 3 else f"{v:.4f}" for j, v in enumerate(e["rms"] * _SCALE))
    mx = ", ".join(f"{v:.3f}" if j < 3 else f"{v:.4f}" for j, v in enumerate(e["max"] * _SCALE))
    return f"| {label} | {rms} | {mx} |"


# ---------------------------------------------------------------- the bench command
def register_bench(targets: argparse._SubParsersAction) -> None:
    p = targets.add_parser("tracking", help="tracking on the product's path: virtual, real time, over the bridges")
    p.add_argument("--where", default="virtual,realtime,can,serial",
                   help="comma-separated: virtual, realtime (the embedded rig), can, serial (emulated bridges)")
    p.add_argument("--shapes", default="sines,moves,chirp", help="motions.py shapes, comma-separated")
    p.add_argument("--seeds", default="7,11,5", help="motion seeds, comma-separated")
    p.add_argument("--duration", type=float, default=12.0, help="seconds of each motion (sines, chirp)")
    p.add_argument("--calibration", help="valve null calibration for the bridges (default: the emulated rig's "
                   "true nulls, what rtctl calibrate finds to 0.003 mA)")
    p.add_argument("--firmware", help="serve the bridges with the firmware's linux build at PATH")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.set_defaults(func=bench_tracking)


def _true_null_calibration(cfg_path: Path, out: Path, seed: int = 0) -> str:
    import datetime as dt

    from rtctl.calibration import Calibration, save_calibration
    from rtctl.config import load
    from sim_backend.plant import HydraulicPlant

    cfg = load(str(cfg_path))
    null = HydraulicPlant(cfg, seed=seed).truth.valve_null_bias_ma
    save_calibration(Calibration(rig_id=cfg.rig_id, created_utc=dt.datetime.now(dt.timezone.utc),
                                 valve_null_ma=np.array(null, dtype=float), valve_null_uncertainty_ma=np.zeros(6),
                                 method="the emulated rig's true nulls (bench)", backend=cfg.driver.backend), out)
    return str(out)


def bench_tracking(args: argparse.Namespace) -> int:
    from rtctl import config as rconfig
    from rtctl.cli import UsageError

    where = [w.strip() for w in args.where.split(",") if w.strip()]
    bad = [w for w in where if w not in WHERE]
    if bad:
        raise UsageError(f"--where: unknown {', '.join(bad)}; known: {', '.join(WHERE)}")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        raise UsageError(f"--seeds must be integers separated by commas, got {args.seeds!r}") from None
    shapes = [s.strip() for s in args.shapes.split(",") if s.strip()]
    from rtctl.experiments.motions import SHAPES

    if any(s not in SHAPES for s in shapes):
        raise UsageError(f"--shapes: known shapes are {', '.join(SHAPES)}, got {args.shapes!r}")
    results: list[dict[str, Any]] = []
    lines = ["| run | rms surge, sway, heave mm; roll, pitch, yaw ° | max |", "|---|---|---|"]
    with tempfile.TemporaryDirectory(prefix="rtctl-bench-tracking-") as tmp:
        for shape in shapes:
            for seed in seeds:
                motion = _motion(shape, seed, args.duration)
                seen: dict[str, Any] = {}
                for w in where:
                    print(f"{shape} seed {seed}: {w} ({os.getloadavg()[0]:.1f} load) ...", file=sys.stderr, flush=True)
                    if w in ("virtual", "realtime"):
                        run = run_embedded(rconfig.load(None), motion, realtime=w == "realtime")
                    else:
                        cfg_path = bridge_config(w, Path(tmp))
                        cal = args.calibration or _true_null_calibration(cfg_path, Path(tmp) / f"cal-{w}.yaml")
                        run = run_bridge(cfg_path, w, motion, cal, firmware=args.firmware)
                    err = seen[w] = errors(run)
                    base = seen.get("virtual") if w == "realtime" else seen.get("realtime") if w != "virtual" else None
                    miss = misses(err) + ratio_misses(err, base, f"{w} against {'virtual' if w == 'realtime' else 'realtime'}")
                    label = f"{shape} {seed} {w} (payload {run.notes['payload_in_motion']:.3f})"
                    lines.append(row(label, err))
                    results.append({"shape": shape, "seed": seed, "where": w, "faults": run.faults,
                                    "payload_in_motion": run.notes["payload_in_motion"],
                                    "misses": miss, "overruns": run.timing.get("overruns"),
                                    "load": round(os.getloadavg()[0], 2),
                                    **{k: {kk: (vv * _SCALE).round(5).tolist() for kk, vv in v.items() if kk != "t_max_s"}
                                       for k, v in err.items() if isinstance(v, dict)}})
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print("\n".join(lines))
        for r in results:
            if r["faults"] or r["misses"]:
                print(f"{r['shape']} {r['seed']} {r['where']}: faults {r['faults']}; misses {r['misses']}")
    return 0 if all(not r["faults"] and not r["misses"] for r in results) else 1
