"""The web dashboard's API in-process (the fake loop, a ring written by a test thread): the token
rules, the same answers as the control socket, the stream's rate and rows, the ring reader."""

from __future__ import annotations

import grp
import json
import os
import socket
import stat
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from rtctl import config
from rtctl.executive.telemetry import Ring
from rtctl.service.loop_link import LoopLink, StatusSnapshot
from rtctl.service.client import request
from rtctl.service.control import ControlServer
from rtctl.service.web import TOKEN_HEADER, Dashboard, RingTail, parse_http_address, read_token
from tests.service_fakes import FakeLoop


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def http(url: str, method: str = "GET", headers: dict | None = None, body: bytes | None = None,
         timeout: float = 10.0) -> tuple[int, dict]:
    req = urllib.request.Request(url, method=method, headers=headers or {}, data=body)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


class Served:
    """A bridge, the control socket and the dashboard; ``loop`` a FakeLoop or None (publish by hand)."""

    def __init__(self, tmp_path: Path, address: str = "127.0.0.1", loop: bool = True, ring: Ring | None = None,
                 group: str | None = None, **http_cfg) -> None:
        self.port = _free_port()
        self.token_file = str(tmp_path / "http-token")
        cfg = config.load_dict({"service": {
            "socket_path": str(tmp_path / "ctl.sock"), "socket_group": group, "command_timeout_s": 5.0,
            "http": {"enabled": True, "address": address, "port": self.port, "token_file": self.token_file,
                     **http_cfg}}}).service
        self.bridge = LoopLink()
        self.loop = FakeLoop(self.bridge).start() if loop else None
        if self.loop is not None:
            assert self.loop.wait_state("IDLE")
        self.server = ControlServer(cfg, self.bridge)
        self.server.start()
        self.dash = Dashboard(cfg.http, self.bridge, self.server.status_answer, ring=ring, rig={"rig_id": "test"},
                              command_timeout_s=cfg.command_timeout_s, socket_group=cfg.socket_group)
        self.dash.start()
        self.base = f"http://127.0.0.1:{self.port}"
        self.sock = cfg.socket_path

    @property
    def token(self) -> str:
        return read_token(self.token_file)

    def post(self, name: str, token: str | None, body: bytes | None = None) -> tuple[int, dict]:
        return http(f"{self.base}/api/command/{name}", "POST", {TOKEN_HEADER: token} if token is not None else {}, body)

    def close(self) -> None:
        self.dash.stop()
        self.server.stop()
        if self.loop is not None:
            self.loop.stop()
        self.bridge.close()


@pytest.fixture
def served(tmp_path):
    s = Served(tmp_path)
    yield s
    s.close()


def test_token_file_is_0640_in_the_socket_group_and_changes_per_start(tmp_path) -> None:
    other = next(g for g in grp.getgrall() if g.gr_gid != os.getgid())  # proves the group is set, not inherited
    tokens = []
    for k in range(2):
        s = Served(tmp_path, loop=False, group=other.gr_name)
        try:
            st = os.stat(s.token_file)
            assert stat.S_IMODE(st.st_mode) == 0o640, oct(st.st_mode)
            assert st.st_gid == other.gr_gid
            assert len(s.token) >= 32
            tokens.append(s.token)
        finally:
            s.close()
        assert not os.path.exists(s.token_file)  # removed at stop: an old token opens nothing
    assert tokens[0] != tokens[1]


def test_a_command_needs_the_right_token_and_without_it_changes_nothing(served) -> None:
    for token in (None, "", "wrong-" + served.token[6:], served.token + "x"):
        code, answer = served.post("engage", token)
        assert code == 403 and not answer["ok"] and TOKEN_HEADER in answer["error"], (token, code, answer)
        code, answer = served.post("estop", token)
        assert code == 403
    time.sleep(0.1)  # the loop would have answered within a few cycles
    assert served.loop.transitions == [] and served.bridge.pending() == 0 and served.loop.state == "IDLE"
    assert request(served.sock, {"cmd": "status"})["status"]["state"] == "IDLE"
    assert served.dash.counters["forbidden"] == 8 and served.dash.counters["commands"] == 0
    code, answer = served.post("engage", served.token)
    assert code == 200 and answer == {"ok": True, "cmd": "engage", "detail": "ENGAGING"}
    assert served.loop.transitions[0] == ("IDLE", "ENGAGING")  # (ENGAGED follows 50 ms later)
    # a cookie is no token
    code, _ = http(f"{served.base}/api/command/park", "POST", {"Cookie": f"{TOKEN_HEADER}={served.token}"})
    time.sleep(0.1)
    assert code == 403 and not any(new == "PARKING" for _, new in served.loop.transitions), served.loop.transitions


