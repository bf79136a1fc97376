"""The bridge driver's link timing on a virtual clock: the start-up probe of the round trip, the
read budget checked against it, and polls that stay a period ahead of the reads (IDLE, POWER_UP)."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.bridge import BridgeDriver
from drivers.messages import PROTOCOL_VERSION, Command, ConfigMessage, Feedback, StatusReport
from rtctl import config
from rtctl.driver import DriverInitError

PERIOD_S = 1e-3


class FakeLink(BridgeDriver):
    """A bridge on a virtual clock: a command is answered ``rtt(n)`` s after it was sent (n: its
    count); the config message is confirmed at once. ``pass_time`` is the loop's share of a period."""

    transport = "fake"

    def __init__(self, cfg, rtt) -> None:
        self.now = 0.0
        super().__init__(cfg, clock=lambda: self.now)
        self._rtt = rtt
        self._flight: list[tuple[float, Feedback]] = []
        self.sent = 0

    def _link_open(self) -> None:
        pass

    def _link_close(self) -> None:
        pass

    def _link_send(self, msg) -> None:
        if isinstance(msg, ConfigMessage):
            self.bridge_status = StatusReport(watchdog_ms_x10=msg.watchdog_ms_x10, version=PROTOCOL_VERSION)
            self._on_status(self.bridge_status)
            return
        assert isinstance(msg, Command)
        self.sent += 1
        self._flight.append((self.now + self._rtt(self.sent), Feedback(seq=msg.seq, length_codes=[30000] * 6,
                                                                         pressure_codes=[30000] * 6)))
        self._flight.sort(key=lambda x: x[0])

    def _link_poll(self, timeout_s: float):
        t_end = self.now + timeout_s
        if self._flight and self._flight[0][0] <= t_end:
            self.now = max(self.now, self._flight[0][0])
            return self._flight.pop(0)[1]
        self.now = t_end
        return None

    def _pause(self, dt_s: float) -> None:
        self.now += max(dt_s, 0.0)

    def pass_time(self, dt_s: float) -> None:
        self.now += dt_s


def _cfg(**driver):
    return config.load_dict({"driver": {"backend": "can", "error_limit": 1000, **driver}})


def _started(cfg, rtt) -> FakeLink:
    d = FakeLink(cfg, rtt)
    d.open()
    d.configure()
    d.activate()
    return d


def _idle_reads(d: FakeLink, n: int) -> int:
    """``n`` reads a period apart, no writes (POWER_UP, IDLE); returns how many were not fresh."""
    stale = 0
    for _ in range(n):
        t0 = d.now
        stale += not d.read().fresh
        d.pass_time(max(0.0, t0 + PERIOD_S - d.now))
    return stale


def test_probe_measures_the_round_trip_and_keeps_a_budget_it_meets() -> None:
    d = _started(_cfg(read_budget_ms=0.8, link_probe_exchanges=100), lambda n: 300e-6 + 1e-6 * (n % 50))
    link = d.link
    assert link["exchanges"] == 100 and d.sent == 1 + 10 + 100 + 1    # configure, warm-up, probe, activate
    # the probe's samples (after 10 warm-up exchanges, the 12th to the 111th command): 300 + n % 50 µs
    samples = 300.0 + np.arange(12, 112) % 50
    assert link["rtt_p50_us"] == pytest.approx(np.percentile(samples, 50), abs=0.2)
    assert link["rtt_p99_us"] == pytest.approx(np.percentile(samples, 99), abs=0.2)
    assert link["rtt_max_us"] == pytest.approx(349.0, abs=0.2)
    assert d.read_budget_s == pytest.approx(0.8e-3) and link["read_budget_ms"] == 0.8 and not d.warnings


def test_a_budget_the_link_cannot_meet_is_refused_naming_the_key() -> None:
    with pytest.raises(DriverInitError, match=r"driver\.read_budget_ms: 0\.5 ms is below what the link needs: the "
                       r"fake link's measured round trip is p50 600 µs, p99 600 µs"):
        _started(_cfg(read_budget_ms=0.5, read_budget_policy="refuse"), lambda n: 600e-6)


def test_a_budget_the_link_cannot_meet_is_raised_with_a_warning() -> None:
    d = _started(_cfg(read_budget_ms=0.5, read_budget_policy="raise"), lambda n: 600e-6)
    assert d.read_budget_s == pytest.approx(0.75e-3)           # 1.25 x the p99 round trip
    assert d.link["read_budget_ms"] == 0.75 and d.link["configured_budget_ms"] == 0.5
    assert d.warnings == ["driver.read_budget_ms raised from 0.5 to 0.75 ms (driver.read_budget_policy: raise; at "
                          "most 90 % of the period): the fake link's measured round trip is p50 600 µs, p99 600 µs, "
                          "max 600 µs over 200 exchanges"]
    assert d.stats()["read_budget_ms"] == 0.75
    # never above 90 % of the period, and then the warning says how many answers took longer
    d = _started(_cfg(read_budget_ms=0.5), lambda n: 950e-6)
    assert d.read_budget_s == pytest.approx(0.9e-3) and "100.0 % of the probe's answers took longer" in d.warnings[0]


def test_no_probe_when_it_is_off() -> None:
    d = _started(_cfg(read_budget_ms=0.5, link_probe_exchanges=0), lambda n: 600e-6)
    assert d.link == {} and d.read_budget_s == pytest.approx(0.5e-3) and d.sent == 2


def test_polls_stay_a_period_ahead_after_a_read_out_of_budget() -> None:
    """A link whose round trip (0.7 ms) is above the read budget (0.5 ms) but below a period: only
    the first read, which sends its own poll, is out of budget; every later poll goes out a period
    before its read, also after that first read gave up (a poll sent only at the next read would
    leave every answer late for ever: the POWER_UP fault of issue 15)."""
    d = _started(_cfg(read_budget_ms=0.5, link_probe_exchanges=0), lambda n: 700e-6)
    stale = _idle_reads(d, 500)
    assert stale == 1, stale
    assert d.health.late_frames == 2 and d.health.good_frames == 499   # the first read, and its answer arriving
    # a single slow answer (a stall of the bridge, 3 ms) costs a few reads, then the chain is back
    slow = d.sent + 1
    d._rtt = lambda n: 3e-3 if n == slow else 700e-6
    assert _idle_reads(d, 500) <= 4
