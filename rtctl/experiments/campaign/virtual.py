"""The campaign's in-process runner: the executive over the simulated plant, in virtual time.

``Executive.run`` drives the loop exactly as in the daemon, but on a virtual clock whose ``sleep``
advances it: a case of 20 s of rig time takes a few seconds and is deterministic. The simulated
driver steps the plant by the time elapsed on that clock (as the embedded rig of ``rtctl serve``
does), so a slow cycle (the overrun storm) is also rig time passing. The run is recorded like any
run (``TelemetryWriter.start_recording``); the plant's true leg lengths and velocities of every
cycle are kept beside it (``truth.npz``) for the checker.
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import numpy as np

from rtctl import config as rconfig
from rtctl.backends import SIMULATED, backend_class
from rtctl.config.loader import merge
from rtctl.driver import Status
from rtctl.executive.states import State

from .cases import INJECT_AFTER_S, Case, motion
from .check import RunData

__all__ = ["run_virtual", "RT_OFF", "merge", "file_override", "fresh_dir"]

#: No real-time setup in-process (the campaign is an ordinary process; the clock is virtual), and a
#: faster ENGAGE than the default (the rise is not what the campaign tests; the settle keeps its limits).
RT_OFF = {"executive": {"rt_priority": 0, "lock_memory": False, "freeze_gc": False, "timer_slack_ns": 0,
                        "switch_interval_s": 0.005, "cpu_latency_us": None, "spin_margin_s": 0.0,
                        "powerup_frames": 20},
          "safety": {"engage_velocity_mps": 0.35, "engage_acceleration_mps2": 1.5}}
OBSERVE_S = 3.0     # after the injection: how long to wait for a fault before parking
AFTER_END_S = 0.5   # kept running after the settle (or park) ended ...
DOWN_S = 30.0       # ... until the legs are at rest, at most this (a descent on the orifices)
LIMIT_S = 60.0      # rig time after the injection at most


class VirtualClock:
    """Seconds that pass only when slept (or when a test cycle says it took longer)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        if s > 0.0:
            self.t += s


class _Source:
    """The campaign motion (a trajectory sampled each cycle); ``jump(pose)`` replaces it by a
    constant far pose."""

    slow_until_s = -1.0   # until then (on ``clock``) each sample takes ``slow_s``: an overrun storm
    slow_s = 1.6e-3

    def __init__(self, traj: Any, period_s: float, clock: VirtualClock) -> None:
        self.period_s, self.far, self.clock = period_s, None, clock
        self.poses = traj.euler(np.arange(int(traj.duration_s / period_s) + 1) * period_s)[0]

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        if self.clock() < self.slow_until_s:
            self.clock.sleep(self.slow_s)   # this cycle's own compute is late: a compute overrun
        if self.far is not None:
            out[:] = self.far
            return True
        out[:] = self.poses[min(int(t_s / self.period_s + 0.5), self.poses.shape[0] - 1)]
        return True

    def done(self, t_s: float) -> bool:
        return False


class Handle:
    """What a virtual case's ``inject`` may touch."""

    def __init__(self, ex: Any, plant: Any, driver: Any, source: _Source) -> None:
        self.ex, self.plant, self.driver, self.source = ex, plant, driver, source

    def set_status(self, flag: str) -> None:
        self.driver.status = Status[flag]

    def estop(self) -> None:
        self.driver.estop = True

    def set_input(self, name: str, value: bool) -> None:
        """A safety-chain contact of the simulated bridge (gate_closed, run_key, filter_ok)."""
        setattr(self.driver, name, bool(value))

    def jump_source(self, pose: tuple[float, ...]) -> None:
        self.source.far = np.array(pose, dtype=float)

    def overrun_storm(self, duration_s: float) -> None:
        self.source.slow_until_s = self.source.clock() + duration_s


