"""sd_notify against a real listener on $NOTIFY_SOCKET (filesystem path and abstract name)."""

from __future__ import annotations

import os
import socket
import threading
import time
import uuid

import pytest

from rtctl.service.sdnotify import Notifier, WatchdogPinger, watchdog_interval_s


def _listener(kind: str, tmp_path) -> tuple[socket.socket, str]:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    if kind == "path":
        name = str(tmp_path / "notify.sock")
        s.bind(name)
    else:
        name = "@rtctl-test-" + uuid.uuid4().hex
        s.bind(b"\0" + name[1:].encode())
    s.settimeout(2.0)
    return s, name


def _messages(sock: socket.socket, timeout_s: float) -> list[dict[str, str]]:
    out = []
    sock.settimeout(0.05)
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            data = sock.recv(4096)
        except TimeoutError:
            continue
        out.append(dict(line.split("=", 1) for line in data.decode().split("\n")))
    return out


def _drain(sock: socket.socket) -> int:
    """Read what is already queued on ``sock`` without waiting; returns how many datagrams."""
    n = 0
    sock.setblocking(False)
    try:
        while True:
            try:
                sock.recv(4096)
            except BlockingIOError:
                return n
            n += 1
    finally:
        sock.setblocking(True)


@pytest.mark.parametrize("kind", ["path", "abstract"])
def test_ready_status_stopping_reach_the_listener(kind, tmp_path) -> None:
    sock, name = _listener(kind, tmp_path)
    n = Notifier({"NOTIFY_SOCKET": name})
    assert n.enabled
    assert n.ready("IDLE")
    assert n.status("ENGAGED, 0 faults")
    assert n.stopping()
    assert sock.recv(4096) == b"READY=1\nSTATUS=IDLE"
    assert sock.recv(4096) == b"STATUS=ENGAGED, 0 faults"
    assert sock.recv(4096) == b"STOPPING=1"
    n.close()
    sock.close()


def test_no_socket_means_silent_and_bad_socket_is_counted(tmp_path) -> None:
    assert not Notifier({}).ready()
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "nobody-listens")})
    assert not n.ready()
    assert n.errors == 1


def test_newline_in_status_cannot_inject_a_key(tmp_path) -> None:
    sock, name = _listener("path", tmp_path)
    Notifier({"NOTIFY_SOCKET": name}).status("bad\nREADY=1")
    assert sock.recv(4096) == b"STATUS=bad READY=1"


def test_watchdog_interval_is_half_of_watchdog_usec() -> None:
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000"}) == pytest.approx(1.0)
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}) == pytest.approx(1.0)
    assert watchdog_interval_s({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}) is None  # meant for another pid
    assert watchdog_interval_s({}) is None
    assert watchdog_interval_s({"WATCHDOG_USEC": "junk"}) is None


@pytest.mark.parametrize("kind", ["path", "abstract"])
def test_pings_are_periodic_and_stop_when_the_loop_stalls(kind, tmp_path) -> None:
    sock, name = _listener(kind, tmp_path)
    env = {"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "40000"}  # 40 ms -> ping every 20 ms
    interval = watchdog_interval_s(env)
    assert interval == pytest.approx(0.02)
    beats = [0]
    stall = threading.Event()
    stalled_seen = threading.Event()  # the loop has seen the stall: no beat after this
    done = threading.Event()

    def loop() -> None:  # a stand-in control loop: bumps the heartbeat every ms until stalled
        while not done.is_set():
            if stall.is_set():
                stalled_seen.set()
            else:
                beats[0] += 1
            time.sleep(0.001)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    pinger = WatchdogPinger(Notifier(env), interval, heartbeat=lambda: beats[0])
    pinger.start()
    try:
        healthy = _messages(sock, 0.3)
        stall.set()
        assert stalled_seen.wait(2.0)
        # the first tick after the last beat may still ping; once one tick has seen no new beat,
        # none can (the heartbeat no longer moves). Waiting for that, not for a fixed time, keeps
        # this exact on a VM that freezes for 100 ms now and then.
        skipped_before = pinger.skipped
        deadline = time.monotonic() + 2.0
        while pinger.skipped == skipped_before and time.monotonic() < deadline:
            time.sleep(0.002)
        assert pinger.skipped > skipped_before, "the pinger never ticked during the stall"
        _drain(sock)  # the pings sent before that tick (a datagram socket: already queued)
        stalled = _messages(sock, 0.3)
        stall.clear()
        resumed = _messages(sock, 0.3)
    finally:
        pinger.stop()
        done.set()
        t.join()
    pings = [m for m in healthy if m.get("WATCHDOG") == "1"]
    assert 6 <= len(pings) <= 16, len(pings)  # 0.3 s / 20 ms = 15, allow a loaded machine
    assert [m for m in stalled if "WATCHDOG" in m] == []
    assert len([m for m in resumed if m.get("WATCHDOG") == "1"]) >= 5
    assert pinger.skipped >= 10


def test_unhealthy_loop_gets_no_ping_even_if_it_beats(tmp_path) -> None:
    sock, name = _listener("path", tmp_path)
    beats = [0]
    healthy = [True]
    p = WatchdogPinger(Notifier({"NOTIFY_SOCKET": name}), 1.0, heartbeat=lambda: beats[0],
                       healthy=lambda: healthy[0], status=lambda: "IDLE")
    beats[0] += 1
    assert p.tick()
    assert sock.recv(4096) == b"STATUS=IDLE\nWATCHDOG=1"
    beats[0] += 1
    healthy[0] = False
    assert not p.tick()
    with pytest.raises(TimeoutError):
        sock.settimeout(0.05)
        sock.recv(4096)
    assert not p.tick()  # no beat since the last tick
