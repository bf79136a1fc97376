"""``rtctl tracking FILE [--json]``: the tracking error of a recording (``rtctl serve``'s, ``rtctl run``'s).

The one definition of :mod:`rtctl.tracking` (docs/tracking.md, "The tracking error"): against the
recorded source target and the generator's output, on the FK pose the recording holds (a recording
has no true pose), over ENGAGED less its first 0.2 s.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from rtctl.cli import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tracking", help="the tracking error of a recording (docs/tracking.md)",
                       description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("file", metavar="FILE", help="a recording or black box (.parquet, or a crash journal .arrows)")
    p.add_argument("--source-duration", type=float, default=None, metavar="S",
                   help="the setpoint source's length in s (a CSV's): the window ends there (default: "
                        "each stretch of ENGAGED to its end)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def format_table(s: dict[str, Any]) -> str:
    """The summary as lines: one per reference, rms and max per axis in mm and degrees."""
    lines = [f"tracking error: pose = {s['pose_note']}; {s['cycles']} cycles ({s['window']})"]
    for ref in ("target", "generator"):
        r = s.get(ref)
        if r is None:
            lines.append(f"  against the {ref}: not recorded")
            continue
        for kind in ("rms", "max"):
            cells = []
            for key, v in r[kind].items():
                lin = key.endswith("_m")
                cells.append(f"{key.rsplit('_', 1)[0]} " + ("—" if v is None else
                                                            f"{v * (1e3 if lin else math.degrees(1.0)):.4f}"
                                                            f"{' mm' if lin else '°'}"))
            lines.append(f"  against the {ref:9s} {kind}: " + ", ".join(cells))
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from rtctl import tracking
    from rtctl.executive.recording import RecordingError
    from rtctl.executive.telemetry import load_recording

    if args.source_duration is not None and not (math.isfinite(args.source_duration) and args.source_duration > 0):
        raise UsageError(f"--source-duration must be positive seconds, got {args.source_duration!r}")
    try:
        d = load_recording(args.file)
    except (OSError, RecordingError) as exc:
        raise UsageError(f"{args.file}: {getattr(exc, 'strerror', None) or exc}") from None
    summary = tracking.from_recording(d, source_duration_s=args.source_duration)
    if summary["cycles"] == 0:
        raise UsageError(f"{args.file}: no ENGAGED cycles to judge (the recording never engaged)")
    print(json.dumps(summary, indent=2) if args.json else format_table(summary), end="" if not args.json else "\n")
    return 0
