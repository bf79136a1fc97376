"""`rtctl bridge-sim` and `rtctl bench driver` on the command line: bad input exits 2 with one line;
an injected crash exits 70; a wire fault under `rtctl run` ends in FAULT with the cause logged, a
black box written, and the bridge's valves off."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml

from bridge_rig import IMPLS, firmware_build, retry_explained
from sim_backend.stall_watch import StallWatch
from test_bridge_e2e import ROOT, RTCTL, _rtctl, _wait_line, explaining_stall, run_against_bridge


def _cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([*RTCTL, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args, message", [
    (["bridge-sim", "--transport", "serial", "--fault-rate", "3"], "wire fault rate must be within [0, 1], got 3.0"),
    (["bridge-sim", "--transport", "serial", "--duration", "-1"], "--duration must be positive seconds, got -1.0"),
    (["bench", "driver", "--transport", "serial", "--cycles", "5"], "--cycles must be at least 100, got 5"),
    (["bench", "driver", "--transport", "serial", "--fd"], "--fd applies to --transport can only"),
    (["bridge-sim", "--transport", "serial", "--firmware", "/nonexistent/rtctl-bridge"],
     "--firmware: /nonexistent/rtctl-bridge is not an executable (build it with make -C firmware)"),
    (["bench", "driver", "--transport", "serial", "--firmware", "/nonexistent/rtctl-bridge"],
     "--firmware: no such file /nonexistent/rtctl-bridge (build it with make -C firmware)"),
])
def test_bad_arguments_exit_2_with_one_line(args: list[str], message: str) -> None:
    r = _cli(*args)
    assert r.returncode == 2 and r.stderr.strip().endswith(message) and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_firmware_on_a_socketcan_interface_it_cannot_open_exits_2_naming_it(tmp_path: Path) -> None:
    """The firmware's linux build serves SocketCAN where a can/vcan interface exists; here none does
    (no AF_CAN on this kernel, or no such interface): one line naming the interface, exit 2."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"backend": "can", "can": {"interface": "socketcan",
                                                                         "channel": "rtctlnone0"}}}))
    r = _cli("bridge-sim", "--transport", "can", "--config", str(cfg), "--firmware", firmware_build(), "--duration", "5")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1 and "rtctl-bridge: socketcan rtctlnone0: " in r.stderr, r.stderr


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
        want = (f"driver.can: CAN bridge did not confirm the config (watchdog {hil['driver']['hardware_watchdog_ms']:g} "
                "ms, version 2, driver.protocol_version) within")
    else:
        hil["driver"]["serial"]["port"] = str(tmp_path / "nobody.pty")
        want = f"driver.serial: cannot open serial port '{tmp_path / 'nobody.pty'}'"
    cfg = tmp_path / "hil.yaml"
    cfg.write_text(yaml.safe_dump(hil))
    r = _cli("run", "--config", str(cfg), "--allow-uncalibrated", "--duration", "1", "--out", str(tmp_path / "o"),
             "--no-plots")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert len(r.stderr.strip().splitlines()) == 1 and want in r.stderr


