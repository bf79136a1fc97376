"""One contract suite, run against every backend of the registry (rtctl.backends.BACKENDS): the
in-process simulated driver, the CAN bridge and the serial bridge against the emulated bridge (as
python-can runs its tests per interface), plus the CAN bridge in CAN FD mode. Every driver is built
by the registry's ``create_driver`` from a config; a backend added to the map is run here as soon as
``_RIGS`` says how to stand a rig behind it (a test fails until it does)."""

from __future__ import annotations

import contextlib
import time

import numpy as np
import pytest

from bridge_rig import RELAXED, K_MPS_PER_MA, LinearPlant, emulated, host_driver, rt_host, run_cycles  # noqa: F401
from rtctl.backends import BACKENDS, create_driver
from rtctl.config import load_dict
from rtctl.driver import (DriverError, DriverInitError, DriverOperationError, DriverState, Measurement,
                          Status)
from sim_backend.bridge_faults import WireFault


def _sim_rig(backend: str):
    plant = LinearPlant()
    # the relaxed read budget (3 ms) and error bucket (40) reach the driver through the config
    return create_driver(load_dict(RELAXED), plant=plant, realtime=True), None, plant


#: How each backend's rig is stood up for the suite: () -> (driver, emulated bridge or None, plant).
_RIGS = {"sim": _sim_rig, "can": None, "serial": None}   # None: the emulated bridge of that transport
RUNS = [*BACKENDS, "can-fd"]
#: the same contract against the bridge firmware's linux build ("transport@firmware")
RUNS += ["serial@firmware", "can@firmware", "can-fd@firmware"]


def test_every_registered_backend_has_a_rig_in_the_suite() -> None:
    assert set(BACKENDS) <= set(_RIGS), f"no contract-suite rig for {sorted(set(BACKENDS) - set(_RIGS))}"


def test_the_config_allows_exactly_the_registered_backends() -> None:
    import dataclasses

    from rtctl.config import ConfigError
    from rtctl.config.schema import DriverConfig

    field = next(f for f in dataclasses.fields(DriverConfig) if f.name == "backend")
    assert field.metadata["choices"] == tuple(BACKENDS)
    with pytest.raises(ConfigError, match=r"driver.backend: 'nope' is not one of " + ", ".join(BACKENDS)):
        load_dict({"driver": {"backend": "nope"}})


_BUDGET = {"read_budget_ms": 2.5, "error_limit": 77}


@pytest.mark.parametrize("name", list(BACKENDS))
def test_create_driver_applies_the_configs_read_budget_and_error_limit(name) -> None:
    cfg = load_dict({"driver": {"backend": name, **_BUDGET}})
    drv = create_driver(cfg, **({"plant": LinearPlant()} if name == "sim" else {}))
    assert type(drv).__name__ == BACKENDS[name][1]
    assert drv.read_budget_s == pytest.approx(2.5e-3) and drv.health.error_limit == 77


def test_calibrate_builds_its_driver_through_the_registry() -> None:
    """``rtctl calibrate``'s simulated rig ignored driver.read_budget_ms and driver.error_limit."""
    from rtctl.commands.calibrate import _open_driver

    drv, realtime = _open_driver(load_dict({"driver": _BUDGET}), seed=0)
    assert drv.read_budget_s == pytest.approx(2.5e-3) and drv.health.error_limit == 77 and not realtime


class Rig:
    """A driver plus the means to reach behind it: silence the bridge, raise its e-stop input."""

    def __init__(self, backend: str, drv, bridge=None, plant=None) -> None:
        self.backend, self.drv, self.bridge, self.plant = backend, drv, bridge, plant

    def silence(self) -> None:
        if self.bridge is None:
            self.drv.inject_stale_frames(10 ** 6)
        else:
            self.bridge.set_fault(WireFault("silent"))

    def estop(self, on: bool) -> None:
        if self.bridge is None:
            self.drv.estop = on
        else:
            self.bridge.set_estop(on)

    def bridge_currents(self) -> np.ndarray:
        if self.bridge is None:
            return np.array(self.plant.last)
        return np.array(self.bridge.state()["currents_ma"])


