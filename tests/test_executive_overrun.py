"""The real-time loop's overrun logic, on a virtual clock: absolute deadlines, a late cycle counted
once with its missed periods skipped (never run in a burst), the consecutive count reset by an
on-time cycle, and the fault at exactly ``executive.overrun_fault_count`` consecutive overruns."""

from __future__ import annotations

import math

import numpy as np

from rtctl.executive.states import Fault, State
from sim_backend.driver import SimDriver
from tests.executive_rig import Rig

QUIET_RT = {"executive": {"rt_priority": 0, "lock_memory": False, "freeze_gc": False, "timer_slack_ns": 0,
                          "cpu_latency_us": None,
                          "spin_margin_s": 0.0, "overrun_fault_count": 5}}


class _VirtualClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += max(s, 0.0)


class _StallingDriver(SimDriver):
    """Each read costs 20 µs of virtual time, read number n additionally ``stalls[n]`` seconds."""

    def __init__(self, *a, vclock: _VirtualClock, stalls: dict[int, float], **kw) -> None:
        super().__init__(*a, **kw)
        self.vclock, self.stalls, self.reads = vclock, stalls, 0

    def _do_read(self, out, timeout_s):
        self.reads += 1
        self.vclock.t += 20e-6 + self.stalls.get(self.reads, 0.0)
        return super()._do_read(out, timeout_s)


def _rig(tmp_path, stalls: dict[int, float]) -> tuple[Rig, _VirtualClock]:
    rig = Rig(tmp_path, QUIET_RT)
    vc = _VirtualClock()
    drv = _StallingDriver(rig.cfg, rig.plant, vclock=vc, stalls=stalls)
    rig.ex.driver = rig.driver = drv
    drv.open(), drv.configure(), drv.activate()
    rig.ex.clock, rig.ex.sleep = vc, vc.sleep
    return rig, vc


def _cycle_times(rig: Rig) -> np.ndarray:
    return rig.ex.ring.last(rig.ex.cycle)[:, 0]


def test_one_long_stall_is_one_overrun_and_its_periods_are_skipped(tmp_path) -> None:
    rig, vc = _rig(tmp_path, {100: 0.0505})
    try:
        rig.ex.run(duration_s=0.3)
        ex = rig.ex
        assert ex.overruns == 1 and ex.max_consecutive_overruns == 1 and ex.state is not State.FAULT
        t = _cycle_times(rig)
        gaps = np.round(np.diff(t) / ex.period_s).astype(int)
        assert np.all(np.abs(np.diff(t) - gaps * ex.period_s) < 1e-9)  # every cycle on a deadline
        assert sorted(set(gaps.tolist())) == [1, 1 + ex.skipped_periods]   # one gap, never a burst
        assert ex.skipped_periods == 50    # ended 50.5 ms after its deadline: the 50 deadlines it passed are not run
        assert ex.cycle + ex.skipped_periods == int(round((t[-1] - t[0]) / ex.period_s)) + 1
        assert ex.lateness.max == 0.0       # the next wake was on time
    finally:
        rig.close()


def test_consecutive_overruns_fault_at_the_configured_count_only(tmp_path) -> None:
    slow = 3e-3  # longer than a period: the cycle ends past the next deadline
    stalls = {n: slow for n in range(100, 104)}        # four in a row: below the count of five
    stalls.update({n: slow for n in range(150, 155)})  # five in a row
    rig, vc = _rig(tmp_path, stalls)
    try:
        rig.ex.run(duration_s=0.5, until=lambda ex: ex.state is State.FAULT)
        ex = rig.ex
        assert ex.fault is Fault.OVERRUN and "5 consecutive overruns" in ex.fault_cause
        assert ex.overruns == 9 and ex.max_consecutive_overruns == 5
        assert ex.compute_overruns == 9  # the stalls are inside the cycle (the read), not the wake-up
        assert ex.cycle == 154  # tripped in the run loop right after the fifth (the 154th cycle)
        rig.ex.writer.flush()
        assert list(rig.bb_dir.glob("*-overrun.parquet"))
    finally:
        rig.close()


