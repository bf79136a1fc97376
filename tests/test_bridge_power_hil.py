"""Bridge protocol v2 in the loop: the executive over a bridge (the Python emulator and the
firmware's linux build, one suite) with the simulated hydraulic plant and its power unit behind it.

- pressurise → engage → a fault the valves cannot stop (a servovalve stuck open) → the daemon opens
  the dump valve through the bridge, and the platform comes down on its descent regulators;
- pressurised, the host falls silent (a hung or killed daemon): the bridge's own watchdog stops
  the pump and opens the dump valve, and the supply discharges.
"""

from __future__ import annotations

import io
import time

import numpy as np
import pytest

from bridge_rig import IMPLS, RELAXED, emulated, rt_host  # noqa: F401
from executive_rig import FAST, merge
from rtctl.backends import create_driver
from rtctl.control import make_controller
from rtctl.executive.loop import Executive
from rtctl.executive.states import Fault, State
from rtctl.model import Platform
from sim_backend.faults import Fault as PlantFault
from sim_backend.plant import HydraulicPlant

SEED = 0
#: the loop on CPU 0, the bridge (emulator, or firmware and its analog front end) on the others, as
#: deploy/examples/hil-*.yaml have it: sharing a CPU, the firmware and the front end each waited for
#: the other behind the loop (measured: 11 reads in a row unanswered, or a length answered twice)
LOOP_CPU = 0
#: the rig's engage speed (0.1 m/s per leg), not executive_rig's faster one: the sample of a command
#: the bridge gets late (this VM delays a pty by up to ~8 ms) is as far on as the legs move meanwhile,
#: and at 0.35 m/s a late one read as a 1.86 m/s jump (SENSOR_RATE at 1.5 m/s)
OVERRIDE = merge(RELAXED, {"executive": {"powerup_frames": FAST["executive"]["powerup_frames"],
                                         "cpu_affinity": [LOOP_CPU]},
                           "sim": {"valve_null_bias_ma": [0.0] * 6}})


def _plant(cfg):
    return HydraulicPlant(cfg, seed=SEED)


@pytest.fixture
def loop_cpu():
    """This process (the loop) on LOOP_CPU for one test."""
    import os

    before = os.sched_getaffinity(0)
    if LOOP_CPU not in before or len(before) < 2:
        pytest.skip(f"needs CPU {LOOP_CPU} and another one for the bridge")
    os.sched_setaffinity(0, {LOOP_CPU})
    try:
        yield
    finally:
        os.sched_setaffinity(0, before)


class Loop:
    """The executive over the bridge's driver, stepped at 1 kHz on the wall clock."""

    def __init__(self, br, tmp_path) -> None:
        cfg = br.config
        platform = Platform(cfg)
        self.ex = Executive(cfg, create_driver(cfg), make_controller(cfg, platform=platform, valve_null_ma=np.zeros(6)),
                            platform, blackbox_dir=str(tmp_path / "bb"), log_stream=io.StringIO())
        self.ex.start()
        self.t0 = time.monotonic()
        self.period = cfg.executive.period_s

    def run(self, seconds: float, until=None) -> bool:
        t_end = time.monotonic() + seconds
        t_next = time.monotonic()
        while time.monotonic() < t_end:
            self.ex.step(time.monotonic() - self.t0)
            if until is not None and until(self.ex):
                return True
            t_next += self.period
            time.sleep(max(0.0, t_next - time.monotonic()))
        return until is None

    def pressurise(self) -> None:
        assert self.run(15.0, until=lambda ex: ex.state is State.IDLE), self.ex.status()
        assert self.ex.driver.power_io and self.ex.driver.dump_closed and self.ex.driver.pump_run


@pytest.mark.parametrize("impl", IMPLS)
def test_a_stuck_open_valve_over_the_bridge_opens_the_dump_valve_and_the_platform_comes_down(
        rt_host, loop_cpu, tmp_path, impl: str) -> None:
    with emulated("serial", OVERRIDE, plant=_plant, impl=impl) as br:
        loop = Loop(br, tmp_path)
        ex = loop.ex
        try:
            loop.pressurise()
            st = br.state()
            assert st["pump_run"] and st["dump_closed"] and st["plant_dump_closed"], st
            assert st["supply_pa"] >= ex.config.power_unit.supply_ready_pa
            r = ex.request("engage")
            assert loop.run(15.0, until=lambda ex: ex.state is State.ENGAGED), ex.status()
            assert r.result == (True, "ENGAGING"), r.result
            loop.run(0.5)
            br.inject(PlantFault.valve_stuck_open(1, 1.0))
            assert loop.run(2.0, until=lambda ex: ex.state is State.FAULT), ex.status()
            assert ex.fault in (Fault.ACT_RUNAWAY, Fault.FOLLOWING_ERROR), ex.fault_log
            loop.run(0.5)
            assert any("dump valve opened" in c for c in ex.power.came_down), ex.power.came_down
            st = br.state()
            # the bridge drives the dump valve open (de-energised) and the pump off: the rig's, not a flag
            assert not st["pump_run"] and not st["dump_closed"] and not st["plant_dump_closed"], st
            loop.run(1.5)
            st = br.state()
            v = np.abs(np.array(st["true_speeds_mps"]))
            assert v.max() < ex.config.safety.settle_velocity_mps, v     # on the descent regulators
            assert st["supply_pa"] < ex.config.power_unit.supply_low_pa, st["supply_pa"]
        finally:
            ex.shutdown()


@pytest.mark.parametrize("impl", IMPLS)
def test_a_silent_host_makes_the_bridge_watchdog_open_the_dump_valve(rt_host, loop_cpu, tmp_path, impl: str) -> None:
    with emulated("serial", OVERRIDE, plant=_plant, impl=impl) as br:
        loop = Loop(br, tmp_path)
        ex = loop.ex
        try:
            loop.pressurise()
            p0 = br.state()["supply_pa"]
            time.sleep(3 * ex.config.driver.hardware_watchdog_ms * 1e-3)   # the daemon hangs: no commands
            st = br.state()
            assert st["tripped"] and not st["pump_run"] and not st["dump_closed"] and not st["plant_dump_closed"], st
            assert any("pump off, dump valve open" in e for _, e in st["events"]), st["events"][-3:]
            time.sleep(1.5)
            p1 = br.state()["supply_pa"]                                 # the accumulator discharges
            assert p1 < ex.config.power_unit.supply_low_pa < p0, (p0, p1)
            loop.run(0.2, until=lambda ex: ex.state is State.FAULT)      # the daemon comes back: it sees why
            assert ex.state is State.FAULT and ex.fault is Fault.BRIDGE, ex.fault_log
            # the bridge made it a category-0 stop: the daemon does not steer valves it cannot
            # reach, and its record says how the platform came down
            assert ex.settle.done and not ex.driver.valves_enabled, ex.settle.phase
            assert any(c.startswith("BRIDGE: dump valve opened, valves off") for c in ex.power.came_down), \
                ex.power.came_down
        finally:
            ex.shutdown()
