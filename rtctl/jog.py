"""Jog: a maintenance mode of the executive. ENGAGE, move one pose axis (or one actuator's length)
by an amount from the neutral pose, hold, PARK; all under the executive's limits and supervisor.

The jog is a setpoint source like any other (an S-curve to the target, then a hold): it produces
pose targets only; the executive's pose and leg limiters, its plausibility checks, following-error
trip and fault settle apply as in every mode. A target outside the executive's envelope
(``safety.pose_limit_m_rad``, the soft stroke the leg limiter keeps, the workspace and the rate
limits of the reference checks) is refused before anything moves (:class:`JogRefused`), and the
mode starts only if the executive accepts ENGAGE (the script asks once and does not wait).

Amounts are SI: m for surge, sway, heave and an actuator's length; rad for roll, pitch, yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rtctl.executive.setpoints import SampledSource, Script, sequence_source
from rtctl.model.platform import POSE_NAMES
from rtctl.trajectory import SCurveMove

__all__ = ["AXES", "JogRefused", "JogTarget", "JogResult", "plan_jog", "run_jog"]

AXES = tuple(POSE_NAMES)
#: The jog moves at this share of the control.limits velocity and acceleration (a slow maintenance move).
SPEED_SHARE, ACCELERATION_SHARE = 0.1, 0.05


class JogRefused(ValueError):
    """A jog the executive would not run: its target is outside a limit, or ENGAGE was refused."""


@dataclass(frozen=True)
class JogTarget:
    """What to jog (``"heave"``, ``"leg 2"``), by how much (m or rad), and where it ends."""

    what: str
    by: float
    unit: str
    pose_m_rad: np.ndarray      # target pose (surge, sway, heave m; roll, pitch, yaw rad)
    lengths_m: np.ndarray       # target leg lengths


@dataclass
class JogResult:
    """How the jog went. ``held_*``: the executive's measurement (FK of the measured legs, and the
    legs) in the last ENGAGED cycle, at the end of the hold; ``outcome``: the script's."""

    ok: bool
    outcome: str
    target: JogTarget
    held_pose_m_rad: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    held_lengths_m: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    final_state: str = ""
    faults: list[str] = field(default_factory=list)
    blackboxes: list[str] = field(default_factory=list)


def _unit(axis: int) -> str:
    return "m" if axis < 3 else "rad"


def plan_jog(ex: Any, *, axis: str | None = None, leg: int | None = None, by: float,
             hold_s: float = 1.0) -> tuple[JogTarget, SampledSource]:
    """The target and the checked source of a jog from the executive's neutral pose.

    ``axis``: one of :data:`AXES` (moved by ``by`` m or rad, the other axes held); ``leg``: 0-5
    (its length changed by ``by`` m, the others held; the pose is the FK of those lengths). Raises
    :class:`JogRefused` naming the axis or leg and the limit when any sample of the move leaves the
    executive's envelope.
    """
    if (axis is None) == (leg is None):
        raise JogRefused("give one of an axis or a leg to jog")
    if not np.isfinite(by) or by == 0.0:
        raise JogRefused(f"the jog amount must be a finite non-zero number, got {by!r}")
    start = np.array(ex.neutral_pose, dtype=float)
    if axis is not None:
        if axis not in AXES:
            raise JogRefused(f"unknown axis {axis!r}; one of {', '.join(AXES)}")
        i = AXES.index(axis)
        what, unit = axis, _unit(i)
        pose = start.copy()
        pose[i] += by
        lengths = ex.platform.inverse_kinematics(pose)
    else:
        if not 0 <= leg <= 5:
            raise JogRefused(f"leg {leg} does not exist; legs are 0 to 5")
        what, unit = f"leg {leg}", "m"
        lengths = np.array(ex.neutral_lengths, dtype=float)
        lengths[leg] += by
        _check_legs(f"jog {what} by {by:+g} m", ex.leg_limiter, lengths, ex.config)
        fk = ex.platform.forward_kinematics(lengths, guess=start)
        if not fk.converged:
            raise JogRefused(f"jog {what} by {by:+g} m: no pose has these leg lengths ({fk.message})")
        pose = fk.pose
    target = JogTarget(what, float(by), unit, pose, np.asarray(lengths, dtype=float))
    _check_envelope(ex, target)
    cfg = ex.config
    lim = cfg.control.limits
    move = SCurveMove(start, pose, max_velocity=(SPEED_SHARE * lim.linear_velocity_mps,
                                                 SPEED_SHARE * lim.angular_velocity_radps),
                      max_acceleration=(ACCELERATION_SHARE * lim.linear_acceleration_mps2,
                                        ACCELERATION_SHARE * lim.angular_acceleration_radps2),
                      hold_after_s=hold_s)
    try:  # the reference checks of every source: workspace, velocity and acceleration limits
        source = sequence_source([move], cfg, ex.platform, f"jog {what} {by:+g} {unit}")
    except ValueError as exc:
        raise JogRefused(f"jog {what} by {by:+g} {unit}: {exc}") from exc
    _check_path(ex, target, source.pose)
    return target, source


