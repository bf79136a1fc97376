"""Time for the loop: absolute-deadline period timer with hybrid sleep, latency histograms, and the
real-time setup of the loop thread (SCHED_FIFO, mlockall, affinity, timer slack, gc, PM QoS).

Only the executive knows time; everything here takes its clock as an argument for tests.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numba import njit

__all__ = ["Histogram", "hist_add", "PeriodTimer", "RtSetup", "setup_realtime", "setup_realtime_for",
           "restore_realtime", "realtime_section", "setup_helper_threads"]


@njit(cache=True)
def hist_add(bins: np.ndarray, stats: np.ndarray, value_us: float) -> None:
    """Add one sample (µs) to a histogram's ``bins`` and ``stats`` = [count, max, total] in place."""
    if not value_us > 0.0:  # negative (clock step) or NaN
        value_us = 0.0
    last = bins.shape[0] - 1
    i = int(value_us) if value_us < last else last
    bins[i] += 1
    stats[0] += 1.0
    stats[2] += value_us
    if value_us > stats[1]:
        stats[1] = value_us


class Histogram:
    """Fixed 1 µs bins up to ``max_us`` (larger values go to the last bin; the true max is kept).

    ``add`` does one integer index, no allocation; the loop's compiled record kernel calls
    :func:`hist_add` on ``bins`` and ``stats`` directly. Percentiles are bin upper edges: exact to 1 µs.
    """

    def __init__(self, max_us: int = 20000, bins: np.ndarray | None = None, stats: np.ndarray | None = None) -> None:
        """``bins`` ((max_us + 1,) int64) and ``stats`` ((3,) float) may be views the caller owns."""
        self.bins = np.zeros(max_us + 1, dtype=np.int64) if bins is None else bins
        self.stats = np.zeros(3) if stats is None else stats  # count, max, total
        if self.bins.shape != (max_us + 1,) or self.stats.shape != (3,):
            raise ValueError(f"Histogram: bins must have {max_us + 1} entries and stats 3")
        self.max_us = max_us

    @property
    def count(self) -> int:
        return int(self.stats[0])

    @property
    def max(self) -> float:
        return float(self.stats[1])

    @property
    def total(self) -> float:
        return float(self.stats[2])

    def add(self, value_us: float) -> None:
        hist_add(self.bins, self.stats, value_us)

    def reset(self) -> None:
        self.bins[:] = 0
        self.stats[:] = 0.0

    def percentile(self, q: float) -> float:
        """The q-th percentile (0..100) in µs: the upper edge of the bin holding it (0 if empty)."""
        if self.count == 0:
            return 0.0
        rank = q / 100.0 * self.count
        cum = np.cumsum(self.bins)
        i = int(np.searchsorted(cum, max(rank, 1.0) - 1e-9))
        if i >= self.max_us:
            return self.max
        return float(min(i + 1, self.max))

    def summary(self) -> dict[str, float]:
        """``{"p50", "p99", "p99.9", "max", "mean", "count"}`` in µs (count: samples)."""
        return {"p50": self.percentile(50), "p99": self.percentile(99), "p99.9": self.percentile(99.9),
                "max": round(self.max, 3), "mean": round(self.total / self.count, 3) if self.count else 0.0,
                "count": self.count}


