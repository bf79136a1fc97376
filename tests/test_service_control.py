"""The control socket: every command in every state, garbage, huge lines, stalled clients, permissions."""

from __future__ import annotations

import grp
import json
import os
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rtctl import config
from rtctl.service.loop_link import LoopLink
from rtctl.service.client import ControlClientError, request
from rtctl.service.control import ControlServer, ControlSocketError

from service_fakes import FakeLoop, executive_switch_interval


def _cfg(tmp_path, **kw):
    return config.load_dict({"service": {"socket_path": str(tmp_path / "ctl.sock"), **kw}}).service


@pytest.fixture
def rig(tmp_path):
    cfg = _cfg(tmp_path, client_timeout_s=0.5, command_timeout_s=0.3, max_clients=4, max_line_bytes=256)
    link = LoopLink()
    loop = FakeLoop(link).start()
    server = ControlServer(cfg, link, extra_status=lambda: {"host_stream": {"accepted": 0}})
    server.start()
    assert loop.wait_state("IDLE")
    yield cfg.socket_path, loop, server
    server.stop()
    loop.stop()
    link.close()


# (command, state) -> accepted?; the refusal names the state
TABLE = {
    "engage": {"IDLE": True, "ENGAGING": False, "ENGAGED": False, "PARKING": False, "FAULT": False},
    "park": {"IDLE": False, "ENGAGING": True, "ENGAGED": True, "PARKING": True, "FAULT": False},
    "reset": {"IDLE": False, "ENGAGING": False, "ENGAGED": False, "PARKING": False, "FAULT": True},
    "estop": {"IDLE": True, "ENGAGING": True, "ENGAGED": True, "PARKING": True, "FAULT": True},
}


@pytest.mark.parametrize("state", ["IDLE", "ENGAGING", "ENGAGED", "PARKING", "FAULT"])
@pytest.mark.parametrize("cmd", sorted(TABLE))
def test_every_command_in_every_state(rig, state, cmd) -> None:
    path, loop, _ = rig
    loop.force(state)
    answer = request(path, {"cmd": cmd})
    assert answer["cmd"] == cmd
    assert answer["ok"] is TABLE[cmd][state], answer
    if TABLE[cmd][state]:
        assert "error" not in answer
    else:  # the refusal gives the reason: the command and the state that forbids it
        assert state in answer["error"] and cmd.upper() in answer["error"]


def test_engage_then_park_round_trip(rig) -> None:
    path, loop, _ = rig
    assert request(path, {"cmd": "engage"})["ok"]
    assert loop.wait_state("ENGAGED")
    assert request(path, {"cmd": "park"})["ok"]
    assert loop.wait_state("IDLE")
    assert loop.transitions == [("IDLE", "ENGAGING"), ("ENGAGING", "ENGAGED"), ("ENGAGED", "PARKING"),
                                ("PARKING", "IDLE")]


def test_status_carries_state_faults_timing_health_calibration(rig) -> None:
    path, loop, _ = rig
    assert request(path, {"cmd": "estop"})["ok"]
    assert loop.wait_state("FAULT")
    a = request(path, {"cmd": "status"})
    assert a["ok"] and a["status"]["state"] == "FAULT" and a["status"]["faults"] == ["ESTOP"]
    assert a["status"]["timing"]["lateness_us"]["p99.9"] == 90.0
    assert a["status"]["health"] == {"sensor_rejects": 0} and a["status"]["calibration"] == "none"
    assert a["service"]["host_stream"] == {"accepted": 0}
    assert a["service"]["control_socket"]["requests"] >= 2


def test_record_start_stop_and_bad_record_requests(rig) -> None:
    path, loop, _ = rig
    assert request(path, {"cmd": "record", "action": "start", "path": "x"})["ok"]
    again = request(path, {"cmd": "record", "action": "start"})
    assert not again["ok"] and "already recording" in again["error"]
    assert request(path, {"cmd": "record", "action": "stop"})["ok"]
    assert not request(path, {"cmd": "record", "action": "stop"})["ok"]
    bad = request(path, {"cmd": "record", "action": "pause"})
    assert not bad["ok"] and "start, stop" in bad["error"]
    bad = request(path, {"cmd": "record", "action": "start", "path": 5})
    assert not bad["ok"] and "path must be a string" in bad["error"]


