"""Every subcommand through its documented failure modes, run as a person runs it: the ``rtctl``
script in a subprocess, from a clean HOME with no daemon, no /etc/rtctl and no systemd.

Each case asserts the exit code of :mod:`rtctl.exitcodes`, one error line naming the cause on
stderr, and no ``Traceback`` anywhere: a traceback also exits non-zero, so the status alone cannot
tell a handled error from a crash (issue 27).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

RTCTL = str(Path(sys.executable).with_name("rtctl"))


@pytest.fixture(scope="module")
def home(tmp_path_factory) -> Path:
    h = tmp_path_factory.mktemp("home")
    (h / "serial.yaml").write_text("driver:\n  backend: serial\n  serial:\n    port: /dev/ttyRTCTL-NONE\n")
    (h / "bad-key.yaml").write_text("control:\n  bogus: 1\n")
    (h / "bad-value.yaml").write_text("executive:\n  period_s: -1\n")
    (h / "confdir").mkdir()
    (h / "bad.csv").write_text("x,y\n1,2\n")
    (h / "afile").write_text("not a directory\n")
    return h


def clean_env(home: Path) -> dict[str, str]:
    """What a fresh login has: PATH, HOME, no systemd or session runtime directory, no rtctl config."""
    env = {"PATH": f"{Path(RTCTL).parent}:/usr/bin:/bin", "HOME": str(home), "LANG": "C.UTF-8",
           "TMPDIR": str(home / "tmp")}
    (home / "tmp").mkdir(exist_ok=True)
    return env


def rtctl(home: Path, *argv: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([RTCTL, *argv], cwd=home, env=clean_env(home), capture_output=True, text=True,
                          timeout=timeout_s)


def assert_one_line_error(p: subprocess.CompletedProcess[str], code: int, *needles: str) -> str:
    """The exit code, no traceback, and exactly one stderr line holding every needle; returns it."""
    both = p.stdout + p.stderr
    assert "Traceback" not in both, both
    assert p.returncode == code, (p.returncode, both)
    lines = [ln for ln in p.stderr.splitlines() if all(n in ln for n in needles)]
    assert len(lines) == 1, (needles, p.stderr)
    return lines[0]


# (argv, exit code, what the one error line must name). {h} is the clean HOME.
CASES: list[tuple[list[str], int, tuple[str, ...]]] = [
    # a missing, unreadable or invalid config, on every command that takes one
    *[([*cmd, "--config", "{h}/missing.yaml"], 2, ("error", "missing.yaml", "No such file"))
      for cmd in (["run"], ["serve"], ["calibrate"], ["jog", "--axis", "heave", "--by", "0.01"], ["dbc"],
                  ["check-config"], ["status"], ["engage"], ["park"], ["host-send", "--sine", "heave", "0.01", "1"],
                  ["sim", "step"], ["model", "ik", "0", "0", "0", "0", "0", "0"], ["demo"],
                  ["bridge-sim", "--transport", "serial"], ["bench", "loop"])],
    (["run", "--config", "{h}/confdir"], 2, ("error", "confdir", "Is a directory")),
    (["check-config", "{h}/bad-key.yaml"], 2, ("error", "control.bogus", "unknown key")),
    (["check-config", "--config", "{h}/bad-value.yaml"], 2, ("error", "executive.period_s")),
    (["check-config"], 2, ("error", "--config FILE")),
    # bad arguments
    (["run", "--duration", "-1"], 2, ("error", "--duration",)),
    (["serve", "--host-port", "0"], 2, ("error", "--host-port")),
    (["serve", "--http", "nope"], 2, ("error", "--http")),
    (["model", "ik", "1", "2"], 2, ("error", "6 values")),
    (["run", "--no-plots", "--trajectory", "{h}/bad.csv"], 2, ("error", "bad.csv", "header")),
    (["run", "--no-plots", "--trajectory", "{h}/missing.csv"], 2, ("error", "missing.csv")),
    (["export", "--csv", "{h}/missing.parquet"], 2, ("error", "missing.parquet")),
    (["export", "--csv", "{h}/bad.csv"], 2, ("error", "bad.csv", "Parquet")),
    (["sim", "faults", "--case", "no-such-case"], 2, ("error", "no-such-case")),
    (["bench", "descent", "--workspace", "0", "--campaign", "0"], 2, ("error", "--workspace", "no pose")),
    (["frobnicate"], 2, ("error", "frobnicate")),
    # an unwritable output directory
    (["run", "--no-plots", "--out", "{h}/afile/x"], 2, ("error", "--out", "afile")),
    (["sim", "step", "--out", "{h}/afile/x"], 2, ("error", "--out", "afile")),
    (["calibrate", "--out", "{h}/afile/x/cal.yaml"], 2, ("error", "--out", "afile")),
    (["dbc", "--out", "{h}/afile/x/rig.dbc"], 2, ("error", "--out", "afile")),
    # a missing device
    (["run", "--no-plots", "--config", "{h}/serial.yaml", "--allow-uncalibrated"], 2,
     ("error", "driver.serial", "/dev/ttyRTCTL-NONE")),
    (["calibrate", "--config", "{h}/serial.yaml", "--out", "{h}/cal.yaml"], 2,
     ("error", "driver.serial", "/dev/ttyRTCTL-NONE")),
    (["jog", "--config", "{h}/serial.yaml", "--axis", "heave", "--by", "0.01", "--allow-uncalibrated"], 2,
     ("error", "driver.serial", "/dev/ttyRTCTL-NONE")),
    # a daemon that is not running: every client names where it looked
    *[(cmd, 1, ("no rtctl daemon is running", "control.sock"))
      for cmd in (["status"], ["engage"], ["park"], ["reset"], ["estop"], ["record", "start", "x"],
                  ["record", "stop"], ["dashboard"], ["status", "--json"])],
    (["host-send", "--sine", "heave", "0.01", "1", "--duration", "0.2", "--to", "127.0.0.1:9"], 1, ("no reply",)),
]


def _ids() -> list[str]:
    return [" ".join(a).replace("{h}/", "") for a, _, _ in CASES]


@pytest.fixture(scope="module")
def results(home: Path) -> list[subprocess.CompletedProcess[str]]:
    """Every case, two at a time (each is a short process of its own)."""
    def one(case: tuple[list[str], int, tuple[str, ...]]) -> subprocess.CompletedProcess[str]:
        return rtctl(home, *[a.format(h=home) for a in case[0]])

    with ThreadPoolExecutor(max_workers=2) as pool:
        return list(pool.map(one, CASES))


@pytest.mark.parametrize("k", range(len(CASES)), ids=_ids())
def test_user_error_is_one_line_with_its_exit_code(results, k: int) -> None:
    _, code, needles = CASES[k]
    assert_one_line_error(results[k], code, *needles)


def _taken_tcp_port() -> socket.socket:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    return s


def test_serve_on_a_taken_port_or_socket_dir_says_so_in_one_line(home: Path) -> None:
    tcp = _taken_tcp_port()
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    try:
        p = rtctl(home, "serve", "--http", str(tcp.getsockname()[1]), "--socket", f"{home}/a.sock")
        assert_one_line_error(p, 1, "error", "service.http", str(tcp.getsockname()[1]), "in use")
        p = rtctl(home, "serve", "--host-port", str(udp.getsockname()[1]), "--socket", f"{home}/b.sock")
        assert_one_line_error(p, 1, "error", "host stream", str(udp.getsockname()[1]), "in use")
        p = rtctl(home, "serve", "--socket", f"{home}/afile/c.sock")
        assert_one_line_error(p, 1, "error", "service.socket_path", "afile")
    finally:
        tcp.close()
        udp.close()


def test_sigint_mid_run_parks_and_exits_without_a_traceback(home: Path) -> None:
    """Ctrl-C during ``rtctl run``'s motion sequence: it parks at once (the summary says IDLE, long
    before the sequence's end), exits 0 as a run that ended without a fault does, and the interpreter
    says nothing more."""
    import json

    from rtctl import config
    from rtctl.executive.setpoints import paper_sequence

    sequence_s = sum(t.duration_s for t in paper_sequence(config.load_dict({})))
    out_dir = home / "sigint-run"
    p = subprocess.Popen([RTCTL, "run", "--no-plots", "--out", str(out_dir)], cwd=home, env=clean_env(home),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120.0
    for line in p.stdout:          # the executive's events: wait until the sequence runs
        if '"new": "ENGAGED"' in line or time.monotonic() > deadline:
            break
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert "Traceback" not in out + err, err
    assert p.returncode == 0, (p.returncode, err[-2000:])
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["final_state"] == "IDLE" and not summary["faults"], summary["faults"]
    assert summary["duration_s"] < 0.8 * sequence_s, (summary["duration_s"], sequence_s)