class PeriodTimer:
    """Deadlines at ``t0 + k·period``: ``next += period``; an overrun skips the missed periods.

    ``wait()`` sleeps until ``spin_margin_s`` before the deadline, then spins on the clock (margin 0:
    pure sleep) and returns the wake lateness in s. ``catch_up(now)`` skips the deadlines a late wake
    passed; ``advance(now)`` moves to the next deadline after a cycle and returns how many periods were
    skipped (0 on time); skipped periods are never run.
    """

    def __init__(self, period_s: float, spin_margin_s: float = 0.0,
                 clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.period_s = float(period_s)
        self.spin_margin_s = float(spin_margin_s)
        self.clock = clock
        self.sleep = sleep
        self.next_s = 0.0
        self.overruns = 0
        self.skipped = 0

    def start(self, now: float | None = None) -> None:
        self.next_s = (self.clock() if now is None else now) + self.period_s

    def wait(self) -> float:
        clock = self.clock
        deadline = self.next_s
        remaining = deadline - clock()
        if remaining > self.spin_margin_s:
            self.sleep(remaining - self.spin_margin_s)
        if self.spin_margin_s > 0.0:
            now = clock()
            while now < deadline:
                now = clock()
        else:
            now = clock()
        return now - deadline

    def catch_up(self, now: float) -> int:
        """After ``wait()`` returned at ``now``: when a whole period or more late (the process was not
        scheduled), move to the newest deadline already passed, so that the cycle about to run is
        stamped within a period of the time it runs at, not with the deadline it missed (the rig has
        moved on meanwhile: a reference sampled that far behind its measurement is a spurious error,
        1.6 mm after an 8.7 ms freeze on the embedded rig). Returns the periods skipped (0: none);
        they are never run."""
        if now < self.next_s + self.period_s:
            return 0
        missed = int((now - self.next_s) // self.period_s)
        self.next_s += missed * self.period_s
        self.overruns += 1
        self.skipped += missed
        return missed

    def advance(self, now: float) -> int:
        self.next_s += self.period_s
        if now < self.next_s:
            return 0
        missed = int((now - self.next_s) // self.period_s) + 1
        self.next_s += missed * self.period_s
        self.overruns += 1
        self.skipped += missed
        return missed


@dataclass
class RtSetup:
    """What the real-time setup achieved; ``warnings`` go to the log and the status."""

    warnings: list[str] = field(default_factory=list)
    applied: list[str] = field(default_factory=list)
    gc_was_enabled: bool = True
    switch_interval_s: float = 0.005
    qos_fd: int | None = None  # the open PM QoS request (/dev/cpu_dma_latency); closing it ends the request
    helpers: list[tuple[Any, ...]] = field(default_factory=list)  # (tid, policy, param, CPUs) to restore
    # the calling (loop) thread's policy, param and CPUs before the setup: restored when the loop stops,
    # so that a loop run on a thread that goes on (rtctl calibrate in-process, a test) leaves it as it was
    thread_before: tuple[Any, ...] | None = None


_PR_SET_TIMERSLACK = 29
_MCL_CURRENT, _MCL_FUTURE = 1, 2
CPU_DMA_LATENCY_PATH = "/dev/cpu_dma_latency"


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or "libc.so.6", use_errno=True)
    except OSError:
        return None


def request_cpu_latency(latency_us: int, res: RtSetup, path: str | None = None) -> None:
    """Hold a PM QoS request for at most ``latency_us`` µs of CPU wake-up latency (``res.qos_fd``).

    The kernel keeps the request while the file stays open: the idle governor then uses no idle
    state that takes longer to leave (0: none but polling, as cyclictest does by default). Without
    it an idle CPU between two cycles halts (on a VM, the vCPU exits to the host), and each cycle
    starts late and runs on cold caches at a low clock: measured here, a fixed compiled workload
    took 1.8× (arithmetic) to 4.7× (L2-resident memory) longer after a 0.9 ms sleep than back to
    back, and 1.1× with this request held.
    """
    path = path or CPU_DMA_LATENCY_PATH
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        res.warnings.append(f"PM QoS request of {latency_us} µs CPU latency refused ({path}: {exc.strerror}); "
                            "idle states stay allowed and each cycle wakes slower and on cold caches "
                            "(deploy/99-rtctl.rules gives the service's group write access)")
        return
    try:
        os.write(fd, int(latency_us).to_bytes(4, sys.byteorder, signed=True))
    except OSError as exc:
        os.close(fd)
        res.warnings.append(f"PM QoS request of {latency_us} µs CPU latency failed ({path}: {exc.strerror})")
        return
    res.qos_fd = fd
    res.applied.append(f"CPU latency {latency_us} µs (PM QoS)")


def setup_realtime(priority: int, cpus: tuple[int, ...] | None, lock_memory: bool, freeze_gc: bool,
                   timer_slack_ns: int, switch_interval_s: float, cpu_latency_us: int | None = None,
                   qos_path: str | None = None) -> RtSetup:
    """Apply the real-time settings to the calling thread; each failure is a warning, never a raise.

    ``cpu_latency_us`` None leaves the CPU idle states alone; else see :func:`request_cpu_latency`.
    """
    res = RtSetup(gc_was_enabled=gc.isenabled(), switch_interval_s=sys.getswitchinterval())
    with contextlib.suppress(OSError, AttributeError):
        res.thread_before = (os.sched_getscheduler(0), os.sched_getparam(0), os.sched_getaffinity(0))
    libc = _libc()
    if cpu_latency_us is not None:
        request_cpu_latency(cpu_latency_us, res, qos_path)
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            res.applied.append(f"SCHED_FIFO priority {priority}")
        except (OSError, AttributeError) as exc:
            res.warnings.append(f"SCHED_FIFO priority {priority} refused ({exc}); the loop runs with normal "
                                "scheduling and its timing will suffer (needs CAP_SYS_NICE/LimitRTPRIO; "
                                "kernels with RT group scheduling refuse it inside a systemd service)")
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
            res.applied.append(f"CPU affinity {sorted(cpus)}")
        except (OSError, ValueError) as exc:
            res.warnings.append(f"CPU affinity {sorted(cpus)} refused ({exc})")
    if lock_memory:
        if libc is None:
            res.warnings.append("mlockall unavailable: no libc")
        elif libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            res.warnings.append(f"mlockall failed ({os.strerror(err)}); page faults may stall the loop "
                                "(needs CAP_IPC_LOCK/LimitMEMLOCK)")
        else:
            res.applied.append("mlockall")
    if timer_slack_ns > 0:
        if libc is None or libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(timer_slack_ns), 0, 0, 0) != 0:
            err = ctypes.get_errno() if libc is not None else 0
            res.warnings.append(f"PR_SET_TIMERSLACK {timer_slack_ns} ns failed ({os.strerror(err)})")
        else:
            res.applied.append(f"timer slack {timer_slack_ns} ns")
    if freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
        res.applied.append("gc frozen and disabled")
    sys.setswitchinterval(switch_interval_s)
    return res


@contextlib.contextmanager
def realtime_section(priority: int, cpus: tuple[int, ...] | None) -> Iterator[list[str]]:
    """SCHED_FIFO ``priority`` (0: leave) and CPU affinity ``cpus`` (None: leave) for the calling
    thread inside the block, as the loop will have them, and the previous ones restored after it:
    for start-up work whose timing must be the loop's (a driver's link probe). Never raises for
    what is refused; the yielded list says what was."""
    refused: list[str] = []
    policy, param, mask = os.sched_getscheduler(0), os.sched_getparam(0), os.sched_getaffinity(0)
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as exc:
            refused.append(f"SCHED_FIFO priority {priority} ({exc})")
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
        except (OSError, ValueError) as exc:
            refused.append(f"CPU affinity {sorted(cpus)} ({exc})")
    try:
        yield refused
    finally:
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, mask)
            os.sched_setscheduler(0, policy, param)


