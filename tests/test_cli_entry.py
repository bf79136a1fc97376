"""The ``rtctl`` entry point: --version, and the exit codes every command shares."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import rtctl
from rtctl import exitcodes

ROOT = Path(__file__).resolve().parents[1]


def test_version_prints_the_package_version_and_exits_0() -> None:
    r = subprocess.run([sys.executable, "-m", "rtctl", "--version"], capture_output=True, text=True, timeout=60,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"rtctl {rtctl.__version__}"
    # one place for the version: the package metadata takes it from rtctl.__version__
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "rtctl.__version__"}


def test_exit_codes_are_distinct() -> None:
    codes = [exitcodes.OK, exitcodes.FAILED, exitcodes.USAGE, exitcodes.ABORTED, exitcodes.INTERRUPTED,
             exitcodes.BROKEN_PIPE]
    assert len(set(codes)) == len(codes) and exitcodes.USAGE == 2   # argparse's own usage errors exit 2


def test_a_closed_stdout_exits_141_without_a_traceback() -> None:
    """``rtctl dbc | head -c0``: the reader is gone before the DBC is written; the command says
    nothing on stderr and exits 128 + SIGPIPE, as a pipeline's program killed by it would."""
    p = subprocess.Popen([sys.executable, "-m", "rtctl", "dbc"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         cwd=ROOT)
    p.stdout.close()          # before the interpreter has even started: every write fails
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == exitcodes.BROKEN_PIPE == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
