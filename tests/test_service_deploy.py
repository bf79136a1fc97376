"""deploy/: the systemd unit passes `systemd-analyze verify` and says what the daemon relies on; the
example rig config is valid."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rtctl import config
from rtctl.cli import build_parser
from rtctl.service.daemon import EXIT_ABORTED

ROOT = Path(__file__).resolve().parent.parent
UNIT = ROOT / "deploy" / "rtctl.service"


def _directives(text: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith(("#", ";", "[")):
            continue
        key, _, value = line.partition("=")
        out.setdefault(key.strip(), []).append(value.strip())
    return out


def _seconds(value: str) -> float:
    return float(value[:-1]) if value.endswith("s") else float(value)


def test_unit_has_the_settings_the_daemon_relies_on() -> None:
    d = _directives(UNIT.read_text())
    one = {k: v[-1] for k, v in d.items()}
    assert one["Type"] == "notify" and one["NotifyAccess"] == "main"
    assert one["Restart"] == "on-failure"
    assert one["CPUSchedulingPolicy"] == "fifo" and 1 <= int(one["CPUSchedulingPriority"]) <= 99
    assert int(one["LimitRTPRIO"]) >= config.load().executive.rt_priority
    assert one["LimitMEMLOCK"] == "infinity"
    assert one["CPUAffinity"] and one["TimerSlackNSec"] == "1"
    assert one["RestartPreventExitStatus"] == str(EXIT_ABORTED)
    assert one["KillSignal"] == "SIGTERM"
    assert one["ExecReload"].endswith("-HUP $MAINPID")
    # the watchdog pings at half of WatchdogSec: the loop must be able to answer that often
    assert _seconds(one["WatchdogSec"]) >= 1.0
    # stop: the park wait, then (second signal or timeout) the fault settle wait
    assert _seconds(one["TimeoutStopSec"]) > 2 * config.load(ROOT / "deploy/examples/rig.yaml").service.shutdown_timeout_s
    # ExecStart names a real subcommand with a --config option
    exe, *args = one["ExecStart"].split()
    assert exe.endswith("/rtctl") and args[0] == "serve" and "--config" in args
    build_parser().parse_args(args[:1] + ["--config", "x.yaml"])
    # the socket directory is the one the default config puts the socket in
    assert one["RuntimeDirectory"] == Path(config.load().service.socket_path).parent.name


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_accepts_the_unit(tmp_path) -> None:
    exe = Path(sys.executable).with_name("rtctl")
    if not exe.exists():
        pytest.skip(f"{exe} is not installed (pip install -e .)")
    text = UNIT.read_text().replace("/opt/rtctl/venv/bin/rtctl", str(exe))
    unit = tmp_path / "rtctl.service"
    unit.write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    # verify exits 0 on directives it ignores, but names them on stderr: both must be clean
    problems = [ln for ln in (r.stdout + r.stderr).splitlines() if "rtctl.service" in ln or "ignoring" in ln]
    assert r.returncode == 0 and not problems, r.stdout + r.stderr
    bad = tmp_path / "bad" / "rtctl.service"
    bad.parent.mkdir()
    bad.write_text(text.replace("Type=notify", "Type=notfy"))
    r = subprocess.run(["systemd-analyze", "verify", str(bad)], capture_output=True, text=True, timeout=60)
    assert "notfy" in r.stderr  # the check above would have caught it


def test_example_rig_config_is_valid() -> None:
    cfg = config.load(ROOT / "deploy" / "examples" / "rig.yaml")
    assert cfg.service.host.enabled and cfg.service.socket_group == "rtctl"
    r = subprocess.run([sys.executable, "-m", "rtctl.cli", "check-config", str(ROOT / "deploy/examples/rig.yaml")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("OK"), r.stderr


def _udev_rule(key: str, value: str) -> dict[str, str]:
    """The one rule of deploy/99-rtctl.rules whose ``key`` matches ``value``, as {key: value}."""
    rules = [ln for ln in (ROOT / "deploy/99-rtctl.rules").read_text().splitlines()
             if ln.strip() and not ln.lstrip().startswith("#")]
    parsed = [dict(tuple(x.strip().replace('"', "").split("==" if "==" in x else "=", 1)) for x in r.split(","))
              for r in rules]
    hits = [r for r in parsed if r.get(key) == value]
    assert len(hits) == 1, f"expected one rule with {key}=={value}, found {len(hits)}"
    return hits[0]


def test_udev_rule_sets_ftdi_adapters_to_a_1_ms_latency_timer() -> None:
    """The serial driver refuses an adapter whose latency timer exceeds a cycle + the read budget."""
    fields = _udev_rule("DRIVERS", "ftdi_sio")
    assert fields["SUBSYSTEM"] == "usb-serial" and fields["ACTION"] == "add"
    cfg = config.load()
    assert int(fields["ATTR{latency_timer}"]) <= cfg.executive.period_s * 1e3 + cfg.driver.read_budget_ms


def test_udev_rule_opens_the_pm_qos_device_to_the_units_group() -> None:
    """executive.cpu_latency_us needs write access to /dev/cpu_dma_latency (root-only by default)."""
    one = {k: v[-1] for k, v in _directives(UNIT.read_text()).items()}
    fields = _udev_rule("KERNEL", "cpu_dma_latency")
    assert fields["GROUP"] == one["Group"]
    assert int(fields["MODE"], 8) & 0o020  # group write
    # and the unit does not hide the device from the service
    assert one.get("PrivateDevices", "no") in ("no", "false")
    assert one.get("DevicePolicy", "auto") == "auto" or "/dev/cpu_dma_latency" in one.get("DeviceAllow", "")
    assert config.load().executive.cpu_latency_us is not None