@pytest.mark.parametrize("impl", IMPLS)
def test_injected_crash_exits_70_after_the_first_command(tmp_path: Path, impl: str) -> None:
    from rtctl.backends import create_driver
    from rtctl.config import load

    link = tmp_path / "bridge.pty"
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump({"driver": {"backend": "serial", "serial": {"port": str(link)}}}))
    fw = ["--firmware", firmware_build()] if impl == "firmware" else []
    bridge = _rtctl("bridge-sim", "--transport", "serial", "--config", str(cfg), "--fault", "crash", "--fault-start",
                    "0.3", "--duration", "30", *fw, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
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


def _run_with_wire_fault_when_engaging(cfg: Path, out_dir: Path, duration_s: float, after_s: float):
    """`rtctl bridge-sim --fault corrupt --fault-on-signal` and `rtctl run` against it; the wire
    fault begins (SIGUSR1 to the bridge) ``after_s`` after the daemon logs IDLE -> ENGAGING, i.e. by
    the daemon's own progress, not a time after its first command: how long the start-up takes
    (handshake, link probe, loading compiled kernels) depends on the machine's load that minute, and
    a wire fault that began during POWER_UP would test POWER_UP instead. With ``--json`` the run's
    events come on stderr and its stdout is the summary alone. Returns (summary, run's returncode,
    run's stdout, run's stderr, bridge's stdout)."""
    bridge = _rtctl("bridge-sim", "--transport", "serial", "--config", str(cfg), "--duration", "150",
                    "--fault", "corrupt", "--fault-on-signal", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines: list[str] = []
    engaging = threading.Event()
    try:
        _wait_line(bridge, '"ready"', 60.0)
        run = _rtctl("run", "--config", str(cfg), "--allow-uncalibrated", "--duration", str(duration_s), "--out",
                     str(out_dir), "--no-plots", "--json", stdout=subprocess.PIPE, stderr=subprocess.PIPE)

        def read_events() -> None:
            for line in run.stderr:
                lines.append(line)
                if '"event": "state"' in line and '"new": "ENGAGING"' in line:
                    engaging.set()

        reader = threading.Thread(target=read_events, daemon=True)
        reader.start()
        assert engaging.wait(120.0), f"the daemon never began to engage: {''.join(lines)[-2000:]}"
        time.sleep(after_s)
        bridge.send_signal(signal.SIGUSR1)
        out = run.stdout.read()
        run.wait(timeout=150)
        reader.join(timeout=10)
    finally:
        bridge.terminate()
        b_out, _ = bridge.communicate(timeout=10)
    summary = json.loads((out_dir / "summary.json").read_text())
    assert json.loads(out) == summary      # stdout: the summary, nothing before or after it
    return summary, run.returncode, out, "".join(lines), b_out


def test_wire_fault_under_rtctl_run_ends_in_fault_with_valves_off(tmp_path: Path) -> None:
    """Every frame of the bridge corrupted from 1 s after the daemon began to engage: the daemon's
    first fault comes after the wire fault began (by the emulator's clock, CLOCK_MONOTONIC like the
    daemon's) and within 0.5 s of it, and CRC errors caused it: DRIVER (the error bucket full), or
    OVERRUN, which the HIL limits let come first (each read waits its whole budget for an answer
    that arrives garbled: 40 consecutive overruns before 80 CRC errors fill the bucket)."""
    hil = yaml.safe_load((ROOT / "deploy" / "examples" / "hil-serial.yaml").read_text())
    hil["driver"]["serial"]["port"] = str(tmp_path / "bridge.pty")
    cfg = tmp_path / "hil.yaml"
    cfg.write_text(yaml.safe_dump(hil))

    def attempt(k: int):   # again only for a fault before the wire fault that a measured stall explains
        with StallWatch(cpu=hil["executive"]["cpu_affinity"][0]) as watch:
            summary, code, out, err, b_out = _run_with_wire_fault_when_engaging(cfg, tmp_path / f"run{k}", 8.0, 1.0)
        stopped = [json.loads(x) for x in b_out.splitlines() if '"stopped"' in x][0]
        assert code == 1 and summary["final_state"] == "FAULT" and summary["fault_events"], summary["faults"]
        first = summary["fault_events"][0]
        wire_fault_s = stopped["fault_start_monotonic_s"]
        assert wire_fault_s is not None, "the bridge never began the wire fault"
        if first["t_monotonic_s"] >= wire_fault_s:
            return (summary, out, err, stopped, first, wire_fault_s), None
        return None, (f"{summary['faults'][0]}, {wire_fault_s - first['t_monotonic_s']:.3f} s before the wire fault",
                      explaining_stall(first, hil, [(t, ms * 1e-3) for t, ms in stopped["stall_log"]], watch.stalls))

    (summary, out, err, stopped, first, wire_fault_s), _ = retry_explained(attempt)
    print(f"first fault {summary['faults'][0]}, {first['t_monotonic_s'] - wire_fault_s:.3f} s after the wire fault began")
    # STALE_FRAMES too: every garbled answer is a read without a fresh frame, and with the HIL limits
    # 40 of them in a row can come just before the 40th overrun or the 80th CRC error
    assert first["fault"] in ("DRIVER", "OVERRUN", "STALE_FRAMES"), summary["faults"]
    assert 0.0 <= first["t_monotonic_s"] - wire_fault_s <= 0.5, (first, wire_fault_s)
    health = summary["driver_health"]
    # a corrupted answer at every cycle since the wire fault began (none before: the fault comes from it)
    assert health["crc_errors"] >= hil["executive"]["overrun_fault_count"], health
    assert "Traceback" not in err
    # the log names the fault; a black box was written before anything else
    events = [json.loads(x) for x in err.splitlines() if x.startswith("{") and '"logger"' in x]
    fault_events = [e for e in events if e.get("event") == "fault"]
    assert fault_events and fault_events[0]["cause"] == first["cause"]
    assert fault_events[0]["during"] in ("ENGAGING", "ENGAGED"), fault_events[0]   # not at POWER_UP
    assert summary["blackboxes"] and all(Path(p).exists() for p in summary["blackboxes"])
    assert not stopped["valves_enabled"] and stopped["currents_ma"] == [0.0] * 6


def test_a_wire_fault_on_signal_begins_at_sigusr1(tmp_path: Path) -> None:
    """``--fault-on-signal``: the fault waits (here a crash: the bridge keeps serving commands) until
    SIGUSR1, then begins at once."""
    import signal
    import time

    from rtctl.backends import create_driver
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