def test_refusals_are_the_control_sockets_answers(served) -> None:
    served.loop.force("ENGAGED")
    for name in ("engage", "reset"):
        socket_answer = request(served.sock, {"cmd": name})
        code, web_answer = served.post(name, served.token)
        assert code == 409 and not socket_answer["ok"]
        assert web_answer == socket_answer, (web_answer, socket_answer)
        assert "ENGAGED" in web_answer["error"]
    assert served.loop.state == "ENGAGED"
    # the protocol checks are the socket's too: an unknown field is named the same way
    code, web_answer = served.post("park", served.token, b'{"speed": 2}')
    socket_answer = request(served.sock, {"cmd": "park", "speed": 2})
    assert code == 400 and web_answer["error"] == socket_answer["error"] == "park: unknown field 'speed'"
    assert served.loop.state == "ENGAGED"
    # no record on the web (it would take a path from the client), not even with the token
    code, answer = served.post("record", served.token, b'{"action": "start", "path": "/tmp/x"}')
    assert code == 404 and "engage, park, reset, estop" in answer["error"] and served.loop.recording is None
    code, answer = served.post("estop", served.token)
    assert code == 200 and served.loop.wait_state("FAULT")


def test_status_is_the_status_json_of_the_control_socket(tmp_path) -> None:
    s = Served(tmp_path, loop=False)
    try:
        s.bridge.publish_status(StatusSnapshot(state="IDLE", settled=True, pose=(0.01, 0, -0.3, 0, 0.02, 0),
                                               timing={"lateness_us": {"p50": 4.0}}, calibration="cal.yaml"))
        code, web = http(f"{s.base}/api/status")
        sock = request(s.sock, {"cmd": "status"})
        assert code == 200
        assert web["status"] == sock["status"] and web["ok"] and web["cmd"] == "status"
        assert set(web) == set(sock) and set(web["service"]) == set(sock["service"])
    finally:
        s.close()


def test_bound_off_loopback_reading_needs_the_token(tmp_path) -> None:
    s = Served(tmp_path, address="0.0.0.0")  # requests below still go to 127.0.0.1 only
    try:
        for path in ("/api/status", "/api/rig", "/api/stream"):
            code, answer = http(s.base + path)
            assert code == 403 and "reading needs" in answer["error"], (path, code, answer)
            code, _ = http(s.base + path, headers={TOKEN_HEADER: "nope"})
            assert code == 403
        code, answer = http(s.base + "/api/status", headers={TOKEN_HEADER: s.token})
        assert code == 200 and answer["status"]["state"] == "IDLE"
        with urllib.request.urlopen(s.base + "/") as r:  # the page itself holds no rig data
            assert r.status == 200 and b"rtctl dashboard" in r.read()
    finally:
        s.close()


def test_loopback_reads_are_open_but_only_under_a_loopback_host_name(served) -> None:
    code, answer = http(served.base + "/api/status")
    assert code == 200 and answer["status"]["state"] == "IDLE"
    code, answer = http(served.base + "/api/status", headers={"Host": f"localhost:{served.port}"})
    assert code == 200
    # a page of another site whose name now resolves to 127.0.0.1 (DNS rebinding)
    code, answer = http(served.base + "/api/status", headers={"Host": f"attacker.example:{served.port}"})
    assert code == 403 and "not a loopback name" in answer["error"]


def _write_rows(ring: Ring, n: int, period_s: float) -> None:
    """Rows whose every value is known from the row's index: t = k·period, pose[i] = k + i/10."""
    for _ in range(n):
        k = ring.head
        row = ring.next_row()
        row[:] = 0.0
        row[ring.slices["t_s"]] = k * period_s
        row[ring.slices["cycle"]] = k
        row[ring.slices["pose"]] = k + np.arange(6) / 10
        ring.commit()


def _events(base: str, seconds: float, headers: dict | None = None) -> tuple[list[dict], float]:
    req = urllib.request.Request(base + "/api/stream", headers=headers or {})
    frames, t0 = [], None
    with urllib.request.urlopen(req, timeout=10) as r:
        assert r.headers["Content-Type"].startswith("text/event-stream")
        while True:
            line = r.readline()
            if line.startswith(b"data: "):
                frames.append(json.loads(line[6:]))
                t0 = t0 or time.monotonic()
                if time.monotonic() - t0 >= seconds:
                    return frames, time.monotonic() - t0


