"""The driver contract's base-class policy (lifecycle, read budget, leaky bucket) and SimDriver."""

from __future__ import annotations

import types

import numpy as np
import pytest

from rtctl import config
from rtctl.driver import (Driver, DriverError, DriverInitError, DriverOperationError, DriverState,
                          DriverTimeoutError, ErrorKind, Measurement, Status)
from sim_backend.driver import SimDriver


class ScriptedDriver(Driver):
    """A backend whose reads follow a script: 'g' good, 's' silent, 'c' crc error, 't' timeout."""

    def __init__(self, script: str, **kw) -> None:
        super().__init__(**kw)
        self.script = list(script)
        self.written: list[np.ndarray] = []
        self.enabled: list[bool] = []

    def _do_read(self, out: Measurement, timeout_s: float) -> bool:
        step = self.script.pop(0) if self.script else "g"
        if step == "t":
            raise DriverTimeoutError("no frame")
        if step == "c":
            self._count_error(ErrorKind.CRC)
            return False
        if step == "s":
            return False
        out.seq += 1
        return True

    def _do_write(self, currents_ma: np.ndarray) -> None:
        self.written.append(np.array(currents_ma))

    def _do_enable_valves(self, on: bool) -> None:
        self.enabled.append(on)


def _active(drv: Driver) -> Driver:
    drv.open()
    drv.configure()
    drv.activate()
    return drv


def test_error_hierarchy_split_by_phase() -> None:
    for cls in (DriverInitError, DriverOperationError, DriverTimeoutError):
        assert issubclass(cls, DriverError)
    assert issubclass(DriverTimeoutError, TimeoutError)


def test_lifecycle_order_enforced() -> None:
    drv = ScriptedDriver("")
    with pytest.raises(DriverOperationError, match="read needs the driver inactive or active, it is closed"):
        drv.read()
    with pytest.raises(DriverOperationError, match="activate"):
        drv.activate()
    drv.open()
    assert drv.state is DriverState.UNCONFIGURED
    drv.configure()
    drv.read()  # reading is allowed while inactive
    with pytest.raises(DriverOperationError, match="write needs the driver active"):
        drv.write(np.zeros(6))
    with pytest.raises(DriverOperationError, match="enable_valves"):
        drv.enable_valves(True)
    drv.enable_valves(False)  # disabling always allowed
    drv.activate()
    drv.enable_valves(True)
    drv.write(np.full(6, 3.0))
    assert drv.valves_enabled
    drv.deactivate()
    assert drv.state is DriverState.INACTIVE and not drv.valves_enabled
    assert np.all(drv.written[-1] == 0.0) and drv.enabled[-1] is False
    drv.close()
    drv.close()  # idempotent
    assert drv.state is DriverState.CLOSED


def test_init_errors_are_wrapped() -> None:
    class Broken(ScriptedDriver):
        def _do_open(self) -> None:
            raise OSError(19, "No such device")

    with pytest.raises(DriverInitError, match="open failed.*No such device"):
        Broken("").open()


def _reads_until_fault(drv: Driver, n: int) -> int | None:
    for i in range(n):
        try:
            drv.read()
        except DriverOperationError:
            return i + 1
    return None


@pytest.mark.parametrize("script, limit", [("s" * 20, 10), ("t" * 20, 10), ("c" * 20, 7), ("sg" * 40, 10),
                                           ("ssg" * 40, 10), ("sgg" * 40, 10)])
def test_leaky_bucket_faults_when_it_fills(script: str, limit: int) -> None:
    # independent model: +2 per bad read, -1 per good one (not below 0), fault at >= limit
    level, expected = 0, None
    for i, c in enumerate(script):
        level = level + 2 if c != "g" else max(0, level - 1)
        if level >= limit:
            expected = i + 1
            break
    drv = _active(ScriptedDriver(script, error_limit=limit))
    assert _reads_until_fault(drv, len(script)) == expected
    if expected is not None:
        assert drv.state is DriverState.FAULTED and drv.health.faulted
        assert not drv.valves_enabled and np.all(drv.written[-1] == 0.0)
        assert "error bucket full" in drv.fault_reason
        with pytest.raises(DriverOperationError, match="faulted"):
            drv.write(np.zeros(6))
        drv.reset_health()
        assert drv.state is DriverState.INACTIVE and drv.health.error_bucket == 0


def test_crc_error_counted_once_and_stale_flag() -> None:
    drv = _active(ScriptedDriver("cgs"))
    m = drv.read()
    assert not m.fresh and drv.health.crc_errors == 1 and drv.health.late_frames == 0
    assert drv.read().fresh and drv.health.error_bucket == 1
    assert not drv.read().fresh and drv.health.late_frames == 1


def test_read_over_budget_counts_late() -> None:
    t = [0.0]

    class Slow(ScriptedDriver):
        def _do_read(self, out: Measurement, timeout_s: float) -> bool:
            t[0] += 2 * timeout_s
            return True

    drv = _active(Slow("", clock=lambda: t[0], read_budget_s=1e-3))
    drv.read()
    assert drv.health.late_frames == 1 and drv.health.good_frames == 0


class LinearPlant:
    """Test plant: each leg moves at k·current (m/s per mA); pressure proportional to current."""

    def __init__(self, k: float = 1e-3) -> None:
        self.k = k
        self.reset()

    def reset(self, pose=None) -> None:
        self.l = np.full(6, 1.5)
        self.t = 0.0
        self.last = np.zeros(6)

    def step(self, currents_ma: np.ndarray, dt_s: float) -> None:
        self.last = np.array(currents_ma)
        self.l = self.l + self.k * self.last * dt_s
        self.t += dt_s

    def measure(self):
        return types.SimpleNamespace(lengths_m=self.l.copy(), load_pressures_pa=1e5 * self.last, time_s=self.t)


def test_sim_driver_steps_plant_with_last_command() -> None:
    plant = LinearPlant()
    drv = _active(SimDriver(config.load(), plant))
    drv.write(np.full(6, 10.0))
    drv.read()
    assert np.allclose(plant.l, 1.5)  # valves not enabled: the plant saw 0 mA
    drv.enable_valves(True)
    drv.write(np.full(6, 10.0))
    for _ in range(100):
        m = drv.read()
    assert m.fresh and m.status & Status.VALVES_ENABLED
    assert np.allclose(m.lengths_m, 1.5 + 1e-3 * 10.0 * 0.1)
    assert m.time_s == pytest.approx(0.101)
    drv.inject_stale_frames(2)
    assert not drv.read().fresh and not drv.read().fresh and drv.read().fresh
    drv.estop = True
    assert drv.read().estop


def test_sim_driver_realtime_step_is_elapsed_time_capped() -> None:
    t = [0.0]
    plant = LinearPlant()
    drv = _active(SimDriver(config.load(), plant, realtime=True, max_step_s=0.01, clock=lambda: t[0]))
    drv.read()
    t[0] = 0.003
    drv.read()
    assert plant.t == pytest.approx(0.003)
    t[0] = 1.0
    drv.read()
    assert plant.t == pytest.approx(0.013)