def _raw(path: str) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(2.0)
    s.connect(path)
    return s


def _lines(s: socket.socket, n: int) -> list[dict]:
    buf = b""
    while buf.count(b"\n") < n:
        chunk = s.recv(65536)
        if not chunk:
            break
        buf += chunk
    return [json.loads(x) for x in buf.split(b"\n") if x]


def test_garbage_gets_errors_and_the_connection_still_works(rig) -> None:
    path, loop, server = rig
    s = _raw(path)
    s.sendall(b"\x00\xff garbage\n[1,2]\n{\"cmd\": \"fly\"}\n{\"cmd\": \"fault\"}\n"
              b"{\"cmd\": \"park\", \"x\": 1}\n\n{\"cmd\": \"status\"}\n")
    answers = _lines(s, 6)
    s.sendall(b"junk\n" * 2)
    assert [a["ok"] for a in _lines(s, 2)] == [False, False]
    s.sendall(b"junk\n" * 5)  # the 8th bad request on this connection ends it
    tail = _lines(s, 5)
    assert len(tail) == 1 and "disconnecting" in tail[0]["error"]
    s.close()
    assert [a["ok"] for a in answers] == [False, False, False, False, False, True]
    assert "not a JSON object" in answers[0]["error"]
    assert "expected a JSON object" in answers[1]["error"]
    assert "unknown cmd 'fly'" in answers[2]["error"] and "unknown cmd 'fault'" in answers[3]["error"]
    assert "unknown field 'x'" in answers[4]["error"]
    assert server.counters["bad_requests"] == 8 and server.counters["garbage_clients"] == 1
    assert loop.link.snapshot().state == "IDLE"


def test_huge_line_is_refused_and_disconnected(rig) -> None:
    path, loop, server = rig
    s = _raw(path)
    try:
        s.sendall(b"{" + b"x" * 10000)
    except BrokenPipeError:
        pass
    answers = _lines(s, 1)
    assert not answers[0]["ok"] and "longer than 256 bytes" in answers[0]["error"]
    assert s.recv(100) == b""  # disconnected
    s.close()
    assert server.counters["oversize_lines"] == 1
    assert request(path, {"cmd": "status"})["ok"]


def test_stalled_and_silent_clients_are_dropped_and_do_not_block_others(rig) -> None:
    path, loop, server = rig
    silent = [_raw(path) for _ in range(3)]  # connect, send nothing (4 allowed)
    partial = _raw(path)
    partial.sendall(b'{"cmd": "sta')  # never finishes its line
    t0 = time.monotonic()
    a = None
    refused = _raw(path)  # 6th: over max_clients
    assert not _lines(refused, 1)[0]["ok"]
    refused.close()
    cycles0 = loop.cycles
    time.sleep(0.8)  # client_timeout_s = 0.5
    for s in silent + [partial]:
        assert s.recv(100) == b""
        s.close()
    a = request(path, {"cmd": "status"})
    assert a["ok"]
    assert server.counters["idle_timeouts"] == 4 and server.counters["clients_refused"] == 1
    # the loop ran on meanwhile: at least half of its cycles
    assert loop.cycles - cycles0 >= 0.5 * (time.monotonic() - t0) / 1e-3


def test_client_that_does_not_read_its_answers_is_dropped(rig) -> None:
    path, loop, server = rig
    s = _raw(path)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    req = b'{"cmd": "status"}\n' * 4000
    s.settimeout(0.5)
    try:
        s.sendall(req)
    except (TimeoutError, BrokenPipeError, ConnectionResetError):
        pass
    deadline = time.monotonic() + 2.0
    while server.counters["stalled_clients"] == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    s.close()
    assert server.counters["stalled_clients"] == 1
    assert request(path, {"cmd": "status"})["ok"]


