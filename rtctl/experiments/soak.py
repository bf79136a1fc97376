"""The soak benchmark (``rtctl bench soak``): the daemon for a long time under a normal load, and
whether anything grows.

``rtctl serve`` runs as a child (the embedded simulated rig, or a bridge emulator) ENGAGED, with:

* a host streaming the campaign's six-axis sine (at ``motion_scale``, default half: the soak is
  about endurance, not tracking margins under this machine's freezes) at 200 Hz over UDP;
* a recording of ``record_s`` every ``record_every_s`` (``record start`` / ``stop`` on the control
  socket; all but the last two files removed as it goes);
* a status poller (10 Hz, a new connection each time, as ``rtctl status`` does);
* a dashboard-sized reader: status at 20 Hz on one connection, and each finished recording read
  back whole with :func:`~rtctl.executive.telemetry.load_recording`, as a dashboard plotting it would.

A fault (or a PARK the daemon did by itself, e.g. its host-stream timeout) during the soak is
counted with its cause (``fault_recoveries``), then the soak resets and engages again and goes on
under its load. Every ``sample_s`` the daemon's RSS (``/proc/PID/status`` VmRSS) and open file descriptors
(``/proc/PID/fd``) are read; its Python heap (``sys.getallocatedblocks()``, live blocks of the
interpreter's allocator) is written once a second by a probe thread inside the daemon
(:func:`daemon_main`, the child's entry point, then ``rtctl serve`` as usual). Growth is the slope
of a least-squares line over the samples after the warm-up (the first ``warmup_fraction``, half
by default: a 900 s run measured the heap filling its caches, +2000 blocks, over the first ~450 s,
then flat), times the measured span; it counts as growth when it exceeds both 3 σ of the residuals
about the line and a floor (1 MiB RSS, 1000 heap blocks, 0 descriptors).
"""

from __future__ import annotations

import json
import os
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["soak", "daemon_main", "growth"]

PROBE_ENV = "RTCTL_SOAK_PROBE"


def daemon_main() -> None:
    """The soak's child: a heap probe thread (1 Hz, to the file named by ``$RTCTL_SOAK_PROBE``),
    then the ``rtctl`` command line with this process's arguments."""
    path = os.environ.get(PROBE_ENV)
    if path:
        def probe() -> None:
            with open(path, "a", encoding="utf-8") as f:
                while True:
                    f.write(json.dumps({"t": time.monotonic(), "heap_blocks": sys.getallocatedblocks()}) + "\n")
                    f.flush()
                    time.sleep(1.0)

        threading.Thread(target=probe, name="soak-probe", daemon=True).start()
    from rtctl.cli import main

    sys.exit(main(sys.argv[1:]))


def _rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise OSError(f"no VmRSS for pid {pid}")


def _fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def growth(t_s: np.ndarray, y: np.ndarray, floor: float, warmup_fraction: float) -> dict[str, float | bool]:
    """Least-squares growth of ``y`` over ``t_s`` after the warm-up: slope (per s), growth over the
    span, the residuals' σ, and whether the growth exceeds both 3 σ and ``floor``."""
    t_s, y = np.asarray(t_s, dtype=float), np.asarray(y, dtype=float)
    keep = t_s >= t_s[0] + warmup_fraction * (t_s[-1] - t_s[0]) if t_s.size else t_s.astype(bool)
    t, v = t_s[keep], y[keep]
    if t.size < 3:
        return {"slope_per_s": 0.0, "growth": 0.0, "sigma": 0.0, "growing": False, "samples": int(t.size)}
    a, b = np.polyfit(t - t[0], v, 1)
    resid = v - (a * (t - t[0]) + b)
    span = float(t[-1] - t[0])
    sigma = float(resid.std())
    g = float(a * span)
    return {"slope_per_s": float(a), "growth": g, "sigma": sigma, "growing": bool(g > 3 * sigma and g > floor),
            "samples": int(t.size), "first": float(v[0]), "last": float(v[-1]), "max": float(v.max())}


def _command(d: Any, req: dict, problems: list[str]) -> dict:
    """A control-socket command; a client error is noted and the soak goes on ({} returned)."""
    from rtctl.service.client import ControlClientError

    try:
        return d.command(req, timeout_s=10.0)
    except (ControlClientError, OSError) as exc:
        problems.append(f"{req['cmd']} {req.get('action', '')}: {exc}")
        return {}


class _Reader(threading.Thread):
    """Repeats ``fn`` every ``period_s`` until stopped; counts calls and errors."""

    def __init__(self, name: str, period_s: float, fn: Any) -> None:
        super().__init__(name=name, daemon=True)
        self.period_s, self.fn = period_s, fn
        self.calls = self.errors = 0
        self.last_error = ""
        self.max_s = 0.0
        self.stop_flag = threading.Event()

    def run(self) -> None:
        t_next = time.monotonic()
        while not self.stop_flag.is_set():
            t_next += self.period_s
            t0 = time.monotonic()
            try:
                self.fn()
                self.calls += 1
                self.max_s = max(self.max_s, time.monotonic() - t0)
            except Exception as exc:  # noqa: BLE001 - counted and reported, the soak goes on
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
            self.stop_flag.wait(max(0.0, t_next - time.monotonic()))


