"""``rtctl bridge-sim --transport can|serial [--config FILE]``: the bridge emulator.

A separate process that runs the simulated plant (``sim_backend.plant.HydraulicPlant``) in real
time behind the bridge protocol and the bridge's hardware watchdog, so that ``rtctl run`` with
``deploy/examples/hil-can.yaml`` or ``hil-serial.yaml`` drives it through the real python-can and
pyserial stacks. CAN: the ``driver.can`` bus of the config (``udp_multicast`` between processes on
this host, over loopback). Serial: a pty whose slave is linked at ``driver.serial.port``.
Wire faults can be injected (``--fault``). Prints one JSON line per event; stops on SIGINT/SIGTERM
or after ``--duration``.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import pty
import signal
import sys
import time
import tty
from pathlib import Path
from typing import Any

from rtctl import config as rconfig
from rtctl.cli import UsageError

FAULTS = ("none", "drop", "delay", "duplicate", "corrupt", "wrong_length", "wrong_id", "silent", "crash")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bridge-sim", help="emulate the rig's CAN or serial bridge (simulated plant, real time)")
    p.add_argument("--transport", required=True, choices=("can", "serial"), help="which bridge to emulate")
    p.add_argument("--config", help="rig config YAML (the driver: section names the bus or the pty link)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: run until signalled)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated plant (default 0)")
    p.add_argument("--fault", choices=FAULTS, default="none", help="wire fault to inject into the bridge's frames")
    p.add_argument("--fault-rate", type=float, default=1.0, help="probability that a frame is hit, 0..1 (default 1)")
    p.add_argument("--fault-start", type=float, default=0.0,
                   help="seconds after the host's first command when the fault begins (default 0)")
    p.add_argument("--fault-duration", type=float, default=float("inf"), help="seconds the fault lasts (default: for ever)")
    p.add_argument("--fault-delay-ms", type=float, default=3.0, help="delay of the 'delay' fault, ms (default 3)")
    p.add_argument("--cpus", help="pin the emulator to these CPUs, e.g. 1 or 2,3 (default: those the config's "
                   "executive.cpu_affinity leaves free, if it pins the loop; else no pinning)")
    p.add_argument("--truth", help="write the emulated rig's true pose every 1 ms to this .npz at the end "
                   "(t_monotonic_s, pose_m_rad): for tests and reports")
    p.add_argument("--fault-on-signal", action="store_true",
                   help="the fault begins when this process gets SIGUSR1 (instead of --fault-start), for "
                        "--fault-duration")
    p.add_argument("--firmware", metavar="PATH",
                   help="serve the wire with the bridge firmware's linux build at PATH (make -C firmware builds "
                        "firmware/build/linux/rtctl-bridge) instead of the Python emulator; the plant runs behind "
                        "its analog side (docs/firmware.md)")
    p.set_defaults(func=run)


def _emit(**fields: Any) -> None:
    print(json.dumps(fields), flush=True)


def _serial_link(cfg: Any) -> tuple[Any, Path]:
    from sim_backend.bridge_links import SerialBridgeLink

    link_path = Path(cfg.driver.serial.port)
    if link_path.exists() and not link_path.is_symlink():
        raise UsageError(f"driver.serial.port: {link_path} exists and is not a symlink; the emulator links its pty "
                         "there, so name a free path (e.g. /tmp/rtctl-bridge.pty)")
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    slave_name = os.ttyname(slave)
    tmp = link_path.with_name(link_path.name + ".tmp")
    try:
        if tmp.is_symlink():
            tmp.unlink()
        tmp.symlink_to(slave_name)
        tmp.replace(link_path)
    except OSError as exc:
        raise UsageError(f"driver.serial.port: cannot link {link_path} to the pty {slave_name}: {exc.strerror}") from exc
    link = SerialBridgeLink(master)
    link.keep_open = slave          # the pty lives while this process holds its slave end
    return link, link_path


def _cpus(text: str) -> set[int]:
    try:
        cpus = {int(c) for c in text.split(",")}
    except ValueError:
        raise UsageError(f"--cpus must be CPU numbers separated by commas, e.g. 1 or 2,3, got {text!r}") from None
    have = os.sched_getaffinity(0)
    if not cpus <= have:
        raise UsageError(f"--cpus {text}: CPUs {sorted(cpus - have)} are not available (have {sorted(have)})")
    return cpus


def _run_firmware(args: argparse.Namespace, cfg: Any, fault: Any, cpus: set[int] | None) -> int:
    """--firmware: the firmware's linux build answers on the wire, the plant behind its analog side."""
    from sim_backend.firmware_bridge import serve
    from sim_backend.plant import HydraulicPlant

    if not os.access(args.firmware, os.X_OK):     # before the plant's kernels load (seconds)
        raise UsageError(f"--firmware: {args.firmware} is not an executable (build it with make -C firmware)")
    plant = HydraulicPlant(cfg, seed=args.seed)
    plant.reset()
    plant.step([0.0] * 6, 1e-3)      # compile / warm the kernels before the first command
    plant.measure()
    truth: list | None = [] if args.truth else None
    code = serve(args.firmware, cfg, args.transport, plant, fault, duration_s=args.duration, cpus=cpus,
                 fault_on_signal=args.fault_on_signal, truth=truth, emit=_emit, usage_error=UsageError)
    if args.truth and truth is not None:
        import numpy as np

        np.savez(args.truth, t_monotonic_s=np.array([t for t, _ in truth]),
                 pose_m_rad=np.array([p for _, p in truth]).reshape(-1, 6))
    if code == 70:
        sys.stdout.flush()
        os._exit(70)
    return code


