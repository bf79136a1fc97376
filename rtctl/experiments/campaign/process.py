"""The campaign's process runner: ``rtctl serve`` (and, over a bridge, ``rtctl bridge-sim``) as
subprocesses, driven like a real host: the motion over the host UDP stream, commands and a
recording over the control socket, faults by signals, wire faults by the emulator.

Backends: ``sim`` (the daemon's embedded simulated rig), ``can`` / ``serial`` (the bridge
emulator, configured as ``deploy/examples/hil-*.yaml``). The recording is started over the
socket; the loop time of an injection is the recording's first row time plus the wall time since
the ``record start`` request (the ring cursor is taken when the request is served).
"""

from __future__ import annotations

import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from rtctl import config as rconfig
from rtctl.service import hostproto as hp
from rtctl.service.client import ControlClientError, request
from rtctl.service.hostsend import HostSender

from .cases import INJECT_AFTER_S, Case, motion
from .check import RunData
from .virtual import file_override, fresh_dir, merge

__all__ = ["run_process", "Daemon", "daemon_config", "HostStream", "free_udp_port"]

HOST_RATE_HZ = 200.0
START_S = 240.0      # a process's start-up (imports, compiled kernels from the cache) on a loaded machine
OBSERVE_S = 3.0
SETTLE_WAIT_S = 30.0

#: The daemon over an emulated bridge on this shared machine (as deploy/examples/hil-can.yaml).
HIL = {"driver": {"hardware_watchdog_ms": 250.0, "error_limit": 400, "read_budget_ms": 0.5},
       "executive": {"spin_margin_s": 0.0, "overrun_fault_count": 200, "rt_priority": 85},
       "safety": {"stale_frames_max": 200},
       "sim": {"valve_null_bias_ma": [0.0] * 6},
       # bridge protocol v2 (the default driver.protocol_version) carries the power unit's I/O: the daemon
       # drives the emulated rig's pump and dump valve, as on the simulated backend
       }
FAST = {"executive": {"powerup_frames": 20, "powerup_timeout_s": 30.0}}  # start-up is not what is tested


def _loop_t0_monotonic(events_path: Path) -> float | None:
    """The daemon loop's time 0 on CLOCK_MONOTONIC, from its ``loop_clock`` event (None: not logged)."""
    try:
        lines = events_path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return None
    for line in lines:
        if '"loop_clock"' in line:
            try:
                return float(json.loads(line)["t0_monotonic_s"])
            except (ValueError, KeyError, TypeError):
                return None
    return None


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def daemon_config(backend: str, work: Path, base: dict | None = None) -> tuple[Path, dict]:
    """Write the daemon's (and emulator's) config for ``backend`` into ``work``; (path, mapping)."""
    sock_dir = Path(tempfile.mkdtemp(prefix="rtctl-c-"))   # a socket path must stay short
    over = merge(base or {}, FAST)
    over = merge(over, {"service": {"socket_path": str(sock_dir / "ctl.sock"),
                                    "host": {"enabled": True, "port": free_udp_port()}},
                        "telemetry": {"blackbox_dir": str(work / "blackbox"), "record_dir": str(work)}})
    if backend == "can":
        over = merge(merge(over, HIL), {"driver": {"backend": "can", "can": {
            "interface": "udp_multicast", "channel": "239.74.163.2", "udp_port": random.randrange(20000, 60000),
            "fd": False}}})
    elif backend == "serial":
        over = merge(merge(over, HIL), {"driver": {"backend": "serial", "serial": {"port": str(sock_dir / "bridge.pty")}}})
    if backend != "sim":   # the emulated rig's valves are nulled (sim.valve_null_bias_ma): a file that says so
        over = merge(over, {"control": {"calibration_file": str(_zero_calibration(backend, work))}})
    path = work / "config.yaml"
    import yaml

    path.write_text(yaml.safe_dump(over, sort_keys=False), encoding="utf-8")
    rconfig.load(path)   # refuse a bad config here, not in the child
    return path, over


