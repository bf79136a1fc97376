"""The bridge firmware's linux build (firmware/board/linux) as a bridge for tests and ``rtctl
bridge-sim --firmware``: the firmware process on the wire, the plant behind its analog side
(sim_backend/analog_frontend.py).

``with FirmwareBridge(config, "can" | "serial", plant_factory) as br:`` is a drop-in for
sim_backend.bridge_harness.EmulatedBridge: the same ``config``, ``state()``, ``set_fault()``,
``set_estop()``, ``alive()`` and ``proc`` (here the firmware process: ``join``, ``exitcode``). The
front end runs in a forked child (its own interpreter lock, as the emulator), the firmware is a
child of the caller. Wire faults are injected by the firmware's linux transport, never its core.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import random
import shutil
import signal
import socket
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rtctl.config import load_dict

from .analog_frontend import AnalogFrontEnd
from .bridge_faults import WireFault
from .bridge_harness import (HIL_PRIORITY, BridgeHandle, hil_override, pin_cpus, plant_state, realtime_priority,
                             spare_cpus)

__all__ = ["FirmwareBridge", "FIRMWARE_DIR", "default_firmware", "build_firmware", "firmware_args", "serve"]

FIRMWARE_DIR = Path(__file__).resolve().parents[1] / "firmware"


def default_firmware(variant: str = "linux") -> Path:
    """Where ``make -C firmware`` puts the linux build (``variant`` "linux-asan": ``make asan``)."""
    return FIRMWARE_DIR / "build" / variant / "rtctl-bridge"


def build_firmware(target: str = "all", timeout_s: float = 120.0) -> subprocess.CompletedProcess:
    """``make -C firmware TARGET``; the completed process (check its returncode)."""
    return subprocess.run(["make", "-s", "-C", str(FIRMWARE_DIR), target], capture_output=True, text=True,
                          timeout=timeout_s)


def firmware_args(firmware: str | Path, config, analog: str, *, transport: str | None = None,
                  link: str | None = None, realtime: int = 0) -> list[str]:
    """The firmware's command line for ``transport`` (default: the config's driver.backend) as the
    config's driver section sets it up (``link``: the serial pty's path)."""
    d = config.driver
    args = [str(firmware), "--analog", analog, "--watchdog-ms", repr(float(d.hardware_watchdog_ms))]
    if (transport or d.backend) == "can":
        if d.can.interface == "udp_multicast":
            args += ["--can", d.can.channel, "--port", str(d.can.udp_port)]
        elif d.can.interface == "socketcan":
            args += ["--socketcan", d.can.channel]
        else:
            raise ValueError(f"driver.can.interface {d.can.interface!r}: the firmware's linux build serves "
                             "udp_multicast or socketcan")
        args += ["--fd"] if d.can.fd else []
    else:
        args += ["--serial", link or d.serial.port]
    if realtime:
        args += ["--realtime", str(realtime)]
    return args


class _FirmwareProcess:
    """The firmware's Popen with the multiprocessing.Process calls the tests use."""

    def __init__(self, popen: subprocess.Popen) -> None:
        self.popen = popen
        self.pid = popen.pid

    def join(self, timeout: float | None = None) -> None:
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            pass

    @property
    def exitcode(self) -> int | None:
        return self.popen.poll()

    def is_alive(self) -> bool:
        return self.popen.poll() is None

    def kill(self) -> None:
        if self.is_alive():
            self.popen.kill()


def _child(config, listener: socket.socket, plant_factory, conn, cpus) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pin_cpus(cpus)
    realtime_priority()
    gc.freeze()
    gc.disable()
    conn.send("listening")
    listener.settimeout(20.0)
    try:
        sock, _ = listener.accept()
    except OSError:
        conn.send("no firmware")
        return
    fe = AnalogFrontEnd(config, sock, plant_factory(config))
    if not fe.wait(lambda: fe.ready, 20.0):
        conn.send("firmware not ready")
        return
    conn.send("ready")
    while True:
        if conn.poll(0):
            cmd, arg = conn.recv()
            if cmd == "stop":
                fe.stop()
                break
            if cmd == "fault":
                fe.set_fault(arg)
            elif cmd == "estop":
                fe.set_inputs(estop=bool(arg))
            elif cmd == "supply_low":
                fe.set_inputs(supply_low=bool(arg))
            elif cmd == "chain":
                fe.set_inputs(**arg)
            elif cmd == "inject":
                fe.plant.inject(arg)
            fw = fe.query() if not fe.closed else None
            st = {"enabled": fe.enabled, "currents_ma": list(fe.currents_ma), "events": list(fe.events),
                  "max_stall_s": fe.max_stall_s, "stall_log": list(fe.stall_log), "alive": fw is not None,
                  "tripped": None, "commands": None, "watchdog_trips": None, "frames_sent": None,
                  "frame_errors": None, "version": None, "pump_run": fe.pump_run, "dump_closed": fe.dump_closed,
                  **plant_state(fe.plant)}
            st.update(fw or {})
            conn.send(st)
        fe.poll(0.002)
    conn.send({"stopped": True, "events": list(fe.events), "stall_log": list(fe.stall_log)})


