"""The bridge's hardware watchdog in real time, judged the same on both implementations (the Python
emulator and the firmware's linux build): no trip on a gap shorter than the watchdog time, valves
nulled and disabled just after it, latched through an enabling command, re-armed by a disabled one."""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from bridge_rig import IMPLS, emulated, host_driver, retry_explained, rt_host, run_cycles  # noqa: F401
from rtctl.driver import Status

WATCHDOG_MS = 30.0
OVERRIDE = {"driver": {"hardware_watchdog_ms": WATCHDOG_MS, "read_budget_ms": 3.0, "link_probe_exchanges": 0,
                       "error_limit": 400}}
#: how late after the watchdog time the bridge may notice: its wake-up slack (0.1 ms) and scheduling
#: latency below 1 ms (a longer stall of the bridge process is not rig time on either implementation)
LATE_MS = 1.5


def _trips(st: dict) -> list[float]:
    return [float(m.group(1)) for _, e in st["events"] if (m := re.search(r"no command for ([0-9.]+) ms", e))]


@pytest.mark.parametrize("impl", IMPLS)
def test_watchdog_nulls_after_its_time_and_rearms_on_a_disabled_command(rt_host, impl: str) -> None:
    with emulated("serial", OVERRIDE, impl=impl) as br:
        drv = host_driver(br)
        drv.open()
        drv.configure()
        drv.activate()
        drv.enable_valves(True)

        def attempt(k: int):
            fresh, exc = run_cycles(drv, 100, 6.0)
            assert exc is None and fresh >= 50, drv.health.as_dict()
            before = br.state()
            time.sleep(WATCHDOG_MS * 1e-3 / 3)          # a gap of a third of the watchdog time
            run_cycles(drv, 20, 6.0)
            st = br.state()
            if st["watchdog_trips"] == before["watchdog_trips"]:
                return st, None
            # only a gap in the host's commands that the bridge itself measured explains a trip here
            gap = _trips(st)[-1]
            return None, (f"tripped on a {WATCHDOG_MS / 3:.0f} ms gap", f"the bridge saw no command for {gap} ms"
                          if gap > WATCHDOG_MS else None)

        st, _ = retry_explained(attempt)
        assert st["enabled"] and st["currents_ma"] == pytest.approx([6.0] * 6, abs=0.02), st["events"]
        trips = st["watchdog_trips"]
        time.sleep(0.15)                                 # the host holds, as a hung daemon
        st = br.state()
        assert st["tripped"] and not st["enabled"] and np.all(np.array(st["currents_ma"]) == 0.0)
        assert st["watchdog_trips"] == trips + 1
        gap = _trips(st)[-1]
        # the bridge trips on a gap above its time; its event rounds it to 0.1 ms (30.04 ms reads 30.0)
        assert WATCHDOG_MS <= gap <= WATCHDOG_MS + LATE_MS, st["events"][-3:]
        # an enabling command is refused while latched, and the host sees why
        run_cycles(drv, 30, 6.0, stop_on_error=False)
        st = br.state()
        assert st["tripped"] and not st["enabled"] and st["currents_ma"] == [0.0] * 6
        assert drv.read().status & Status.BRIDGE_WATCHDOG
        # a disabled command re-arms it; a later enable powers the valves again
        drv.enable_valves(False)
        run_cycles(drv, 10, 0.0, stop_on_error=False)
        st = br.state()
        assert not st["tripped"] and any("re-armed" in e for _, e in st["events"]), st["events"][-3:]
        drv.enable_valves(True)
        run_cycles(drv, 50, -4.0, stop_on_error=False)
        st = br.state()
        assert st["enabled"] and st["currents_ma"] == pytest.approx([-4.0] * 6, abs=0.02)
        assert st["watchdog_trips"] == trips + 1
        drv.close()
