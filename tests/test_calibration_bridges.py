"""``rtctl calibrate`` end to end over the emulated CAN and serial bridges (issue 8, item 4).

The bridge emulator runs the simulated plant in real time in a child process behind the wire
protocol; the calibration session drives it through the real python-can / pyserial stacks. The
schedule is shortened (one short hold per load pose) to keep the wall time of the test small.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time

import numpy as np
import pytest

from rtctl import config
from rtctl.calibration_run import CalibrationSession
from sim_backend.bridge_harness import EmulatedBridge
from sim_backend.plant import HydraulicPlant

SEED = 7
SHORT = {"calibration": {"move_time_s": 2.0, "settle_s": 0.3, "measure_s": 2.0, "max_uncertainty_ma": 0.05,
                         "window_m": 0.01}}
# Timing on the shared 2-core machine: generous watchdog, budget and error bucket (timing is not the point)
RELAXED = {"driver": {"hardware_watchdog_ms": 200.0, "read_budget_ms": 3.0, "error_limit": 400,
                      "reply_timeout_ms": 3000.0}}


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


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_calibrate_over_emulated_bridge(transport) -> None:
    if transport == "can":
        from sim_backend.bridge_net import ensure_loopback_multicast

        why = ensure_loopback_multicast()
        if why is not None:
            pytest.skip(f"emulated CAN needs loopback multicast: {why}")
    from rtctl.backends import create_driver

    # Over the emulated bridge the rig runs on while this process is frozen, so a long freeze can
    # take a leg out of the calibration window, as on a real rig. Such a session says nothing about
    # the software: it is run again (at most twice more) only when the probe saw the freeze.
    attempts = []
    for _ in range(3):
        with EmulatedBridge({**RELAXED, **SHORT}, transport, _plant) as bridge:
            cfg = bridge.config
            with _realtime_host(), _FreezeProbe() as probe:
                res = CalibrationSession(cfg, create_driver(cfg), backend=transport, realtime=True).run()
        attempts.append((res.reason, f"longest freeze {probe.longest_s * 1e3:.1f} ms"))
        if res.ok or probe.longest_s <= _FREEZE_S:
            break
    assert res.ok, (res.reason, res.events, attempts)
    truth = HydraulicPlant(config.load_dict(SHORT), seed=SEED).truth.valve_null_bias_ma
    err = res.calibration.valve_null_ma - truth
    # real-time transport jitter and a 4 s measurement: a looser bound than the in-process 0.02 mA
    print(f"{transport}: null errors mA {np.round(err, 4).tolist()}, U {np.round(res.calibration.valve_null_uncertainty_ma, 4).tolist()}; attempts {attempts}")
    assert np.max(np.abs(err)) < 0.05, err
    assert res.calibration.backend == transport