@pytest.fixture(params=RUNS)
def rig(request, rt_host):
    backend, _, impl = request.param.partition("@")
    name = backend.split("-")[0]
    if name not in _RIGS:
        pytest.fail(f"backend {name!r} is registered in rtctl.backends.BACKENDS but has no rig in _RIGS")
    make = _RIGS[name]
    if make is not None:
        drv, _, plant = make(backend)
        yield Rig(backend, drv, plant=plant)
        drv.close()
        return
    with emulated(backend, impl=impl or "emulator") as br:
        drv = host_driver(br)
        yield Rig(backend, drv, bridge=br)
        drv.close()


def _up(drv) -> None:
    drv.open()
    drv.configure()
    drv.activate()


def _first_fresh(drv, within_s: float = 1.0) -> Measurement:
    """The first fresh measurement within ``within_s``: one read may come back not fresh (no frame
    inside its budget: the contract returns it with ``fresh=False``), e.g. when this VM's host
    freezes the emulator for tens of ms; the contract is that frames keep arriving."""
    deadline = time.monotonic() + within_s
    m = drv.read()
    while not m.fresh and time.monotonic() < deadline:
        m = drv.read()
    return m


def test_lifecycle_and_states(rig) -> None:
    drv = rig.drv
    with pytest.raises(DriverOperationError, match="read needs the driver"):
        drv.read()
    drv.open()
    drv.configure()
    assert drv.state is DriverState.INACTIVE
    m = _first_fresh(drv)                # reads work while inactive
    assert isinstance(m, Measurement) and m.fresh and m.lengths_m.shape == (6,)
    assert np.allclose(m.lengths_m, 1.8, atol=1e-4)
    with pytest.raises(DriverOperationError, match="write needs the driver active"):
        drv.write(np.zeros(6))
    drv.activate()
    drv.enable_valves(True)
    drv.write(np.zeros(6))
    assert _first_fresh(drv).fresh
    drv.deactivate()
    assert drv.state is DriverState.INACTIVE and not drv.valves_enabled
    drv.close()
    drv.close()
    assert drv.state is DriverState.CLOSED


def test_currents_reach_the_plant_only_when_enabled(rig) -> None:
    drv = rig.drv
    _up(drv)
    l0 = drv.read().lengths_m.copy()
    run_cycles(drv, 100, 10.0)                       # amplifiers still disabled
    assert np.allclose(drv.read().lengths_m, l0, atol=5e-5)
    drv.write(np.zeros(6))    # (SimDriver integrates the interval before an enable with the held command)
    drv.enable_valves(True)
    currents = np.array([10.0, -10.0, 5.0, 0.0, 20.0, -20.0])
    t0 = time.monotonic()
    fresh, exc = run_cycles(drv, 300, currents)
    elapsed = time.monotonic() - t0
    assert exc is None and fresh >= 270
    m = drv.read()
    assert m.status & Status.VALVES_ENABLED
    moved = m.lengths_m - l0
    # independent of the driver: the plant integrates K*I over the time the currents were on, so the
    # legs moved in proportion to their currents, by at most K*I*(wall time) (the emulator caps a
    # step after a stall of its own, so on a loaded machine it may be less, never more)
    on = currents != 0
    diag = (moved, elapsed, drv.health.as_dict(), rig.bridge.state() if rig.bridge else None)
    assert moved[~on] == pytest.approx(0.0, abs=3e-5), diag
    assert moved[on] / currents[on] == pytest.approx(np.full(on.sum(), moved[4] / currents[4]), rel=0.03)
    assert 0.5 * K_MPS_PER_MA * elapsed < moved[4] / currents[4] < 1.05 * K_MPS_PER_MA * elapsed
    assert rig.bridge_currents() == pytest.approx(currents, abs=0.02)   # within one D/A LSB
    drv.enable_valves(False)
    drv.read()
    assert rig.bridge_currents() == pytest.approx(np.zeros(6), abs=1e-9)


