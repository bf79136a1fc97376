"""Running the executive through one mode to its end (calibration, jog): the script engages, the
mode's source runs, the script parks; a fault ends it after the supervisor's settle.

Used by the commands that run a single mode and then stop (``rtctl calibrate``, ``rtctl jog``);
``rtctl run`` and ``rtctl serve`` run the loop themselves.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["run_to_end"]


def run_to_end(ex: Any, *, realtime: bool, bound_s: float, each_cycle: Callable[[Any], None] | None = None,
               every_second: Callable[[], None] | None = None) -> None:
    """Start ``ex`` and run it until its script has finished and no fault settle still drives the
    valves, or ``bound_s`` of loop time. ``realtime``: :meth:`Executive.run` on its clock (a rig
    that runs on its own: a bridge); else stepped in virtual time, one period per step (the
    in-process simulated rig advances one period per read). ``each_cycle(ex)`` runs after every
    cycle on the loop thread (keep it cheap: no I/O, no allocation); ``every_second()`` once a
    second of loop time, in virtual time only (in real time, report from a thread of your own).
    The caller shuts the executive down.
    """
    def over(e: Any) -> bool:
        if each_cycle is not None:
            each_cycle(e)
        return e.script.finished and e.settle_finished

    ex.start()
    if realtime:
        ex.run(duration_s=bound_s, until=over)
        return
    dt, k = ex.period_s, 0
    per_second = max(1, int(round(1.0 / dt)))
    while k * dt < bound_s:
        ex.step(k * dt)
        k += 1
        if over(ex):
            return
        if every_second is not None and k % per_second == 0:
            every_second()
