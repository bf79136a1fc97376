"""``rtctl host-send``: drive the rig over the host UDP stream from a CSV trajectory or a sine.

CSV: header ``t, surge, sway, heave, roll, pitch, yaw`` (s, m, m, m, deg, deg, deg), as ``rtctl run``
reads. Sine: ``--sine AXIS AMPLITUDE FREQ_HZ`` with the amplitude in m (surge, sway, heave) or deg
(roll, pitch, yaw). Exit 0 when the stream was sent (and, with --engage, the daemon engaged), 1
when the daemon did not engage or never replied, 2 for bad input. ``--json`` prints one object on
stdout instead of the summary line (see :func:`report`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from rtctl import config, exitcodes
from rtctl.service import hostproto as hp
from rtctl.service.hostsend import HostSender

_FAULTS = {b: name for name, b in hp.FAULT_BITS.items()}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("host-send", help="stream poses to the daemon's host UDP port (from a CSV or a sine)",
                       description=__doc__.split("\n\n")[0] if __doc__ else None)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--csv", metavar="FILE", help="trajectory CSV (t, surge, sway, heave, roll, pitch, yaw)")
    src.add_argument("--sine", nargs=3, metavar=("AXIS", "AMPLITUDE", "FREQ_HZ"),
                     help="one sine: axis surge|sway|heave|roll|pitch|yaw, amplitude in m or deg, frequency")
    p.add_argument("--duration", type=float, metavar="S", help="seconds to stream (default: the CSV's length; sine: 10)")
    p.add_argument("--rate", type=float, default=60.0, metavar="HZ", help="datagrams per second, 30-1000 (default 60)")
    p.add_argument("--ramp", type=float, default=1.0, metavar="S", help="sine: fade-in time (default 1 s)")
    p.add_argument("--to", metavar="ADDR:PORT", help="daemon address (default: service.host bind_address:port)")
    p.add_argument("--config", metavar="FILE", help="rig config to take the address from (default: "
                   f"${config.ENV_VAR}, else {config.SYSTEM_PATH} if it exists, else the built-in default)")
    p.add_argument("--engage", action="store_true", help="send ENGAGE first and wait for ENGAGED")
    p.add_argument("--park", action="store_true", help="send PARK at the end")
    p.add_argument("--wait", type=float, default=60.0, metavar="S", help="--engage: seconds to wait (default 60)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.set_defaults(func=run)


def _target(args: argparse.Namespace) -> tuple[str, int]:
    from rtctl.cli import UsageError

    if args.to:
        host, sep, port = args.to.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise UsageError(f"--to: expected ADDRESS:PORT, got {args.to!r}")
        return host.strip("[]"), int(port)
    h = config.load(config.discover(args.config)[0]).service.host   # --config > $RTCTL_CONFIG > /etc/rtctl
    return h.bind_address, h.port


def _trajectory(args: argparse.Namespace):
    from rtctl import trajectory as tr
    from rtctl.cli import UsageError

    try:
        if args.csv:
            traj = tr.load_csv(args.csv)
            return traj, args.duration if args.duration is not None else traj.duration_s
        axis, amp_s, freq_s = args.sine
        if axis not in tr.AXES:
            raise UsageError(f"--sine: axis must be one of {', '.join(tr.AXES)}, got {axis!r}")
        try:
            amp, freq = float(amp_s), float(freq_s)
        except ValueError:
            raise UsageError(f"--sine: amplitude and frequency must be numbers, got {amp_s!r} {freq_s!r}") from None
        if not (math.isfinite(amp) and math.isfinite(freq) and 0 < freq <= 50):
            raise UsageError(f"--sine: frequency must be in (0, 50] Hz, got {freq_s}")
        if tr.AXES.index(axis) >= 3:
            amp = math.radians(amp)
        duration = args.duration if args.duration is not None else 10.0
        return tr.Sine(axis, amp, freq, duration, ramp_s=max(0.0, args.ramp)), duration
    except tr.TrajectoryError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    from rtctl.cli import UsageError

    if not 30.0 <= args.rate <= 1000.0:
        raise UsageError(f"--rate must be in [30, 1000] Hz, got {args.rate:g}")
    if args.duration is not None and not 0 < args.duration <= 86400:
        raise UsageError(f"--duration must be in (0, 86400] s, got {args.duration:g}")
    traj, duration = _trajectory(args)
    address, port = _target(args)

    def pose_at(t: float) -> tuple[float, ...]:
        return tuple(float(v) for v in traj.sample_many([t])[0][0])

    sender = HostSender(address, port)
    error = ""
    try:
        first = pose_at(0.0)
        if args.engage:
            sender.send(hp.CMD_ENGAGE, first)
            if not sender.wait_state(("ENGAGED",), first, args.rate, args.wait):
                error = (f"the daemon did not engage within {args.wait:g} s (last state {sender.summary.last_state}, "
                         f"faults {_bits(sender.summary.last_fault_bits)})")
        if not error:
            sender.stream(pose_at, duration, args.rate)
            if args.park:
                sender.send(hp.CMD_PARK, pose_at(duration))
            sender.wait_state((), pose_at(duration), args.rate, 0.1)  # collect the last replies
    finally:
        sender.close()
    s = sender.summary
    if not error and s.replies == 0:
        error = (f"no reply from {address}:{port} (is the daemon running with service.host.enabled, "
                 "and is this host its service.host.source_address?)")
    code = exitcodes.FAILED if error else exitcodes.OK
    if args.json:
        print(json.dumps(report(s, address, port, error, code)))
    else:
        print(f"sent {s.sent} datagrams to {address}:{port}, {s.replies} replies; daemon state {s.last_state}, "
              f"dropped {s.dropped_by_daemon}, faults {_bits(s.last_fault_bits)}")
    if error:
        print(f"rtctl host-send: {error}", file=sys.stderr)
    return code


def report(s, address: str, port: int, error: str, exit_code: int) -> dict:
    """``rtctl host-send --json``: ok, exit_code, error ("" when ok), to (address:port), sent,
    replies, bad_replies, daemon_state (the newest reply's), dropped_by_daemon, faults (names)."""
    return {"ok": not error, "exit_code": exit_code, "error": error, "to": f"{address}:{port}", "sent": s.sent,
            "replies": s.replies, "bad_replies": s.bad_replies, "daemon_state": s.last_state,
            "dropped_by_daemon": s.dropped_by_daemon,
            "faults": _fault_names(s.last_fault_bits)}


def _fault_names(bits: int) -> list[str]:
    return [_FAULTS.get(b, "other") for b in range(32) if bits >> b & 1]


def _bits(bits: int) -> str:
    return ", ".join(_fault_names(bits)) or "none"