def test_the_stream_carries_every_tenth_row_at_its_rate(tmp_path) -> None:
    ring = Ring(2000)
    stop = threading.Event()

    def writer() -> None:  # a 1 kHz loop stand-in, in steps of 5 rows
        nxt = time.monotonic()
        while not stop.is_set():
            _write_rows(ring, 5, 1e-3)
            nxt += 0.005
            time.sleep(max(0.0, nxt - time.monotonic()))

    t = threading.Thread(target=writer, daemon=True)
    t.start()
    s = Served(tmp_path, ring=ring, stream_rate_hz=30.0, plot_rate_hz=100.0, status_rate_hz=5.0)
    try:
        frames, span_s = _events(s.base, 2.0)
    finally:
        s.close()
        stop.set()
        t.join()
    rate_hz = (len(frames) - 1) / span_s
    print(f"stream: {rate_hz:.1f} frames/s over {span_s:.2f} s")
    assert rate_hz >= 20.0  # the dashboard's promise; configured 30
    assert frames[0]["state"] == "IDLE" and "status" in frames[0]  # a new reader gets the status at once
    with_status = sum("status" in f for f in frames)
    assert 0.1 * len(frames) <= with_status <= 0.3 * len(frames) + 1  # 5 of 30 per second
    assert frames[0]["status"]["status"]["state"] == "IDLE"
    rows = [r for f in frames for r in f["rows"]]
    assert len(rows) > 100
    pose = [r[3 + 6:3 + 12] for r in rows]  # t, state, fault, ref_pose(6), pose(6)
    ks = [round(r[0] / 1e-3) for r in rows]
    assert all(k % 10 == 0 for k in ks)  # every 10th row of the 1 kHz ring: 100 rows/s
    assert all(b - a == 10 for a, b in zip(ks, ks[1:])), "a row missing or repeated between frames"
    for k, p in zip(ks, pose):
        assert p == pytest.approx(k + np.arange(6) / 10)


def test_ring_tail_decimates_by_index_and_drops_what_was_overwritten() -> None:
    ring = Ring(100)
    tail = RingTail(ring, ("t_s", "pose"), step=4)
    _write_rows(ring, 10, 1e-3)
    assert [round(r[0] * 1e3) for r in tail.read()] == [8]  # the first read starts at the newest row
    _write_rows(ring, 9, 1e-3)
    rows = tail.read()
    assert [round(r[0] * 1e3) for r in rows] == [12, 16]
    _write_rows(ring, 3, 1e-3)
    assert [round(r[0] * 1e3) for r in tail.read()] == [20]
    # a reader that fell behind by more than the ring: the overwritten rows are gone, and counted
    _write_rows(ring, 250, 1e-3)
    rows = tail.read()
    ks = [round(r[0] * 1e3) for r in rows]
    assert ks[0] > 272 - 100 and ks[-1] == 268 and all(k % 4 == 0 for k in ks)
    assert tail.lost >= (172 - 24) // 4
    for r in rows:
        assert r[1:] == pytest.approx(round(r[0] * 1e3) + np.arange(6) / 10)


def test_ring_tail_discards_a_copy_taken_across_a_bank_switch() -> None:
    ring = Ring(100)
    tail = RingTail(ring, ("t_s",), step=1)
    _write_rows(ring, 5, 1e-3)
    tail.read()
    _write_rows(ring, 5, 1e-3)
    real_rows = ring.rows

    def rows_then_freeze(start, end=None):
        out = real_rows(start, end)
        ring.freeze()  # a fault's black box lands while the reader copies
        return out

    ring.rows = rows_then_freeze
    assert tail.read().shape[0] == 0 and tail.retries == 1
    ring.rows = real_rows
    assert [round(r[0] * 1e3) for r in tail.read()] == [5, 6, 7, 8, 9]  # read again, from the other bank


def test_parse_http_address() -> None:
    assert parse_http_address("8080", "127.0.0.1") == ("127.0.0.1", 8080)
    assert parse_http_address("0.0.0.0:80", "127.0.0.1") == ("0.0.0.0", 80)
    assert parse_http_address("[::1]:9000", "127.0.0.1") == ("::1", 9000)
    for bad, words in (("http", "not a number"), ("70000", "[1, 65535]"), ("rig.local:80", "not an IP address")):
        with pytest.raises(ValueError, match=words.replace("[", r"\[").replace("]", r"\]")):
            parse_http_address(bad, "127.0.0.1")


def test_serve_rejects_a_bad_http_address_with_exit_code_2(tmp_path) -> None:
    import subprocess
    import sys

    for bad, words in (("8o80", "not a number"), ("0", "[1, 65535]"), ("rig:8080", "not an IP address")):
        p = subprocess.run([sys.executable, "-m", "rtctl.cli", "serve", "--http", bad], cwd=tmp_path,
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, (bad, p.returncode, p.stderr)
        assert "--http" in p.stderr and words in p.stderr and "Traceback" not in p.stderr, p.stderr
