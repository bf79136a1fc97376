"""``rtctl bench TARGET ...``: timing benchmarks (never run as timed unit tests).

Each target is a module with ``register_bench(subparsers)``; add yours to ``BENCH_MODULES``.
"""

from __future__ import annotations

import argparse
import importlib

BENCH_MODULES = [
    "rtctl.commands.bench_model",
    "rtctl.commands.bench_loop",
    "rtctl.commands.bench_plant",
    "rtctl.commands.bench_driver",
    "rtctl.commands.bench_control",
    "rtctl.commands.bench_soak",
    "rtctl.commands.bench_motion",
    "rtctl.commands.bench_hosts",
    "rtctl.commands.bench_mda",
    "rtctl.commands.bench_tracking",
    "rtctl.commands.bench_descent",
]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="timing benchmarks: " + ", ".join(m.rsplit("_", 1)[-1] for m in BENCH_MODULES))
    targets = p.add_subparsers(dest="target", metavar="TARGET", parser_class=type(p))
    targets.required = True
    for name in BENCH_MODULES:
        importlib.import_module(name).register_bench(targets)
