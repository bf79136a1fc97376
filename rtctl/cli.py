"""The ``rtctl`` command line: parse, call, print. Each subcommand lives in ``rtctl/commands/``.

Every command module exposes ``register(subparsers)``, which adds its parser and sets
``func`` to a callable taking the parsed namespace and returning an exit code. Bad input
(:class:`rtctl.config.ConfigError`, :class:`UsageError`) prints one clear line to stderr and exits 2,
never a traceback. Every exit code is in :mod:`rtctl.exitcodes`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from rtctl import __version__, exitcodes
from rtctl.config import ConfigError

# Order is the order of `rtctl --help`.
COMMAND_MODULES = [
    "rtctl.commands.check_config",
    "rtctl.commands.demo",
    "rtctl.commands.model",
    "rtctl.commands.control",
    "rtctl.commands.host_send",
    "rtctl.commands.calibrate",
    "rtctl.commands.jog",
    "rtctl.commands.bridge_sim",
    "rtctl.commands.dbc",
    "rtctl.commands.run",
    "rtctl.commands.serve",
    "rtctl.commands.bench",
    "rtctl.commands.sim",
    "rtctl.commands.qualify",
    "rtctl.commands.cueing",
    "rtctl.commands.export",
    "rtctl.commands.tracking",
]

#: The module of each command where it is not the command's own name (``rtctl status`` is in
#: control.py). ``rtctl COMMAND`` imports that module alone: a client does not pay for numba.
COMMAND_MODULE_OF = {name: "rtctl.commands.control"
                     for name in ("status", "engage", "park", "reset", "estop", "pressurise", "depressurise",
                                  "dashboard", "record")}


def _module_of(command: str) -> str | None:
    name = COMMAND_MODULE_OF.get(command, "rtctl.commands." + command.replace("-", "_"))
    return name if name in COMMAND_MODULES else None


class UsageError(Exception):
    """Bad input from the command line or a file it names; exit code 2."""


def output_dir(path: str) -> Path:
    """``--out``: the directory, created if need be; a UsageError naming it when it cannot be."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create: {exc.strerror or exc}") from None
    return out


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse exits 2 too; keep its one-line style
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser; with ``command`` (the first argument) only that command's module is
    imported, when it names one, so that a short command starts quickly."""
    parser = _Parser(prog="rtctl", description="Controller for hydraulic 6-DOF Gough-Stewart motion platforms.")
    parser.add_argument("--version", action="version", version=f"rtctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    only = _module_of(command) if command else None
    for name in [only] if only else COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from rtctl import logs

    logs.setup()  # structlog and stdlib logging (python-can, numba) rendered alike, journald priorities
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv and not argv[0].startswith("-") else None)
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return exitcodes.USAGE
    try:
        return int(func(args) or 0)
    except (ConfigError, UsageError) as exc:
        print(f"rtctl {args.command}: error: {exc}", file=sys.stderr)
        return exitcodes.USAGE
    except KeyboardInterrupt:
        return exitcodes.INTERRUPTED
    except BrokenPipeError:
        # stdout's reader closed it (| head): say nothing more; point stdout at /dev/null so that
        # the interpreter's own flush at exit does not raise again
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return exitcodes.BROKEN_PIPE


if __name__ == "__main__":  # pragma: no cover
    # Run as a script this file is a second module object, whose UsageError would not be the one
    # the commands raise: dispatch through the imported module instead.
    from rtctl.cli import main as _main

    sys.exit(_main())