def test_a_status_flood_encodes_each_snapshot_once(rig) -> None:
    """Status answers reuse the encoding of the published snapshot: a flood of status requests (the
    campaign's socket-stalled case: 5 clients, 2000 each, that never read) costs a copy per answer,
    so the other clients are still answered. Encoded per request, the flood kept the campaign's own
    status request unanswered for 5 s."""
    path, loop, server = rig
    snap = loop.link.snapshot()
    calls = [0]
    real = type(snap).to_dict

    def counting(self):
        calls[0] += 1
        return real(self)

    type(snap).to_dict = counting
    try:
        c0 = loop.cycles
        s = _raw(path)
        s.sendall(b'{"cmd": "status"}\n' * 50)
        got = b""
        s.settimeout(2.0)
        while got.count(b"\n") < 50:
            got += s.recv(65536)
        s.close()
        answers = [json.loads(x) for x in got.splitlines()]
        assert all(a["ok"] and a["cmd"] == "status" for a in answers)
        assert answers[-1]["service"]["control_socket"]["requests"] >= 50   # counters stay live
        published = (loop.cycles - c0) // 10 + 2   # the fake loop publishes every 10th cycle
        assert calls[0] <= min(published, 25), (calls[0], published)
    finally:
        type(snap).to_dict = real


def test_a_stalled_loop_gives_a_timeout_answer(rig) -> None:
    path, loop, server = rig
    loop.stalled.set()
    a = request(path, {"cmd": "engage"})
    loop.stalled.clear()
    assert not a["ok"] and "did not answer within 0.3 s" in a["error"]
    assert server.counters["loop_timeouts"] == 1


def test_half_closed_client_gets_its_answer(rig) -> None:
    path, loop, _ = rig
    s = _raw(path)
    s.sendall(b'{"cmd": "engage"}')  # no newline, then shut down writing (like `socat` with a pipe)
    s.shutdown(socket.SHUT_WR)
    (a,) = _lines(s, 1)
    assert a["ok"] and a["cmd"] == "engage"
    s.close()


def test_socket_mode_group_and_stale_socket(tmp_path) -> None:
    group = grp.getgrgid(os.getgid()).gr_name
    cfg = _cfg(tmp_path, socket_group=group, socket_mode="0660")
    # a stale socket file from a dead daemon is replaced
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(cfg.socket_path)
    dead.close()
    link = LoopLink()
    server = ControlServer(cfg, link)
    server.start()
    try:
        st = os.stat(cfg.socket_path)
        assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o660 and st.st_gid == os.getgid()
        with pytest.raises(ControlSocketError, match="another rtctl daemon"):
            ControlServer(cfg, LoopLink()).open()
        a = request(cfg.socket_path, {"cmd": "status"})
        assert not a["ok"] and "not published a status yet" in a["error"]
    finally:
        server.stop()
        link.close()
    assert not os.path.exists(cfg.socket_path)
    (tmp_path / "ctl.sock").write_text("not a socket")
    with pytest.raises(ControlSocketError, match="not a socket"):
        ControlServer(cfg, LoopLink()).open()
    with pytest.raises(ControlSocketError, match="no group named"):
        ControlServer(_cfg(tmp_path, socket_group="no-such-group-xyz"), LoopLink()).open()


def test_client_errors_name_the_problem(tmp_path) -> None:
    with pytest.raises(ControlClientError, match="is the rtctl daemon running"):
        request(str(tmp_path / "none.sock"), {"cmd": "status"})


@pytest.mark.parametrize("mode, ok", [("0660", True), ("0600", True), ("660", True), ("0440", False),
                                      ("rw", False), ("01777", False)])
def test_socket_mode_config_is_checked(tmp_path, mode, ok) -> None:
    if ok:
        assert _cfg(tmp_path, socket_mode=mode).socket_mode_bits == int(mode, 8)
    else:
        with pytest.raises(config.ConfigError, match="service.socket_mode"):
            _cfg(tmp_path, socket_mode=mode)


