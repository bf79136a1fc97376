"""``rtctl calibrate [--config FILE] [--out FILE]``: find the servovalve nulls and write them.

Runs the calibration as a mode of the executive on the rig named by the config (``driver.backend``:
the in-process simulated rig, the CAN or the serial bridge), under its supervisor: engages, holds
the calibration poses, finds each valve's null current by flow balance
(rtctl/control/null_calibration.py), parks (a fault ends in the executive's controlled settle and
a black box), prints a table per valve (null, uncertainty, change from
the previous calibration) and writes the calibration file. Exit 0 on success; 2 when the run is
refused (bad config or arguments, nothing was moved); 3 when it was aborted (a fault, a leg out of
its window, the time bound, a result less certain than ``calibration.max_uncertainty_ma``; nothing is
written). ``--json`` prints one JSON document on stdout instead of the table (see :func:`report`).
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from rtctl import config as rtconfig
from rtctl import exitcodes
from rtctl.calibration import Calibration, CalibrationError, load_calibration, save_calibration

DEFAULT_OUT = "rtctl-calibration.yaml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="find the servovalve nulls (zero bias) and write a calibration file")
    p.add_argument("--config", metavar="FILE", help="rig config (merged over the built-in default)")
    p.add_argument("--out", metavar="FILE",
                   help=f"calibration file to write (default: control.calibration_file, else {DEFAULT_OUT})")
    p.add_argument("--previous", metavar="FILE",
                   help="earlier calibration to compare with (default: the file at --out, if any)")
    p.add_argument("--seed", type=int, default=0, help="simulated rig only: the plant's seed (default 0)")
    p.add_argument("--blackbox-dir", metavar="DIR",
                   help="where a fault's black box is written (default: telemetry.blackbox_dir)")
    # removed: the calibration runs inside the executive on every backend; kept to say so (exit 2)
    p.add_argument("--loop", help=argparse.SUPPRESS)
    p.add_argument("--quiet", action="store_true", help="no progress lines, only the summary")
    p.add_argument("--json", action="store_true", help="print the result as one JSON document on stdout")
    p.set_defaults(func=run)


def _open_driver(cfg: rtconfig.RigConfig, seed: int):
    """(driver, realtime) for ``driver.backend``."""
    from rtctl.backends import SIMULATED, create_rig_driver

    realtime = cfg.driver.backend != SIMULATED  # the in-process rig runs in virtual time
    return create_rig_driver(cfg, seed=seed, realtime=False), realtime


def _previous(path: Path | None, cfg: rtconfig.RigConfig, quiet: bool) -> Calibration | None:
    if path is None or not path.exists():
        return None
    try:  # any age will do for a comparison
        return load_calibration(path, cfg, max_age_s=math.inf)
    except CalibrationError as exc:
        if not quiet:
            print(f"note: previous calibration not used: {exc}", file=sys.stderr)
        return None


def _progress(quiet: bool):
    if quiet:
        return None

    def show(phase: str, fraction: float, nulls: np.ndarray) -> None:
        vals = " ".join("   --   " if not np.isfinite(v) else f"{v:+8.4f}" for v in nulls)
        print(f"  {phase:<9} {100 * fraction:5.1f} %   running null mA: {vals}", file=sys.stderr, flush=True)

    return show


def summary_table(cal: Calibration, previous: Calibration | None) -> str:
    """The per-valve table printed at the end (also used by the README)."""
    lines = ["valve  null mA   ±U mA (k=2)  leakage m³/(s·Pa)  previous mA  change mA"]
    for i in range(6):
        leak = "-" if cal.leakage_m3_per_s_pa is None else f"{cal.leakage_m3_per_s_pa[i]:.3e}"
        if previous is not None:
            prev, change = f"{previous.valve_null_ma[i]:+.4f}", f"{cal.valve_null_ma[i] - previous.valve_null_ma[i]:+.4f}"
        else:
            prev = change = "-"
        lines.append(f"{i:>5}  {cal.valve_null_ma[i]:+.4f}   {cal.valve_null_uncertainty_ma[i]:.4f}       "
                     f"{leak:>17}  {prev:>11}  {change:>9}")
    if cal.length_offsets_m is not None:
        offs = " ".join(f"{1e6 * v:+.1f}" for v in cal.length_offsets_m)
        lines.append(f"length transducer zeros (µm): {offs}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from rtctl.calibration_run import DIRECT_LOOP_REMOVED, calibrate_in_executive
    from rtctl.cli import UsageError

    if args.loop not in (None, "executive"):
        raise UsageError(DIRECT_LOOP_REMOVED if args.loop == "direct" else
                         f"--loop {args.loop!r}: there is one loop, the executive's; drop the option")
    cfg = rtconfig.load(args.config)  # ConfigError -> exit 2
    out = Path(args.out or cfg.control.calibration_file or DEFAULT_OUT)
    if out.exists() and out.is_dir():
        raise rtconfig.ConfigError("--out", f"{out} is a directory")
    if not out.parent.exists():
        raise rtconfig.ConfigError("--out", f"directory {out.parent} does not exist")
    previous = _previous(Path(args.previous) if args.previous else out, cfg, args.quiet)
    driver, realtime = _open_driver(cfg, args.seed)
    backend = cfg.driver.backend
    if not args.quiet:
        print(f"rtctl calibrate: rig {cfg.rig_id}, backend {backend}; hold pose {list(cfg.calibration.hold_pose_m_rad)}, "
              f"{len(cfg.calibration.load_poses_m_rad)} load poses", file=sys.stderr)
    prev_null = None if previous is None else previous.valve_null_ma
    log = sys.stderr if not args.quiet else io.StringIO()  # the executive's JSON events
    from rtctl.driver import DriverInitError

    try:
        result = calibrate_in_executive(cfg, driver, backend=backend, realtime=realtime, previous_null_ma=prev_null,
                                        log_stream=log, blackbox_dir=args.blackbox_dir, progress=_progress(args.quiet))
    except DriverInitError as exc:  # the bridge or board is not there: bad setup, not a crash
        raise UsageError(f"driver.{backend}: {exc}") from exc
    if not args.quiet:
        for line in result.events:
            print(f"  - {line}", file=sys.stderr)
    code = exitcodes.OK if result.ok else exitcodes.ABORTED
    if result.ok:
        assert result.calibration is not None
        save_calibration(result.calibration, out)
    if args.json:
        print(json.dumps(report(cfg, result, previous, out if result.ok else None, code), indent=2))
    elif result.ok:
        print(summary_table(result.calibration, previous))
        print(f"wrote {out} (calibration phase {result.calibration_time_s:.1f} s of rig time)")
    if not result.ok:
        print(f"rtctl calibrate: aborted: {result.reason}", file=sys.stderr)
        for line in result.faults:
            print(f"  fault {line}", file=sys.stderr)
        for path in result.blackboxes:
            print(f"  black box {path}", file=sys.stderr)
    return code


def report(cfg: rtconfig.RigConfig, result, previous: Calibration | None, written: Path | None,
           exit_code: int) -> dict:
    """``rtctl calibrate --json``: ok, exit_code, reason (empty when ok), rig_id, backend, written (the
    calibration file, null when aborted), calibration (the file's document, null when aborted),
    previous_null_ma and change_ma (mA per valve, null without a previous calibration),
    calibration_time_s and total_time_s (rig time), events; final_state (the executive's, IDLE after
    a park, FAULT after a fault and its settle), faults (its fault log), blackboxes (files written)."""
    cal = result.calibration if result.ok else None
    prev = None if previous is None else [float(v) for v in previous.valve_null_ma]
    change = None if cal is None or prev is None else [float(a - b) for a, b in zip(cal.valve_null_ma, prev)]
    return {
        "ok": bool(result.ok), "exit_code": exit_code, "reason": result.reason, "rig_id": cfg.rig_id,
        "backend": cfg.driver.backend, "written": None if written is None else str(written),
        "calibration": None if cal is None else cal.to_dict(), "previous_null_ma": prev, "change_ma": change,
        "calibration_time_s": result.calibration_time_s, "total_time_s": result.total_time_s,
        "events": list(result.events), "final_state": result.final_state, "faults": list(result.faults),
        "blackboxes": list(result.blackboxes),
    }