class _DashboardClient:
    """One persistent control-socket connection asking ``status`` (as a dashboard would)."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.sock: socket.socket | None = None
        self.buf = b""

    def __call__(self) -> None:
        if self.sock is None:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.sock.settimeout(5.0)
            self.sock.connect(self.path)
        self.sock.sendall(b'{"cmd": "status"}\n')
        while b"\n" not in self.buf:
            chunk = self.sock.recv(65536)
            if not chunk:
                self.close()
                raise ConnectionError("the daemon closed the dashboard connection")
            self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        if not json.loads(line).get("ok"):
            raise RuntimeError(f"status refused: {line[:200]!r}")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        self.sock, self.buf = None, b""


def soak(duration_s: float, backend: str = "sim", work: Path | None = None, sample_s: float = 5.0,
         record_every_s: float = 30.0, record_s: float = 5.0, warmup_fraction: float = 0.5,
         motion_scale: float = 0.5, progress: Any = None) -> dict[str, Any]:
    """Run the soak for ``duration_s`` seconds ENGAGED; the report (see the module docstring)."""
    from rtctl.executive.telemetry import load_recording
    from rtctl.service import hostproto as hp
    from rtctl.service.client import request

    from .campaign.process import START_S, Daemon, HostStream, daemon_config

    work = Path(work) if work is not None else Path(tempfile.mkdtemp(prefix="rtctl-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    cfg_path, over = daemon_config(backend, work.resolve())
    probe_path = work / "heap.jsonl"
    probe_path.unlink(missing_ok=True)
    launcher = [sys.executable, "-c", "from rtctl.experiments.soak import daemon_main; daemon_main()"]
    d = Daemon(backend, work, cfg_path, over, launcher=launcher, env={PROBE_ENV: str(probe_path)})
    host = HostStream(d.port, duration_s + 600.0, scale=motion_scale)
    finished: list[Path] = []   # recordings stopped (the dashboard reader reads each once)
    read_done: set[Path] = set()
    counts = {"recordings": 0, "recordings_read": 0, "rows_read": 0}
    problems: list[str] = []
    readers: list[_Reader] = []
    samples: list[tuple[float, int, int]] = []
    t0_mono = {"t": float("inf")}
    recoveries: list[dict[str, Any]] = []   # faults during the soak, each followed by reset + engage
    exit_code = None
    final: dict[str, Any] = {}
    try:
        if d.wait(lambda s: s["state"] == "IDLE" and s["settled"], START_S) is None:
            raise RuntimeError(f"the daemon did not reach IDLE settled within {START_S:g} s")
        host.send(hp.CMD_ENGAGE)
        if d.wait(lambda s: s["state"] == "ENGAGED", 60.0, poll_s=0.02) is None:
            raise RuntimeError("the daemon did not reach ENGAGED")
        host.t0 = time.monotonic()
        sock = d.sock
        dash = _DashboardClient(sock)

        def dashboard_recording() -> None:
            for p in list(finished):
                if p not in read_done:
                    rows = load_recording(p)["t_s"].shape[0]
                    read_done.add(p)
                    counts["recordings_read"] += 1
                    counts["rows_read"] += rows

        readers = [_Reader("status-poller", 0.1, lambda: request(sock, {"cmd": "status"})),
                   _Reader("dashboard-status", 0.05, dash), _Reader("dashboard-recordings", 1.0, dashboard_recording)]
        for r in readers:
            r.start()
        t0 = time.monotonic()
        t0_mono["t"] = t0
        next_check, next_rec, rec_stop, rec_path = t0 + 5.0, t0 + 1.0, None, None

        def sample() -> None:
            samples.append((time.monotonic() - t0, _rss_bytes(d.proc.pid), _fds(d.proc.pid)))
            if progress is not None:
                progress(samples[-1][0], samples[-1])

        sampler = _Reader("sampler", sample_s, sample)
        sampler.start()
        readers.append(sampler)
        while True:
            now = time.monotonic()
            if now - t0 >= duration_s:
                break
            if d.proc.poll() is not None:
                raise RuntimeError(f"the daemon exited ({d.proc.returncode}) during the soak")
            if now >= next_check:   # the sampler thread takes the figures; here faults are looked for
                next_check += 5.0
                a = d.status()
                st = a["status"] if a else {}
                down = st.get("state") in ("FAULT", "IDLE") and st.get("settled")
                if down:
                    # a fault (or a park: the host stream timed out): counted with its cause; reset and
                    # engage again so that the soak goes on under its load rather than idling
                    recoveries.append({"t_s": round(now - t0, 1), "state": st.get("state"),
                                       "faults": st.get("faults"), "cause": st.get("fault_cause")})
                    if st.get("state") == "IDLE" or _command(d, {"cmd": "reset"}, problems).get("ok"):
                        host.t0 = None
                        host.send(hp.CMD_ENGAGE)
                        if d.wait(lambda s: s["state"] == "ENGAGED", 60.0, poll_s=0.05) is not None:
                            host.t0 = time.monotonic()
            if rec_stop is None and now >= next_rec:
                p = work / f"soak-{counts['recordings']:04d}"   # the daemon's telemetry.record_dir
                a = _command(d, {"cmd": "record", "action": "start", "path": p.name}, problems)
                if a.get("ok"):
                    rec_path = p
                    counts["recordings"] += 1
                    rec_stop = now + record_s
                elif "error" in a:
                    problems.append(f"record start refused: {a.get('error')}")
                    if "already recording" in a["error"]:   # a start whose answer came too late
                        _command(d, {"cmd": "record", "action": "stop"}, problems)
                next_rec += record_every_s
            if rec_stop is not None and now >= rec_stop:
                if _command(d, {"cmd": "record", "action": "stop"}, problems).get("ok"):
                    finished.append(rec_path)
                rec_stop = None
                for old in [q for q in finished[:-2] if q in read_done]:   # bounded disk use
                    finished.remove(old)
                    for suffix in (".parquet", ".arrows"):
                        old.with_suffix(suffix).unlink(missing_ok=True)
            time.sleep(0.05)
        a = None
        for _ in range(10):   # a loaded machine may make one request time out
            a = d.status(timeout_s=5.0)
            if a is not None:
                break
            time.sleep(0.5)
        if a is None:
            problems.append("no status from the daemon at the end of the soak")
        final = a["status"] if a else {}
        final_service = a.get("service", {}) if a else {}
        for r in readers:
            r.stop_flag.set()
        for r in readers:
            r.join(5.0)
        dash.close()
        samples.append((time.monotonic() - t0, _rss_bytes(d.proc.pid), _fds(d.proc.pid)))
        _command(d, {"cmd": "park"}, problems)
        if d.wait(lambda s: s["state"] in ("IDLE", "FAULT"), 60.0) is None:
            problems.append("PARK did not end within 60 s")
    except (RuntimeError, OSError) as exc:
        problems.append(str(exc))
        final_service = {}
    finally:
        for r in readers:
            r.stop_flag.set()
        host.close()
        exit_code = d.stop()
        d.stop_bridge()
        d.close()
    heap = [json.loads(line) for line in probe_path.read_text().splitlines()] if probe_path.exists() else []
    t = np.array([s[0] for s in samples])
    rss = np.array([s[1] for s in samples], dtype=float)
    fds = np.array([s[2] for s in samples], dtype=float)
    if heap:
        ht = np.array([h["t"] for h in heap])
        hb = np.array([h["heap_blocks"] for h in heap], dtype=float)
        engaged = ht >= t0_mono["t"]   # the soak proper, not the start-up
        ht, hb = ht[engaged], hb[engaged]
    else:
        ht = hb = np.zeros(0)
    timing = final.get("timing", {}) if final else {}
    faults = [f for r in recoveries for f in (r["faults"] or [])] + (list(final.get("faults", [])) if final else [])
    parks = sum(r["state"] == "IDLE" for r in recoveries)
    report = {
        "duration_s": duration_s, "backend": backend, "motion_scale": motion_scale, "samples": len(samples), "exit_code": exit_code,
        "rss_mib": {k: (v / 2**20 if k not in ("growing", "samples") else v)
                    for k, v in growth(t, rss, 2**20, warmup_fraction).items()} if t.size else {},
        "heap_blocks": growth(ht - t0_mono["t"], hb, 1000, warmup_fraction) if ht.size >= 3 else {},
        "fds": growth(t, fds, 0.0, warmup_fraction) if t.size else {},
        "overruns": timing.get("overruns"), "skipped_periods": timing.get("skipped_periods"),
        "max_consecutive_overruns": timing.get("max_consecutive_overruns"),
        "lateness_us": timing.get("lateness_us"), "state": final.get("state"), "faults": faults,
        "health": final.get("health"), "host_stream": final_service.get("host_stream"),
        "control_socket": final_service.get("control_socket"),
        "readers": {r.name: {"calls": r.calls, "errors": r.errors, "last_error": r.last_error,
                             "period_s": r.period_s, "max_call_s": round(r.max_s, 4)} for r in readers},
        "fault_recoveries": recoveries, "unexpected_parks": parks, **counts, "problems": problems,
    }
    g = [report["rss_mib"].get("growing"), report["heap_blocks"].get("growing"), report["fds"].get("growing")]
    report["ok"] = bool(not problems and not faults and not parks and report["state"] == "ENGAGED" and not any(g)
                        and all(r["errors"] == 0 for r in report["readers"].values()) and exit_code == 0)
    return report
