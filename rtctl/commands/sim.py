"""``rtctl sim step|sine|robustness|trajectory FILE.csv``: the paper's experiments in simulation;
``rtctl sim faults``: the fault campaign (:mod:`rtctl.commands.sim_faults`).

The product's own loop, faster than real time: the executive over the in-process plant, its
``step()`` on a virtual clock (:mod:`rtctl.experiments.runner`), the tracking error
:mod:`rtctl.tracking`'s. Writes to ``--out`` the traces as CSV, ``summary.json``, ``table.md`` and
PNG figures, and prints the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rtctl import config
from rtctl.commands import sim_faults, sim_omct
from rtctl.control.limits import ReferenceLimitError
from rtctl.trajectory import INTERPOLATIONS, TrajectoryError, load_csv

CHOICES = {"pdgc": ["pdgc"], "pid": ["pid"], "both": ["pdgc", "pid"], "default": ["default"], "ff": ["pdgc_ff"],
           "all": ["pdgc", "pid", "pdgc_id", "pdgc_payload", "pdgc_id_payload", "pdgc_ff"]}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the paper's experiments against the simulated plant")
    p.add_argument("experiment", choices=["step", "sine", "robustness", "trajectory", "motion", "sweep",
                                          "decompose", "drift", "faults", "omct"],
                   help="the paper's step, sine, robustness; trajectory FILE.csv; motion: generated smooth "
                        "multi-axis test motions (--shapes, --seeds, --speed); sweep: the frequency response of "
                        "every DOF to --max-frequency; decompose: where the motion error comes from (each "
                        "effect of the simulated rig idealised in turn, then each feed-forward term); drift: a held "
                        "pose while the valve nulls drift (--duration, --drift-ma), with the online null estimate "
                        "off, warning and correcting; faults: the fault campaign (docs/fault-campaign.md); omct: the objective "
                        "motion cueing test of the MDA mode (docs/cueing.md)")
    p.add_argument("file", nargs="?", help="reference CSV for 'trajectory' (t, surge, sway, heave in s and m; "
                                           "roll, pitch, yaw in degrees)")
    p.add_argument("--controller", choices=list(CHOICES), default="both",
                   help="pdgc (the paper's), pid, both (default), default (the controller as the config sets "
                        "it), ff (PDGC with inverse dynamics, friction and payload estimation) or all (adds PDGC "
                        "with inverse dynamics, with payload estimation, with both, and ff)")
    p.add_argument("--seed", type=int, default=0, help="plant seed (hidden null bias, scatter, noise)")
    p.add_argument("--out", default="sim-out", help="output directory (default: sim-out)")
    p.add_argument("--config", default=None, help="rig config file merged over the built-in default")
    p.add_argument("--calibration", choices=["run", "truth"], default="run",
                   help="valve nulls from the calibration procedure run on the simulated rig (default), or "
                        "written from the plant's seeded truth (faster)")
    p.add_argument("--interpolation", choices=list(INTERPOLATIONS), default="cubic",
                   help="'trajectory' only: playback between the CSV's samples, a C2 cubic spline at rest at "
                        "both ends (default) or straight lines (the velocity jumps at every sample)")
    p.add_argument("--shapes", default="sines,moves,chirp", help="motion: comma-separated shapes (sines, moves, chirp)")
    p.add_argument("--seeds", default="1,2,3", help="motion: comma-separated seeds of the motions")
    p.add_argument("--speed", type=float, default=1.0,
                   help="motion: scale of the speed caps (1.0: 0.25 m/s and 0.3 rad/s per DOF), in (0, 2]")
    p.add_argument("--max-frequency", type=float, default=3.0, help="sweep: highest frequency in Hz (0.5 to 5)")
    p.add_argument("--duration", type=float, default=None,
                   help="drift: seconds held while the nulls drift (default 600, 10 to 7200)")
    p.add_argument("--drift-ma", type=float, default=None,
                   help="drift: how far the most drifting null moves over the run, mA (default 0.3, 0 to 5)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    sim_faults.add_arguments(p)
    sim_omct.add_arguments(p)
    p.set_defaults(func=run)


def _motion_args(args: argparse.Namespace) -> tuple[list[str], list[int]]:
    from rtctl.cli import UsageError
    from rtctl.experiments.motions import SHAPES

    shapes = [x.strip() for x in args.shapes.split(",") if x.strip()]
    bad = [x for x in shapes if x not in SHAPES]
    if bad or not shapes:
        raise UsageError(f"--shapes: {', '.join(bad) or 'none given'}: known shapes are {', '.join(SHAPES)}")
    try:
        seeds = [int(x) for x in args.seeds.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--seeds must be comma-separated non-negative integers, got {args.seeds!r}") from None
    if not seeds or min(seeds) < 0:
        raise UsageError(f"--seeds must be comma-separated non-negative integers, got {args.seeds!r}")
    if not 0.0 < args.speed <= 2.0:
        raise UsageError(f"--speed must be in (0, 2], got {args.speed:g}")
    return shapes, seeds


def run(args: argparse.Namespace) -> int:
    from rtctl.optional import require

    require("matplotlib", "rtctl sim's plots")
    if not args.no_progress:
        require("tqdm", "rtctl sim's progress bar", "pass --no-progress")
    from rtctl.cli import UsageError, output_dir
    from rtctl.experiments.report import markdown_table, write_all
    from rtctl.experiments.motions import sweep_frequencies_hz
    from rtctl.experiments.suite import Experiment

    if args.experiment == "omct":
        if sim_faults.unused_options(args):
            raise UsageError(f"{', '.join(sim_faults.unused_options(args))}: only with 'faults'")
        return sim_omct.run(args)
    if sim_omct.unused_options(args):
        raise UsageError(f"{', '.join(sim_omct.unused_options(args))}: only with 'omct'")
    if args.experiment == "faults":
        if args.file is not None:
            raise UsageError("'faults' takes no reference CSV file")
        return sim_faults.run(args)
    if sim_faults.unused_options(args):
        raise UsageError(f"{', '.join(sim_faults.unused_options(args))}: only with 'faults'")
    cfg = config.load(args.config)
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.experiment == "drift":
        return _drift(args, cfg)
    given = [o for o, v in (("--duration", args.duration), ("--drift-ma", args.drift_ma)) if v is not None]
    if given:
        raise UsageError(f"{', '.join(given)}: only with 'drift'")
    if (args.experiment == "trajectory") != (args.file is not None):
        raise UsageError("give a reference CSV file with 'trajectory', and only with it")
    shapes, seeds = _motion_args(args)
    if not 0.5 <= args.max_frequency <= 5.0:
        raise UsageError(f"--max-frequency must be within [0.5, 5] Hz, got {args.max_frequency:g}")
    traj = None
    if args.file is not None:
        try:
            traj = load_csv(args.file, interpolation=args.interpolation)
        except TrajectoryError as exc:
            raise UsageError(str(exc)) from None
    out = output_dir(args.out)
    if traj is not None:  # refuse a bad reference before spending time on the calibration
        from rtctl.control.limits import sample_and_check
        from rtctl.model import Platform

        try:
            sample_and_check(traj, Platform(cfg), cfg.geometry, cfg.control.limits, cfg.executive.period_s)
        except ReferenceLimitError as exc:
            raise UsageError(str(exc)) from None
    if args.calibration == "run" and not args.no_progress:
        print("calibrating the valve nulls on the simulated rig (about 30 s of rig time) ...", flush=True)
    ex = Experiment(cfg, CHOICES[args.controller], seed=args.seed, calibration_path=out / "calibration.yaml",
                    calibration=args.calibration)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        from rtctl.experiments.suite import DECOMPOSITION_PLANTS, DECOMPOSITION_VARIANTS

        runs = {"motion": len(shapes) * len(seeds) * 12.0,
                "decompose": (len(DECOMPOSITION_PLANTS) + len(DECOMPOSITION_VARIANTS) + 1) * (12.0 + ex.sine_duration_s()),
                "sweep": len(sweep_frequencies_hz(args.max_frequency)) * 6 * ex.sine_duration_s()}
        if traj is not None:
            total = int(traj.duration_s / ex.period_s + 1) * len(ex.variants)
        elif args.experiment in runs:
            total = int(runs[args.experiment] / ex.period_s) * len(ex.variants)
        else:
            total = ex.cycles(args.experiment)
        bar = tqdm(total=total, unit="cycle", unit_scale=True, desc=f"sim {args.experiment}", leave=False)
        ex.progress = bar.update
    try:
        if traj is not None:
            result = ex.trajectory(traj, args.file)
        elif args.experiment == "motion":
            result = ex.motion(shapes, seeds, speed=args.speed)
        elif args.experiment == "decompose":
            result = ex.decompose()
        elif args.experiment == "sweep":
            result = ex.sweep(sweep_frequencies_hz(args.max_frequency))
        else:
            result = getattr(ex, args.experiment)()
    except ReferenceLimitError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    paths = write_all(result, out)
    print(markdown_table(result), end="")
    print(f"wrote {out}/: {', '.join(p.name for p in paths)}")
    return 0


def drift_markdown(summary: dict) -> str:
    """The table of ``rtctl sim drift`` (mm, degrees, mA)."""
    import math

    lines = [f"Held {summary['duration_s']:g} s while the valve nulls drifted by "
             f"{', '.join(f'{d:+.2f}' for d in summary['drift_ma'])} mA (seed {summary['seed']}); "
             f"steady error over the last {summary['window_s']:g} s.", "",
             "| null estimation | steady error | worst valve: estimate − drift | worst valve: correction − drift |",
             "| --- | --- | --- | --- |"]
    for mode, r in summary["modes"].items():
        drift = r["true_drift_ma"]
        est = max((e - d for e, d in zip(r["estimate_ma"], drift)), key=abs)
        cor = max((c - d for c, d in zip(r["correction_ma"], drift)), key=abs)
        fault = f" (faults: {'; '.join(r['faults'])})" if r["faults"] else ""
        lines.append(f"| {mode} | {r['steady_error_m'] * 1e3:.4f} mm / {math.degrees(r['steady_error_rad']):.5f}° "
                     f"| {est:+.3f} mA | {cor:+.3f} mA |{fault}")
    return "\n".join(lines) + "\n"


def _drift(args: argparse.Namespace, cfg) -> int:
    import json

    from rtctl.cli import UsageError, output_dir
    from rtctl.experiments.drift import drift_table

    if args.file is not None:
        raise UsageError("'drift' takes no reference CSV file")
    duration_s = 600.0 if args.duration is None else args.duration
    drift_ma = 0.3 if args.drift_ma is None else args.drift_ma
    if not 10.0 <= duration_s <= 7200.0:
        raise UsageError(f"--duration must be within [10, 7200] s, got {duration_s:g}")
    if not 0.0 <= drift_ma <= 5.0:
        raise UsageError(f"--drift-ma must be within [0, 5] mA, got {drift_ma:g}")
    out = output_dir(args.out)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=int(3 * duration_s / cfg.executive.period_s), unit="cycle", unit_scale=True,
                   desc="sim drift", leave=False)
    try:
        summary = drift_table(cfg, duration_s, drift_ma, seed=args.seed, window_s=min(60.0, duration_s / 4),
                              progress=None if bar is None else bar.update)
    finally:
        if bar is not None:
            bar.close()
    table = drift_markdown(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "table.md").write_text(table)
    print(table, end="")
    print(f"wrote {out}/: summary.json, table.md")
    return 0