def run(args: argparse.Namespace) -> int:
    from drivers.can_bridge import open_bus
    from sim_backend.bridge_emulator import BridgeCrash, BridgeEmulator
    from sim_backend.bridge_faults import WireFault
    from sim_backend.bridge_harness import pin_cpus, realtime_priority, spare_cpus
    from sim_backend.bridge_links import CanBridgeLink
    from sim_backend.bridge_net import ensure_loopback_multicast

    cfg = rconfig.load(args.config)
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be positive seconds, got {args.duration!r}")
    try:
        fault = WireFault(args.fault, rate=args.fault_rate, start_s=args.fault_start, duration_s=args.fault_duration,
                          delay_s=args.fault_delay_ms * 1e-3, seed=args.seed)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    cpus = _cpus(args.cpus) if args.cpus else spare_cpus(cfg)
    link_path = None
    if args.transport == "can":
        cc = cfg.driver.can
        if cc.interface == "udp_multicast":
            why = ensure_loopback_multicast(cc.channel)
            if why is not None:
                raise UsageError(f"driver.can: the emulated CAN bus needs loopback multicast: {why}")
    if args.firmware:
        return _run_firmware(args, cfg, fault, cpus)
    if args.transport == "can":
        try:
            link = CanBridgeLink(open_bus(cc), fd=cc.fd)
        except Exception as exc:  # noqa: BLE001 - python-can raises many types on a bad interface
            raise UsageError(f"driver.can: cannot open {cc.interface!r} channel {cc.channel!r}: {exc}") from exc
        where = {"interface": cc.interface, "channel": cc.channel, "fd": cc.fd}
        if cc.interface == "udp_multicast":
            where["udp_port"] = cc.udp_port
    else:
        link, link_path = _serial_link(cfg)
        where = {"port": str(link_path), "pty": os.ttyname(link.keep_open)}
    link.fault = fault

    from sim_backend.plant import HydraulicPlant

    plant = HydraulicPlant(cfg, seed=args.seed)
    plant.reset()
    plant.step([0.0] * 6, 1e-3)      # compile / warm the kernels before the first command
    plant.measure()
    emu = BridgeEmulator(cfg, link, plant)
    printed = 0
    stop = {"now": False}

    def on_signal(signum: int, frame: Any) -> None:
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if args.fault_on_signal:
        fault.start_s = float("inf")

        def on_fault_signal(signum: int, frame: Any) -> None:
            now = emu.clock()
            if link.t0 > now:          # no host command yet: the fault clock starts now
                link.t0 = now
            fault.start_s = now - link.t0
            stop["fault_started"] = now

        signal.signal(signal.SIGUSR1, on_fault_signal)
    pinned = pin_cpus(cpus)
    if pinned is not None:
        raise UsageError(f"--cpus: {pinned}")
    rt = realtime_priority()   # HIL_PRIORITY: a real bridge has its own CPU, nothing else preempts it
    truth_t: list[float] = []
    truth_pose: list[Any] = []
    next_truth = 0.0
    gc.collect()
    gc.freeze()
    gc.disable()     # the serving loop makes no reference cycles; refcounting frees all it allocates
    _emit(event="ready", transport=args.transport, **where, watchdog_ms=emu.watchdog_s * 1e3, seed=args.seed,
          fault=args.fault, realtime=rt or "SCHED_FIFO", cpus=sorted(cpus) if cpus else None)
    t_end = None if args.duration is None else time.monotonic() + args.duration
    code = 0
    try:
        while not stop["now"] and (t_end is None or time.monotonic() < t_end):
            if fault.mode == "crash" and fault.active(emu.clock() - link.t0):
                raise BridgeCrash("injected crash")
            emu.poll(emu.next_timeout(emu.clock(), cap_s=0.01))
            if args.truth and emu.commands and emu.clock() >= next_truth:
                next_truth = emu.clock() + 0.001   # every command: a tracking error is judged on it
                truth_t.append(emu.clock())
                truth_pose.append(plant.truth.pose)
            if "fault_started" in stop:
                _emit(event="fault_started", fault=args.fault, t_monotonic_s=stop.pop("fault_started"))
            while printed < len(emu.events):
                t, what = emu.events[printed]
                printed += 1
                _emit(event="bridge", t_s=t, what=what)
    except BridgeCrash:
        _emit(event="crash", what="injected crash: the bridge stops without nulling the valves")
        sys.stdout.flush()
        os._exit(70)
    finally:
        if link_path is not None and link_path.is_symlink():
            link_path.unlink()
    if args.truth:
        import numpy as np

        np.savez(args.truth, t_monotonic_s=np.array(truth_t), pose_m_rad=np.array(truth_pose).reshape(-1, 6))
    _emit(event="stopped", commands=emu.commands, watchdog_trips=emu.watchdog_trips, frames_sent=link.sent,
          frame_errors=link.frame_errors, max_stall_ms=round(emu.max_stall_s * 1e3, 2), stalls=emu.stalls,
          stalled_ms=round(emu.stalled_s * 1e3, 1),
          # each stall over 1 ms: [start on CLOCK_MONOTONIC s, length ms] (the newest 4096)
          stall_log=[[round(t, 6), round(d * 1e3, 3)] for t, d in emu.stall_log],
          fault_t0_monotonic_s=link.t0 if link.t0 != float("inf") else None,
          # when the wire fault began (CLOCK_MONOTONIC s), None if it never did
          fault_start_monotonic_s=link.t0 + fault.start_s if fault.start_s != float("inf") and link.t0 != float("inf")
          else None,
          valves_enabled=emu.enabled, currents_ma=[round(float(c), 4) for c in emu.currents_ma])
    link.close()
    return code
