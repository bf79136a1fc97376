"""``rtctl calibrate`` end to end over the emulated CAN and serial bridges (issue 8, item 4).

The bridge emulator runs the simulated plant in real time in a child process behind the wire
protocol; the calibration session drives it through the real python-can / pyserial stacks. The
schedule is shortened (one short hold per load pose) to keep the wall time of the test small.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np
import pytest

from rtctl import config
from rtctl.calibration_run import CalibrationSession
from sim_backend.bridge_harness import EmulatedBridge
from sim_backend.plant import HydraulicPlant
from sim_backend.stall_watch import StallWatch

SEED = 7
SHORT = {"calibration": {"move_time_s": 2.0, "settle_s": 0.3, "measure_s": 2.0, "max_uncertainty_ma": 0.05,
                         "window_m": 0.01}}
# Timing on the shared 2-core machine: generous watchdog, budget and error bucket (timing is not the point)
RELAXED = {"driver": {"hardware_watchdog_ms": 200.0, "read_budget_ms": 3.0, "link_probe_exchanges": 0, "error_limit": 400,
                      "reply_timeout_ms": 3000.0}}


LOOP_CPU, BRIDGE_CPU = 0, 1      # the session's loop and the emulator on CPUs of their own


@contextlib.contextmanager
def _realtime_host():
    """SCHED_FIFO for the host loop while it runs, pinned to LOOP_CPU, when permitted (as the
    executive runs; the emulator runs on BRIDGE_CPU)."""
    mask = os.sched_getaffinity(0)
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(30))
        os.sched_setaffinity(0, {LOOP_CPU})
    except (OSError, AttributeError):
        before = None
    try:
        yield
    finally:
        os.sched_setaffinity(0, mask)
        if before is not None:
            os.sched_setscheduler(0, before[0], before[1])


def _plant(cfg):
    return HydraulicPlant(cfg, seed=SEED)


#: A stall of the host's CPU this long (s), seen by the stall watcher above the host's priority on
#: that CPU, lets the emulated rig run on uncontrolled long enough to push a leg out of the
#: calibration window or fill the error bucket: such a failed session may be run again.
_STALL_S = 0.02
#: the failures a stall of the host explains: a leg out of the window, a full error bucket
_EXPLAINED = ("left the window", "error bucket full")


def _explaining_stall(res, watch: StallWatch) -> str | None:
    """Why a failed session may be run again, or None: a named failure and a stall of the host's
    CPU of at least _STALL_S, measured by the watcher process, in the 0.2 s before the abort."""
    if res.failed_monotonic_s is None or not any(k in res.reason for k in _EXPLAINED):
        return None
    hits = watch.overlapping(res.failed_monotonic_s - 0.2, res.failed_monotonic_s, _STALL_S)
    return f"CPU {LOOP_CPU} stalled {max(d for _, d in hits) * 1e3:.1f} ms before it" if hits else None


@pytest.mark.parametrize("transport", ["serial", "can"])
def test_calibrate_over_emulated_bridge(transport) -> None:
    if transport == "can":
        from sim_backend.bridge_net import ensure_loopback_multicast

        why = ensure_loopback_multicast()
        if why is not None:
            pytest.skip(f"emulated CAN needs loopback multicast: {why}")
    if not {LOOP_CPU, BRIDGE_CPU} <= os.sched_getaffinity(0):
        pytest.skip(f"needs CPUs {LOOP_CPU} and {BRIDGE_CPU}")
    from drivers import create_driver

    # Over the emulated bridge the rig runs on while this process is frozen, so a long freeze can
    # take a leg out of the calibration window, as on a real rig: only such a failure, with the
    # freeze measured outside this process, is run again (at most twice more).
    attempts = []
    for _ in range(3):
        with EmulatedBridge({**RELAXED, **SHORT}, transport, _plant, cpus={BRIDGE_CPU}) as bridge:
            cfg = bridge.config
            with StallWatch(cpu=LOOP_CPU) as watch, _realtime_host():
                res = CalibrationSession(cfg, create_driver(cfg), backend=transport, realtime=True).run()
        if res.ok:
            attempts.append("ok")
            break
        why = _explaining_stall(res, watch)
        attempts.append(f"{res.reason}; {why or 'no stall explains it'}")
        assert why is not None, (res.reason, res.events, attempts)
    assert res.ok, (res.reason, res.events, attempts)
    truth = HydraulicPlant(config.load_dict(SHORT), seed=SEED).truth.valve_null_bias_ma
    err = res.calibration.valve_null_ma - truth
    print(f"{transport}: null errors mA {np.round(err, 4).tolist()}, U {np.round(res.calibration.valve_null_uncertainty_ma, 4).tolist()}; "
          f"{len(attempts)} attempt(s) {attempts}")
    # measured over both bridges at most 0.003 mA (real-time transport jitter, a 4 s measurement): ~10x
    assert np.max(np.abs(err)) < 0.03, err
    assert res.calibration.backend == transport


_WARM_PROBE = r"""
import sys
sys.path.insert(0, sys.argv[1])
from rtctl import config
from rtctl.calibration_run import CalibrationSession
from rtctl.control import kernels as ck
from rtctl.driver import Driver, DriverInitError
from rtctl.model import kernels as mk

class NoRig(Driver):
    def _do_open(self):
        cold = [n for n, f in (("pdgc_step", ck.pdgc_step), ("fk_into", mk.fk_into)) if not f.signatures]
        raise DriverInitError("cold when the driver opens: " + ",".join(cold))

res = CalibrationSession(config.load_dict({}), NoRig()).run()
print(res.reason)
"""


def test_the_direct_calibration_loop_compiles_its_kernels_before_the_driver_opens() -> None:
    """In a fresh interpreter the controller's and the FK's kernels are compiled (or loaded) when
    the session opens the driver, not at the first cycles of the engage (measured here: the first
    controller update 201 ms, the first FK 107 ms from the cache), while the emulated rig runs on."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, "-c", _WARM_PROBE, str(root)], capture_output=True, text=True, timeout=300,
                       cwd=root)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "cold when the driver opens:", r.stdout
