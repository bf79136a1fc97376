"""``rtctl dbc [--config FILE] [--out FILE]``: the CAN DBC of the bridge protocol for this rig.

The signals carry the rig's own scaling (valve rated current and D/A width, transducer ranges,
pressure full scale) and each frame its cycle time, so that bus tools (SavvyCAN, cantools,
candump | cantools decode) show SI values and rates. deploy/bridge.dbc is the default rig's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rtctl import config, exitcodes


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dbc", help="write the CAN DBC of the bridge protocol with this rig's scaling and rates",
                       description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("--config", metavar="FILE", help="rig config (merged over the built-in default)")
    p.add_argument("--out", metavar="FILE", help="file to write (default: stdout)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rtctl.cli import UsageError

    from rtctl.optional import require

    require("cantools", "rtctl dbc")
    cfg = config.load(args.config)  # ConfigError -> exit 2
    from drivers.can_dbc import dbc_string
    text = dbc_string(cfg)         # a converter wider than the wire: ConfigError naming sensors.*_bits
    if not args.out:
        sys.stdout.write(text)
        return exitcodes.OK
    out = Path(args.out)
    if not out.parent.is_dir():
        raise UsageError(f"--out: directory {out.parent} does not exist")
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out} (rig {cfg.rig_id}, {cfg.driver.can.bitrate} bit/s"
          f"{', CAN FD' if cfg.driver.can.fd else ''})", file=sys.stderr)
    return exitcodes.OK