def _check_envelope(ex: Any, target: JogTarget) -> None:
    """The target inside the executive's pose limits and the soft stroke of its leg limiter."""
    pl, ll = ex.pose_limiter, ex.leg_limiter
    head = f"jog {target.what} by {target.by:+g} {target.unit}"
    for j, name in enumerate(AXES):
        v = float(target.pose_m_rad[j])
        if not pl.x_min[j] <= v <= pl.x_max[j]:
            u = _unit(j)
            raise JogRefused(f"{head}: the target {name} {v:+.4g} {u} is outside the executive's envelope "
                             f"safety.pose_limit_m_rad = ±{pl.x_max[j]:g} {u} ({name})")
    _check_legs(head, ll, target.lengths_m, ex.config)


def _check_legs(head: str, ll: Any, lengths: np.ndarray, cfg: Any) -> None:
    for i, length in enumerate(lengths):
        if not ll.x_min[i] <= length <= ll.x_max[i]:
            margin = max(cfg.control.limits.stroke_margin_m, cfg.safety.soft_stroke_margin_m)
            raise JogRefused(f"{head}: leg {i} would be {length:.4f} m, outside the executive's soft stroke "
                             f"[{ll.x_min[i]:.4f}, {ll.x_max[i]:.4f}] m (the stroke less "
                             f"max(control.limits.stroke_margin_m, safety.soft_stroke_margin_m) = {margin:g} m)")


def _check_path(ex: Any, target: JogTarget, poses: np.ndarray) -> None:
    """Every sample of the move inside the soft stroke (the pose box is convex: the ends suffice)."""
    head = f"jog {target.what} by {target.by:+g} {target.unit} (on the way)"
    for pose in poses[:: max(1, poses.shape[0] // 200)]:
        _check_legs(head, ex.leg_limiter, ex.platform.inverse_kinematics(pose), ex.config)


def run_jog(ex: Any, target: JogTarget, source: SampledSource, *, realtime: bool,
            each_cycle: Any = None) -> JogResult:
    """Run the jog on ``ex`` (built with no source and no script; shut down here): ENGAGE (asked
    once: refused means no jog), the move and hold, PARK. ``each_cycle(ex)``: called after every
    cycle on the loop thread (tests)."""
    from rtctl.executive.modes import run_to_end
    from rtctl.executive.states import State

    ex.source = source
    ex.script = Script(retry_engage=False)
    res = JogResult(ok=False, outcome="", target=target)
    held_pose, held_lengths = res.held_pose_m_rad, res.held_lengths_m
    engaged = State.ENGAGED

    def watch(e: Any) -> None:
        if e.state is engaged:
            held_pose[:] = e.pose
            held_lengths[:] = e.meas_lengths
        if each_cycle is not None:
            each_cycle(e)

    c = ex.config.executive
    bound_s = c.powerup_timeout_s + c.engage_timeout_s + source.duration_s + c.park_timeout_s + 5.0
    try:
        run_to_end(ex, realtime=realtime, bound_s=bound_s, each_cycle=watch)
    finally:
        ex.shutdown()
    res.outcome = ex.script.outcome or f"did not finish within {bound_s:g} s"
    res.final_state = ex.state.name
    res.faults = [f"{t:.3f} s {f}: {c}" for t, f, c in ex.fault_log]
    res.blackboxes = [str(p) for p in ex.writer.blackboxes]
    res.ok = res.outcome == "parked" and not res.faults
    return res
