"""The executive and the power unit (issue 24), in virtual time on the simulated plant: the pressure
sequencing, ENGAGE's refusals, each interlock, each fault the valves cannot stop (the dump valve),
the dump valve that does not open, a backend without power-unit I/O, and the load pressures
against the 13-body model (SENSOR_PRESSURE, and no false trip on the campaign's motion)."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.executive.power import runaway_check
from rtctl.executive.states import Fault, State
from rtctl.experiments.campaign.cases import motion
from sim_backend.faults import Fault as PlantFault

from executive_rig import Rig

DISCHARGED = {"sim": {"power_unit": {"initial": "depressurised", "initial_pressure_pa": 0.0}},
              "power_unit": {"depressurise_after_park": True}}


class _Campaign:
    """The campaign's six-axis motion (m, rad) as a setpoint source."""

    def __init__(self, scale: float = 1.0) -> None:
        self.tr = motion(600.0, scale)

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        out[:] = self.tr.euler(np.array([t_s]))[0][0]
        return True

    def done(self, t_s: float) -> bool:
        return False


def test_sequencing_from_a_discharged_accumulator(tmp_path) -> None:
    rig = Rig(tmp_path, DISCHARGED)
    try:
        pc, drv = rig.cfg.power_unit, rig.driver
        rig.run(0.05, until=lambda ex: ex.state is State.PRESSURISING)
        assert rig.ex.state is State.PRESSURISING
        # the pump first, unloaded: the dump valve stays open until its feedback and the delay
        assert drv.pump_run and not drv.dump_closed
        t0 = rig.ex.t_s
        r = rig.ex.request("engage")
        rig.run(pc.dump_close_delay_s * 0.5)
        assert r.result[0] is False and "supply" in r.result[1], r.result
        assert not drv.dump_closed
        rig.run(pc.dump_close_delay_s)
        assert drv.dump_closed and rig.ex.t_s - t0 >= pc.dump_close_delay_s
        rig.run(10.0, until=lambda ex: ex.state is not State.PRESSURISING)
        assert rig.ex.state is State.IDLE, rig.ex.status()
        assert rig.plant.supply_pressure_pa >= pc.supply_ready_pa - 5 * rig.cfg.sim.power_unit.supply_noise_pa
        assert rig.ex.t_s - t0 > 1.0   # the accumulator took charging (a discharged one, 20 L)
        rig.engage()
        rig.run(0.2)
        r = rig.ex.request("park")
        rig.run(10.0, until=lambda ex: ex.state is State.DEPRESSURISING)
        assert rig.ex.state is State.DEPRESSURISING and not drv.pump_run and not drv.dump_closed
        rig.run(10.0, until=lambda ex: ex.state is State.IDLE)
        assert rig.ex.state is State.IDLE and rig.plant.supply_pressure_pa < pc.depressurised_pa * 1.1
        r = rig.ex.request("engage")
        rig.run(0.01)
        assert r.result[0] is False and "pressurise first" in r.result[1], r.result
        r = rig.ex.request("pressurise")
        rig.run(10.0, until=lambda ex: ex.state is State.IDLE and ex.driver.dump_closed)
        assert r.result == (True, "PRESSURISING") and rig.ex.state is State.IDLE
        states = [e["new"] for e in rig.events() if e["event"] == "state"]
        assert states == ["PRESSURISING", "IDLE", "ENGAGING", "ENGAGED", "PARKING", "DEPRESSURISING", "IDLE",
                          "PRESSURISING", "IDLE"], states
    finally:
        rig.close()


@pytest.mark.parametrize("contact, words", [("gate_closed", "gate"), ("run_key", "maintenance key")])
def test_engage_refused_naming_the_open_contact(tmp_path, contact, words) -> None:
    rig = Rig(tmp_path)
    try:
        rig.run(1.0, until=lambda ex: ex.state is State.IDLE)
        setattr(rig.driver, contact, False)
        rig.run(0.01)
        r = rig.ex.request("engage")
        rig.run(0.01)
        assert r.result[0] is False and words in r.result[1], r.result
        assert rig.ex.state is State.IDLE and rig.ex.fault is Fault.NONE   # no fault while parked
        setattr(rig.driver, contact, True)
        rig.run(0.01)
        r = rig.ex.request("engage")
        rig.run(0.01)
        assert r.result == (True, "ENGAGING")
    finally:
        rig.close()


