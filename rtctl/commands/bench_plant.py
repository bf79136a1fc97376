"""``rtctl bench plant [--seconds S] [--config FILE] [--json]``: the simulated plant's real-time
factor and its oil-column natural frequencies against the formula (see sim_backend.benchmark)."""

from __future__ import annotations

import argparse
import json

from rtctl import config as rconfig
from rtctl.cli import UsageError


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plant", help="the simulated plant: real-time factor, natural frequencies")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds at 1 kHz (default 10)")
    p.add_argument("--seed", type=int, default=0, help="plant seed (default 0)")
    p.add_argument("--config", help="rig config YAML (default: built-in)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not 0.01 <= args.seconds <= 3600:
        raise UsageError(f"--seconds must be in [0.01, 3600] s, got {args.seconds!r}")
    from sim_backend import benchmark

    res = benchmark.run(rconfig.load(args.config), seconds=args.seconds, seed=args.seed)
    print(json.dumps(res, indent=2) if args.json else benchmark.format_report(res))
    return 0
