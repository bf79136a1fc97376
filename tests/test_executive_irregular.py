"""The executive on a loop that overruns and on a link with late frames, in virtual time.

A shared host skips periods now and then (a slow read, a VM stall) and a bridge's answer is late
now and then: the cycle then runs 2 or 3 ms after the last one, or on the last frame again. The
rig runs on in real time meanwhile. What the control must not do is turn that irregular timing
into valve chatter: the currents must stay as smooth as on a regular loop, the following error as
small, and nothing may fault. Found over the emulated serial bridge under load: the reference
stepped one period per cycle whatever the time (the motion generator two), the controller
differentiated a repeated frame as zero speed, and the currents swung ±40 mA.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_backend.driver import SimDriver
from tests.executive_rig import Rig, Sine

QUIET_RT = {"executive": {"rt_priority": 0, "lock_memory": False, "freeze_gc": False, "timer_slack_ns": 0,
                          "cpu_latency_us": None, "overrun_fault_count": 50},
            "safety": {"stale_frames_max": 20}, "driver": {"error_limit": 1000}}   # late frames are the point here


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _session(tmp_path, irregular: bool, late_fraction: float = 0.0, seconds: float = 3.0) -> tuple[np.ndarray, np.ndarray, Rig]:
    """Engage, then a 0.5 Hz surge-and-roll sine for ``seconds``; the currents (n, 6) and the
    following errors of the ENGAGED cycles after the first second, and the rig."""
    rig = Rig(tmp_path, QUIET_RT, source=Sine(0.5))
    clock = _Clock()
    drv = SimDriver(rig.cfg, rig.plant, realtime=True, clock=clock)   # the rig runs in (virtual) real time
    rig.ex.driver = rig.driver = drv
    drv.open(), drv.configure(), drv.activate()
    dt = rig.cfg.executive.period_s
    rng = np.random.default_rng(11)
    k = 0

    def cycle(skip: int, stale: bool) -> None:
        nonlocal k
        k += skip
        clock.t = k * dt
        if stale:
            drv.inject_stale_frames(1)
        rig.ex.step(k * dt)

    for _ in range(int(0.05 / dt)):
        cycle(1, False)
    rig.ex.request("engage")
    while rig.ex.state.name in ("IDLE", "ENGAGING") and k * dt < 6.0:
        cycle(1, False)
    assert rig.ex.state.name == "ENGAGED", rig.ex.status()
    currents, errors = [], []
    t_end = k * dt + seconds
    sl = rig.ex.ring.slices
    while k * dt < t_end:
        if irregular:   # a third of the cycles late by 1-2 periods, some on a late (repeated) frame
            cycle(int(rng.choice([1, 1, 1, 1, 2, 3])), bool(rng.random() < late_fraction))
        else:
            cycle(1, False)
        if k * dt > t_end - seconds + 1.0:
            currents.append(rig.ex.currents_ma.copy())
            row = rig.ex.ring.last(1)[0]   # this cycle's commanded legs, against the rig's true ones
            errors.append(np.abs(row[sl["cmd_lengths_m"]] - rig.plant.truth.lengths_m).max())
    return np.array(currents), np.array(errors), rig


@pytest.mark.parametrize("late_fraction", [0.0, 0.2])
def test_an_overrunning_loop_on_late_frames_commands_the_valves_as_smoothly(tmp_path, late_fraction) -> None:
    ref_i, ref_e, ref_rig = _session(tmp_path / "regular", irregular=False)
    i, e, rig = _session(tmp_path / "irregular", irregular=True, late_fraction=late_fraction)
    for r in (ref_rig, rig):
        assert r.ex.fault_log == [], r.ex.fault_log
    # chatter: the cycle-to-cycle change of the currents (a regular loop's is the sine's own slope)
    ref_chatter = np.percentile(np.abs(np.diff(ref_i, axis=0)), 99)
    chatter = np.percentile(np.abs(np.diff(i, axis=0)), 99)
    print(f"\np99 |Δi| per cycle: regular {ref_chatter:.3f} mA, irregular {chatter:.3f} mA; "
          f"max following error {ref_e.max() * 1e3:.3f} / {e.max() * 1e3:.3f} mm; "
          f"max |i| {np.abs(ref_i).max():.1f} / {np.abs(i).max():.1f} mA")
    if late_fraction == 0.0:
        # skipped periods alone: as smooth as the regular loop (measured 1.25x; 24 mA before the fix)
        assert chatter < 2.0 * ref_chatter, (chatter, ref_chatter)
    else:
        # a repeated frame also costs the P term a period of the reference's motion against the
        # last length: within 1 mA per cycle, 2.5 % of the rated current (0.43 mA measured; 21 mA
        # before the fix)
        assert chatter < 1.0, (chatter, ref_chatter)
    assert np.abs(i).max() < 1.5 * np.abs(ref_i).max()
    assert e.max() < 2.0 * ref_e.max() + 0.2e-3, (e.max(), ref_e.max())
    ref_rig.close(), rig.close()


def test_a_vm_freeze_of_the_process_with_its_simulated_rig_is_no_following_error(tmp_path) -> None:
    """The daemon with its embedded simulated rig freezes for 90 ms (this machine does, now and
    then). The rig stands still with the process: its plant covers at most ``max_step_s`` (20 ms)
    of that in the next read. Found in an hour's soak: the motion generator and the limiters ran
    the 90 ms on, 10 mm ahead of the rig at 0.13 m/s, and FOLLOWING_ERROR latched. The executive's
    time now follows the rig's (``paused_s``): no fault, and the following error stays that of a
    regular loop."""
    rig = Rig(tmp_path, QUIET_RT, source=Sine(1.0))
    clock = _Clock()
    drv = SimDriver(rig.cfg, rig.plant, realtime=True, clock=clock)
    rig.ex.driver = rig.driver = drv
    drv.open(), drv.configure(), drv.activate()
    dt = rig.cfg.executive.period_s
    k = 0

    def cycle(skip: int = 1) -> None:
        nonlocal k
        k += skip
        clock.t = k * dt
        rig.ex.step(k * dt)

    for _ in range(int(0.05 / dt)):
        cycle()
    rig.ex.request("engage")
    while rig.ex.state.name in ("IDLE", "ENGAGING") and k * dt < 6.0:
        cycle()
    assert rig.ex.state.name == "ENGAGED", rig.ex.status()
    sl = rig.ex.ring.slices
    worst = 0.0
    for n in range(3000):
        cycle(90 if n in (700, 1900) else 1)   # two freezes, near the sine's fastest and slowest
        row = rig.ex.ring.last(1)[0]
        worst = max(worst, float(np.abs(row[sl["cmd_lengths_m"]] - row[sl["meas_lengths_m"]]).max()))
    assert rig.ex.fault_log == [], rig.ex.fault_log
    assert rig.ex.paused_s == pytest.approx(2 * (90 * dt - drv.max_step_s), abs=1e-9)
    # one event per freeze, none for the rounding of the regular cycles' loop times
    assert [e["event"] for e in rig.events()].count("rig_paused") == 2
    assert worst < 3e-3, worst   # a regular loop: about 1 mm on this sine; the old executive tripped at 10
