"""``rtctl bench soak [--duration S] [--backend sim|can|serial] [--json]``: the daemon ENGAGED for S
seconds with a host stream, periodic recordings, status polling and a dashboard-sized reader;
reports the growth of its RSS, Python heap and file descriptors, its overruns and faults
(:mod:`rtctl.experiments.soak`). Exit 0 when nothing grew beyond noise and nothing faulted, else 1.
"""

from __future__ import annotations

import argparse
import json
import sys


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("soak", help="the daemon for a long time under load: memory, descriptors, overruns, faults")
    p.add_argument("--duration", type=float, default=600.0, metavar="S", help="seconds ENGAGED (default 600)")
    p.add_argument("--backend", choices=("sim", "can", "serial"), default="sim",
                   help="the daemon's embedded simulated rig (default) or a bridge emulator")
    p.add_argument("--sample", type=float, default=5.0, metavar="S", help="seconds between samples (default 5)")
    p.add_argument("--out", default=None, help="working directory (default: a new temporary one)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=run)


def _line(name: str, g: dict, unit: str, fmt: str) -> str:
    if not g:
        return f"{name}: no samples"
    return (f"{name}: {format(g['first'], fmt)} -> {format(g['last'], fmt)} {unit} (max {format(g['max'], fmt)}); "
            f"fit after warm-up {format(g['growth'], '+' + fmt)} {unit} over the run, residual σ "
            f"{format(g['sigma'], fmt)}: {'GROWING' if g['growing'] else 'no growth beyond noise'}")


def run(args: argparse.Namespace) -> int:
    from rtctl.cli import UsageError
    from rtctl.experiments.soak import soak

    if not args.duration >= 10.0:
        raise UsageError(f"--duration must be at least 10 s, got {args.duration!r}")
    if not 0.5 <= args.sample <= args.duration / 3:
        raise UsageError(f"--sample must be within [0.5, duration/3] s, got {args.sample!r}")

    def progress(t_s: float, sample: tuple) -> None:
        print(f"\r{t_s:7.0f} s  RSS {sample[1] / 2**20:7.1f} MiB  fds {sample[2]}", end="", file=sys.stderr, flush=True)

    r = soak(args.duration, args.backend, args.out, sample_s=args.sample,
             progress=None if args.json else progress)
    if args.json:
        print(json.dumps(r, indent=1))
    else:
        print(file=sys.stderr)
        print(f"soak: {r['duration_s']:g} s ENGAGED on {r['backend']}, {r['samples']} samples")
        print(_line("RSS", r["rss_mib"], "MiB", ".1f"))
        print(_line("Python heap", r["heap_blocks"], "blocks", ".0f"))
        print(_line("file descriptors", r["fds"], "", ".0f"))
        print(f"overruns {r['overruns']} (skipped periods {r['skipped_periods']}, longest run "
              f"{r['max_consecutive_overruns']}); faults {r['faults'] or 'none'}; state at the end {r['state']}")
        print(f"recordings {r['recordings']} (read back {r['recordings_read']}, {r['rows_read']} rows); readers "
              + ", ".join(f"{k} {v['calls']} calls {v['errors']} errors" for k, v in r["readers"].items()))
        for p in r["problems"]:
            print(f"problem: {p}")
        print("OK" if r["ok"] else "NOT OK")
    return 0 if r["ok"] else 1