def _zero_calibration(backend: str, work: Path) -> Path:
    import datetime as _dt

    from rtctl.calibration import Calibration, save_calibration

    cfg = rconfig.load_dict(HIL)
    cal = Calibration(rig_id=cfg.rig_id, created_utc=_dt.datetime.now(_dt.timezone.utc), valve_null_ma=np.zeros(6),
                      valve_null_uncertainty_ma=np.zeros(6), method="the emulated rig's nulls (sim.valve_null_bias_ma)",
                      backend=backend)
    return save_calibration(cal, work / "calibration.yaml")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "rtctl.cli", *args]


class Daemon:
    """``rtctl serve`` (and ``rtctl bridge-sim`` for a bridge backend) as child processes."""

    def __init__(self, backend: str, work: Path, config_path: Path, over: dict,
                 bridge_args: tuple[str, ...] = (), launcher: list[str] | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.backend, self.work, self.config_path, self.over = backend, work, config_path, over
        self.sock = over["service"]["socket_path"]
        self.port = over["service"]["host"]["port"]
        self.bridge: subprocess.Popen | None = None
        self.bridge_lines: list[dict] = []
        env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
        if backend != "sim":
            self._bridge_out = open(work / "bridge.jsonl", "w", encoding="utf-8")
            self.bridge = subprocess.Popen(_cli("bridge-sim", "--transport", backend, "--config", str(config_path),
                                                *bridge_args), stdout=subprocess.PIPE, stderr=open(work / "bridge.err", "w"),
                                           text=True, env=env)
            threading.Thread(target=self._read_bridge, daemon=True).start()
            end = time.monotonic() + START_S
            while not any(d.get("event") == "ready" for d in self.bridge_lines):
                if self.bridge.poll() is not None or time.monotonic() > end:
                    code = self.bridge.poll()
                    if code is None:
                        self.bridge.kill()
                        self.bridge.wait()
                    self._bridge_out.close()
                    raise RuntimeError(f"bridge-sim did not start ({'exit ' + str(code) if code is not None else f'no ready in {START_S:g} s'}): "
                                       f"{(work / 'bridge.err').read_text()[-500:]}")
                time.sleep(0.05)
        self._out = open(work / "daemon.jsonl", "w", encoding="utf-8")
        self._err = open(work / "daemon.err", "w", encoding="utf-8")
        argv = (launcher or _cli()) + ["serve", "--config", str(config_path)]
        self.proc = subprocess.Popen(argv, stdout=self._out, stderr=self._err, cwd=work, env=env)

    def _read_bridge(self) -> None:
        assert self.bridge is not None and self.bridge.stdout is not None
        for line in self.bridge.stdout:
            self._bridge_out.write(line)
            self._bridge_out.flush()
            try:
                self.bridge_lines.append(json.loads(line))
            except ValueError:
                pass

    def status(self, timeout_s: float = 2.0) -> dict | None:
        try:
            a = request(self.sock, {"cmd": "status"}, timeout_s=timeout_s)
        except (ControlClientError, OSError):
            return None
        return a if a.get("ok") else None

    def command(self, req: dict, timeout_s: float = 5.0) -> dict:
        return request(self.sock, req, timeout_s=timeout_s)

    def wait(self, pred: Any, timeout_s: float, poll_s: float = 0.05) -> dict | None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                return None
            a = self.status()
            if a is not None and pred(a["status"]):
                return a
            time.sleep(poll_s)
        return None

    def stop(self, timeout_s: float = 60.0) -> int | None:
        """SIGTERM (if still running) and wait; SIGKILL if it does not go. The exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return self.proc.returncode

    def stop_bridge(self) -> dict | None:
        """Stop the emulator (SIGTERM); its final report (the ``stopped`` event) or None."""
        if self.bridge is None:
            return None
        if self.bridge.poll() is None:
            self.bridge.send_signal(signal.SIGTERM)
        try:
            self.bridge.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.bridge.kill()
            self.bridge.wait()
        time.sleep(0.1)
        return next((d for d in reversed(self.bridge_lines) if d.get("event") == "stopped"), None)

    def close(self) -> None:
        for p in (self.proc, self.bridge):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        for f in (self._out, self._err, getattr(self, "_bridge_out", None)):
            if f is not None:
                f.close()


class HostStream:
    """The host: streams the campaign motion (times ``scale``; from when ``t0`` is set) at
    ``HOST_RATE_HZ`` on a thread."""

    def __init__(self, port: int, duration_s: float = 600.0, scale: float = 1.0) -> None:
        self.sender = HostSender("127.0.0.1", port)
        self.traj = motion(duration_s, scale)
        self.t0: float | None = None      # motion time 0 (monotonic); None: hold pose 0
        self.paused = False
        self.stop_flag = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from sim_backend.bridge_harness import realtime_priority

        # this thread only (Linux): a real host is another machine, not a thread starved on this one
        self.realtime = realtime_priority(30) is None
        period, t_next = 1.0 / HOST_RATE_HZ, time.monotonic()
        tt = np.zeros(1)
        while not self.stop_flag.is_set():
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
            if self.paused:
                continue
            pose = (0.0,) * 6
            if self.t0 is not None:
                tt[0] = time.monotonic() - self.t0
                pose = tuple(float(x) for x in self.traj.euler(tt)[0][0])
            with self._lock:
                try:
                    self.sender.send(hp.CMD_NEW_POSE, pose)
                except OSError:
                    pass

    def send(self, command: int, pose: tuple[float, ...] = (0.0,) * 6) -> None:
        with self._lock:
            self.sender.send(command, pose)

    def raw(self, data: bytes) -> None:
        with self._lock:
            self.sender.sock.sendto(data, self.sender.addr)

    def close(self) -> None:
        self.stop_flag.set()
        self._thread.join(2.0)
        self.sender.close()


class Handle:
    """What a process case's ``inject`` may do."""

    def __init__(self, d: Daemon, host: HostStream) -> None:
        self.d, self.host = d, host
        self.t_signal: dict[str, float] = {}
        self._threads: list[threading.Thread] = []
        self._socks: list[socket.socket] = []

    def signal_daemon(self, sig: int, again_after_s: float | None = None) -> None:
        self.d.proc.send_signal(sig)
        self.t_signal[signal.Signals(sig).name] = time.monotonic()
        if again_after_s is not None:
            time.sleep(again_after_s)
            self.d.proc.send_signal(sig)

    def pause_daemon(self, seconds: float) -> None:
        self.d.proc.send_signal(signal.SIGSTOP)
        time.sleep(seconds)
        self.d.proc.send_signal(signal.SIGCONT)

    def kill_bridge(self) -> None:
        assert self.d.bridge is not None
        self.d.bridge.kill()

    def host_garbage(self, n: int) -> None:
        rng = random.Random(7)
        good = hp.encode_command(hp.CMD_NEW_POSE, 1, 1, (0.0,) * 6)
        for k in range(n):
            kind = k % 3
            if kind == 0:
                data = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 200)))
            elif kind == 1:
                b = bytearray(good)
                b[rng.randrange(len(b))] ^= 0xFF
                data = bytes(b)
            else:
                self.host.sender.seq += 1
                data = hp.encode_command(hp.CMD_NEW_POSE, self.host.sender.seq, int(time.monotonic() * 1e6),
                                         (5.0, 0.0, 0.0, 0.0, 0.0, 0.0))
            self.host.raw(data)
            if k % 50 == 0:
                time.sleep(0.005)

    def host_flood(self, n: int) -> None:
        tt = np.zeros(1)
        for _ in range(n):
            tt[0] = time.monotonic() - (self.host.t0 or time.monotonic())
            pose = tuple(float(x) for x in self.host.traj.euler(tt)[0][0])
            self.host.send(hp.CMD_NEW_POSE, pose)

    def host_silence(self) -> None:
        self.host.paused = True

    def socket_garbage(self) -> None:
        for payload in (b"\x00\xff\xfe garbage \x80\x81\n" * 20, b"{not json\n" * 20, b"[1,2,3]\n{\"cmd\": 5}\n",
                        b"x" * 70000 + b"\n"):
            try:
                with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                    s.settimeout(2.0)
                    s.connect(self.d.sock)
                    s.sendall(payload)
                    time.sleep(0.05)
            except OSError:
                pass

    def socket_stalled(self) -> None:
        for _ in range(5):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            s.connect(self.d.sock)
            s.setblocking(False)
            try:
                s.sendall(b'{"cmd": "status"}\n' * 2000)
            except (BlockingIOError, OSError):
                pass
            self._socks.append(s)

    def close(self) -> None:
        for s in self._socks:
            s.close()