def test_reads_go_into_the_callers_arrays_after_measure_into(rig) -> None:
    """The executive hands the driver its packed measurement rows (no copy a cycle): a fresh frame
    fills them, a frame that is not fresh leaves them alone, and arrays of the wrong kind are refused."""
    drv = rig.drv
    _up(drv)
    rows = np.full((2, 8), -1.0)          # rows of a bigger array, like the executive's
    lengths, pressures = rows[0, 1:7], rows[1, 1:7]
    with pytest.raises(ValueError, match="lengths_m must be 6 float64"):
        drv.measure_into(np.zeros(5), np.zeros(6))
    with pytest.raises(ValueError, match="load_pressures_pa must be 6 float64"):
        drv.measure_into(np.zeros(6), np.zeros(6, dtype=np.float32))
    drv.measure_into(lengths, pressures)
    m = _first_fresh(drv)
    assert m.fresh and m.lengths_m is lengths and m.load_pressures_pa is pressures
    assert np.allclose(lengths, 1.8, atol=1e-4) and np.all(np.isfinite(pressures))
    assert rows[0, 0] == rows[0, 7] == rows[1, 0] == rows[1, 7] == -1.0    # nothing outside the rows
    drv.enable_valves(True)
    before = lengths.copy()
    run_cycles(drv, 50, np.full(6, 10.0))     # the legs move: fresh frames change the rows
    assert _fresh_after_write(drv).lengths_m is lengths
    assert np.all(lengths > before + 1e-4), (lengths - before, drv.health.as_dict())
    drv.enable_valves(False)
    rig.silence()
    for _ in range(5):        # an answer already on its way may still come in
        kept = lengths.copy()
        if not drv.read().fresh:
            break
    else:
        pytest.fail("the silenced bridge kept answering")
    assert np.array_equal(lengths, kept)


def test_sequence_numbers_advance_and_estop_is_reported(rig) -> None:
    drv = rig.drv
    _up(drv)
    seqs = []
    for _ in range(20):
        m = drv.read()
        drv.write(np.zeros(6))
        if m.fresh:                 # a late answer leaves the previous measurement (and its seq) in place
            seqs.append(m.seq)
    assert len(seqs) >= 10 and len(set(seqs)) == len(seqs), seqs
    assert not drv.read().estop
    rig.estop(True)
    assert _fresh_after_write(drv).estop
    rig.estop(False)
    assert not _fresh_after_write(drv).estop


def _fresh_after_write(drv, tries: int = 20) -> Measurement:
    """The answer to a new command (a loaded machine may make one answer late)."""
    for _ in range(tries):
        drv.write(np.zeros(6))
        m = drv.read()
        if m.fresh:
            return m
    raise AssertionError(f"no fresh answer in {tries} tries: {drv.health.as_dict()}")


def test_silent_bridge_reads_are_bounded_then_fault_with_safe_outputs(rig) -> None:
    drv = rig.drv
    _up(drv)
    drv.enable_valves(True)
    run_cycles(drv, 50, 5.0)
    rig.silence()
    drv.read()                           # the answer to the last command may be on its way already
    drv.write(np.full(6, 5.0))
    # bounded: a silent read returns within its budget (+10 ms). The least of up to three reads,
    # because this VM's host freezes the process for 10-130 ms now and then (42.7 ms seen once in
    # a clean-clone run): a read that waited for a frame would take far longer every time.
    took = []
    for _ in range(3):
        t0 = time.monotonic()
        m = drv.read()
        took.append(time.monotonic() - t0)
        assert not m.fresh
        if took[-1] < drv.read_budget_s + 0.01:
            break
    assert min(took) < drv.read_budget_s + 0.01, took
    fresh, exc = run_cycles(drv, 200, 5.0)
    assert isinstance(exc, DriverOperationError) and "error bucket full" in str(exc)
    assert drv.state is DriverState.FAULTED and not drv.valves_enabled
    assert drv.health.late_frames >= drv.health.error_limit // 2
    with pytest.raises(DriverOperationError, match="faulted"):
        drv.write(np.zeros(6))


