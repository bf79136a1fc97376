"""``rtctl calibrate`` end to end over the emulated CAN and serial bridges (issue 8, item 4), inside
the executive (issue 13, item 5): its supervisor, engage, park and fault settle on every backend.

The bridge emulator runs the simulated plant in real time in a child process behind the wire
protocol; the executive drives it through the real python-can / pyserial stacks, the calibration
being its setpoint mode. The schedule is shortened (one short hold per load pose) to keep the wall
time of the test small.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import yaml

from bridge_rig import firmware_build, retry_explained
from rtctl import config
from rtctl.calibration import load_calibration
from rtctl.executive.telemetry import load_recording
from sim_backend.bridge_faults import WireFault
from sim_backend.bridge_harness import EmulatedBridge, hil_override
from sim_backend.plant import HydraulicPlant
from sim_backend.stall_watch import StallWatch

SEED = 7
#: The loop's CPU (as in deploy/examples/hil-*.yaml): the emulator runs on the others, and the stall
#: watcher sits here above the loop's priority.
LOOP_CPU = 0
SHORT = {"calibration": {"move_time_s": 2.0, "settle_s": 0.3, "measure_s": 2.0, "max_uncertainty_ma": 0.05,
                         "window_m": 0.01}}
# Timing on the shared 2-core machine: generous watchdog, error bucket and stale-frame run (timing is
# not the point), the loop settings of deploy/examples/hil-*.yaml (a VM's freeze is a run of late
# cycles). The read budget stays below the period: the executive runs at 1 kHz.
RELAXED = {"driver": {"hardware_watchdog_ms": 200.0, "read_budget_ms": 0.5, "error_limit": 400,
                      "reply_timeout_ms": 3000.0},
           "executive": {"spin_margin_s": 0.0, "overrun_fault_count": 200, "cpu_affinity": [LOOP_CPU],
                         "helper_rt_priority": 1},
           "safety": {"stale_frames_max": 200}}


def _plant(cfg):
    return HydraulicPlant(cfg, seed=SEED)


def _need(transport: str) -> None:
    if transport == "can":
        from sim_backend.bridge_net import ensure_loopback_multicast

        why = ensure_loopback_multicast()
        if why is not None:
            pytest.skip(f"emulated CAN needs loopback multicast: {why}")


def _rig_file(bridge: EmulatedBridge, tmp_path: Path) -> Path:
    """A rig config file pointing ``rtctl calibrate`` at the emulated bridge."""
    d = bridge.config.driver
    override = hil_override(bridge.transport, port=d.can.udp_port, pty_path=d.serial.port, extra={**RELAXED, **SHORT})
    f = tmp_path / "rig.yaml"
    f.write_text(yaml.safe_dump(override))
    return f


# not `python -m rtctl.cli`: run as __main__, the module's UsageError would be a second class
_RTCTL = [sys.executable, "-c", "import sys; from rtctl.cli import main; sys.exit(main(sys.argv[1:]))"]
_ROOT = Path(__file__).resolve().parents[1]


def _calibrate(rig: Path, tmp_path: Path) -> tuple[int, str, list[dict]]:
    """``rtctl calibrate`` run as the rig's owner runs it, a process of its own (none of the test's
    threads can hold its interpreter lock): (exit code, stderr, the executive's JSON events)."""
    run = subprocess.run([*_RTCTL, "calibrate", "--config", str(rig), "--out", str(tmp_path / "cal.yaml"),
                          "--previous", str(tmp_path / "none.yaml"), "--blackbox-dir", str(tmp_path / "bb")],
                         cwd=_ROOT, capture_output=True, text=True, timeout=300)
    err = run.stderr
    return run.returncode, err, [json.loads(x) for x in err.splitlines() if x.startswith('{"logger": "rtctl.executive"')]


def _explaining_stall(err: str, events: list[dict], watch: StallWatch, cfg) -> str | None:
    """Why a failed calibration session may be run again, or None: only a following-error trip or
    a leg out of the calibration window (what a loop frozen while the emulated rig runs on gets)
    that a stall of the loop's CPU, measured by the watcher pinned there above the loop, explains:
    one at least as long as the error's limit takes at the fastest leg speed
    (safety.leg_velocity_max_mps), overlapping the half second before it."""
    t0 = next((e["t0_monotonic_s"] for e in events if e["event"] == "loop_clock"), None)
    first = next((e for e in events if e["event"] == "fault"), None)
    v_max = cfg.safety.leg_velocity_max_mps
    if first is not None:
        if first["fault"] != "FOLLOWING_ERROR" or first.get("t_monotonic_s") is None:
            return None
        t_mono, limit_m, what = first["t_monotonic_s"], cfg.safety.following_error_max_m, "FOLLOWING_ERROR"
    else:
        m = re.search(r"left the window at t = ([0-9.]+) s", err)
        engaged = next((e["t_s"] for e in events if e["event"] == "state" and e["new"] == "ENGAGED"), None)
        if m is None or t0 is None or engaged is None:
            return None
        # the calibration's time runs from ENGAGED: within a few cycles of the loop's
        t_mono, limit_m, what = t0 + engaged + float(m.group(1)), cfg.calibration.window_m, "window"
    min_s = limit_m / v_max
    hits = watch.overlapping(t_mono - 0.5, t_mono, min_s)
    if not hits:
        return None
    return f"{what}: the loop's CPU stalled {max(d for _, d in hits) * 1e3:.1f} ms (>= {min_s * 1e3:.1f} ms explains it)"


def _states(events: list[dict]) -> list[tuple[str, str]]:
    return [(e["old"], e["new"]) for e in events if e["event"] == "state"]


def _bridge(transport: str, impl: str = "emulator"):
    """The bridge of ``transport`` as the Python emulator or the firmware's linux build implements it."""
    if impl == "firmware":
        from sim_backend.firmware_bridge import FirmwareBridge

        return FirmwareBridge({**RELAXED, **SHORT}, transport, _plant, firmware=firmware_build())
    return EmulatedBridge({**RELAXED, **SHORT}, transport, _plant)


# the firmware's linux build on one transport: the calibration in the loop through the firmware's code
@pytest.mark.parametrize("transport, impl", [("serial", "emulator"), ("can", "emulator"), ("can", "firmware")])
def test_calibrate_over_emulated_bridge(transport, impl, tmp_path) -> None:
    """``rtctl calibrate`` on a bridge backend runs inside the executive: its engage, park, states."""
    _need(transport)
    # Over the emulated bridge the rig runs on while the daemon is frozen, so a long freeze of its
    # CPU can take a leg out of the calibration window, as on a real rig. Such a session says
    # nothing about the software: it is run again (at most twice more) only when the stall
    # watcher, a process of its own, measured a freeze that explains the failure (_explaining_stall).
    def attempt(k: int):
        out = tmp_path / f"attempt-{k}"
        out.mkdir()
        with _bridge(transport, impl) as bridge:
            rig = _rig_file(bridge, out)
            with StallWatch(cpu=LOOP_CPU) as watch:
                code, err, events = _calibrate(rig, out)
        if code == 0:
            return (out, events), None
        return None, (f"exit {code} (loop CPU's longest stall {watch.max_gap_s * 1e3:.1f} ms; {err[-2000:]})",
                      _explaining_stall(err, events, watch, config.load(rig)))

    (out, events), attempts = retry_explained(attempt)
    # the executive ran it: engaged, parked, back in IDLE, no fault and no black box
    # bridge protocol v2: the power unit is sequenced over the bridge as on the simulated rig
    assert _states(events) == [("POWER_UP", "PRESSURISING"), ("PRESSURISING", "IDLE"), ("IDLE", "ENGAGING"),
                               ("ENGAGING", "ENGAGED"), ("ENGAGED", "PARKING"), ("PARKING", "IDLE"),
                               ("IDLE", "DEPRESSURISING"), ("DEPRESSURISING", "IDLE")], _states(events)
    assert not list((out / "bb").glob("blackbox-*"))
    cal = load_calibration(out / "cal.yaml", config.load(out / "rig.yaml"))
    truth = HydraulicPlant(config.load_dict(SHORT), seed=SEED).truth.valve_null_bias_ma
    err_ma = cal.valve_null_ma - truth
    # real-time transport jitter and a 4 s measurement (0.0023 mA worst here, both transports)
    print(f"{transport} ({impl}): null errors mA {np.round(err_ma, 4).tolist()}, U {np.round(cal.valve_null_uncertainty_ma, 4).tolist()}; attempts {attempts}")
    assert np.max(np.abs(err_ma)) < 0.03, err_ma   # about 10x the <= 0.003 mA measured (issue 15)
    assert cal.backend == transport


def _fault_when_calibrating(bridge: EmulatedBridge, stop: threading.Event, fired: threading.Event) -> None:
    """Silence the bridge about 1.5 s into the calibration phase: once it has answered ~5600
    commands (the host sends one per 1 ms cycle: ~4.1 s of power-up and engage, then the schedule)."""
    while not stop.wait(0.05):
        if bridge.state()["commands"] >= 5600:
            bridge.set_fault(WireFault("silent"))
            fired.set()
            return


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_wire_fault_during_calibration_ends_in_a_controlled_settle(transport, tmp_path) -> None:
    """The bridge falls silent during the calibration: the supervisor trips (stale frames, or the
    driver's error bucket), settles, writes a black box; exit 3 (an abort) and no calibration file."""
    _need(transport)
    # A retry only for what a frozen loop gets while the emulated rig runs on (a following-error
    # trip, a leg out of the window) and the stall watcher on the loop's CPU explains
    # (_explaining_stall); the injected fault's own trips, or anything else, are judged at once.
    def attempt(k: int):
        out = tmp_path / f"attempt-{k}"
        out.mkdir()
        with EmulatedBridge({**RELAXED, **SHORT}, transport, _plant) as bridge:
            stop, fired = threading.Event(), threading.Event()
            injector = threading.Thread(target=_fault_when_calibrating, args=(bridge, stop, fired), daemon=True)
            injector.start()
            rig = _rig_file(bridge, out)
            try:
                with StallWatch(cpu=LOOP_CPU) as watch:
                    code, err, events = _calibrate(rig, out)
            finally:
                stop.set()
                injector.join(5.0)
            # valves off at the bridge: by the settle's last command, or (a faulted driver sends none)
            # by the bridge's watchdog, driver.hardware_watchdog_ms = 200 ms after the last command
            deadline = time.monotonic() + 1.0
            after = bridge.state()
            while after["enabled"] and time.monotonic() < deadline:
                time.sleep(0.05)
                after = bridge.state()
        first = next((e for e in events if e["event"] == "fault"), None)
        if first is not None and first["fault"] in ("STALE_FRAMES", "DRIVER"):
            return (out, code, err, events, fired, after), None     # the injected fault's: judged below
        return None, (f"injected {fired.is_set()}, first fault {first and first['fault']} ({err[-2000:]})",
                      _explaining_stall(err, events, watch, config.load(rig)))

    (out, code, err, events, fired, after), attempts = retry_explained(attempt)
    assert fired.is_set(), (attempts, err[-3000:])
    states = _states(events)
    assert code == 3 and "Traceback" not in err, err[-3000:]
    assert not (out / "cal.yaml").exists()
    assert states[-1] == ("ENGAGED", "FAULT"), states          # it tripped in the calibration phase
    faults = [e for e in events if e["event"] == "fault"]
    assert faults and faults[0]["fault"] in ("STALE_FRAMES", "DRIVER"), faults
    assert "aborted: the executive ended before the calibration finished (fault: " in err
    # the controlled settle ran to its end (the command waited for it) and left the valves off
    assert [e for e in events if e["event"] == "settled"], states
    assert not after["enabled"] and after["currents_ma"] == pytest.approx([0.0] * 6), after
    # one black box, named on stderr, holding the calibration cycles up to the fault
    boxes = sorted((out / "bb").glob("blackbox-*.parquet"))
    assert len(boxes) == 1 and f"black box {boxes[0]}" in err, (boxes, err[-2000:])
    bb = load_recording(boxes[0])
    meta, rows = bb.meta, bb.rows
    assert meta["state"] == "ENGAGED" and meta["fault"] == faults[0]["fault"]
    assert rows.shape[0] > 1000
