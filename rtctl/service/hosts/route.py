"""What a :class:`~rtctl.service.hosts.command.HostCommand` does, the same for every protocol:
the flags become loop commands (engage, park, reset), freeze and effects go to the host setpoint
source, the target to the source in pose space: DOF as it is, LENGTH through forward kinematics
(so that the envelope and the generator's leg-space bounds apply to it), MDA through a washout
filter when one is configured (issue 26: :attr:`HostRouter.washout`), else refused with the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from rtctl.model.platform import fk_solver
from rtctl.service.loop_link import QueueFull

from .command import DOF, LENGTH, MDA, HostCommand
from .effects import EffectsPlayer

__all__ = ["HostRouter", "Washout", "MDA_REFUSAL", "fk_solver"]

MDA_REFUSAL = "MDA mode needs a washout filter (motion cueing, issue 26) and none is configured"


class Washout(Protocol):
    """The hook for an MDA source (issue 26): six motion cues at ``t_local_s`` → the pose (x, y, z,
    roll, pitch, yaw; m, rad) to render then, or None (nothing to render yet)."""

    def cues_to_pose(self, t_local_s: float, cues: tuple[float, ...]) -> tuple[float, ...] | None: ...


class HostRouter:
    """Applies host commands for a receiver thread. ``source``: the host pose source the executive
    samples; ``fk``: leg lengths → pose (LENGTH mode; None: refused); ``washout``: the MDA hook."""

    def __init__(self, link: Any, source: Any, fk: Callable | None = None, washout: Washout | None = None,
                 submit_source: str = "host", effect_bounds: Any = None) -> None:
        self.link = link
        self.source = source
        self.fk = fk
        self.washout = washout
        self.submit_source = submit_source
        self.effect_bounds = effect_bounds   # the generator's bounds an effect must stay within
        self.commands_refused = 0
        self.effects_refused = ""
        self.submitted: dict[str, int] = {"engage": 0, "park": 0, "reset": 0}

    def submit(self, name: str, cause: str) -> None:
        try:
            self.link.submit(name, {"cause": cause}, source=self.submit_source)
            self.submitted[name] = self.submitted.get(name, 0) + 1
        except QueueFull:
            self.commands_refused += 1

    def pose_of(self, cmd: HostCommand) -> tuple[tuple[float, ...] | None, str]:
        """The pose a command's target stands for, or (None, the drop reason: detail)."""
        t = cmd.target
        if t is None:
            return None, ""
        if cmd.mode == DOF:
            return t, ""
        if cmd.mode == LENGTH:
            if self.fk is None:
                return None, "length_unsolvable: no kinematics for LENGTH mode"
            pose = self.fk(t)
            if pose is None:
                return None, f"length_unsolvable: no pose has these leg lengths {[round(v, 4) for v in t]}"
            return pose, ""
        if cmd.mode == MDA:
            if self.washout is None:
                return None, f"mda_refused: {MDA_REFUSAL}"
            pose = self.washout.cues_to_pose(cmd.t_local_s, t)
            return (pose, "") if pose is not None else (None, "")
        return None, f"malformed: unknown mode {cmd.mode!r}"

    def set_effects(self, fx: Any) -> None:
        """A new effects overlay (ValueError naming what is wrong, beyond the generator's bounds too)."""
        self.source.set_effects(None if fx.empty else EffectsPlayer(fx, bounds=self.effect_bounds))

    def apply(self, cmd: HostCommand, pose: tuple[float, ...] | None, now_s: float, what: str) -> None:
        """Carry out ``cmd`` (``pose``: its target as :meth:`pose_of` gave it, range-checked)."""
        if cmd.freeze is not None:
            self.source.set_freeze(cmd.freeze)
        if cmd.effects is not None:
            try:
                self.set_effects(cmd.effects)
                self.effects_refused = ""
            except ValueError as exc:
                self.effects_refused = str(exc)
        if pose is not None:
            self.source.push(cmd.t_local_s, pose, now_s)
        for name in ("reset", "engage", "park"):
            if getattr(cmd, name):
                self.submit(name, f"{what} command")

