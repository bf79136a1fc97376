"""`rtctl bridge-sim` and `rtctl bench driver` on the command line: bad input exits 2 with one line;
an injected crash exits 70; a wire fault under `rtctl run` ends in FAULT with the cause logged, a
black box written, and the bridge's valves off."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
import yaml

from test_bridge_e2e import ROOT, RTCTL, _rtctl, _wait_line, run_against_bridge


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*RTCTL, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, message", [
    (["bridge-sim", "--transport", "serial", "--fault-rate", "3"], "wire fault rate must be within [0, 1], got 3.0"),
    (["bridge-sim", "--transport", "serial", "--duration", "-1"], "--duration must be positive seconds, got -1.0"),
    (["bench", "driver", "--transport", "serial", "--cycles", "5"], "--cycles must be at least 100, got 5"),
    (["bench", "driver", "--transport", "serial", "--fd"], "--fd applies to --transport can only"),
])
def test_bad_arguments_exit_2_with_one_line(args: list[str], message: str) -> None:
    r = _cli(*args)
    assert r.returncode == 2 and r.stderr.strip().endswith(message) and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_config_and_occupied_port_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("driver:\n  hardware_watchdog_ms: 0.5\n")
    r = _cli("bridge-sim", "--transport", "serial", "--config", str(bad))
    assert r.returncode == 2 and "driver.hardware_watchdog_ms: 0.5 is out of range; allowed range [1.5, 1000] ms" in r.stderr
    occupied = tmp_path / "ttyFAKE"
    occupied.write_text("a regular file, not a link")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"serial": {"port": str(occupied)}}}))
    r = _cli("bridge-sim", "--transport", "serial", "--config", str(cfg))
    assert r.returncode == 2 and f"driver.serial.port: {occupied} exists and is not a symlink" in r.stderr
    assert occupied.read_text() == "a regular file, not a link"


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_rtctl_run_without_a_bridge_exits_2_with_one_line(transport: str, tmp_path: Path) -> None:
    """A bridge that is not there (no pty at the port; no heartbeat on the bus) is a setup error."""
    hil = yaml.safe_load((ROOT / "deploy" / "examples" / f"hil-{transport}.yaml").read_text())
    if transport == "can":
        from bridge_rig import need_multicast

        need_multicast()
        hil["driver"]["can"]["udp_port"] = 20000 + (os.getpid() + 7) % 40000    # a bus nobody serves
        want = "driver.can: CAN bridge did not confirm the config (watchdog 250 ms, version 1) within"
    else:
        hil["driver"]["serial"]["port"] = str(tmp_path / "nobody.pty")
        want = f"driver.serial: cannot open serial port '{tmp_path / 'nobody.pty'}'"
    cfg = tmp_path / "hil.yaml"
    cfg.write_text(yaml.safe_dump(hil))
    r = _cli("run", "--config", str(cfg), "--allow-uncalibrated", "--duration", "1", "--out", str(tmp_path / "o"),
             "--no-plots")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1 and want in r.stderr


def test_injected_crash_exits_70_after_the_first_command(tmp_path: Path) -> None:
    from drivers import create_driver
    from rtctl.config import load

    link = tmp_path / "bridge.pty"
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"backend": "serial", "serial": {"port": str(link)}}}))
    bridge = _rtctl("bridge-sim", "--transport", "serial", "--config", str(cfg), "--fault", "crash", "--fault-start",
                    "0.3", "--duration", "30", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        ready = json.loads(_wait_line(bridge, '"ready"', 60.0))
        assert ready["port"] == str(link) and link.is_symlink()
        drv = create_driver(load(cfg))
        drv.open()
        drv.configure()                  # the first command starts the fault clock
        code = bridge.wait(timeout=20)
        drv.close()
    finally:
        if bridge.poll() is None:
            bridge.kill()
        out, _ = bridge.communicate(timeout=10)
    assert code == 70 and json.loads(out.splitlines()[-1])["event"] == "crash"


def test_wire_fault_under_rtctl_run_ends_in_fault_with_valves_off(tmp_path: Path) -> None:
    hil = yaml.safe_load((ROOT / "deploy" / "examples" / "hil-serial.yaml").read_text())
    hil["driver"]["serial"]["port"] = str(tmp_path / "bridge.pty")
    cfg = tmp_path / "hil.yaml"
    cfg.write_text(yaml.safe_dump(hil))
    summary, code, out, err, b_out, _ = run_against_bridge(cfg, "serial", 8.0, tmp_path / "run", "--fault", "corrupt",
                                                           "--fault-start", "2.5")
    assert code == 1 and summary["final_state"] == "FAULT" and summary["faults"], summary["faults"]
    first_fault_s = float(summary["faults"][0].split(" s ")[0])
    if first_fault_s < 2.0:
        late_ms = summary["timing"]["lateness_us"]["max"] / 1e3
        pytest.skip(f"the run faulted before the wire fault began ({summary['faults'][0]}; loop stalled "
                    f"up to {late_ms:.0f} ms on this machine)")
    assert "Traceback" not in err
    # the log names the fault; a black box was written before anything else
    events = [json.loads(x) for x in out.splitlines() if x.startswith("{") and '"logger"' in x]
    fault_events = [e for e in events if e.get("event") == "fault"]
    assert fault_events and fault_events[0]["cause"]
    assert summary["blackboxes"] and all(Path(p).exists() for p in summary["blackboxes"])
    if any("DRIVER" in f for f in summary["faults"]):
        assert summary["driver_health"]["crc_errors"] >= 2
    stopped = [json.loads(x) for x in b_out.splitlines() if '"stopped"' in x][0]
    assert not stopped["valves_enabled"] and stopped["currents_ma"] == [0.0] * 6


def test_a_wire_fault_on_signal_begins_at_sigusr1(tmp_path: Path) -> None:
    """``--fault-on-signal``: the fault waits (here a crash: the bridge keeps serving commands) until
    SIGUSR1, then begins at once."""
    import signal
    import time

    from drivers import create_driver
    from rtctl.config import load

    link = tmp_path / "bridge.pty"
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"backend": "serial", "serial": {"port": str(link)}}}))
    bridge = _rtctl("bridge-sim", "--transport", "serial", "--config", str(cfg), "--fault", "crash",
                    "--fault-on-signal", "--duration", "60", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_line(bridge, '"ready"', 180.0)   # start-up: over 60 s measured at a load average of 25
        drv = create_driver(load(cfg))
        drv.open()
        drv.configure()                  # the first command: without the flag the fault would begin now
        time.sleep(1.0)
        assert bridge.poll() is None, "the fault began before the signal"
        bridge.send_signal(signal.SIGUSR1)
        code = bridge.wait(timeout=20)
        drv.close()
    finally:
        if bridge.poll() is None:
            bridge.kill()
        out, _ = bridge.communicate(timeout=10)
    events = [json.loads(x)["event"] for x in out.splitlines() if x.startswith("{")]
    assert code == 70 and events[-1] == "crash", events
