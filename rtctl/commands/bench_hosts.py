"""``rtctl bench hosts``: the host interfaces' figures (issue 25), in virtual time on the simulated
rig through the real receivers: per protocol the delay from a 60 Hz host's step to the reference
moving, to 1 mm of true motion and to 1 mm of motion in the replies the host reads; and a random-host
property run per protocol (``--property-s``)."""

from __future__ import annotations

import math
import struct
from typing import Any

import argparse
import json
import time

from rtctl.cli import UsageError

__all__ = ["reported_delay", "datagram", "reply_heave", "register_bench", "PROTOCOL_NAMES"]

PROTOCOL_NAMES = ("rtctl", "moog-2000e", "moog-mbe", "template")
#: The interfaces that answer (measured against a real daemon with --realtime).
REPLYING = ("rtctl", "moog-2000e", "moog-mbe")


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hosts", help="host interfaces: host-to-motion delay, replies, random hosts per protocol")
    p.add_argument("--property-s", type=float, default=600.0,
                   help="seconds of simulated random host behaviour per protocol (default 600; 0: skip)")
    p.add_argument("--realtime", action="store_true",
                   help="also measure against a real `rtctl serve` over loopback (rtctl, moog-2000e, moog-mbe)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def realtime_delay(protocol: str, steps: int = 3) -> dict[str, Any]:
    """Against ``rtctl serve --host-protocol PROTOCOL`` on the embedded simulated rig in real time,
    over loopback, a 60 Hz host: ENGAGE, rest, then ``steps`` 20 mm heave steps up and back; per
    step the time from its first datagram to the first reply showing 1 mm (ms), and every reply's
    latency (send to receive, ms). Real time: the machine's scheduling is in the figures."""
    import os
    import signal
    import socket
    import subprocess
    import sys
    import tempfile

    import numpy as np

    from rtctl.service.client import ControlClientError, request

    tmp = tempfile.mkdtemp(prefix="rtctl-bench-hosts-")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sock = os.path.join(tmp, "ctl.sock")
    p = subprocess.Popen([sys.executable, "-m", "rtctl", "serve", "--socket", sock, "--host-protocol", protocol,
                          "--host-port", str(port)], cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    class _Rig:   # what datagram() needs of a rig
        def __init__(self) -> None:
            from rtctl import config as rconfig

            self.cfg = rconfig.load_dict({})
            self.t0 = time.monotonic()

        @property
        def t_s(self) -> float:
            return time.monotonic() - self.t0

    rig = _Rig()
    host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    host.settimeout(1.0)
    seq = [0]
    lat: list[float] = []

    def send(pose, command="pose") -> tuple[str, float]:
        seq[0] += 1
        t0 = time.perf_counter()
        host.sendto(datagram(protocol, rig, pose, seq[0], command), ("127.0.0.1", port))
        data = host.recv(256)
        lat.append(time.perf_counter() - t0)
        if protocol == "rtctl":
            from rtctl.service import hostproto as hp

            r = hp.decode_reply(data)
            state = {v: k for k, v in hp.STATE_CODES.items()}.get(r.state, "?")
        elif protocol == "moog-mbe":
            from rtctl.service.hosts.moogmbe import decode_response

            w = decode_response(data)["state"]
            state = {0: "POWER_UP", 1: "IDLE", 2: "ENGAGING", 3: "ENGAGED", 4: "PARKING"}.get(w, "FAULT")
        else:
            w = struct.unpack(">III6fI", data)[2] & 0x0F
            state = {0: "POWER_UP", 1: "IDLE", 2: "ENGAGING", 3: "ENGAGED", 7: "PARKING"}.get(w, "FAULT")
        return state, reply_heave(protocol, rig, data)

    def stream(pose, seconds: float, until=None):
        end = time.monotonic() + seconds
        nxt = time.monotonic()
        while time.monotonic() < end:
            out = send(pose)
            if until is not None and until(out):
                return out
            nxt += 1 / 60
            time.sleep(max(0.0, nxt - time.monotonic()))
        return out

    try:
        end = time.monotonic() + 90
        while time.monotonic() < end:
            try:
                if request(sock, {"cmd": "status"}).get("status", {}).get("state") == "IDLE":
                    break
            except ControlClientError:
                if p.poll() is not None:
                    raise RuntimeError("rtctl serve exited")
            time.sleep(0.1)
        rest = (0.0,) * 6
        up = (0.0, 0.0, STEP_M, 0.0, 0.0, 0.0)
        stream(rest, 1.0)
        send(rest, "engage")
        st = stream(rest, 20.0, until=lambda o: o[0] == "ENGAGED")
        if st[0] != "ENGAGED":
            return {"protocol": protocol, "error": f"not engaged: {st[0]}"}
        lat.clear()
        delays = []
        target = rest
        for _ in range(steps):
            _, z0 = stream(target, 1.5)
            target = up if target is rest else rest
            t0 = time.perf_counter()
            out = stream(target, 1.0, until=lambda o: abs(o[1] - z0) >= 1e-3)
            delays.append((time.perf_counter() - t0) * 1e3 if abs(out[1] - z0) >= 1e-3 else math.nan)
        send(rest, "park")
        l_ms = np.array(lat) * 1e3
        return {"protocol": protocol, "reported_1mm_ms": [round(d, 1) for d in delays],
                "reply_latency_ms": {"median": round(float(np.median(l_ms)), 3),
                                     "p99": round(float(np.percentile(l_ms, 99)), 3), "max": round(float(l_ms.max()), 3),
                                     "replies": int(l_ms.size)}}
    finally:
        host.close()
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()


def run(args: argparse.Namespace) -> int:
    if not 0.0 <= args.property_s <= 36000.0:
        raise UsageError(f"--property-s must be in [0, 36000] s, got {args.property_s!r}")
    from rtctl.experiments.host_random import run_episode

    res: dict[str, Any] = {"delay": {p: reported_delay(p) for p in PROTOCOL_NAMES},
                           "delay_snapshot_replies": reported_delay("rtctl", fresh=False)}
    if args.realtime:
        res["realtime"] = {p: realtime_delay(p) for p in REPLYING}
    if args.property_s > 0:
        res["property"] = {}
        for proto in PROTOCOL_NAMES:
            eps, left, seed = [], args.property_s, 1
            wall0 = time.perf_counter()
            while left > 1e-9:
                d = min(100.0, left)
                eps.append(run_episode(seed, d, None, proto).as_dict())
                left -= d
                seed += 1
            res["property"][proto] = {
                "simulated_s": args.property_s, "wall_s": round(time.perf_counter() - wall0, 1), "episodes": len(eps),
                "faults": sum(len(e["faults"]) for e in eps), "misses": sum(len(e["misses"]) for e in eps),
                "held_targets": sum(e["checked_holds"] for e in eps),
                "outside_envelope": sum(e["limited_holds"] for e in eps),
                "worst_reach_mm": round(max(e["reach_m"] for e in eps) * 1e3, 4),
                "datagrams_accepted": sum(e["counts"].get("accepted", 0) for e in eps)}
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print("host-to-motion delay, 60 Hz host, 20 mm heave step (virtual time, ms from its first datagram):")
    print(f"  {'protocol':<12}{'reference':>10}{'1 mm true':>11}{'1 mm in reply':>15}{'reply vs newest':>17}")
    for name, d in [*res["delay"].items(), ("rtctl (snapshot)", res["delay_snapshot_replies"])]:
        rep = "no reply" if math.isnan(d["reported_1mm_ms"]) else f"{d['reported_1mm_ms']:.0f}"
        print(f"  {name:<12}{d['reference_moves_ms']:>10.0f}{d['true_1mm_ms']:>11.0f}{rep:>15}"
              f"{d['reply_vs_newest_m'] * 1e3:>14.3f} mm")
    for name, rt in res.get("realtime", {}).items():
        print(f"real time, rtctl serve over loopback, {name}: 1 mm in a reply {rt.get('reported_1mm_ms')} ms after "
              f"each step's first datagram; reply latency {rt.get('reply_latency_ms')}")
    for name, pr in res.get("property", {}).items():
        print(f"random hosts, {name}: {pr['simulated_s']:.0f} s simulated in {pr['wall_s']} s, {pr['faults']} faults, "
              f"{pr['misses']} misses of {pr['held_targets']} held targets ({pr['outside_envelope']} outside the "
              f"envelope), worst reach {pr['worst_reach_mm']} mm, {pr['datagrams_accepted']} datagrams")
    return 0

STEP_M = 0.02


def datagram(protocol: str, rig: Any, pose: tuple[float, ...], seq: int, command: str = "pose") -> bytes:
    """What a host of ``protocol`` sends for ``pose`` (rtctl frame, m and rad) or a command."""
    if protocol == "rtctl":
        from rtctl.service import hostproto as hp

        word = {"pose": hp.CMD_NEW_POSE, "engage": hp.CMD_ENGAGE, "park": hp.CMD_PARK}[command]
        return hp.encode_command(word, seq, int(rig.t_s * 1e6) + seq, pose)
    if protocol == "moog-2000e":
        from rtctl.service.hosts.moog2000e import COMMAND, MCW, to_moog

        word = {"pose": MCW["NEW_POSITION"], "engage": MCW["ENGAGE"], "park": MCW["PARK"]}[command]
        return COMMAND.pack(word, *to_moog(pose, rig.cfg.service.host.moog_neutral_heave_m), 0)
    if protocol == "moog-mbe":
        from rtctl.service.hosts.moog import frame_to_moog
        from rtctl.service.hosts.moogmbe import MCW as MBE_MCW
        from rtctl.service.hosts.moogmbe import encode_command

        word = {"pose": MBE_MCW["NULL"], "engage": MBE_MCW["ENGAGE"], "park": MBE_MCW["DISENGAGE"]}[command]
        m = frame_to_moog(pose, rig.cfg.service.host.moog_neutral_heave_m)
        return encode_command(word, (m["roll"], m["pitch"], m["yaw"], m["surge"], m["lateral"], m["heave"]), seq, 60)
    if protocol == "template":
        from rtctl.service.hosts.template import encode_packet

        ad = rig.rx.adapter
        if command == "engage" and ad.start:
            return ad.start
        if command == "park" and ad.stop:
            return ad.stop
        g = rig.cfg.geometry
        legs = rig.platform.inverse_kinematics(list(pose))
        t = ad.template
        vals = [round((l - g.length_min_m) / (g.length_max_m - g.length_min_m) * t.full_scale(k))
                for k, l in enumerate(legs)]
        return encode_packet(t, vals)
    raise ValueError(protocol)


def reply_heave(protocol: str, rig: Any, data: bytes | None) -> float:
    """The heave (rtctl frame, m) a host reads in a reply; NaN for a protocol that answers nothing."""
    if data is None:
        return math.nan
    if protocol == "rtctl":
        from rtctl.service import hostproto as hp

        return hp.decode_reply(data).pose[2]
    if protocol == "moog-2000e":
        fb = struct.unpack(">III6fI", data)[3:9]
        return rig.cfg.service.host.moog_neutral_heave_m - fb[2]
    if protocol == "moog-mbe":
        from rtctl.service.hosts.moogmbe import decode_response

        return rig.cfg.service.host.moog_neutral_heave_m - decode_response(data)["dof"][5]
    raise ValueError(protocol)


def reported_delay(protocol: str, override: dict | None = None, fresh: bool = True) -> dict[str, Any]:
    """A 60 Hz host streams rest for 1 s, then a 20 mm heave step (its first datagram at t = 0):
    when the reference moves, when the true platform has moved 1 mm, when a reply first shows 1 mm
    (ms), and how many cycles old the reply's pose is. ``fresh=False``: replies from the status
    snapshot (every 50 cycles), as before issue 25, for comparison."""
    from rtctl.experiments.host_random import HostRig
    from rtctl.executive.states import State

    ov = {"service": {"host": {"enabled": True, "protocol": protocol}}}
    if protocol == "template":
        ov["service"]["host"]["template"] = {"start": "S", "stop": "E"}
    rig = HostRig(1, _merge(ov, override or {}))
    ex, plant, rx = rig.ex, rig.plant, rig.rx
    if not fresh:
        rx.latest = None
    seq = [0]

    def send(pose, command="pose"):
        seq[0] += 1
        rx.handle(datagram(protocol, rig, pose, seq[0], command), ("127.0.0.1", 40000), rig.t_s)
        return rx.reply()

    try:
        rest, step = (0.0,) * 6, (0.0, 0.0, STEP_M, 0.0, 0.0, 0.0)
        while rig.t_s < 0.5 and ex.state is not State.IDLE:
            rig.cycle()
        send(rest, "engage")
        n = 0
        while ex.state is not State.ENGAGED and rig.t_s < 10.0 and ex.state is not State.FAULT:
            if n % 17 == 0:
                send(rest)
            rig.cycle()
            n += 1
        for n in range(1000):
            if n % 17 == 0:
                send(rest)
            rig.cycle()
        z0_ref, z0_true = float(ex.reference.pose[2]), float(plant.truth.pose[2])
        z0_rep = reply_heave(protocol, rig, send(rest)) if rx.adapter.replies else math.nan
        t_ref = t_true = t_rep = math.nan
        age, stale = 0, 0.0
        for n in range(600):
            if n % 17 == 0:
                out = send(step)
                if out is not None:   # the reply's pose against the cycle just run (the newest)
                    stale = max(stale, abs(reply_heave(protocol, rig, out) - float(ex.pose[2])))
                if out is not None and math.isnan(t_rep):
                    if abs(reply_heave(protocol, rig, out) - z0_rep) >= 1e-3:
                        t_rep = n * rig.dt
                    if rx.latest is not None:
                        age = max(age, ex.cycle - 1 - rx.latest.read().cycle)
            rig.cycle()
            if math.isnan(t_ref) and abs(ex.reference.pose[2] - z0_ref) > 1e-6:
                t_ref = n * rig.dt
            if math.isnan(t_true) and abs(plant.truth.pose[2] - z0_true) >= 1e-3:
                t_true = n * rig.dt
        return {"protocol": protocol, "reference_moves_ms": t_ref * 1e3, "true_1mm_ms": t_true * 1e3,
                "reported_1mm_ms": t_rep * 1e3, "reply_age_cycles": age, "reply_vs_newest_m": stale, "faults": len(ex.fault_log),
                "state": ex.state.name}
    finally:
        ex.shutdown()


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out
