"""Every limit and watchdog trips as specified, against the simulated plant with its fault injection:
the fault is latched, a black box is written, the true legs never leave the stroke and the settle
speed stays under its limit."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rtctl.driver import Status
from rtctl.executive.states import Fault, State
from rtctl.executive.telemetry import load_recording
from sim_backend.driver import SimDriver
from sim_backend.faults import Fault as PlantFault
from tests.executive_rig import Rig


def _fault_rows(rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """True leg lengths and velocities from the fault cycle on."""
    states = np.array([int(s) for s in rig.states])
    k = int(np.argmax(states == State.FAULT))
    assert states[k] == State.FAULT
    return np.array(rig.truth_lengths)[k:], np.array(rig.truth_velocities)[k:]


def _check_fault(rig: Rig, fault: Fault | tuple[Fault, ...], words: str = "", in_stroke: bool = True) -> None:
    faults = fault if isinstance(fault, tuple) else (fault,)
    assert rig.ex.state is State.FAULT and rig.ex.fault in faults, (rig.ex.state, rig.ex.fault_log)
    assert words in rig.ex.fault_cause
    # the open-loop settle from neutral: 0.4 m at 0.6 x 0.05 m/s at most (safety.open_loop_settle_fraction)
    rig.run(15.0, until=lambda ex: not ex.driver.valves_enabled)
    assert not rig.driver.valves_enabled, "the settle did not finish"
    lengths, vel = _fault_rows(rig)
    g = rig.cfg.geometry
    if in_stroke:
        assert lengths.min() >= g.length_min_m and lengths.max() <= g.length_max_m, "a true leg left the stroke"
    # the settle: after 50 ms (these faults come at rest: faults from motion, tests/test_safety_settle.py),
    # no true leg faster than the settle limit
    brake = int(0.05 / rig.cfg.executive.period_s)
    if in_stroke and vel.shape[0] > brake:  # (a driver fault disables the valves at once: nothing to settle)
        assert np.abs(vel[brake:]).max() <= rig.cfg.safety.settle_velocity_mps, np.abs(vel[brake:]).max()
    # black box: written first, holding the cycles up to the fault, naming it
    rig.ex.writer.flush()
    boxes = list(rig.bb_dir.glob(f"*-{rig.ex.fault.name.lower()}.parquet"))
    assert len(boxes) == 1, list(rig.bb_dir.iterdir()) if rig.bb_dir.exists() else "no black box dir"
    box = load_recording(boxes[0])
    meta, rows = box.meta, box.rows
    assert meta["fault"] == rig.ex.fault.name and rows.shape[0] > 0
    # it ends at the cycle before the one that tripped (the tripping cycle's row is not yet written),
    # with no cycle missing: column 1 is the cycle counter
    assert meta["cycle"] == round(rig.ex.fault_log[0][0] / rig.cfg.executive.period_s), (meta, rig.ex.fault_log[0])
    assert rows[-1, 1] == meta["cycle"] - 1, (rows[-1, 1], meta)
    assert np.all(np.diff(rows[:, 1]) == 1) and rows.shape[0] == min(meta["cycle"], rig.ex._bb_rows)
    # latched: still FAULT after the settle, reset refused while the cause is present (checked by callers)
    assert rig.ex.state is State.FAULT


@pytest.fixture
def engaged(tmp_path):
    r = Rig(tmp_path)
    r.engage()
    r.run(0.2)
    yield r
    r.close()


def test_estop_settles_closed_loop_and_reset_needs_release(engaged: Rig) -> None:
    engaged.driver.estop = True
    engaged.run(0.01)
    _check_fault(engaged, Fault.ESTOP, "e-stop")
    assert engaged.ex.settled
    engaged.assert_estop_reset_needs_release()


@pytest.mark.parametrize("fault, expect, override", [
    # a dropped channel jumps to a rail: the range or the rate check (same cycle) catches it
    (PlantFault.sensor_dropped("length", 2, "zero"), (Fault.SENSOR_RANGE, Fault.SENSOR_RATE), {}),
    (PlantFault.sensor_dropped("length", 4, "full"), (Fault.SENSOR_RANGE, Fault.SENSOR_RATE), {}),
    (PlantFault.sensor_spiking("length", 1, 0.05, probability=1.0), Fault.SENSOR_RATE, {}),
    # without supply pressure the valves cannot hold the platform: SUPPLY_LOSS (the supply reading)
    # opens the dump valve, the blocking manifold closes, the legs come down on their descent orifices
    (PlantFault.supply_loss(0.0), Fault.SUPPLY_LOSS, {}),
])
def test_plant_faults_trip_while_engaged(tmp_path, fault, expect, override) -> None:
    rig = Rig(tmp_path)
    try:
        rig.engage()
        rig.run(0.2)
        rig.plant.inject(fault)
        rig.run(3.0, until=lambda ex: ex.state is State.FAULT)
        _check_fault(rig, expect, **override)
    finally:
        rig.close()


def test_stuck_sensor_while_moving_trips_stuck(tmp_path) -> None:
    rig = Rig(tmp_path, {"safety": {"following_error_max_m": 0.2}})
    try:
        rig.run(0.05)
        rig.ex.request("engage")
        rig.run(0.5)  # rising at the engage speed
        rig.plant.inject(PlantFault.sensor_stuck("length", 3))
        rig.run(2.0, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.SENSOR_STUCK and "leg 3" in rig.ex.fault_cause
        rig.plant.clear_faults()
        rig.run(12.0, until=lambda ex: not ex.driver.valves_enabled)
        lengths, _ = _fault_rows(rig)
        g = rig.cfg.geometry
        assert lengths.min() >= g.length_min_m and lengths.max() <= g.length_max_m
        assert not rig.driver.valves_enabled
    finally:
        rig.close()


def test_stale_frames_fault_and_open_loop_settle(engaged: Rig) -> None:
    engaged.driver.inject_stale_frames(100)
    engaged.run(0.2, until=lambda ex: ex.state is State.FAULT)
    _check_fault(engaged, (Fault.STALE_FRAMES, Fault.DRIVER))


def test_bridge_status_fault(engaged: Rig) -> None:
    engaged.driver.status = Status.SUPPLY_LOW
    engaged.run(0.01)
    _check_fault(engaged, Fault.BRIDGE, "SUPPLY_LOW")
    r = engaged.ex.request("reset")
    engaged.run(0.01)
    assert r.result[0] is False and "BRIDGE" in r.result[1]


def test_requested_fault_and_fault_while_faulted_is_logged_once(engaged: Rig) -> None:
    engaged.ex.request("fault")
    engaged.run(0.01)
    engaged.ex.request("estop")
    engaged.run(0.01)
    _check_fault(engaged, Fault.REQUESTED)
    assert [f for _, f, _ in engaged.ex.fault_log] == ["REQUESTED", "ESTOP"]
    assert len(list(engaged.bb_dir.glob("*.parquet"))) == 1


class _OffsetDriver(SimDriver):
    """Adds a growing offset to one length reading (a transducer drifting beyond the stroke)."""

    rate_mps = 1.0
    t_on: float | None = None

    def _do_read(self, out, timeout_s):
        ok = super()._do_read(out, timeout_s)
        if self.t_on is not None:
            out.lengths_m[0] += self.rate_mps * (out.time_s - self.t_on)
        return ok


def test_hard_limit_on_a_reading_beyond_the_stroke(tmp_path) -> None:
    # the drifting reading makes the loop pull its leg against the others: their load pressures pass
    # the default transducer's 25 MPa (its rail: SENSOR_RANGE, 0.54 s in); a wider transducer leaves
    # the hard limit to trip
    # the drifting reading is also a leg its valve command does not explain: ACT_RUNAWAY's margin is
    # opened so that the hard limit is what trips
    # (and the pressures the pull makes disagree with the model: SENSOR_PRESSURE is off here too)
    rig = Rig(tmp_path, {"sensors": {"pressure_full_scale_pa": 100e6},
                         "power_unit": {"runaway_speed_margin_mps": 10.0},
                         "safety": {"following_error_max_m": 0.9, "pressure_model": {"enabled": False}}})
    try:
        drv = _OffsetDriver(rig.cfg, rig.plant)
        rig.ex.driver = rig.driver = drv
        drv.open(), drv.configure(), drv.activate()
        rig.engage()
        drv.t_on = rig.plant.time_s
        rig.run(1.0, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.HARD_LIMIT and "leg 0" in rig.ex.fault_cause
    finally:
        rig.close()


class _SlowDriver(SimDriver):
    def _do_read(self, out, timeout_s):
        time.sleep(1.3e-3)  # longer than a period: every cycle overruns
        return super()._do_read(out, timeout_s)


def test_consecutive_overruns_fault_in_real_time(tmp_path) -> None:
    rig = Rig(tmp_path, {"executive": {"overrun_fault_count": 4, "rt_priority": 0, "lock_memory": False}})
    try:
        drv = _SlowDriver(rig.cfg, rig.plant, realtime=True)
        rig.ex.driver = rig.driver = drv
        drv.open(), drv.configure(), drv.activate()
        rig.ex.run(duration_s=0.3, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.OVERRUN and "4 consecutive overruns" in rig.ex.fault_cause
        assert rig.ex.overruns >= 4 and rig.ex.skipped_periods >= rig.ex.overruns
        rig.ex.writer.flush()
        assert list(rig.bb_dir.glob("*-overrun.parquet"))
    finally:
        rig.close()