def run_process(case: Case, backend: str, out_dir: Path, config_path: str | None = None) -> RunData:
    """Run one process case on ``backend`` into ``out_dir``."""
    fresh_dir(out_dir)
    cfg_path, over = daemon_config(backend, out_dir.resolve(), merge(file_override(config_path), case.override))
    cfg = rconfig.load(cfg_path)
    bridge_args: tuple[str, ...] = ()
    if "bridge_fault" in case.options:
        bridge_args = ("--fault", case.options["bridge_fault"], "--fault-on-signal", "--fault-delay-ms", "10")
    problems: list[str] = []
    wall0 = time.perf_counter()
    rec_path = (out_dir / "run").resolve()
    t_inject = t_park = None
    exit_code = None
    bridge_report = None
    records_lost = 0
    setup_failures: list[str] = []
    while True:   # the start-up (before any injection) is tried again once if it failed
        try:
            d = Daemon(backend, out_dir, cfg_path, over, bridge_args)
        except RuntimeError as exc:
            d, why = None, str(exc)
        else:
            host = HostStream(d.port)
            h = Handle(d, host)
            why = ""
        if d is None:
            pass
        elif d.wait(lambda s: s["state"] == "IDLE" and s["settled"], START_S) is None:
            a = d.status()
            why = f"the daemon did not reach IDLE settled within {START_S:g} s ({a['status'] if a else 'no status'})"
        else:
            a = d.command({"cmd": "record", "action": "start", "path": rec_path.name})   # in telemetry.record_dir
            if not a.get("ok"):
                why = f"record start refused: {a}"
            else:
                host.send(hp.CMD_ENGAGE)
                if d.wait(lambda s: s["state"] == "ENGAGED", 30.0, poll_s=0.01) is None:
                    a = d.status()
                    why = f"the daemon did not reach ENGAGED ({a['status']['faults'] if a else 'no status'})"
                else:
                    host.t0 = time.monotonic()
                    time.sleep(INJECT_AFTER_S)
                    a = d.status()
                    if a is None or a["status"]["state"] != "ENGAGED":
                        why = (f"not ENGAGED at the injection time: {a['status']['state']} "
                               f"{a['status']['fault_cause']}" if a else "no status at the injection time")
        if not why:
            break
        setup_failures.append(why)
        if d is not None:
            host.close()
            d.stop(10.0)
            d.stop_bridge()
            d.close()
        if len(setup_failures) == 2:
            problems.append("start-up failed twice: " + " / ".join(setup_failures))
            return RunData(case=case, backend=backend, config=cfg, recording=rec_path,
                           blackbox_dir=out_dir / "blackbox", t_inject_s=None, problems=problems,
                           wall_s=time.perf_counter() - wall0, extra={"setup_failures": setup_failures})
        fresh_dir(out_dir)
        cfg_path, over = daemon_config(backend, out_dir.resolve(), merge(file_override(config_path), case.override))
    try:
        t_inj_wall = time.monotonic()
        if "bridge_fault" in case.options:
            assert d.bridge is not None
            d.bridge.send_signal(signal.SIGUSR1)
        case.inject(h)
        if case.end == "bridge_null":
            time.sleep(1.5)
        elif "SIGTERM" in h.t_signal:
            t_park = h.t_signal["SIGTERM"]
            try:
                d.proc.wait(timeout=SETTLE_WAIT_S + 30.0)
            except subprocess.TimeoutExpired:
                problems.append("the daemon did not exit after SIGTERM")
        else:
            deadline = time.monotonic() + OBSERVE_S
            faulted = None
            while time.monotonic() < deadline and faulted is None:
                a = d.status()
                if a is not None and a["status"]["state"] == "FAULT":
                    faulted = a
                if d.proc.poll() is not None:
                    problems.append(f"the daemon exited ({d.proc.returncode}) after the injection")
                    break
                time.sleep(0.05)
            if faulted is None and d.proc.poll() is None:
                t_park = time.monotonic()
                host.paused = False
                d.command({"cmd": "park"})
                if d.wait(lambda s: s["state"] in ("IDLE", "FAULT"), SETTLE_WAIT_S) is None:
                    problems.append("PARK did not end within the wait")
            if d.proc.poll() is None:
                # the settle: over when the daemon's own shutdown test says down (valves off)
                d.wait(lambda s: s["state"] == "IDLE" or (s["state"] == "FAULT" and s["settled"]), SETTLE_WAIT_S)
                time.sleep(1.0)
                a = d.status()
                if a is not None:
                    records_lost = int(a["status"]["health"].get("records_lost", 0))
                d.command({"cmd": "record", "action": "stop"})
        t_inject = t_inj_wall
    except (RuntimeError, OSError, ControlClientError) as exc:
        problems.append(f"runner: {exc}")
    finally:
        host.close()
        h.close()
        if case.end == "bridge_null":
            exit_code = d.proc.returncode
        else:
            exit_code = d.stop()
        bridge_report = d.stop_bridge()
        d.close()
    err = (out_dir / "daemon.err").read_text(encoding="utf-8", errors="replace")
    tb = err if "Traceback" in err else ""
    berr = out_dir / "bridge.err"
    if berr.exists() and "Traceback" in berr.read_text(errors="replace"):
        tb += berr.read_text(errors="replace")
    # loop time of the injection (and the PARK): CLOCK_MONOTONIC less the loop's time 0 on it (the
    # daemon's loop_clock event). The recording's first row plus the time since the record request
    # was late by the request's own latency (up to 0.6 s under load): a fault detected within that
    # time of the injection read as one before it, and its first FAULT row was missed.
    t_inj_s = t_park_s = None
    t0_mono = _loop_t0_monotonic(out_dir / "daemon.jsonl")
    if t0_mono is None:
        problems.append("the daemon logged no loop_clock event: the injection cannot be placed in loop time")
    else:
        t_inj_s = None if t_inject is None else t_inject - t0_mono
        t_park_s = None if t_park is None else t_park - t0_mono
    bridge = None
    if case.end == "bridge_null":
        bridge = dict(bridge_report or {})
        trips = [e for e in d.bridge_lines if e.get("event") == "bridge" and "watchdog: no command" in e.get("what", "")]
        if trips:
            try:
                bridge["watchdog_after_s"] = float(trips[-1]["what"].split("for ")[1].split(" ms")[0]) * 1e-3
            except (IndexError, ValueError):
                pass
    return RunData(case=case, backend=backend, config=cfg, recording=rec_path, blackbox_dir=out_dir / "blackbox",
                   t_inject_s=t_inj_s, t_park_s=t_park_s, traceback=tb, problems=problems, records_lost=records_lost,
                   wall_s=time.perf_counter() - wall0, exit_code=exit_code if case.end != "bridge_null" else None,
                   bridge=bridge, extra={"setup_failures": setup_failures})