@pytest.mark.parametrize("contact, fault", [("gate_closed", Fault.GATE_OPEN), ("run_key", Fault.MAINTENANCE_KEY),
                                            ("estop", Fault.ESTOP)])
def test_opening_the_chain_while_engaged_trips_its_fault(tmp_path, contact, fault) -> None:
    rig = Rig(tmp_path)
    try:
        rig.engage()
        rig.run(0.1)
        setattr(rig.driver, contact, contact == "estop")
        rig.run(0.002)
        assert rig.ex.state is State.FAULT and rig.ex.fault is fault, rig.ex.fault_log
        # the valves can settle it: a controlled settle on the accumulator, the dump valve closed
        rig.run(0.3)
        assert rig.driver.valves_enabled and rig.driver.dump_closed and not rig.ex.power.came_down
        if contact == "estop":
            assert not rig.plant.pump_contactor   # the loop itself cut the pump's contactor
    finally:
        rig.close()


def test_a_settle_ends_with_the_energy_removed(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.engage()
        rig.ex.request("fault")
        rig.run(15.0, until=lambda ex: ex.settle.done)
        assert rig.ex.settle.done and not rig.driver.valves_enabled
        assert not rig.driver.dump_closed and not rig.driver.pump_run
        assert "controlled settle" in rig.ex.power.came_down[0], rig.ex.power.came_down
        ev = [e for e in rig.events() if e["event"] == "came_down"]
        assert ev and ev[0]["how"] == rig.ex.power.came_down[0]
    finally:
        rig.close()


@pytest.mark.parametrize("inject, faults", [
    (PlantFault.supply_loss(0.0), (Fault.SUPPLY_LOSS,)),
    (PlantFault.oil_temperature(75.0), (Fault.OVER_TEMPERATURE,)),
    (PlantFault.valve_stuck_open(1, 1.0), (Fault.ACT_RUNAWAY, Fault.FOLLOWING_ERROR)),
])
def test_faults_the_valves_cannot_stop_open_the_dump_valve(tmp_path, inject, faults) -> None:
    rig = Rig(tmp_path, source=_Campaign(0.5))
    try:
        rig.engage()
        rig.run(1.0)
        rig.plant.inject(inject)
        rig.run(0.3, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault in faults, rig.ex.fault_log
        rig.run(0.1, until=lambda ex: not ex.driver.dump_closed)
        assert not rig.driver.dump_closed and not rig.driver.pump_run, rig.ex.fault_log
        assert "dump valve opened" in rig.ex.power.came_down[0], rig.ex.power.came_down
        assert any(f in ("ACT_RUNAWAY", "SUPPLY_LOSS", "OVER_TEMPERATURE") for _, f, _ in rig.ex.fault_log)
        # the manifold has blocked the valves: every leg comes down slower than the settle's limit
        rig.run(1.0)
        v = np.abs(np.array(rig.truth_velocities[-300:]))
        assert rig.plant.truth.manifold_open < 0.01
        assert v.max() < rig.cfg.safety.settle_velocity_mps, v.max(axis=0)
        rig.assert_true_legs_in_stroke()
    finally:
        rig.close()


def test_a_contactor_that_never_pulls_in_trips_after_its_feedback_time(tmp_path) -> None:
    rig = Rig(tmp_path, DISCHARGED)
    try:
        rig.plant.inject(PlantFault.pump_trip())
        rig.run(1.0, until=lambda ex: ex.state is State.PRESSURISING)
        t0 = rig.ex.t_s
        rig.run(1.0, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.PUMP_TRIP, rig.ex.fault_log
        wait = rig.ex.fault_log[0][0] - t0
        fb = rig.cfg.power_unit.pump_feedback_time_s
        assert fb < wait <= fb + 0.003, wait
        assert not rig.driver.dump_closed   # it never closed: the pump never ran
    finally:
        rig.close()


def test_supply_between_low_and_ready_refuses_engage_but_trips_nothing_parked(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.run(1.0, until=lambda ex: ex.state is State.IDLE)
        pc = rig.cfg.power_unit
        frac = 0.5 * (pc.supply_low_pa + pc.supply_ready_pa) / rig.cfg.hydraulics.supply_pressure_pa
        rig.plant.inject(PlantFault.supply_loss(frac))
        rig.run(0.05)
        r = rig.ex.request("engage")
        rig.run(0.01)
        assert r.result[0] is False and "supply_ready_pa" in r.result[1], r.result
        assert rig.ex.state is State.IDLE
    finally:
        rig.close()


def test_a_runaway_found_during_another_faults_settle_opens_the_dump_valve(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.engage()
        rig.ex.request("fault")
        rig.run(0.5)
        assert rig.ex.settle.closed_loop and rig.driver.dump_closed
        rig.plant.inject(PlantFault.valve_stuck_open(2, 1.0))
        rig.run(0.3, until=lambda ex: not ex.driver.dump_closed)
        assert rig.ex.fault is Fault.REQUESTED and not rig.driver.dump_closed
        assert [f for _, f, _ in rig.ex.fault_log] == ["REQUESTED", "ACT_RUNAWAY"], rig.ex.fault_log
        assert "ACT_RUNAWAY: dump valve opened" in rig.ex.power.came_down[0]
    finally:
        rig.close()


def test_pump_trip_settles_on_the_accumulator(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.engage()
        rig.run(0.1)
        t0 = rig.ex.t_s
        rig.plant.inject(PlantFault.pump_trip())
        rig.run(0.3, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.PUMP_TRIP, rig.ex.fault_log
        assert rig.ex.fault_log[0][0] - t0 <= 0.002   # running: the first frame without its feedback
        rig.run(0.3)
        assert rig.driver.valves_enabled and rig.driver.dump_closed   # the accumulator holds the supply
        assert rig.plant.supply_pressure_pa > rig.cfg.power_unit.supply_low_pa
    finally:
        rig.close()


def test_pressurising_waits_for_the_blocking_manifold_to_open(tmp_path) -> None:
    """A rig that starts with the supply up is ready the moment the dump valve closes; IDLE (and so
    ENGAGE) still waits manifold_open_time_s for the pilot to open the blocking manifold's checks
    (the bridges' 0.3 s: over CAN an ENGAGE at once met them 5-55 % open)."""
    from sim_backend.bridge_harness import MANIFOLD_OPEN_S

    rig = Rig(tmp_path, {"power_unit": {"manifold_open_time_s": MANIFOLD_OPEN_S}})
    try:
        closed: list[float] = []

        def idle(ex) -> bool:
            if not closed and ex.driver.dump_closed:
                closed.append(ex.t_s)
            return ex.state is State.IDLE

        rig.run(2.0, until=idle)
        assert rig.ex.state is State.IDLE and closed, rig.ex.status()
        waited = rig.ex.t_s - closed[0]
        assert MANIFOLD_OPEN_S - 1e-9 <= waited <= MANIFOLD_OPEN_S + 0.002, waited
        assert rig.plant.truth.manifold_open > 0.95, rig.plant.truth.manifold_open
    finally:
        rig.close()


@pytest.mark.parametrize("remaining, trips", [(0.02, True), (0.4, True), (0.8, False)])
def test_a_lost_precharge_is_found_by_the_charge_time(tmp_path, remaining, trips) -> None:
    """The accumulator's gas at a fraction of its precharge takes less oil between the check's
    pressure and the ready pressure: below about half, PRESSURISING ends in ACCUMULATOR, the
    energy removed and ENGAGE refused; a healthy-enough one (80 %) still reaches IDLE."""
    rig = Rig(tmp_path, DISCHARGED)
    try:
        rig.plant.inject(PlantFault.precharge_lost(remaining))
        rig.run(10.0, until=lambda ex: ex.state in (State.IDLE, State.FAULT) and ex.cycle > 60)
        if not trips:
            assert rig.ex.state is State.IDLE, rig.ex.fault_log
            return
        assert rig.ex.state is State.FAULT and rig.ex.fault is Fault.ACCUMULATOR, rig.ex.fault_log
        assert "accumulator_charge_min_s" in rig.ex.fault_cause and "precharge" in rig.ex.fault_cause
        r = rig.ex.request("engage")
        rig.run(1.0)
        assert r.result[0] is False, r.result
        assert not rig.driver.pump_run and not rig.driver.dump_closed   # the energy removed
        assert not rig.driver.valves_enabled
    finally:
        rig.close()


def test_a_dump_valve_that_does_not_open_is_a_fault(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.run(1.0, until=lambda ex: ex.state is State.IDLE)
        rig.plant.inject(PlantFault.dump_stuck_closed())
        r = rig.ex.request("depressurise")
        rig.run(6.0, until=lambda ex: ex.state is not State.DEPRESSURISING and ex.cycle > 60)
        assert r.result == (True, "DEPRESSURISING")
        assert rig.ex.state is State.FAULT and rig.ex.fault is Fault.DUMP_VALVE, rig.ex.fault_log
        assert "did not open" in rig.ex.fault_cause and not rig.driver.pump_run
    finally:
        rig.close()


def test_engage_needs_a_dump_valve_or_a_key_saying_there_is_none(tmp_path) -> None:
    for dump, accepted in (("driver", False), ("none", True)):
        rig = Rig(tmp_path / dump, {"power_unit": {"dump_valve": dump}}, power_io=False)
        try:
            rig.run(0.1, until=lambda ex: ex.state is State.IDLE)
            assert rig.ex.state is State.IDLE   # no power-unit I/O: no PRESSURISING step
            r = rig.ex.request("engage")
            rig.run(0.01)
            assert r.result[0] is accepted, r.result
            if not accepted:
                assert "power_unit.dump_valve" in r.result[1] and "no power-unit I/O" in r.result[1]
        finally:
            rig.close()


def test_runaway_check_counts_only_what_the_command_does_not_explain() -> None:
    n_win, limit, margin, vmax = 10, 5, 0.1, 1.0
    ring, ring_t, count, vel = np.zeros((n_win, 6)), np.zeros(n_win), np.zeros(6, dtype=np.int64), np.zeros(6)
    ring_u, u_mean = np.zeros((n_win, 6)), np.zeros(6)
    u = np.array([0.5, -0.5, 0.0, 0.2, 0.0, 0.0])
    v = np.array([0.45, -0.55, 0.05, -0.05, 0.0, 0.0])   # explained: within the command's reach ± margin
    x = np.zeros(6)
    dt = 1e-3
    for k in range(40):
        assert runaway_check(x, k * dt, ring, ring_t, ring_u, k, n_win, u, vmax, margin, count, limit, vel, u_mean) == -1
        x = x + v * dt
    np.testing.assert_allclose(vel, v, atol=1e-9)
    v[4] = -0.15   # a leg at null moving 0.15 m/s: not explained
    hits = []
    for k in range(40, 60):
        hits.append(runaway_check(x, k * dt, ring, ring_t, ring_u, k, n_win, u, vmax, margin, count, limit, vel, u_mean))
        x = x + v * dt
    # the window sees the new speed in full after n_win frames; beyond the margin a few before,
    # and it trips `limit` frames after that
    first = next(i for i, h in enumerate(hits) if h == 4)
    assert all(h == -1 for h in hits[:first]) and 4 <= first <= n_win + limit
    # a leg moving against its command, either way
    k0 = 60
    for leg, ui, vi in ((5, -0.3, 0.15), (0, 0.3, -0.15)):
        count[:] = 0
        v[4] = 0.0
        u[leg], v[leg] = ui, vi
        got = []
        k0 += 30
        for k in range(k0, k0 + 30):
            got.append(runaway_check(x, k * dt, ring, ring_t, ring_u, k, n_win, u, vmax, margin, count, limit, vel, u_mean))
            x = x + v * dt
        assert leg in got, (leg, got)
        v[leg] = 0.45 if leg == 0 else 0.0


@pytest.mark.parametrize("inject, words", [(PlantFault.sensor_stuck("pressure", 4), "flat"),
                                           (PlantFault.sensor_spiking("pressure", 2, 50e5, probability=0.05), "spiked")])
def test_a_pressure_reading_inside_its_range_that_the_model_refutes(tmp_path, inject, words) -> None:
    rig = Rig(tmp_path, source=_Campaign())
    try:
        rig.engage()
        rig.run(1.5)
        rig.plant.inject(inject)
        rig.run(1.5, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.SENSOR_PRESSURE, rig.ex.fault_log
        leg = inject.index
        assert f"leg {leg}" in rig.ex.fault_cause and words in rig.ex.fault_cause, rig.ex.fault_cause
        assert rig.ex.settle.open_loop   # the settle does not steer by a controller fed that reading
    finally:
        rig.close()


class _OffsetPressure:
    """Leg 3's pressure reading 60 bar high from ``t_on`` (a transducer that lost its zero)."""

    def __init__(self, rig: Rig) -> None:
        self.t_on = None
        orig = rig.driver._do_read

        def read(out, timeout_s):
            ok = orig(out, timeout_s)
            if self.t_on is not None:
                out.load_pressures_pa[3] += 60e5
            return ok

        rig.driver._do_read = read


def test_a_pressure_reading_off_the_model_trips_after_its_persistence(tmp_path) -> None:
    rig = Rig(tmp_path, source=_Campaign())
    try:
        off = _OffsetPressure(rig)
        rig.engage()
        rig.run(1.0)
        off.t_on = rig.ex.t_s
        rig.run(1.0, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.SENSOR_PRESSURE and "leg 3" in rig.ex.fault_cause, rig.ex.fault_log
        persist = rig.cfg.safety.pressure_model.persist_s
        assert persist <= rig.ex.t_s - off.t_on <= persist + 0.15
    finally:
        rig.close()


@pytest.mark.parametrize("payload", [1.0, 1.3])
def test_no_false_pressure_trip_on_the_campaign_motion(tmp_path, payload) -> None:
    """The campaign's motion for 6 s, the nominal and a 30 % heavier payload: no fault, and the
    residual stays well inside its tolerance (a bound that passes by luck would sit near 1)."""
    rig = Rig(tmp_path, {"sim": {"payload_mass_factor": payload}}, source=_Campaign())
    try:
        rig.engage()
        pc = rig.ex.pressure_check
        worst = 0.0
        for _ in range(60):
            rig.run(0.1)
            tol = pc.lim[2] + pc.lim[3] * np.abs(pc.model_pa)
            worst = max(worst, float(np.max(np.abs(pc.resid) / tol)))
        assert rig.ex.state is State.ENGAGED, rig.ex.fault_log
        assert worst < 0.75, worst
    finally:
        rig.close()


def test_late_frames_do_not_swing_the_pressure_model_of_a_platform_at_rest() -> None:
    """The check's pose filter steps by the frames' own spacing. Three frames 20 ms apart (a loop
    woken late on a loaded machine) on a platform at rest must not swing the model's pressures
    beyond what the pose noise swings them by anyway: a semi-implicit Euler step of 20 ms rang
    that noise into 20 bar, past the flat check's 5 bar, and a live transducer read as stuck
    (the dashboard test's SENSOR_PRESSURE on the simulated rig, 1.3 s after ENGAGED)."""
    from rtctl import config
    from rtctl.executive.pressure_check import PressureCheck
    from rtctl.model import Platform

    cfg = config.load_dict({})
    platform = Platform(cfg)
    pc = PressureCheck(cfg, cfg.executive.period_s)
    rng = np.random.default_rng(1)
    pose0 = np.array(cfg.executive.neutral_pose_m_rad, dtype=float)
    noise = np.array([3e-6, 3e-6, 3e-6, 1e-5, 1e-5, 1e-5])    # of the FK pose, about the A/D's step
    press = np.full(6, 36e5)
    t, models = 0.0, []
    for k in range(1500):
        t += 0.020 if k in (1000, 1001, 1002) else 1e-3
        assert pc.check(platform.A, platform.B, pose0 + noise * rng.standard_normal(6), press, t, True) == 0
        models.append(pc.model_pa.copy())
    m = np.array(models)
    quiet, gap = np.ptp(m[500:1000], axis=0).max(), np.ptp(m[1000:1100], axis=0).max()
    assert gap < 1.5 * quiet and gap < 0.5 * cfg.safety.pressure_model.flat_model_swing_pa, (quiet, gap)
