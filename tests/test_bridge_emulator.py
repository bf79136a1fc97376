"""The bridge emulator's own logic on a manual clock: replies, watchdog timing and re-arming,
config handshake, heartbeat, wire-fault manglers."""

from __future__ import annotations

import numpy as np
import pytest

from bridge_rig import LinearPlant
from drivers import serial_protocol as sp
from drivers.messages import FLAG_ESTOP, Command, ConfigMessage, Feedback, StatusReport
from drivers.scaling import Scaling
from rtctl.config import load_dict
from rtctl.driver import Status
from sim_backend.bridge_emulator import BridgeEmulator
from sim_backend.bridge_faults import WireFault
from sim_backend.bridge_links import BridgeLink, SerialBridgeLink


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeLink(BridgeLink):
    """Hands the emulator queued host messages and records what it sends."""

    def __init__(self, clock) -> None:
        super().__init__(clock=clock)
        self.inbox: list = []
        self.out: list = []

    def _recv_raw(self, timeout_s: float) -> list:
        msgs, self.inbox = self.inbox, []
        return msgs

    def _feedback_frames(self, fb):
        return [Feedback(fb.seq, fb.flags, fb.length_codes, fb.pressure_codes)]

    def _status_frames(self, st):
        return [StatusReport(*st.as_tuple())]

    def _send_raw(self, frame) -> None:
        self.out.append(frame)


def _emulator(plant):
    """(emulator, its fake link, its manual clock, the plant) with a 5 ms watchdog."""
    clock = Clock()
    cfg = load_dict({"driver": {"hardware_watchdog_ms": 5.0}})
    link = FakeLink(clock)
    e = BridgeEmulator(cfg, link, plant, clock=clock)
    e.scaling_host = Scaling.from_config(cfg)
    return e, link, clock, plant


@pytest.fixture
def emu():
    return _emulator(LinearPlant())


def _cmd(e, seq: int, enable: bool, ma: float) -> Command:
    return Command(seq, enable, [e.scaling_host.current_to_code(ma)] * 6)


def _feedbacks(link) -> list[Feedback]:
    return [f for f in link.out if isinstance(f, Feedback)]


def test_each_command_is_answered_with_its_seq_and_applied(emu) -> None:
    e, link, clock, plant = emu
    for k in range(1, 6):
        link.inbox.append(_cmd(e, k, True, 10.0))
        e.poll(0.0)
        clock.t += 0.001
    fbs = _feedbacks(link)
    assert [f.seq for f in fbs] == [1, 2, 3, 4, 5]
    assert all(f.flags & Status.VALVES_ENABLED for f in fbs)
    assert e.currents_ma == pytest.approx(np.full(6, 10.0), abs=0.01)
    # the plant ran 4 ms at ~10 mA (the first ms at 0): lengths moved K*I*t, visible in the codes
    s = e.scaling
    assert s.code_to_length(fbs[-1].length_codes[0]) - 1.8 == pytest.approx(1e-3 * 10.0 * 0.004, abs=2 * s.length_lsb_m)


def test_watchdog_trips_after_its_time_and_rearms_on_a_disabled_command(emu) -> None:
    e, link, clock, _ = emu
    link.inbox.append(_cmd(e, 1, True, 10.0))
    e.poll(0.0)
    clock.t += 0.0049
    e.poll(0.0)
    assert e.enabled and not e.tripped          # 4.9 ms: still within 5 ms
    clock.t += 0.0002
    e.poll(0.0)
    assert e.tripped and not e.enabled and np.all(e.currents_ma == 0.0) and e.watchdog_trips == 1
    assert "watchdog: no command for 5.1 ms (limit 5 ms)" in e.events[-1][1]
    link.inbox.append(_cmd(e, 2, True, 10.0))   # enabling again is refused while latched
    e.poll(0.0)
    assert not e.enabled and _feedbacks(link)[-1].flags & Status.BRIDGE_WATCHDOG
    link.inbox.append(_cmd(e, 3, False, 0.0))   # the host acknowledges: re-armed
    e.poll(0.0)
    assert not e.tripped and not _feedbacks(link)[-1].flags & Status.BRIDGE_WATCHDOG
    link.inbox.append(_cmd(e, 4, True, -5.0))
    e.poll(0.0)
    assert e.enabled and e.currents_ma == pytest.approx(np.full(6, -5.0), abs=0.01)


def test_watchdog_idle_until_enabled_and_config_sets_its_time(emu) -> None:
    e, link, clock, _ = emu
    link.inbox.append(_cmd(e, 1, False, 10.0))
    e.poll(0.0)
    clock.t += 1.0
    e.poll(0.0)
    assert not e.tripped and np.all(e.currents_ma == 0.0)   # disabled: nothing to guard, nothing applied
    link.inbox.append(ConfigMessage(200, 1))                 # 20 ms
    e.poll(0.0)
    st = [f for f in link.out if isinstance(f, StatusReport)][-1]
    assert st.watchdog_ms_x10 == 200 and e.watchdog_s == pytest.approx(0.020)
    link.inbox.append(_cmd(e, 2, True, 1.0))
    e.poll(0.0)
    clock.t += 0.015
    e.poll(0.0)
    assert not e.tripped
    clock.t += 0.006
    e.poll(0.0)
    assert e.tripped
    link.inbox.append(ConfigMessage(200, 9))
    e.poll(0.0)
    assert "protocol version 9" in e.events[-1][1] and e.faulted and e._flags() & Status.BRIDGE_FAULT


