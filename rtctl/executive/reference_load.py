"""A fixed compiled workload timed on the loop's own schedule: the compute baseline of a machine.

cyclictest tells how late this machine wakes a real-time thread; it does not tell how much slower
the same code runs once woken (a halted CPU's cold caches and low clock, a VM host taking the
core). This does: the same work, the same inputs every time, timed back to back (``hot``) and once
per period on absolute deadlines under the loop's real-time setup (``scheduled``). Their ratio is
what the machine adds to any cycle's compute, so the executive's control compute can be read
against it, as its lateness is read against cyclictest's. Used by ``rtctl bench loop``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from rtctl.model import kernels as mk

from .timing import Histogram, PeriodTimer, restore_realtime, setup_realtime_for

__all__ = ["reference_workload", "ReferenceLoad"]


@njit(cache=True)
def reference_workload(params, A, B, lengths, guess, pose, vel, acc, forces, fkp, work, repeats):
    """``repeats`` × (FK from ``guess``, then inverse dynamics at that pose): the model work of a
    control cycle, on fixed inputs, so that every call does exactly the same work. Returns a
    checksum (so that nothing is optimised away)."""
    total = 0.0
    for _ in range(repeats):
        mk.fk_into(A, B, lengths, guess, fkp[0], fkp[1], fkp[2], int(fkp[3]), fkp[4], pose, work)
        mk.inverse_dynamics_into(params, A, B, pose, vel, acc, forces, work)
        total += forces[0]
    return total


class ReferenceLoad:
    """The fixed workload on a platform: FK of a pose 5 cm / 3° from the neutral one, cold from
    neutral (3 Newton iterations), and the inverse dynamics there; ``repeats`` of them a call."""

    def __init__(self, config: Any, platform: Any, repeats: int = 5) -> None:
        self.params = mk.dynamics_params(config)
        self.A, self.B = platform.A.copy(), platform.B.copy()
        neutral = np.array(config.executive.neutral_pose_m_rad, dtype=float)
        target = neutral + np.array([0.05, -0.03, 0.04, np.radians(3.0), np.radians(-2.0), np.radians(1.5)])
        self.lengths = platform.inverse_kinematics(target)
        self.guess = neutral
        self.pose = np.zeros(6)
        self.vel = np.array([0.1, 0.0, 0.05, 0.0, 0.1, 0.0])
        self.acc = np.array([0.5, 0.0, 1.0, 0.0, 0.5, 0.0])
        self.forces = np.zeros(6)
        g = config.geometry
        self.fkp = np.array([g.length_min_m, g.length_max_m, config.fk.tolerance_m, config.fk.max_iterations,
                             config.fk.max_condition_number], dtype=float)
        self.work = mk.new_work()
        self.repeats = int(repeats)
        self.checksum = self.run_once()  # compiles or loads the cache

    def run_once(self) -> float:
        return reference_workload(self.params, self.A, self.B, self.lengths, self.guess, self.pose, self.vel,
                                  self.acc, self.forces, self.fkp, self.work, self.repeats)

    def hot(self, n: int, clock: Callable[[], float] = time.perf_counter) -> Histogram:
        """``n`` calls back to back: what the work costs on a warm CPU (µs per call)."""
        h = Histogram(20000)
        run = self.run_once
        for _ in range(n):
            t0 = clock()
            run()
            h.add((clock() - t0) * 1e6)
        return h

    def scheduled(self, executive_config: Any, duration_s: float,
                  clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep
                  ) -> tuple[Histogram, list[str]]:
        """One call per period for ``duration_s``, on the executive's timer and real-time setup
        (``executive_config``: ``config.executive``). Returns (µs per call, the setup's warnings)."""
        ex = executive_config
        rt = setup_realtime_for(ex)
        h = Histogram(20000)
        run = self.run_once
        try:
            timer = PeriodTimer(ex.period_s, ex.spin_margin_s, clock=clock, sleep=sleep)
            t_end = clock() + duration_s
            timer.start()
            while True:
                timer.wait()
                t0 = clock()
                run()
                t1 = clock()
                h.add((t1 - t0) * 1e6)
                timer.advance(t1)
                if t1 >= t_end:
                    break
        finally:
            restore_realtime(rt)
        return h, rt.warnings
