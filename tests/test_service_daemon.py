"""The daemon in a subprocess: READY/WATCHDOG/STOPPING to systemd, SIGTERM parks and exits 0, a second
signal aborts with a fault settle and a non-zero code, SIGHUP reopens files."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from rtctl.service.client import request
from rtctl.service.daemon import EXIT_ABORTED

HERE = Path(__file__).parent
_procs: list["Proc"] = []


@pytest.fixture(autouse=True)
def _kill_leftovers():
    yield
    while _procs:
        d = _procs.pop()
        d._done.set()
        if d.p.poll() is None:  # a failed test left it running
            d.p.kill()
            d.p.communicate()


class Proc:
    def __init__(self, tmp_path: Path, ramp_s: float, engage: bool, watchdog_usec: int | None = 100_000,
                 abstract: bool = False):
        self.sock_path = str(tmp_path / "ctl.sock")
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        if abstract:  # systemd may hand out an abstract name: "@..." in $NOTIFY_SOCKET
            name = f"@rtctl-test-{uuid.uuid4().hex}"
            self.notify.bind(b"\0" + name[1:].encode())
        else:
            name = str(tmp_path / "notify.sock")
            self.notify.bind(name)
        self.notify.settimeout(0.05)
        env = dict(os.environ, NOTIFY_SOCKET=name, PYTHONUNBUFFERED="1")
        if watchdog_usec:
            env["WATCHDOG_USEC"] = str(watchdog_usec)
        env.pop("WATCHDOG_PID", None)
        args = [sys.executable, str(HERE / "service_daemon_main.py"), self.sock_path, str(ramp_s)]
        self.p = subprocess.Popen(args + (["engage"] if engage else []), env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        self.notes: list[dict[str, str]] = []
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._reader, daemon=True)
        self._thread.start()
        _procs.append(self)

    def _reader(self) -> None:  # like systemd, read every notification as it comes (the queue is short)
        while not self._done.is_set():
            try:
                data = self.notify.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            self.notes.append(dict(line.split("=", 1) for line in data.decode().split("\n")))

    def read_notes(self, seconds: float) -> list[dict[str, str]]:
        """The notifications that arrive in the next ``seconds``."""
        n0 = len(self.notes)
        time.sleep(seconds)
        return self.notes[n0:]

    def wait_note(self, key: str, timeout_s: float = 30.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(key in n for n in self.read_notes(0.05)):
                return True
        return False

    def state(self) -> str:
        return request(self.sock_path, {"cmd": "status"})["status"]["state"]

    def finish(self, timeout_s: float = 10.0) -> tuple[int, list[dict]]:
        try:
            out, err = self.p.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.p.kill()
            out, err = self.p.communicate()
            raise AssertionError(f"the daemon did not exit within {timeout_s} s; stdout {out!r}, stderr {err!r}")
        self.read_notes(0.2)
        self._done.set()
        self._thread.join()
        self.notify.close()
        events = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        return self.p.returncode, events


def _wait(cond, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_sigterm_parks_then_exits_0_with_ready_watchdog_stopping(tmp_path) -> None:
    d = Proc(tmp_path, ramp_s=0.3, engage=True)
    assert d.wait_note("READY")
    assert _wait(lambda: d.state() == "ENGAGED")
    pings = [n for n in d.read_notes(0.5) if n.get("WATCHDOG") == "1"]
    assert 3 <= len(pings) <= 12  # every 50 ms (fewer on a loaded machine, never more)
    d.p.send_signal(signal.SIGTERM)
    assert _wait(lambda: d.state() == "PARKING")
    code, events = d.finish()
    assert code == 0, events
    names = [e["event"] for e in events]
    assert names.index("ready") < names.index("stop_requested") < names.index("parked") < names.index("loop_stopped")
    assert events[names.index("loop_stopped")]["transitions"][-2:] == [["ENGAGED", "PARKING"], ["PARKING", "IDLE"]]
    assert "STOPPING" in d.notes[-1]
    assert any("IDLE" in n.get("STATUS", "") for n in d.notes[-3:])
    assert not os.path.exists(d.sock_path)


def test_second_signal_aborts_with_fault_settle_and_nonzero_exit(tmp_path) -> None:
    d = Proc(tmp_path, ramp_s=1.5, engage=True, watchdog_usec=200_000, abstract=True)
    assert d.wait_note("READY")
    assert _wait(lambda: d.state() == "ENGAGED", 5.0)
    d.p.send_signal(signal.SIGINT)
    assert _wait(lambda: d.state() == "PARKING")
    d.p.send_signal(signal.SIGTERM)
    code, events = d.finish()
    assert code == EXIT_ABORTED
    names = [e["event"] for e in events]
    assert "shutdown_abort" in names and "parked" not in names
    transitions = events[names.index("loop_stopped")]["transitions"]
    assert transitions[-1] == ["PARKING", "FAULT"]
    assert any(n.get("WATCHDOG") == "1" for n in d.notes)
    assert "STOPPING" in d.notes[-1], d.notes[-6:]


def test_sigterm_when_idle_exits_at_once_and_sighup_reopens(tmp_path) -> None:
    d = Proc(tmp_path, ramp_s=0.05, engage=False, watchdog_usec=None)
    assert d.wait_note("READY")
    for n in (1, 2):  # one at a time: two pending SIGHUPs are delivered as one
        d.p.send_signal(signal.SIGHUP)
        assert _wait(lambda: request(d.sock_path, {"cmd": "status"})["service"]["daemon"]["reopened"] == n)
    assert d.p.poll() is None  # SIGHUP does not stop it
    t0 = time.monotonic()
    d.p.send_signal(signal.SIGTERM)
    code, events = d.finish()
    assert code == 0 and time.monotonic() - t0 < 3.0
    names = [e["event"] for e in events]
    assert names.count("hook_reopen") == 2
    assert events[names.index("loop_stopped")]["transitions"] == []  # never moved


def test_status_line_gives_state_faults_timing_and_health() -> None:
    from rtctl.service.loop_link import StatusSnapshot
    from rtctl.service.daemon import status_line

    assert status_line(None) == "starting"
    snap = StatusSnapshot(state="FAULT", faults=("OVERRUN",), timing={"lateness_us": {"p99": 41.6}, "overruns": 7},
                          health={"faulted": True, "frames_lost": 3}, warnings=("SCHED_FIFO refused",))
    assert status_line(snap) == ("FAULT; faults: OVERRUN; lateness p99 42 us; overruns 7; driver faulted; "
                                 "frames lost 3; 1 warning(s)")
    assert status_line(StatusSnapshot(state="IDLE")) == "IDLE"