class FirmwareBridge(BridgeHandle):
    """The firmware's linux build with the plant behind it (module docstring). ``firmware``: the
    executable (default: firmware/build/linux/rtctl-bridge)."""

    _who = "the analog front end"

    def __init__(self, config_override: dict[str, Any] | None, transport: str,
                 plant_factory: Callable[[Any], Any], *, fd: bool = False, port: int | None = None,
                 cpus: set[int] | None = None, firmware: str | Path | None = None, realtime: int = HIL_PRIORITY) -> None:
        """``realtime``: the firmware's SCHED_FIFO priority with mlockall (0: neither; a sanitizer
        build must not lock its shadow memory)."""
        if transport not in ("can", "serial"):
            raise ValueError(f"transport must be can or serial, not {transport!r}")
        self.transport = transport
        self.firmware = Path(firmware) if firmware else default_firmware()
        self._override = config_override or {}
        self._plant_factory = plant_factory
        self._fd = fd
        self._port = port or random.randrange(20000, 60000)
        self._cpus = cpus
        self._realtime = realtime
        self.stderr = ""        # the firmware's stderr, once it has exited
        self.proc: _FirmwareProcess | None = None
        self._fe: mp.Process | None = None
        self._dir: str | None = None

    def __enter__(self) -> "FirmwareBridge":
        if not os.access(self.firmware, os.X_OK):
            raise RuntimeError(f"no firmware build at {self.firmware}: run make -C firmware")
        self._dir = tempfile.mkdtemp(prefix="rtctl-fw-")
        link = os.path.join(self._dir, "bridge.pty")
        analog = os.path.join(self._dir, "analog.sock")
        self.config = load_dict(hil_override(self.transport, port=self._port, pty_path=link, fd=self._fd,
                                             extra=self._override))
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        listener.bind(analog)
        listener.listen(1)
        ctx = mp.get_context("fork")
        self._conn, child_conn = ctx.Pipe()
        cpus = self._cpus if self._cpus is not None else spare_cpus(self.config)
        self._fe = ctx.Process(target=_child, args=(self.config, listener, self._plant_factory, child_conn, cpus),
                               daemon=True)
        self._fe.start()
        listener.close()
        try:
            if not self._conn.poll(20.0) or self._conn.recv() != "listening":
                raise RuntimeError("the analog front end did not start")
            popen = subprocess.Popen(firmware_args(self.firmware, self.config, analog, link=link,
                                                   realtime=self._realtime),
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            self.proc = _FirmwareProcess(popen)
            if cpus:
                try:
                    os.sched_setaffinity(popen.pid, cpus)
                except OSError:
                    pass
            if not self._conn.poll(20.0) or self._conn.recv() != "ready":
                err = popen.stderr.read().decode(errors="replace") if popen.poll() is not None else ""
                raise RuntimeError(f"the firmware did not start: {err.strip() or 'no answer'}")
        except BaseException:
            self.__exit__()
            raise
        return self

    def set_supply_low(self, on: bool) -> dict[str, Any]:
        return self._ask("supply_low", on)

    def __exit__(self, *exc: object) -> None:
        if self._fe is not None and self._fe.is_alive():
            try:
                self._conn.send(("stop", None))
            except OSError:
                pass
        if self.proc is not None:
            self.proc.join(3.0)
            self.proc.kill()
            self.proc.join(3.0)
            if self.proc.popen.stderr:
                if self.proc.popen.poll() is not None:
                    self.stderr = self.proc.popen.stderr.read().decode(errors="replace")
                self.proc.popen.stderr.close()
        if self._fe is not None:
            self._fe.join(3.0)
            if self._fe.is_alive():
                self._fe.kill()
                self._fe.join(3.0)
        if self._dir:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None



def serve(firmware: str | Path, cfg, transport: str, plant, fault, *, duration_s: float | None, cpus: set[int] | None,
          fault_on_signal: bool, truth: list | None, emit: Callable[..., None], usage_error: type[Exception]) -> int:
    """``rtctl bridge-sim --firmware PATH``: the firmware on the config's transport with ``plant``
    behind it, in real time, until SIGTERM/SIGINT or ``duration_s``; JSON events through ``emit``
    as the emulator prints them. ``truth``: a list that gets (t_monotonic_s, pose) every 10 ms.
    Returns the exit code (70: the firmware crashed, as the injected crash fault makes it)."""
    import time

    firmware = Path(firmware)
    if not os.access(firmware, os.X_OK):
        raise usage_error(f"--firmware: {firmware} is not an executable (build it with make -C firmware)")
    if transport == "serial":
        link = Path(cfg.driver.serial.port)
        if link.exists() and not link.is_symlink():
            raise usage_error(f"driver.serial.port: {link} exists and is not a symlink; the firmware links its pty "
                              "there, so name a free path (e.g. /tmp/rtctl-bridge.pty)")
    tmp = tempfile.mkdtemp(prefix="rtctl-fw-")
    analog = os.path.join(tmp, "analog.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(analog)
    listener.listen(1)
    try:
        args = firmware_args(firmware, cfg, analog, transport=transport, realtime=HIL_PRIORITY)
    except ValueError as exc:
        raise usage_error(str(exc)) from None
    popen = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stop = {"now": False}

    def on_signal(signum: int, frame: Any) -> None:
        stop["now"] = True

    def on_fault_signal(signum: int, frame: Any) -> None:
        stop["fault_signal"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    if fault_on_signal:
        signal.signal(signal.SIGUSR1, on_fault_signal)
    try:
        listener.settimeout(10.0)
        try:
            sock, _ = listener.accept()
        except OSError:
            popen.kill()
            raise usage_error(f"--firmware {firmware}: did not start: "
                              f"{popen.communicate(timeout=5)[1].decode(errors='replace').strip()}") from None
        fe = AnalogFrontEnd(cfg, sock, plant)
        if not fe.wait(lambda: fe.ready, 10.0):
            popen.kill()
            err = popen.communicate(timeout=5)[1].decode(errors="replace").strip().splitlines()
            raise usage_error(f"--firmware {firmware}: {err[-1] if err else 'not ready within 10 s'}")
        if cpus:                      # this process and the firmware: the CPUs the loop leaves free
            why = pin_cpus(cpus)
            if why is None:
                try:
                    os.sched_setaffinity(popen.pid, cpus)
                except OSError as exc:
                    why = f"CPU affinity {sorted(cpus)} refused for the firmware: {exc}"
            if why is not None:
                raise usage_error(f"--cpus: {why}")
        rt = realtime_priority()
        if fault.mode != "none" and not fault_on_signal:
            fe.set_fault(fault, from_now=False)
        where = ({"interface": cfg.driver.can.interface, "channel": cfg.driver.can.channel, "fd": cfg.driver.can.fd,
                  "udp_port": cfg.driver.can.udp_port} if transport == "can"
                 else {"port": cfg.driver.serial.port, "pty": os.path.realpath(cfg.driver.serial.port)})
        emit(event="ready", transport=transport, **where, watchdog_ms=cfg.driver.hardware_watchdog_ms,
             fault=fault.mode, realtime=rt or "SCHED_FIFO", cpus=sorted(cpus) if cpus else None,
             firmware=str(firmware), firmware_pid=popen.pid)
        t_end = None if duration_s is None else time.monotonic() + duration_s
        printed = 0
        first_cmd_t = None
        fault_t = None
        next_truth = 0.0
        while not stop["now"] and not fe.closed and (t_end is None or time.monotonic() < t_end):
            fe.poll(0.01)
            now = time.monotonic()
            if first_cmd_t is None and fe.samples:
                first_cmd_t = now
                if fault.mode != "none" and not fault_on_signal:
                    fault_t = now + fault.start_s
            if truth is not None and fe.samples and now >= next_truth:
                next_truth = now + 0.01
                truth.append((now, plant.truth.pose))
            if stop.pop("fault_signal", False):
                fe.set_fault(WireFault(fault.mode, rate=fault.rate, start_s=0.0, duration_s=fault.duration_s,
                                       delay_s=fault.delay_s, seed=fault.seed), from_now=True)
                fault_t = now
                emit(event="fault_started", fault=fault.mode, t_monotonic_s=now)
            while printed < len(fe.events):
                t, what = fe.events[printed]
                printed += 1
                emit(event="bridge", t_s=t, what=what)
        if fe.closed:
            code = popen.wait(timeout=5)
            while printed < len(fe.events):
                t, what = fe.events[printed]
                printed += 1
                emit(event="bridge", t_s=t, what=what)
            if code == 70:
                emit(event="crash", what="injected crash: the firmware stops without nulling the valves")
                return 70
            emit(event="error", what=f"the firmware exited with code {code}")
            return 1
        st = fe.query() or {}
        fe.stop()
        popen.wait(timeout=5)
        emit(event="stopped", commands=st.get("commands"), watchdog_trips=st.get("watchdog_trips"),
             frames_sent=st.get("frames_sent"), frame_errors=st.get("frame_errors"),
             max_stall_ms=round(max(fe.max_stall_s, st.get("fw_max_stall_s", 0.0)) * 1e3, 2),
             stalls=fe.stalls + st.get("fw_stalls", 0), stalled_ms=round((fe.stalled_s + st.get("fw_stalled_s", 0.0))
                                                                         * 1e3, 1),
             # each stall over 1 ms of either process: [start on CLOCK_MONOTONIC s, length ms]
             stall_log=[[round(t, 6), round(d * 1e3, 3)] for t, d in sorted(fe.stall_log)],
             fault_t0_monotonic_s=first_cmd_t, fault_start_monotonic_s=fault_t,
             valves_enabled=fe.enabled, currents_ma=[round(float(c), 4) for c in fe.currents_ma])
        return 0
    finally:
        if popen.poll() is None:
            popen.terminate()
            try:
                popen.wait(timeout=3)
            except subprocess.TimeoutExpired:
                popen.kill()
        listener.close()
        shutil.rmtree(tmp, ignore_errors=True)