def test_heartbeat_every_10_ms_and_estop_flag(emu) -> None:
    e, link, clock, _ = emu
    for _ in range(100):
        e.poll(0.0)
        clock.t += 0.001
    beats = [f for f in link.out if isinstance(f, StatusReport)]
    assert len(beats) == 10 and [b.counter for b in beats] == list(range(1, 11))
    e.estop = True
    link.inbox.append(_cmd(e, 7, False, 0.0))
    e.poll(0.0)
    assert _feedbacks(link)[-1].flags & FLAG_ESTOP and beats[-1].commands_received == 0


def test_serial_fault_manglers_produce_the_named_decoder_errors() -> None:
    link = SerialBridgeLink(-1)
    frame = sp.encode_message(Feedback(3, 1, [5] * 6, [7] * 6))
    for mangle, kind in ((link._wrong_length, "length"), (link._wrong_id, "id")):
        d = sp.Deframer()
        assert d.feed(mangle(frame)) == [] and d.errors[kind] == 1
    with pytest.raises(ValueError, match="unknown wire fault 'bogus'"):
        WireFault("bogus")
    with pytest.raises(ValueError, match="rate must be within"):
        WireFault("drop", rate=2.0)


def test_an_input_at_a_rail_raises_the_sensor_fault_flag(emu) -> None:
    e, link, clock, plant = emu
    link.inbox.append(_cmd(e, 1, False, 0.0))
    e.poll(0.0)
    assert not _feedbacks(link)[-1].flags & Status.SENSOR_FAULT
    plant.l[2] = 0.5                      # below the transducer's range: reads code 0 (as a dropped input does)
    link.inbox.append(_cmd(e, 2, False, 0.0))
    e.poll(0.0)
    fb = _feedbacks(link)[-1]
    assert fb.flags & Status.SENSOR_FAULT and fb.length_codes[2] == 0


class StallingLink(FakeLink):
    """A poll that returns ``stall_s`` later than it was asked to (this process not scheduled)."""

    stall_s = 0.0

    def _recv_raw(self, timeout_s: float) -> list:
        self.clock.t += timeout_s + self.stall_s
        return super()._recv_raw(timeout_s)


@pytest.mark.parametrize("discount", [True, False])
def test_own_stall_is_not_rig_time_but_a_silent_host_still_trips(discount: bool) -> None:
    clock = Clock()
    cfg = load_dict({"driver": {"hardware_watchdog_ms": 5.0}})
    link = StallingLink(clock)
    plant = LinearPlant()
    e = BridgeEmulator(cfg, link, plant, clock=clock, stall_discount=discount)
    host = Scaling.from_config(cfg)
    link.inbox.append(Command(1, True, [host.current_to_code(10.0)] * 6))
    e.poll(0.0)
    t_cmd = plant.t
    link.stall_s = 0.040                  # asked to wait 2 ms, came back after 42 ms
    t_poll = clock.t
    e.poll(0.002)
    assert e.stalls == 1 and e.stalled_s == pytest.approx(0.040) and e.max_stall_s == pytest.approx(0.040)
    # logged with its start (when the poll should have returned) on the emulator's clock, for tests
    # that line it up with a host's fault
    assert [(pytest.approx(t), pytest.approx(d)) for t, d in e.stall_log] == [(t_poll + 0.002, 0.040)]
    if not discount:                      # the plant ran the 42 ms at 10 mA and the watchdog counted them
        assert e.tripped and plant.t - t_cmd == pytest.approx(0.042)
        return
    assert not e.tripped and e.enabled    # only the 2 ms it was awake count, for the watchdog and the plant
    assert plant.t - t_cmd == pytest.approx(0.002)
    link.stall_s = 0.0
    e.poll(0.0029)                        # awake 4.9 ms since the command: within the 5 ms watchdog
    assert not e.tripped
    e.poll(0.0002)                        # 5.1 ms awake without a command: trips on time
    assert e.tripped and e.watchdog_trips == 1 and "no command for 5.1 ms" in e.events[-1][1]
    assert plant.t - t_cmd == pytest.approx(0.0051)


def test_the_plant_stands_still_until_the_hosts_first_command(emu) -> None:
    e, link, clock, plant = emu
    for _ in range(10):                   # a second of heartbeats with no host
        clock.t += 0.1
        e.poll(0.0)
    assert plant.t == 0.0 and any(isinstance(f, StatusReport) for f in link.out)
    link.inbox.append(_cmd(e, 1, False, 0.0))
    e.poll(0.0)
    clock.t += 0.04
    e.poll(0.0)
    assert plant.t == pytest.approx(0.04)   # from the first command on, real time


class _BiasedPlant(LinearPlant):
    """Zero flow at its valves' null bias, not at 0 mA (as HydraulicPlant: ``truth.valve_null_bias_ma``)."""

    BIAS_MA = np.array([0.8, -0.8, 0.5, -0.5, 0.3, -0.3])

    def __init__(self, config=None) -> None:
        super().__init__(config)
        import types

        self.truth = types.SimpleNamespace(valve_null_bias_ma=self.BIAS_MA.copy())

    def step(self, currents_ma, dt_s: float) -> None:
        super().step(np.asarray(currents_ma) - self.BIAS_MA, dt_s)


def test_disabled_valves_hold_the_rig_whatever_their_null_bias() -> None:
    """With the amplifiers disabled the rig's blocking manifold holds it: the plant gets its true
    null (zero flow), as the in-process simulated driver gives it, not 0 mA (which would drive a
    biased valve's leg at K·bias, 0.8 mm/s here, off the settled position the executive waits for)."""
    e, link, clock, plant = _emulator(_BiasedPlant())
    for k in range(1, 1001):                 # 1 s of disabled commands at 0 mA
        link.inbox.append(_cmd(e, k, False, 0.0))
        e.poll(0.0)
        clock.t += 0.001
    assert plant.t == pytest.approx(0.999)
    assert np.max(np.abs(plant.l - 1.8)) < 1e-9, plant.l - 1.8
