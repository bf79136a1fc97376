"""A new user follows the README, docs/service.md and docs/dashboard.md word for word on a fresh
machine: no systemd, no /run/rtctl, no session runtime directory, a clean HOME, one shell.

As root the shell runs in a mount namespace of its own with an empty tmpfs on /run (``unshare``),
which is the machine on which ``rtctl serve`` used to fail: the defaults pointed at /run/rtctl, which
only systemd's ``RuntimeDirectory=`` creates. As another user it runs as it is, and the daemon must
take a private directory under $TMPDIR. Either way it must say which it chose, and every client
must find the daemon without flags.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent

# The commands as the docs print them, in one shell session; outputs go to files the test reads.
SESSION = r"""
set -u
rtctl serve --http 8080 >serve.out 2>serve.err &
daemon=$!
n=0
# as an operator does: status until the daemon answers and has pressurised (IDLE)
until rtctl status >status.out 2>status.err && grep -q "^state  *IDLE" status.out; do
  n=$((n + 1)); [ $n -lt 240 ] || { echo "no status" >&2; kill $daemon; exit 9; }; sleep 0.5
done
rtctl dashboard >url.out 2>url.err
rtctl dashboard --json >url.json 2>>url.err
rtctl record start run1 >rec-start.out 2>&1
sleep 1
rtctl record stop >rec-stop.out 2>&1
: >ready
n=0
until [ -e done ] || [ $n -ge 120 ]; do n=$((n + 1)); sleep 0.5; done
kill -TERM $daemon
wait $daemon
echo $? >serve.rc
[ -e "$RUNDIR/control.sock" ] && echo left >socket-left
rtctl status >after.out 2>after.err
echo $? >after.rc
rtctl export run1.parquet --csv >export.out 2>&1
"""


def _port_free(port: int) -> bool:
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as the daemon binds: TIME_WAIT is free
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def test_serve_status_dashboard_record_export_as_the_docs_print_them(tmp_path: Path) -> None:
    if not _port_free(8080):
        pytest.skip("port 8080 (the docs' port) is taken on this machine")
    home = tmp_path / "home"
    (home / "tmp").mkdir(parents=True)
    env = {"PATH": f"{BIN}:/usr/bin:/bin", "HOME": str(home), "TMPDIR": str(home / "tmp"), "LANG": "C.UTF-8"}
    if os.geteuid() == 0:
        if shutil.which("unshare") is None:
            pytest.skip("root without unshare: cannot give the session a /run without /run/rtctl")
        rundir, source = "/run/rtctl", "root"
        argv = ["unshare", "--mount", "sh", "-c", f"mount -t tmpfs tmpfs /run && exec sh -c '{SESSION}'"]
    else:
        rundir, source = f"{home}/tmp/rtctl-{os.getuid()}", "temporary directory"
        argv = ["sh", "-c", SESSION]
    env["RUNDIR"] = rundir
    shell = subprocess.Popen(argv, cwd=home, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 150.0
        while not (home / "ready").exists():
            assert shell.poll() is None and time.monotonic() < deadline, shell.communicate(timeout=60)
            time.sleep(0.2)
        url = (home / "url.out").read_text().strip()
        assert url.startswith("http://127.0.0.1:8080/#token="), (url, (home / "url.err").read_text())
        token = url.split("#token=", 1)[1]
        assert json.loads((home / "url.json").read_text())["token"] == token
        with urllib.request.urlopen("http://127.0.0.1:8080/api/status", timeout=10) as r:
            assert json.load(r)["status"]["state"] == "IDLE"
        # a command needs the token: without it 403, with the printed one the loop answers
        req = urllib.request.Request("http://127.0.0.1:8080/api/command/reset", method="POST", data=b"")
        with pytest.raises(urllib.error.HTTPError) as exc:
            urllib.request.urlopen(req, timeout=10)
        assert exc.value.code == 403
        req.add_header("X-Rtctl-Token", token)
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                answered = r.status
        except urllib.error.HTTPError as e:
            answered = e.code
        assert answered in (200, 409), answered   # accepted, or refused by the loop: nothing to reset
    finally:
        (home / "done").touch()
        out, err = shell.communicate(timeout=120)
    assert shell.returncode == 0, (out, err)
    serve_err = (home / "serve.err").read_text()
    every = "".join(p.read_text() for p in home.iterdir() if p.suffix in (".out", ".err", ".json"))
    assert "Traceback" not in every, every
    assert f"rtctl serve: runtime directory {rundir} (from {source})" in serve_err, serve_err
    assert (home / "serve.rc").read_text().strip() == "0", serve_err
    assert "state        IDLE" in (home / "status.out").read_text()
    assert "recording to" in (home / "rec-start.out").read_text()
    assert "recorded to" in (home / "rec-stop.out").read_text()
    assert not (home / "socket-left").exists()              # the daemon removed its socket
    # with the daemon gone a client says so, naming where it looked
    assert (home / "after.rc").read_text().strip() == "1"
    assert f"no rtctl daemon is running: no control socket in {rundir}/control.sock" in \
        (home / "after.err").read_text()
    rows = (home / "run1.csv").read_text().splitlines()
    assert rows[0].startswith('"t_s",') and len(rows) > 500, ((home / "export.out").read_text(), rows[:2])
