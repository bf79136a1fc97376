"""``rtctl jog (--axis AXIS | --leg N) --by AMOUNT``: a maintenance move inside the executive.

Runs the executive on the configured backend: ENGAGE (only if the executive accepts it), move one
pose axis, or one actuator's length, by AMOUNT from the neutral pose, hold, PARK, all under the
executive's limits (a target outside them is refused before anything moves). AMOUNT is SI: m for
surge, sway, heave and a leg; rad for roll, pitch, yaw. Prints the target and what the executive
measured at the end of the hold. Exit 0 parked; 1 a fault ended it (black box written); 2 refused
(bad arguments, a target outside a limit, ENGAGE refused).
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from typing import Any

import numpy as np

from rtctl import config as rtconfig
from rtctl.cli import UsageError

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    from rtctl.jog import AXES

    p = sub.add_parser("jog", help="maintenance: move one axis or one actuator by an amount, hold, park "
                                   "(inside the executive, under its limits)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--axis", choices=AXES, help="the pose axis to move from the neutral pose")
    what.add_argument("--leg", type=int, metavar="N", help="the actuator (0-5) whose length to change")
    p.add_argument("--by", type=float, required=True, metavar="AMOUNT",
                   help="how far: m for surge, sway, heave and --leg; rad for roll, pitch, yaw")
    p.add_argument("--hold", type=float, default=1.0, metavar="S", help="hold at the target this long (s, default 1)")
    p.add_argument("--config", metavar="FILE", help="rig config (merged over the built-in default)")
    p.add_argument("--calibration", metavar="FILE", help="valve null calibration file (overrides control.calibration_file)")
    p.add_argument("--allow-uncalibrated", action="store_true",
                   help="engage a non-simulated backend without a valve null calibration")
    p.add_argument("--seed", type=int, default=0, help="simulated rig only: the plant's seed (default 0)")
    p.add_argument("--blackbox-dir", metavar="DIR", help="where a fault's black box is written "
                                                         "(default: telemetry.blackbox_dir)")
    p.add_argument("--quiet", action="store_true", help="no executive events on stderr")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rtctl.backends import SIMULATED
    from rtctl.build import build_executive
    from rtctl.driver import DriverInitError
    from rtctl.jog import JogRefused, plan_jog, run_jog

    if not args.hold >= 0.0:
        raise UsageError(f"--hold must be zero or more seconds, got {args.hold!r}")
    cfg = rtconfig.load(args.config)
    realtime = cfg.driver.backend != SIMULATED   # the in-process rig runs in virtual time
    ex, _, note = build_executive(cfg, seed=args.seed, realtime=realtime, calibration=args.calibration,
                                  blackbox_dir=args.blackbox_dir, allow_uncalibrated=args.allow_uncalibrated,
                                  log_stream=io.StringIO() if args.quiet else sys.stderr, script=False,
                                  sequence=False)
    try:
        target, source = plan_jog(ex, axis=args.axis, leg=args.leg, by=args.by, hold_s=args.hold)
    except JogRefused as exc:
        ex.shutdown()
        raise UsageError(f"refused: {exc}") from exc
    try:
        res = run_jog(ex, target, source, realtime=realtime)
    except DriverInitError as exc:  # the bridge or board is not there: bad setup, not a crash
        raise UsageError(f"driver.{cfg.driver.backend}: {exc}") from exc
    if res.outcome.startswith("engage refused"):
        raise UsageError(f"refused: jog {target.what}: {res.outcome}")
    _print(res, note, args.json)
    return 0 if res.ok else 1


def _print(res: Any, note: str, as_json: bool) -> None:
    t = res.target
    out = {"jog": t.what, "by": t.by, "unit": t.unit, "outcome": res.outcome, "final_state": res.final_state,
           "target_pose_m_rad": t.pose_m_rad.tolist(), "held_pose_m_rad": res.held_pose_m_rad.tolist(),
           "target_lengths_m": t.lengths_m.tolist(), "held_lengths_m": res.held_lengths_m.tolist(),
           "faults": res.faults, "blackboxes": res.blackboxes, "calibration": note}
    if as_json:
        print(json.dumps(out, indent=2))
        return
    print(f"jog {t.what} by {t.by:+g} {t.unit}: {res.outcome} (final state {res.final_state}); calibration: {note}")
    print("           surge mm  sway mm  heave mm  roll deg pitch deg  yaw deg")
    scale = np.array([1e3] * 3 + [np.degrees(1.0)] * 3)
    for name, pose in (("target", t.pose_m_rad), ("held", res.held_pose_m_rad),
                       ("error", res.held_pose_m_rad - t.pose_m_rad)):
        print(f"{name:>8} " + " ".join(f"{v:9.3f}" for v in pose * scale))
    print("legs mm " + " ".join(f"{1e3 * (h - g):+9.3f}" for h, g in zip(res.held_lengths_m, t.lengths_m))
          + "   (held - target)")
    for line in res.faults:
        print(f"fault {line}")
    for path in res.blackboxes:
        print(f"black box {path}")