def test_record_handler_answers_on_the_service_thread(tmp_path) -> None:
    calls = []

    def record(action, path):
        calls.append((action, path))
        if path == "nope":
            raise PermissionError("read-only file system")
        return (True, f"recording to {path}") if action == "start" else (False, "not recording")

    cfg = _cfg(tmp_path)
    link = LoopLink()
    server = ControlServer(cfg, link, record=record)
    server.start()
    try:
        a = request(cfg.socket_path, {"cmd": "record", "action": "start", "path": "r1"})
        assert a == {"ok": True, "cmd": "record", "detail": "recording to r1"}
        a = request(cfg.socket_path, {"cmd": "record", "action": "stop"})
        assert a == {"ok": False, "cmd": "record", "error": "not recording"}
        a = request(cfg.socket_path, {"cmd": "record", "action": "start", "path": "nope"})
        assert not a["ok"] and "read-only file system" in a["error"]
        assert link.pending() == 0  # nothing went to the loop
    finally:
        server.stop()
        link.close()
    assert calls == [("start", "r1"), ("stop", None), ("start", "nope")]


def test_status_with_computed_mappings_and_numpy_values(tmp_path) -> None:
    import collections.abc
    import threading

    import numpy as np

    from rtctl.service.loop_link import StatusSnapshot

    class LazyTiming(collections.abc.Mapping):  # like the executive's: computed when read, holds a lock
        lock = threading.Lock()

        def __getitem__(self, k):
            return {"p50": np.float64(2.5), "max": np.int64(7)} if k == "lateness_us" else 3

        def __iter__(self):
            return iter(["lateness_us", "overruns"])

        def __len__(self):
            return 2

    cfg = _cfg(tmp_path, command_timeout_s=0.2)
    link = LoopLink()
    link.publish_status(StatusSnapshot(state="IDLE", timing=LazyTiming(), pose=tuple(np.zeros(6))))
    server = ControlServer(cfg, link)
    server.start()
    try:
        a = request(cfg.socket_path, {"cmd": "status"})
        assert a["ok"] and a["status"]["timing"] == {"lateness_us": {"p50": 2.5, "max": 7}, "overruns": 3}
        link.publish_status(StatusSnapshot(state="IDLE", pose=(float("nan"),) * 6))
        a = request(cfg.socket_path, {"cmd": "status"})
        assert not a["ok"] and "non-finite" in a["error"]
        assert request(cfg.socket_path, {"cmd": "engage"})["cmd"] == "engage"  # the server thread lives on
    finally:
        server.stop()
        link.close()


def test_garbage_flood_from_many_clients_does_not_disturb_the_loop(rig) -> None:
    path, _, server = rig
    # measured like the executive: the loop at SCHED_FIFO, the process's other threads (the control
    # server among them) at executive.helper_rt_priority, as deploy/examples/rig.yaml runs it: a
    # server thread preempted by the flooding process while it holds the GIL would stall the loop
    loop = FakeLoop(LoopLink(), rt_priority=10, helper_rt_priority=1).start()
    time.sleep(0.05)
    if os.geteuid() == 0:   # allowed SCHED_FIFO: the server's thread must be among the raised ones
        assert any("rtctl-control" in a for a in loop.helpers_applied), loop.helpers_applied
    try:
        with executive_switch_interval():
            _flood(path, loop, server)
    finally:
        loop.stop()
        loop.link.close()


def _flood(path, loop, server) -> None:
    p50_base, p90_base = loop.measure(0.4)
    mark = loop.mark()
    r = subprocess.run([sys.executable, str(Path(__file__).with_name("service_flood.py")), "unix", path, "0.6"],
                       capture_output=True, text=True, timeout=60)  # a local client gone wrong
    assert r.returncode == 0, r.stderr
    p50_flood, p90_flood = loop.since(mark)
    assert json.loads(r.stdout)["sent"] > 30
    assert server.counters["bad_requests"] >= 20
    assert p50_flood <= p50_base + 150e-6, (p50_base, p50_flood)
    assert p90_flood <= p90_base + 500e-6, (p90_base, p90_flood)
    assert request(path, {"cmd": "status"})["ok"]