def test_every_error_is_a_driver_error(rig) -> None:
    drv = rig.drv
    _up(drv)
    with pytest.raises(DriverError):
        drv.activate()                   # wrong state
    drv.enable_valves(True)
    if rig.backend != "sim":             # the simulated driver hands NaN to the plant, which refuses it
        run_cycles(drv, 5, 8.0)
        drv.write(np.array([0, 0, np.nan, 0, 0, 0.0]))   # the contract counts it, never raises past write
        assert drv.health.bus_errors == 1 and "valve 2: current nan mA is not finite" in drv.last_error
        m = drv.read()
        assert m.fresh and not m.status & Status.VALVES_ENABLED
        assert rig.bridge_currents() == pytest.approx(np.zeros(6))


@pytest.mark.parametrize("override, match", [
    ({"driver": {"backend": "serial", "serial": {"port": "/nonexistent/tty"}}}, "cannot open serial port '/nonexistent/tty'"),
    ({"driver": {"backend": "can", "can": {"interface": "no_such_interface"}}}, "cannot open CAN interface 'no_such_interface'"),
])
def test_open_failures_are_init_errors(override, match) -> None:
    drv = create_driver(load_dict(override))
    with pytest.raises(DriverInitError, match=match):
        drv.open()


@pytest.mark.parametrize("transport", ["can", "serial"])
def test_configure_fails_clearly_without_a_bridge(transport) -> None:
    from sim_backend.bridge_harness import hil_override

    with contextlib.ExitStack() as stack:
        if transport == "serial":
            import os
            import pty
            master, slave = pty.openpty()
            stack.callback(os.close, master)
            stack.callback(os.close, slave)
            cfg = load_dict(hil_override("serial", pty_path=os.ttyname(slave),
                                         extra={"driver": {"reply_timeout_ms": 50.0}}))
        else:
            from bridge_rig import need_multicast
            need_multicast()
            cfg = load_dict(hil_override("can", port=59999, extra={"driver": {"reply_timeout_ms": 50.0}}))
        drv = create_driver(cfg)
        drv.open()
        stack.callback(drv.close)
        with pytest.raises(DriverInitError, match=f"{'CAN' if transport == 'can' else 'serial'} bridge did not "
                                                  r"confirm the config \(watchdog 5 ms, version 2, driver.protocol_version\) within 50 ms: no heartbeat"):
            drv.configure()


def test_reads_without_writes_recover_after_a_silent_spell(rig) -> None:
    """A loop that only reads (valves off) keeps polling: after the bridge falls silent and
    recovers, fresh frames come back without any write."""
    drv = rig.drv
    _up(drv)
    assert all(drv.read().fresh for _ in range(5))
    rig.silence()
    for _ in range(6):
        drv.read()
    if rig.bridge is None:
        drv.inject_stale_frames(0)
    else:
        rig.bridge.set_fault(WireFault("none"))
    time.sleep(0.01)
    got = [drv.read().fresh for _ in range(10)]
    assert sum(got) >= 8, got


# ---- bridge protocol v2: the power unit's I/O, judged on both implementations -------------------
def _fresh_where(drv, cond, tries: int = 40) -> Measurement:
    """The first fresh answer to a new command for which ``cond`` holds (classic CAN carries the
    power unit every second cycle)."""
    m = None
    for _ in range(tries):
        drv.write(np.zeros(6))
        m = drv.read()
        if m.fresh and cond(m):
            return m
    raise AssertionError(f"no such answer in {tries} tries: last {m}, {drv.health.as_dict()}")