def setup_helper_threads(res: RtSetup, priority: int, cpus: tuple[int, ...] | None) -> None:
    """SCHED_FIFO ``priority`` (below the loop's) and the loop's ``cpus`` for every other thread of
    this process now alive (the telemetry writer, service threads). The loop waits for the GIL
    after each sleep; a helper holding it that other processes can preempt makes that wait as long
    as they run (measured on the shared 2-core machine: the loop woke 22 ms late while a watcher at
    a higher priority on its CPU saw that CPU stall at most 3.9 ms). At a real-time priority on the
    loop's CPU a helper runs whenever the loop waits, and gives the GIL back within a switch
    interval. Each failure is a warning; :func:`restore_realtime` puts them back."""
    import threading

    me = threading.get_native_id()
    for th in threading.enumerate():
        tid = th.native_id
        if tid is None or tid == me or not th.is_alive():
            continue
        try:
            before = os.sched_getscheduler(tid), os.sched_getparam(tid), os.sched_getaffinity(tid)
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            if cpus:
                os.sched_setaffinity(tid, set(cpus))
        except (OSError, ValueError) as exc:
            res.warnings.append(f"thread {th.name}: SCHED_FIFO {priority} refused ({exc})")
            continue
        res.helpers.append((tid, *before))
        res.applied.append(f"thread {th.name} SCHED_FIFO {priority}")


def restore_helper_threads(res: RtSetup) -> None:
    """Give the threads :func:`setup_helper_threads` changed their policy and CPUs back."""
    for tid, policy, param, mask in res.helpers:
        with contextlib.suppress(OSError, ValueError):   # the thread may have ended
            os.sched_setaffinity(tid, mask)
            os.sched_setscheduler(tid, policy, param)
    res.helpers.clear()


def setup_realtime_for(executive_config: Any) -> RtSetup:
    """:func:`setup_realtime` with the settings of ``config.executive``."""
    ex = executive_config
    res = setup_realtime(ex.rt_priority, ex.cpu_affinity, ex.lock_memory, ex.freeze_gc, ex.timer_slack_ns,
                         ex.switch_interval_s, ex.cpu_latency_us)
    if ex.helper_rt_priority > 0:
        setup_helper_threads(res, ex.helper_rt_priority, ex.cpu_affinity)
    return res


def restore_realtime(res: RtSetup) -> None:
    """Undo the setup when the loop stops: what affects the whole process (gc, switch interval, PM
    QoS), the helper threads, and the calling thread's own policy and CPUs (call it on that thread)."""
    sys.setswitchinterval(res.switch_interval_s)
    if res.thread_before is not None:
        policy, param, mask = res.thread_before
        res.thread_before = None
        with contextlib.suppress(OSError, ValueError):
            os.sched_setaffinity(0, mask)
            os.sched_setscheduler(0, policy, param)
    restore_helper_threads(res)
    if res.qos_fd is not None:
        fd, res.qos_fd = res.qos_fd, None
        os.close(fd)
    if "gc frozen and disabled" in res.applied:
        gc.unfreeze()
        if res.gc_was_enabled:
            gc.enable()
