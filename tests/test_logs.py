"""One logging setup for every command (rtctl/logs.py): under systemd each line carries its syslog
priority for journald (a fault at error, so ``journalctl -p warning`` shows it), elsewhere JSON;
stdlib logging (python-can) is rendered by the same processors."""

from __future__ import annotations

import gc
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rtctl import logs
from rtctl.service.client import ControlClientError, request

ROOT = Path(__file__).resolve().parents[1]


def _stream_id(fd: int) -> str:
    st = os.fstat(fd)
    return f"{st.st_dev}:{st.st_ino}"


def _journal_lines(text: str) -> list[tuple[int, dict]]:
    """(priority, record) of each ``<N>{json}`` line; a line without the prefix fails the test."""
    out = []
    for line in text.splitlines():
        if not line.strip():
            continue
        assert line.startswith("<") and ">" in line[:4], f"no priority prefix: {line!r}"
        prio, rest = line[1:].split(">", 1)
        out.append((int(prio), json.loads(rest)))
    return out


def _wait_state(sock: str, p: subprocess.Popen, states: tuple[str, ...], timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            if request(sock, {"cmd": "status"}, timeout_s=1.0).get("status", {}).get("state") in states:
                return True
        except ControlClientError:
            assert p.poll() is None, "rtctl serve ended"
        time.sleep(0.1)
    return False


def test_serve_under_journald_gives_faults_error_priority(tmp_path) -> None:
    """`rtctl serve` with stdout and stderr on one stream named by $JOURNAL_STREAM (as systemd sets
    it): an e-stop's fault line is priority 3 (error), its black box 4 (warning), ordinary events 6."""
    sock = str(tmp_path / "ctl.sock")
    r, w = os.pipe()
    env = dict(os.environ, JOURNAL_STREAM=_stream_id(w), PYTHONPATH=str(ROOT))
    env.pop("NOTIFY_SOCKET", None)
    p = subprocess.Popen([sys.executable, "-m", "rtctl", "serve", "--socket", sock], cwd=tmp_path, env=env,
                         stdout=w, stderr=w)
    os.close(w)
    try:
        assert _wait_state(sock, p, ("IDLE", "FAULT"), 120.0)
        answer = request(sock, {"cmd": "estop"})
        assert answer["ok"], answer
        assert _wait_state(sock, p, ("FAULT",), 20.0)
        time.sleep(0.5)  # the writer thread logs the events within its 50 ms poll
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=150)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    with os.fdopen(r) as f:
        lines = _journal_lines(f.read())
    by_event = {rec["event"]: prio for prio, rec in lines}
    assert by_event["fault"] == 3, lines
    faults = [rec for prio, rec in lines if rec["event"] == "fault"]
    assert faults[0]["fault"] == "ESTOP" and faults[0]["level"] == "error"
    assert by_event["blackbox_written"] == 4
    assert by_event["state"] == 6 and by_event["ready"] == 6
    assert {prio for prio, _ in lines} <= {3, 4, 6}


def test_journal_stream_of_another_file_means_no_prefix(tmp_path) -> None:
    """$JOURNAL_STREAM names one stream (device:inode); a process whose stderr was redirected
    elsewhere must not put priority prefixes into that file."""
    other = tmp_path / "other"
    other.write_text("")
    with open(other) as o, open(tmp_path / "log", "w+") as f:
        env = {"JOURNAL_STREAM": _stream_id(o.fileno())}
        assert not logs.on_journal(f, env)
        assert logs.on_journal(o, env)
        logs.stream_logger(f, environ=env).error("fault", fault="ESTOP")
        f.seek(0)
        rec = json.loads(f.read())
    assert rec["event"] == "fault" and rec["level"] == "error"
    assert not logs.on_journal(sys.stdout, {"JOURNAL_STREAM": "garbage"})


def test_python_can_warning_is_rendered_by_the_same_setup(capsys) -> None:
    """A real python-can warning (a bus dropped without shutdown) comes out as one JSON record with
    level and logger name, like rtctl's own; below WARNING nothing from the library."""
    import can

    root = logging.getLogger()
    before = (list(root.handlers), root.level)
    try:
        logs.setup()
        bus = can.Bus(interface="virtual", channel="rtctl-test-logs")
        logging.getLogger("can").info("an info record")  # below the default level: not shown
        del bus
        gc.collect()
        err = capsys.readouterr().err
    finally:
        root.handlers[:], root.level = before
        logging.captureWarnings(False)
    records = [json.loads(line) for line in err.splitlines() if line.strip()]
    warn = [r for r in records if "not properly shut down" in r["event"]]
    assert len(warn) == 1, err
    assert warn[0]["level"] == "warning" and warn[0]["logger"].startswith("can") and "timestamp" in warn[0]
    assert not any("an info record" in r["event"] for r in records)
