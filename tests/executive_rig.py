"""Test helper: the executive on the simulated plant, stepped in virtual time (no sleeping)."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np

from rtctl import config
from rtctl.control import make_controller
from rtctl.executive.loop import Executive
from rtctl.executive.states import State
from rtctl.model import Platform
from sim_backend.driver import SimDriver
from sim_backend.plant import HydraulicPlant

#: The motion generator off: a source's raw targets go straight to the limiters, as before it, for
#: the tests of what the supervisor does once a host jump *has* tripped the following error.
RAW_REFERENCES = {"control": {"motion": {"enabled": False}}}

#: Faster engage/park than the default so that tests stay short.
FAST = {"safety": {"engage_velocity_mps": 0.35, "engage_acceleration_mps2": 1.5},
        "executive": {"powerup_frames": 20}}


def merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


class Rig:
    """Plant + SimDriver + PDGC + Executive; ``run(seconds)`` steps the loop in virtual time and keeps
    the true leg lengths and velocities of every cycle in ``truth_lengths`` / ``truth_velocities``."""

    def __init__(self, tmp_path, override: dict | None = None, seed: int = 3, controller: Any = None,
                 source: Any = None, fast_path: bool = True, power_io: bool = True) -> None:
        self.cfg = config.load_dict(merge(FAST, override or {}))
        self.platform = Platform(self.cfg)
        self.plant = HydraulicPlant(self.cfg, seed=seed)
        self.plant.reset()
        null = self.plant.truth.valve_null_bias_ma  # stands in for the calibration file
        self.controller = controller or make_controller(self.cfg, platform=self.platform, valve_null_ma=null)
        self.driver = SimDriver(self.cfg, self.plant)
        if not power_io:   # a backend without the power unit's I/O (bridge protocol v1)
            self.driver.power_io = self.driver._power = False
        self.log = io.StringIO()
        self.bb_dir = tmp_path / "bb"
        self.ex = Executive(self.cfg, self.driver, self.controller, self.platform, source=source,
                            blackbox_dir=str(self.bb_dir), log_stream=self.log, fast_path=fast_path)
        self.ex.start()
        self.k = 0
        self.truth_lengths: list[np.ndarray] = []
        self.truth_velocities: list[np.ndarray] = []
        self.states: list[State] = []

    def run(self, seconds: float, until: Any = None) -> None:
        dt = self.cfg.executive.period_s
        for _ in range(int(round(seconds / dt))):
            self.ex.step(self.k * dt)
            self.k += 1
            tr = self.plant.truth
            self.truth_lengths.append(np.array(tr.lengths_m))
            self.truth_velocities.append(np.array(tr.leg_velocities_mps))
            self.states.append(self.ex.state)
            if until is not None and until(self.ex):
                return

    def engage(self) -> None:
        self.run(0.05)
        self.run(5.0, until=lambda ex: ex.state is not State.PRESSURISING)   # a supply that sagged at power-up
        assert self.ex.state is State.IDLE, self.ex.status()
        r = self.ex.request("engage")
        self.run(5.0, until=lambda ex: ex.state is not State.ENGAGING and ex.state is not State.IDLE)
        assert r.result == (True, "ENGAGING"), r.result
        assert self.ex.state is State.ENGAGED, self.ex.status()

    def events(self) -> list[dict]:
        self.ex.writer.flush()
        return [json.loads(line) for line in self.log.getvalue().splitlines() if line.strip()]

    def assert_true_legs_in_stroke(self) -> None:
        """Every true leg length of every cycle run so far inside [length_min_m, length_max_m] (less
        what the weight compresses a bottom cushion, safety.hard_limit_overtravel_m: a depressurised
        platform rests on them)."""
        tl = np.array(self.truth_lengths)
        g = self.cfg.geometry
        over = self.cfg.safety.hard_limit_overtravel_m
        assert tl.min() >= g.length_min_m - over and tl.max() <= g.length_max_m, \
            f"a true leg left the stroke: {tl.min():.4f}..{tl.max():.4f} m"

    def assert_estop_reset_needs_release(self) -> None:
        """With the e-stop pressed reset is refused naming ESTOP; released, reset goes to IDLE."""
        r = self.ex.request("reset")
        self.run(0.01)
        assert r.result[0] is False and "ESTOP" in r.result[1], r.result
        self.driver.estop = False
        self.run(0.01)
        r = self.ex.request("reset")
        self.run(0.01)
        assert r.result == (True, "PRESSURISING"), r.result   # the energy was removed: the pump first
        self.run(5.0, until=lambda ex: ex.state is not State.PRESSURISING)
        assert self.ex.state is State.IDLE, self.ex.status()

    def close(self) -> None:
        self.ex.shutdown()


class Sine:
    """Surge and roll at 0.5 Hz (0.1 m and 5° unless ``scale``): PARK arrives with the pose moving."""

    def __init__(self, scale: float = 1.0) -> None:
        self.scale = scale

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        out[:] = 0.0
        out[0] = self.scale * 0.1 * math.sin(math.pi * t_s)
        out[3] = self.scale * math.radians(5) * math.sin(math.pi * t_s)
        return True

    def done(self, t_s: float) -> bool:
        return False


class JumpSource:
    """Holds pose 0, then jumps to ``far`` at ``t_jump_s`` (what a garbage host packet would do)."""

    def __init__(self, far, t_jump_s: float = 0.1) -> None:
        self.far, self.t_jump_s = np.asarray(far, dtype=float), t_jump_s

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        out[:] = self.far if t_s >= self.t_jump_s else 0.0
        return True

    def done(self, t_s: float) -> bool:
        return False