def test_v2_power_outputs_inputs_and_the_watchdog_opening_the_dump_valve(rig) -> None:
    from rtctl.driver import POWER_INPUTS_OK, PowerInput

    if rig.bridge is None:
        pytest.skip("the simulated backend's power unit is tested in tests/test_power_unit_*.py")
    drv, br = rig.drv, rig.bridge
    _up(drv)
    assert drv.power_io and drv.stats()["protocol_version"] == 2
    # from power-up both outputs are de-energised: pump off, dump valve open; every contact healthy
    m = _fresh_where(drv, lambda m: m.power_inputs != 0)
    assert m.power_inputs == POWER_INPUTS_OK & ~PowerInput.PUMP_RUNNING, PowerInput(m.power_inputs)
    # the test plant has no power unit: its analog inputs read code 0 (0 Pa, the range's bottom)
    assert m.supply_pressure_pa == 0.0 and m.oil_temperature_c == pytest.approx(drv.config.sensors.oil_temperature_min_c)
    st = br.state()
    assert not st["pump_run"] and not st["dump_closed"]
    drv.set_power_outputs(True, True)
    m = _fresh_where(drv, lambda m: m.power_inputs & PowerInput.PUMP_RUNNING)
    st = br.state()
    assert st["pump_run"] and st["dump_closed"], st
    assert drv.stats()["bridge_pump_run"] and drv.stats()["bridge_dump_closed"]
    assert not drv.dump_opened_by_rig
    br.set_chain(gate_closed=False)
    _fresh_where(drv, lambda m: not m.power_inputs & PowerInput.GATE_CLOSED)
    br.set_chain(gate_closed=True, run_key=False)
    m = _fresh_where(drv, lambda m: not m.power_inputs & PowerInput.RUN_KEY)
    assert m.power_inputs & PowerInput.GATE_CLOSED
    br.set_chain(run_key=True)
    # the host falls silent with the pump running and the dump valve closed (valves disabled):
    # the bridge's watchdog stops the pump and opens the dump valve
    time.sleep(3 * drv.watchdog_ms * 1e-3)
    st = br.state()
    assert st["tripped"] and not st["pump_run"] and not st["dump_closed"], st
    assert any("pump off, dump valve open" in e for _, e in st["events"]), st["events"][-3:]
    m = _fresh_where(drv, lambda m: not drv.stats().get("bridge_pump_run", True))
    assert m.status & Status.BRIDGE_WATCHDOG and not drv.stats()["bridge_dump_closed"]
    assert drv.dump_opened_by_rig                     # the host holds it closed; the bridge opened it
    assert br.state()["dump_closed"] is False          # latched: the host's pump and dump bits are refused
    drv.set_power_outputs(False, False)               # every output off: re-armed
    assert not drv.dump_opened_by_rig                 # the host opened it too
    _fresh_where(drv, lambda m: not m.status & Status.BRIDGE_WATCHDOG)
    drv.set_power_outputs(True, False)
    _fresh_where(drv, lambda m: m.power_inputs & PowerInput.PUMP_RUNNING)
    assert br.state()["pump_run"]


@pytest.mark.parametrize("transport", ["serial", "can"])
@pytest.mark.parametrize("impl", ["emulator", "firmware"])
def test_protocol_v1_carries_no_power_io_and_its_bridge_refuses_a_power_output(rt_host, transport, impl) -> None:
    override = {"driver": {**RELAXED["driver"], "protocol_version": 1}}
    with emulated(transport, override, impl=impl) as br:
        drv = host_driver(br)
        try:
            _up(drv)
            assert not drv.power_io and drv.stats()["protocol_version"] == 1
            m = _fresh_after_write(drv)
            assert np.isnan(m.supply_pressure_pa) and np.isnan(m.oil_temperature_c) and m.power_inputs == 0
            drv.set_power_outputs(True, True)       # nothing to drive over v1: the bridge's stay off
            _fresh_after_write(drv)
            st = br.state()
            assert not st["pump_run"] and not st["dump_closed"]
            # a command that asks for a power output anyway is invalid under v1: counted, not answered
            errors = st["frame_errors"]
            drv._cmd.pump_run = drv._cmd.dump_close = True
            drv._send_cmd()
            assert not drv._wait_answer(0.1)
            st = br.state()
            assert st["frame_errors"] > errors and not st["pump_run"] and not st["dump_closed"], st
            assert any("refused: power-unit outputs in protocol v1" in e for _, e in st["events"]), st["events"][-3:]
        finally:
            drv.close()
