"""The rig install leaves the offline tools out (matplotlib, tqdm, cantools: the ``offline`` extra):
the daemon's and the operator's commands import without them, and the commands that need one say so
in one line before they start; ``make demo`` / ``make test`` install them through [test]."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from rtctl.cli import main

ROOT = Path(__file__).resolve().parents[1]
OFFLINE = ("matplotlib", "tqdm", "cantools")


def test_offline_tools_are_an_extra_that_test_pulls_in() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = " ".join(project["dependencies"])
    extras = project["optional-dependencies"]
    for name in OFFLINE:
        assert name not in core, f"{name} is in the rig install"
        assert any(d.startswith(name) for d in extras["offline"]), name
    assert "rtctl[offline]" in extras["test"]
    assert "'.[test]'" in (ROOT / "Makefile").read_text()    # make demo and make test install it


def test_rig_commands_run_without_the_offline_tools() -> None:
    """A fresh interpreter where importing matplotlib, tqdm or cantools fails, as on a rig install."""
    code = f"""
import sys
for name in {OFFLINE!r}:
    sys.modules[name] = None          # import raises ImportError
from rtctl.cli import main
import rtctl.service.daemon, rtctl.executive.loop, drivers.can_bridge, drivers.serial_bridge, sim_backend.driver
assert main(["check-config", "deploy/examples/rig.yaml"]) == 0
assert main(["run", "--duration", "1"]) == 2           # plots wanted: refused before the run
assert main(["dbc"]) == 2
loaded = [m for m in {OFFLINE!r} if sys.modules.get(m) is not None]
assert not loaded, loaded
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stdout[-2000:] + r.stderr[-3000:]
    assert "rtctl run's plots needs matplotlib, which the rig install leaves out: pip install 'rtctl[offline]', " \
           "or pass --no-plots" in r.stderr
    assert "rtctl dbc needs cantools" in r.stderr


def test_sim_without_tqdm_names_the_extra_and_the_option(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setitem(sys.modules, "tqdm", None)
    assert main(["sim", "step"]) == 2
    err = capsys.readouterr().err
    assert "rtctl sim's progress bar needs tqdm" in err and "pass --no-progress" in err
