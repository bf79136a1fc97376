"""The first cycle after a stall of the loop judges no following error on its frame (it answers
the command sent before the stall: the legs as they were then, against a reference of now); the
next frame is judged as usual. Over a bridge, whose rig runs on while the loop is frozen, a
following error on that first frame hid the cause: the bridge-watchdog case (the daemon stopped
for 0.6 s) latched FOLLOWING_ERROR, 12 mm, one cycle before the frame that said BRIDGE."""

from __future__ import annotations

import math

from executive_rig import Rig, Sine
from rtctl.executive.states import Fault, State


def test_a_stall_defers_the_following_error_to_the_next_frame(tmp_path) -> None:
    rig = Rig(tmp_path, source=Sine())
    try:
        rig.engage()
        rig.run(1.0)
        ex = rig.ex
        # a rig on its own clock (a bridge): the loop's stall is not rig time the executive may skip
        rig.driver.rig_max_step_s = math.inf
        dt = rig.cfg.executive.period_s
        gap_s = 0.3
        assert gap_s > ex.supervisor.gap_explains_s
        rig.k += int(round(gap_s / dt))       # the loop wakes 0.3 s late; this rig did not move meanwhile
        ex.step(rig.k * dt)
        rig.k += 1
        assert ex.state is State.ENGAGED, ex.supervisor.fault_log
        ex.step(rig.k * dt)                    # the next frame: the same error, now judged
        assert ex.state is State.FAULT and ex.fault is Fault.FOLLOWING_ERROR, ex.supervisor.fault_log
        err_mm = float(ex.supervisor.fault_cause.split()[2])
        assert err_mm > 1e3 * rig.cfg.safety.following_error_max_m
    finally:
        rig.close()
