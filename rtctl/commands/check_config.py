"""``rtctl check-config FILE``: print OK or the error; exit 0 or 2."""

from __future__ import annotations

import argparse

from rtctl import config


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("check-config", help="validate a rig config file (merged over the built-in default)")
    p.add_argument("file", help="YAML config file")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cfg = config.load(args.file)  # ConfigError -> exit 2 in rtctl.cli
    print(f"OK: {args.file} (rig {cfg.rig_id})")
    return 0
