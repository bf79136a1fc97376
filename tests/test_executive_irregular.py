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


def _engaged(tmp_path, source):
    """A rig in real time on a virtual clock, engaged on ``source``: (rig, its driver, ``cycle``),
    ``cycle(skip)`` running the loop ``skip`` periods after the last cycle (the rig runs on
    meanwhile); ``cycle.t_s`` is the last cycle's time."""
    rig = Rig(tmp_path, QUIET_RT, source=source)
    clock = _Clock()
    drv = SimDriver(rig.cfg, rig.plant, realtime=True, clock=clock)
    rig.ex.driver = rig.driver = drv
    drv.open(), drv.configure(), drv.activate()
    dt = rig.cfg.executive.period_s
    k = 0

    def cycle(skip: int = 1) -> None:
        nonlocal k
        k += skip
        clock.t = cycle.t_s = k * dt
        rig.ex.step(k * dt)

    cycle.t_s = 0.0
    for _ in range(int(0.05 / dt)):
        cycle()
    rig.ex.request("engage")
    while rig.ex.state.name in ("IDLE", "ENGAGING") and k * dt < 6.0:
        cycle()
    assert rig.ex.state.name == "ENGAGED", rig.ex.status()
    return rig, drv, cycle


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
    rig, drv, cycle = _engaged(tmp_path, Sine(1.0))
    dt = rig.cfg.executive.period_s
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



class _Motion:
    """The real-time tracking test's motion (sums of sines to 1.5 Hz, seed 5) as a source."""

    def __init__(self) -> None:
        from rtctl.experiments.motions import make_motion
        self.traj = make_motion("sines", 5, duration_s=30.0, f_max_hz=1.5)

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        pose, _, _ = self.traj.euler(np.array([t_s]))
        out[:] = pose[0]
        return True

    def done(self, t_s: float) -> bool:
        return False


def _stalled_session(tmp_path, stall_periods: int) -> dict:
    """Engage, play the motion 5 s with a stall of the loop of ``stall_periods`` every 0.5 s from
    its second second (the rig runs on meanwhile, on the last currents); the rows' loop times,
    the true pose less the reference, and the currents."""
    rig, _, cycle = _engaged(tmp_path, _Motion())
    t0 = rig.ex._source_t0
    stalls = [t0 + 1.0 + 0.5 * n + 0.0137 * n for n in range(8)]   # each at another phase of the motion
    n_start = rig.ex.ring.head
    sl = rig.ex.ring.slices
    true_pose = []
    while cycle.t_s < t0 + 5.0:
        late = stall_periods if stalls and cycle.t_s >= stalls[0] else 1
        if late > 1:
            stalls.pop(0)
        cycle(late)
        true_pose.append(rig.plant.truth.pose.copy())
    assert rig.ex.fault_log == [], rig.ex.fault_log
    rows, _ = rig.ex.ring.rows(n_start)
    rig.close()
    return {"t": rows[:, sl["t_s"]][:, 0], "err": np.array(true_pose) - rows[:, sl["ref_pose"]],
            "cur": rows[:, sl["currents_ma"]]}


def test_a_late_cycle_at_speed_leaves_the_reference_smooth(tmp_path) -> None:
    """The loop's CPU stalls 14 ms now and then while the platform moves (the real-time tracking
    test's motion); the rig runs on meanwhile, on the last currents. Found over the emulated CAN
    bridge: the first cycles after such a stall swung the valves by ±10 mA and the yaw error reached
    0.11° (bound 0.06°). The pose limiter allowed the velocity to change by a·dt where its mean
    velocities were (dt_last + dt)/2 apart: it chased a feasible reference and its acceleration
    rang, which the inverse dynamics and the compressibility flow put on the valves. Now the
    error after a stall is what the stall itself leaves: the rig's drift on held currents
    (0.030° against 0.021° without stalls; 0.094° before the fix)."""
    base = _stalled_session(tmp_path / "regular", 1)
    run = _stalled_session(tmp_path / "stalled", 14)
    late = np.nonzero(np.diff(run["t"]) > 5e-3)[0] + 1
    assert len(late) == 8
    ang = np.degrees(np.abs(run["err"][:, 3:]).max(axis=1))
    worst_deg = max(float(ang[j:j + 200].max()) for j in late)
    worst_di = max(float(np.abs(np.diff(run["cur"][j + 1:j + 20], axis=0)).max()) for j in late)
    base_deg = float(np.degrees(np.abs(base["err"][:, 3:])).max())
    print(f"\nafter a 14 ms stall: angular error {worst_deg:.4f}° at most (no stalls: {base_deg:.4f}°), "
          f"|Δi| per cycle {worst_di:.2f} mA at most")
    assert worst_deg < 0.06, worst_deg     # the tracking bound: 0.094° before the fix
    # before the fix the valves swung rail to rail (80 mA); what is left is the P term's answer to
    # the stall's drift (2.5 mA, measured with the motion generator off) and the generator's own
    # re-plan after the stall (5-8 mA): its knot velocity over the 14 ms span is a quadratic's
    assert worst_di < 20.0, worst_di
