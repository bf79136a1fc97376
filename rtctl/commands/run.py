"""``rtctl run [--config FILE] [--duration S]``: the executive on the rig the config names.

With no config: the embedded simulated rig (the plant in-process, stepped in real time by the
simulated driver): engage, a short paper-like motion sequence (or ``--trajectory FILE.csv``), park;
then a summary (timing percentiles, tracking errors, faults) and plots of the run in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np

from rtctl import config as rconfig
from rtctl.cli import UsageError

__all__ = ["register", "summarize"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the controller: engage, a motion sequence, park (default: simulated rig)")
    p.add_argument("--config", help="rig config YAML (merged over the built-in default); default: simulated rig")
    p.add_argument("--duration", type=float, default=None, help="stop (parking first) after this many seconds")
    p.add_argument("--trajectory", help="CSV reference to play while engaged (t, surge, sway, heave, roll, "
                   "pitch, yaw; s, m, deg) instead of the built-in sequence")
    p.add_argument("--calibration", help="valve null calibration file (overrides control.calibration_file)")
    p.add_argument("--allow-uncalibrated", action="store_true",
                   help="engage a non-simulated backend without a valve null calibration (valves at 0 mA null)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated plant (default 0)")
    p.add_argument("--out", default="rtctl-run", help="folder for the recording, summary.json and plots")
    p.add_argument("--no-plots", action="store_true", help="do not write PNG figures")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not args.no_plots:
        from rtctl.optional import require

        require("matplotlib", "rtctl run's plots", "pass --no-plots")
    cfg = rconfig.load(args.config)
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be positive seconds, got {args.duration!r}")
    from rtctl.cli import output_dir

    out = output_dir(args.out)
    from rtctl.build import SourceError, build_executive

    try:
        ex, plant, note = build_executive(cfg, seed=args.seed, trajectory=args.trajectory,
                                          calibration=args.calibration, blackbox_dir=str(out / "blackbox"),
                                          log_stream=sys.stderr if args.json else sys.stdout,
                                          allow_uncalibrated=args.allow_uncalibrated)
    except SourceError as exc:
        raise UsageError(str(exc)) from exc
    from rtctl.driver import DriverInitError

    try:
        ex.start()
    except DriverInitError as exc:  # the bridge or board is not there: bad setup, not a crash
        ex.shutdown()
        raise UsageError(f"driver.{cfg.driver.backend}: {exc}") from exc
    rec = ex.writer.start_recording(out / "run")
    parked_for_duration = threading.Event()
    limit = (args.duration or 0.0) + cfg.executive.park_timeout_s + 30.0 + ex.source.duration_s * 2
    # the embedded rig's true pose, every cycle (the tracking error's pose where it is known, rtctl.tracking)
    truth = TruePoses(plant, limit / cfg.executive.period_s) if plant is not None else None

    def until(e: Any) -> bool:
        if truth is not None:
            truth.take(e.cycle)
        if e.script.finished:
            return True
        if args.duration is not None and e.t_s >= args.duration and not parked_for_duration.is_set():
            parked_for_duration.set()
            e.request("park")
        return False

    def on_signal(signum: int, frame: Any) -> None:
        if parked_for_duration.is_set():
            ex.request("fault")
        parked_for_duration.set()
        ex.request("park")

    old = signal.signal(signal.SIGINT, on_signal)
    try:
        ex.run(duration_s=limit, until=until)
    finally:
        signal.signal(signal.SIGINT, old)
        ex.writer.stop_recording()
        ex.shutdown()
    summary = summarize(ex, rec, note, truth)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if not args.no_plots:
        summary["plots"] = write_plots(rec, out)
    _print(summary, args.json)
    return 0 if not summary["faults"] else 1


class TruePoses:
    """The simulated plant's true pose of each cycle, kept in a preallocated array by cycle number
    (``take`` after each step, on the loop thread: a copy of six floats, no allocation)."""

    def __init__(self, plant: Any, cycles: float) -> None:
        self.plant = plant
        self.poses = np.full((int(cycles) + 2, 6), np.nan)

    def take(self, cycles_done: int) -> None:
        k = cycles_done - 1   # the cycle just run
        if 0 <= k < self.poses.shape[0]:
            self.poses[k] = self.plant.true_pose()

    def for_rows(self, cycle: np.ndarray) -> np.ndarray | None:
        """The true poses of the recording rows with these cycle numbers; None if any is missing."""
        k = cycle.astype(int)
        if k.size == 0 or k.min() < 0 or k.max() >= self.poses.shape[0]:
            return None
        out = self.poses[k]
        return None if np.isnan(out).any() else out


def summarize(ex: Any, recording: Path, calibration_note: str, truth: TruePoses | None = None) -> dict[str, Any]:
    """Timing percentiles, the tracking error (:mod:`rtctl.tracking`: against the source's target and
    the generator's output; the embedded rig's true pose where ``truth`` has it, else the FK of the
    measured legs), faults."""
    from rtctl import tracking
    from rtctl.executive.telemetry import load_recording

    d = load_recording(recording)
    true_pose = truth.for_rows(d["cycle"]) if truth is not None else None
    duration = getattr(ex.source, "duration_s", None)
    track = tracking.from_recording(d, true_pose, duration)
    return {"outcome": ex.script.outcome if ex.script else "", "final_state": ex.state.name,
            "duration_s": float(d["t_s"][-1]) if d["t_s"].size else 0.0, "timing": ex.timing_summary(),
            "tracking": track,
            # the figures above against the generator's output (the key of rtctl run before rtctl.tracking)
            "tracking_engaged": track["generator"],
            "faults": [f"{t:.3f} s {f}: {c}" for t, f, c in ex.fault_log],
            # loop time 0 on CLOCK_MONOTONIC (shared by every process of the host): to line the faults
            # up with what other processes measured (an emulator's stalls, a stall watcher)
            "t0_monotonic_s": ex.t0_monotonic_s,
            "fault_events": [{"t_s": t, "t_monotonic_s": ex.t0_monotonic_s + t, "fault": f, "cause": c}
                             for t, f, c in ex.fault_log],
            "link": dict(getattr(ex.driver, "link", {})),
            "warnings": list(ex.warnings), "driver_health": ex.driver.health.as_dict(),
            "events_dropped": ex.events.dropped, "records_lost": ex.writer.records_lost,
            "blackboxes": [str(p) for p in ex.writer.blackboxes], "calibration": calibration_note,
            "recording": str(recording), "states": _state_sequence(d), "power_unit": ex.power.status()}


def _state_sequence(d: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    """The states the run went through, each with the loop time it was entered (s)."""
    from rtctl.executive.states import State

    st, t = d["state"].astype(int), d["t_s"]
    if st.size == 0:
        return []
    k = np.concatenate([[0], np.flatnonzero(np.diff(st)) + 1])
    return [{"state": State(int(st[i])).name, "t_s": round(float(t[i]), 3)} for i in k]


def reference_for_plot(d: dict[str, np.ndarray]) -> np.ndarray:
    """The recorded reference pose, NaN (a gap in a plot) in POWER_UP, IDLE, PRESSURISING and
    DEPRESSURISING, which have none
    (the ring holds zeros there, which would plot as a jump from pose 0 to the settled pose)."""
    from rtctl.executive.states import State

    commanded = np.isin(d["state"], [int(State.ENGAGING), int(State.ENGAGED), int(State.PARKING), int(State.FAULT)])
    return np.where(commanded[:, None], d["ref_pose"], np.nan)


def write_plots(recording: Path, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rtctl.executive.telemetry import load_recording

    d = load_recording(recording)
    t = d["t_s"]
    ref = reference_for_plot(d)
    names = ("surge [mm]", "sway [mm]", "heave [mm]", "roll [deg]", "pitch [deg]", "yaw [deg]")
    scale = np.array([1e3] * 3 + [np.degrees(1.0)] * 3)
    fig, axs = plt.subplots(6, 1, figsize=(10, 12), sharex=True)
    for i, ax in enumerate(axs):
        ax.plot(t, ref[:, i] * scale[i], label="reference")
        ax.plot(t, d["pose"][:, i] * scale[i], "--", label="measured (FK)")
        ax.set_ylabel(names[i])
    axs[0].legend(loc="upper right")
    axs[-1].set_xlabel("t [s]")
    fig.tight_layout()
    p1 = out / "pose.png"
    fig.savefig(p1, dpi=90)
    plt.close(fig)
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    axs[0].plot(t, d["meas_lengths_m"])
    axs[0].set_ylabel("leg lengths [m]")
    axs[1].plot(t, d["currents_ma"])
    axs[1].set_ylabel("valve currents [mA]")
    axs[2].plot(t, d["lateness_us"], label="wake lateness")
    axs[2].plot(t, d["compute_us"], label="compute")
    axs[2].set_ylabel("[µs]")
    axs[2].set_yscale("log")
    axs[2].legend(loc="upper right")
    axs[-1].set_xlabel("t [s]")
    fig.tight_layout()
    p2 = out / "legs_timing.png"
    fig.savefig(p2, dpi=90)
    plt.close(fig)
    return [str(p1), str(p2)]


def _print(s: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(s, indent=2))
        return
    t = s["timing"]
    print(f"\nrun: {s['outcome'] or s['final_state']} after {s['duration_s']:.2f} s; calibration: {s['calibration']}",
          file=sys.stderr)
    for key in ("lateness_us", "compute_us", "control_compute_us"):
        h = t[key]
        print(f"  {key:19s} p50 {h['p50']:8.1f}  p99 {h['p99']:8.1f}  p99.9 {h['p99.9']:8.1f}  max {h['max']:9.1f}",
              file=sys.stderr)
    print(f"  overruns {t['overruns']} ({t['compute_overruns']} by the control compute itself; skipped periods "
          f"{t['skipped_periods']}, longest run "
          f"{t['max_consecutive_overruns']}), cycles {t['cycles']}", file=sys.stderr)
    tr = s["tracking"]
    for ref in ("target", "generator"):
        for kind in ("rms", "max"):
            print(f"  tracking {kind} against the {ref} ({tr['pose']} pose): " + ", ".join(
                f"{k.rsplit('_', 1)[0]} " + ("—" if v is None else
                                             f"{v * (1e3 if k.endswith('_m') else 57.29578):.3f}"
                                             f"{' mm' if k.endswith('_m') else '°'}")
                for k, v in tr[ref][kind].items()), file=sys.stderr)
    if s.get("states"):
        print("  states: " + " -> ".join(f"{x['state']} ({x['t_s']:.2f} s)" for x in s["states"]), file=sys.stderr)
    print(f"  faults: {s['faults'] or 'none'}", file=sys.stderr)
    for w in s["warnings"]:
        print(f"  warning: {w}", file=sys.stderr)
    for p in s.get("plots", []):
        print(f"  plot: {p}", file=sys.stderr)