def run_virtual(case: Case, out_dir: Path, seed: int = 0, config_path: str | None = None) -> RunData:
    """Run one virtual case into ``out_dir`` (recording, black boxes, events, truth)."""
    from rtctl.control import make_controller
    from rtctl.executive.loop import Executive
    from rtctl.model import Platform
    from sim_backend.plant import HydraulicPlant

    fresh_dir(out_dir)
    raw = merge(merge(file_override(config_path), RT_OFF), case.override)
    cfg = rconfig.load_dict(raw)
    platform = Platform(cfg)
    plant = HydraulicPlant(cfg, seed=seed)
    plant.reset()
    clock = VirtualClock()
    driver = backend_class(SIMULATED)(cfg, plant, realtime=True, clock=clock)   # the registry's simulated rig
    controller = make_controller(cfg, platform=platform, valve_null_ma=plant.truth.valve_null_bias_ma)
    src = _Source(motion(INJECT_AFTER_S + LIMIT_S + 60.0), cfg.executive.period_s, clock)
    events = io.StringIO()
    ex = Executive(cfg, driver, controller, platform, source=src, clock=clock, sleep=clock.sleep,
                   blackbox_dir=str(out_dir / "blackbox"), log_stream=events)
    h = Handle(ex, plant, driver, src)
    at_start = bool(case.options.get("at_start"))   # a fault of the rig before it ever engages
    n_max = int((60.0 + INJECT_AFTER_S + LIMIT_S + OBSERVE_S + DOWN_S) / cfg.executive.period_s)
    truth_l, truth_v = np.full((n_max, 6), np.nan), np.full((n_max, 6), np.nan)
    tl: dict[str, Any] = {"engaged": None, "inject": None, "end": None, "park": None, "error": ""}
    if at_start:
        case.inject(h)
        tl["inject"] = 0.0
    wall0 = time.perf_counter()

    def until(e: Any) -> bool:
        k = e.cycle - 1
        if k >= n_max:
            tl["error"] = "run longer than the campaign's limit"
            return True
        tr = plant.truth
        truth_l[k], truth_v[k] = tr.lengths_m, tr.leg_velocities_mps
        if k % 1000 == 0:
            e.writer.flush()
        st, t = e.state, e.t_s
        if case.options.get("early_engage") and "early_engage" not in tl and st is State.PRESSURISING:
            tl["early_engage"] = e.request("engage")   # refused: the supply is not ready
        if tl["engaged"] is None:
            if st is State.IDLE and e.settled and not e._requests:
                e.request("engage")
            elif st is State.ENGAGED:
                tl["engaged"] = t
            elif at_start and st is State.FAULT:
                tl["engaged"] = t   # found before ENGAGE: the end follows as for any fault
            elif t > 60.0:
                tl["error"] = f"did not reach ENGAGED within 60 s (state {st.name}, {e.fault_cause})"
                return True
            return False
        if tl["inject"] is None:
            if st is not State.ENGAGED:
                tl["error"] = f"left ENGAGED before the injection: {st.name} {e.fault_cause}"
                tl["inject"] = t
            elif t - tl["engaged"] >= INJECT_AFTER_S:
                case.inject(h)
                tl["inject"] = t + e.period_s   # the first cycle that sees it
            return False
        if tl["end"] is None:
            if st is State.FAULT:
                if not driver.valves_enabled or (case.end == "null" and t - e.t_state_s >= OBSERVE_S):
                    tl["end"] = t
            elif st is State.IDLE and tl["park"] is not None:
                tl["end"] = t
            elif tl["park"] is None and t - tl["inject"] >= OBSERVE_S:
                e.request("park")
                tl["park"] = t
            if t - tl["inject"] > LIMIT_S:
                tl["error"] = f"no safe end within {LIMIT_S:g} s of the injection (state {st.name})"
                return True
            return False
        # kept running until the true legs have come to rest (a dump's descent on the orifices
        # goes on after the valves are off), at least AFTER_END_S, at most DOWN_S
        if t - tl["end"] < AFTER_END_S:
            return False
        return float(np.max(np.abs(truth_v[k]))) < 2e-3 or t - tl["end"] >= DOWN_S

    rec_path = out_dir / "run"
    error = ""
    try:
        ex.start()
        ex.writer.start_recording(rec_path)
        ex.run(until=until)
    except Exception as exc:  # noqa: BLE001 - a crash of the loop is a finding of the case
        import traceback

        error = "".join(traceback.format_exception(exc))
    finally:
        ex.shutdown()
    (out_dir / "events.jsonl").write_text(events.getvalue(), encoding="utf-8")
    n = ex.cycle
    np.savez(out_dir / "truth.npz", lengths_m=truth_l[:n], leg_velocities_mps=truth_v[:n])
    return RunData(
        case=case, backend="sim", config=cfg, recording=rec_path, blackbox_dir=out_dir / "blackbox",
        t_inject_s=tl["inject"], t_park_s=tl["park"], truth_lengths_m=truth_l[:n], truth_velocities_mps=truth_v[:n],
        traceback=error, problems=[p for p in (tl["error"],) if p] + list(ex.handler_errors) + list(ex.writer.errors),
        records_lost=ex.writer.records_lost, wall_s=time.perf_counter() - wall0,
        end_valves_enabled=driver.valves_enabled, exit_code=None,
        extra={"overruns": ex.overruns, "came_down": list(ex.power.came_down),
               "early_engage": getattr(tl.get("early_engage"), "result", None)})


def fresh_dir(path: Path) -> None:
    """``path`` created, and emptied of an earlier run of the case."""
    import shutil

    if path.exists():
        shutil.rmtree(path)
    path.mkdir(parents=True)


def file_override(config_path: str | None) -> dict:
    """The override mapping of a rig config file (checked by loading it first); {} for none."""
    if config_path is None:
        return {}
    import yaml

    rconfig.load(config_path)   # a bad file: the loader's error, naming section and option
    return yaml.safe_load(Path(config_path).read_text(encoding="utf-8")) or {}
