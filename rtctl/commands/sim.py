"""``rtctl sim step|sine|robustness|trajectory FILE.csv``: the paper's experiments in simulation;
``rtctl sim faults``: the fault campaign (:mod:`rtctl.commands.sim_faults`).

Offline and faster than real time, with the plant in-process. Writes to ``--out`` the traces as
CSV, ``summary.json``, ``table.md`` and PNG figures, and prints the table.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rtctl import config
from rtctl.commands import sim_faults
from rtctl.control.limits import ReferenceLimitError
from rtctl.trajectory import TrajectoryError, load_csv

CHOICES = {"pdgc": ["pdgc"], "pid": ["pid"], "both": ["pdgc", "pid"],
           "all": ["pdgc", "pid", "pdgc_id", "pdgc_payload", "pdgc_id_payload"]}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="run the paper's experiments against the simulated plant")
    p.add_argument("experiment", choices=["step", "sine", "robustness", "trajectory", "faults"])
    p.add_argument("file", nargs="?", help="reference CSV for 'trajectory' (t, surge, sway, heave in s and m; "
                                           "roll, pitch, yaw in degrees)")
    p.add_argument("--controller", choices=list(CHOICES), default="both",
                   help="pdgc, pid, both (default) or all (adds PDGC with inverse dynamics, with payload "
                        "estimation, and with both)")
    p.add_argument("--seed", type=int, default=0, help="plant seed (hidden null bias, scatter, noise)")
    p.add_argument("--out", default="sim-out", help="output directory (default: sim-out)")
    p.add_argument("--config", default=None, help="rig config file merged over the built-in default")
    p.add_argument("--calibration", choices=["run", "truth"], default="run",
                   help="valve nulls from the calibration procedure run on the simulated rig (default), or "
                        "written from the plant's seeded truth (faster)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    sim_faults.add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rtctl.optional import require

    require("matplotlib", "rtctl sim's plots")
    if not args.no_progress:
        require("tqdm", "rtctl sim's progress bar", "pass --no-progress")
    from rtctl.cli import UsageError
    from rtctl.experiments.report import markdown_table, write_all
    from rtctl.experiments.suite import Experiment

    if args.experiment == "faults":
        if args.file is not None:
            raise UsageError("'faults' takes no reference CSV file")
        return sim_faults.run(args)
    if sim_faults.unused_options(args):
        raise UsageError(f"{', '.join(sim_faults.unused_options(args))}: only with 'faults'")
    cfg = config.load(args.config)
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    if (args.experiment == "trajectory") != (args.file is not None):
        raise UsageError("give a reference CSV file with 'trajectory', and only with it")
    traj = None
    if args.file is not None:
        try:
            traj = load_csv(args.file)
        except TrajectoryError as exc:
            raise UsageError(str(exc)) from None
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create: {exc.strerror or exc}") from None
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

        total = (ex.cycles(args.experiment) if traj is None
                 else int(traj.duration_s / ex.period_s + 1) * len(ex.variants))
        bar = tqdm(total=total, unit="cycle", unit_scale=True, desc=f"sim {args.experiment}", leave=False)
        ex.progress = bar.update
    try:
        result = ex.trajectory(traj, args.file) if traj is not None else getattr(ex, args.experiment)()
    except ReferenceLimitError as exc:
        raise UsageError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    write_all(result, out)
    print(markdown_table(result), end="")
    print(f"wrote {out}/: traces.csv, summary.json, table.md, {result.name}_response.png, {result.name}_error.png")
    return 0
