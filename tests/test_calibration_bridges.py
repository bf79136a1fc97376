"""``rtctl calibrate`` end to end over the emulated CAN and serial bridges (issue 8, item 4), inside
the executive (issue 13, item 5): its supervisor, engage, park and fault settle on every backend.

The bridge emulator runs the simulated plant in real time in a child process behind the wire
protocol; the executive drives it through the real python-can / pyserial stacks, the calibration
being its setpoint mode. The schedule is shortened (one short hold per load pose) to keep the wall
time of the test small.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import yaml

from rtctl import cli, config
from rtctl.calibration import load_calibration
from rtctl.executive.telemetry import load_recording
from sim_backend.bridge_faults import WireFault
from sim_backend.bridge_harness import EmulatedBridge, hil_override
from sim_backend.plant import HydraulicPlant
from sim_backend.stall_watch import StallWatch

SEED = 7
SHORT = {"calibration": {"move_time_s": 2.0, "settle_s": 0.3, "measure_s": 2.0, "max_uncertainty_ma": 0.05,
                         "window_m": 0.01}}
# Timing on the shared 2-core machine: generous watchdog, error bucket and stale-frame run (timing is
# not the point), the loop settings of deploy/examples/hil-*.yaml (a VM's freeze is a run of late
# cycles). The read budget stays below the period: the executive runs at 1 kHz.
RELAXED = {"driver": {"hardware_watchdog_ms": 200.0, "read_budget_ms": 0.5, "error_limit": 400,
                      "reply_timeout_ms": 3000.0},
           "executive": {"spin_margin_s": 0.0, "overrun_fault_count": 200},
           "safety": {"stale_frames_max": 200}}


@contextlib.contextmanager
def _realtime_host():
    """SCHED_FIFO for the host loop while it runs, when permitted (as the executive runs)."""
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(30))
    except (OSError, AttributeError):
        before = None
    try:
        yield
    finally:
        if before is not None:
            os.sched_setscheduler(0, before[0], before[1])


def _plant(cfg):
    return HydraulicPlant(cfg, seed=SEED)


class _FreezeProbe(threading.Thread):
    """Sleeps 5 ms at a time and keeps the longest gap beyond that: how long this process was not
    scheduled (the VM's host freezes it for 10-130 ms now and then; README, Timing)."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.longest_s = 0.0
        self._done = threading.Event()

    def run(self) -> None:
        last = time.monotonic()
        while not self._done.wait(0.005):
            now = time.monotonic()
            self.longest_s = max(self.longest_s, now - last - 0.005)
            last = now

    def __enter__(self) -> "_FreezeProbe":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self._done.set()
        self.join(1.0)


#: A process frozen longer than this (s), more than any scheduling delay of a quiet machine: a
#: failed session may be run again (see the test).
_FREEZE_S = 0.02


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


def _calibrate(rig: Path, tmp_path: Path, capsys) -> tuple[int, str, list[dict]]:
    """``rtctl calibrate`` in this process: (exit code, stderr, the executive's JSON events)."""
    with _realtime_host():
        code = cli.main(["calibrate", "--config", str(rig), "--out", str(tmp_path / "cal.yaml"),
                         "--previous", str(tmp_path / "none.yaml"), "--blackbox-dir", str(tmp_path / "bb")])
    err = capsys.readouterr().err
    return code, err, [json.loads(x) for x in err.splitlines() if x.startswith('{"logger": "rtctl.executive"')]


def _states(events: list[dict]) -> list[tuple[str, str]]:
    return [(e["old"], e["new"]) for e in events if e["event"] == "state"]


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_calibrate_over_emulated_bridge(transport, tmp_path, capsys) -> None:
    """``rtctl calibrate`` on a bridge backend runs inside the executive: its engage, park, states."""
    _need(transport)
    # Over the emulated bridge the rig runs on while this process is frozen, so a long freeze can
    # take a leg out of the calibration window, as on a real rig. Such a session says nothing about
    # the software: it is run again (at most twice more) only when the probe saw the freeze.
    attempts = []
    for attempt in range(1):   # no retry: a probe inside this process cannot explain a stall (issue 15); its figure is only reported
        out = tmp_path / f"attempt-{attempt}"
        out.mkdir()
        with EmulatedBridge({**RELAXED, **SHORT}, transport, _plant) as bridge:
            with _FreezeProbe() as probe:
                code, err, events = _calibrate(_rig_file(bridge, out), out, capsys)
        attempts.append((code, [ln for ln in err.splitlines() if not ln.startswith("{")][-3:],
                         f"longest freeze {probe.longest_s * 1e3:.1f} ms"))
        if code == 0 or probe.longest_s <= _FREEZE_S:
            break
    assert code == 0, (err[-3000:], attempts)
    # the executive ran it: engaged, parked, back in IDLE, no fault and no black box
    assert _states(events) == [("POWER_UP", "IDLE"), ("IDLE", "ENGAGING"), ("ENGAGING", "ENGAGED"),
                               ("ENGAGED", "PARKING"), ("PARKING", "IDLE")], _states(events)
    assert not list((out / "bb").glob("blackbox-*"))
    cal = load_calibration(out / "cal.yaml", config.load(out / "rig.yaml"))
    truth = HydraulicPlant(config.load_dict(SHORT), seed=SEED).truth.valve_null_bias_ma
    err_ma = cal.valve_null_ma - truth
    # real-time transport jitter and a 4 s measurement: a looser bound than the in-process 0.02 mA
    print(f"{transport}: null errors mA {np.round(err_ma, 4).tolist()}, U {np.round(cal.valve_null_uncertainty_ma, 4).tolist()}; attempts {attempts}")
    assert np.max(np.abs(err_ma)) < 0.05, err_ma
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
def test_wire_fault_during_calibration_ends_in_a_controlled_settle(transport, tmp_path, capsys) -> None:
    """The bridge falls silent during the calibration: the supervisor trips (stale frames, or the
    driver's error bucket), settles, writes a black box; exit 3 (an abort) and no calibration file."""
    _need(transport)
    # One named retry: a following-error or overrun trip is what a frozen loop gets while the emulated
    # rig runs on; the run is made once more only when a stall watcher (a process of its own)
    # measured a stall of more than 50 ms in the half second before that fault. Any other first
    # fault, or one without such a stall, fails at once.
    attempts = []
    for attempt in range(2):
        out = tmp_path / f"attempt-{attempt}"
        out.mkdir()
        with EmulatedBridge({**RELAXED, **SHORT}, transport, _plant) as bridge:
            stop, fired = threading.Event(), threading.Event()
            injector = threading.Thread(target=_fault_when_calibrating, args=(bridge, stop, fired), daemon=True)
            injector.start()
            try:
                with StallWatch(priority=0, threshold_ms=10.0) as watch:
                    code, err, events = _calibrate(_rig_file(bridge, out), out, capsys)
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
        stall = 0.0
        if first is not None and first.get("t_monotonic_s") is not None:
            t_f = first["t_monotonic_s"]
            stall = max((d for _, d in watch.overlapping(t_f - 0.5, t_f)), default=0.0)
        attempts.append((fired.is_set(), first and first["fault"], f"stall before it {stall * 1e3:.0f} ms"))
        if not (first is not None and first["fault"] in ("FOLLOWING_ERROR", "OVERRUN") and stall > 0.050):
            break
    print(f"{transport}: attempts {attempts}")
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