class _FreezingClock(_VirtualClock):
    """Sleeps ``freeze_s`` longer than asked on sleeps number ``first`` .. ``first + count - 1``:
    the whole process is not scheduled (a VM host freeze), the cycle's own compute is on time."""

    def __init__(self, first: int, count: int, freeze_s: float) -> None:
        super().__init__()
        self.n, self.first, self.count, self.freeze_s = 0, first, count, freeze_s

    def sleep(self, s: float) -> None:
        self.n += 1
        super().sleep(s + (self.freeze_s if self.first <= self.n < self.first + self.count else 0.0))


def _frozen_run(tmp_path, pauses_with_process: bool):
    rig = Rig(tmp_path, QUIET_RT)
    vc = _FreezingClock(first=100, count=8, freeze_s=3e-3)   # eight late wake-ups in a row
    drv = _StallingDriver(rig.cfg, rig.plant, vclock=vc, stalls={})
    if not pauses_with_process:
        drv.rig_max_step_s = math.inf   # a rig on its own clock (a bridge)
    rig.ex.driver = rig.driver = drv
    drv.open(), drv.configure(), drv.activate()
    rig.ex.clock, rig.ex.sleep = vc, vc.sleep
    return rig


def test_late_wakeups_fault_a_rig_that_runs_on_without_the_process(tmp_path) -> None:
    rig = _frozen_run(tmp_path, pauses_with_process=False)
    try:
        rig.ex.run(duration_s=0.3, until=lambda ex: ex.state is State.FAULT)
        assert rig.ex.fault is Fault.OVERRUN and rig.ex.compute_overruns == 0
    finally:
        rig.close()


def test_late_wakeups_are_counted_but_do_not_fault_the_in_process_simulated_rig(tmp_path) -> None:
    rig = _frozen_run(tmp_path, pauses_with_process=True)
    try:
        rig.ex.run(duration_s=0.3, until=lambda ex: ex.state is State.FAULT)
        ex = rig.ex
        assert ex.state is not State.FAULT and ex.overruns >= 8 and ex.compute_overruns == 0
        assert ex.max_consecutive_overruns == 0
    finally:
        rig.close()


class _ClockAtRead(_StallingDriver):
    """Keeps (clock at each read, the loop time of the cycle reading)."""

    def __init__(self, *a, ex_ref: list, **kw) -> None:
        super().__init__(*a, **kw)
        self.ex_ref, self.seen = ex_ref, []

    def _do_read(self, out, timeout_s):
        self.seen.append((self.vclock.t, self.ex_ref[0]._t_loop_s))
        return super()._do_read(out, timeout_s)


def test_a_wake_later_than_a_period_runs_the_newest_deadline_passed(tmp_path) -> None:
    """A freeze of 8.7 ms before a wake (measured on the embedded rig in real time): the cycle
    that wakes is stamped with the newest deadline it passed, not the one it missed, so its
    reference and its measurement are of the same time (with the missed one the reference was 8.7 ms
    behind the rig: 1.6 mm of spurious error and a command from it). Counted as one overrun with
    its eight periods skipped."""
    rig = Rig(tmp_path, QUIET_RT)
    vc = _FreezingClock(first=100, count=1, freeze_s=8.7e-3)
    drv = _ClockAtRead(rig.cfg, rig.plant, vclock=vc, stalls={}, ex_ref=[rig.ex])
    rig.ex.driver = rig.driver = drv
    drv.open(), drv.configure(), drv.activate()
    rig.ex.clock, rig.ex.sleep = vc, vc.sleep
    try:
        rig.ex.run(duration_s=0.2)
        ex = rig.ex
        offset = np.array([c - t for c, t in drv.seen])   # clock minus the cycle's own time
        assert offset.max() - offset.min() < ex.period_s, offset.max() - offset.min()
        assert ex.overruns == 1 and ex.skipped_periods == 8
        assert ex.lateness.max >= 8.7e3 - 1.0   # the wake's lateness is still the one measured (µs)
        t = _cycle_times(rig)
        gaps = np.round(np.diff(t) / ex.period_s).astype(int)
        assert sorted(set(gaps.tolist())) == [1, 9] and np.all(np.abs(np.diff(t) - gaps * ex.period_s) < 1e-9)
    finally:
        rig.close()
