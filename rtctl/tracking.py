"""The tracking error: one definition for ``rtctl run``, ``rtctl serve``'s recordings and ``rtctl sim``.

Documented in docs/tracking.md ("The tracking error"); every figure of tracking in the README and
the docs is computed here.

- **Error** = pose − reference, per axis (m, rad; roll, pitch, yaw as the Euler angles of the pose).
- **Pose** (``basis``): the simulated plant's *true* pose where it is known (``rtctl sim``;
  ``rtctl run`` on the embedded simulated rig), otherwise the forward kinematics of the measured
  leg lengths (a real rig or a bridge; ``rtctl serve``'s recordings, which hold no truth). The two
  differ by the length sensors' quantisation, noise and offsets.
- **Two references**, both reported:

  - ``target``: the setpoint source's pose target of the cycle (what the host, the CSV or the
    experiment asked for; the ring's ``target_pose``);
  - ``generator``: the executive's reference of the cycle, the motion generator's output after the
    pose limiter (what the controller was asked to track; the ring's ``ref_pose``).

  ``target`` minus ``generator`` is what the generator and the limiters changed (a jump slowed, a
  target beyond the envelope brought back); on smooth motion within the valves' bounds they agree.
- **Window**: the cycles in ENGAGED while the setpoint source runs: from ENGAGED's start (the
  source's time 0) plus :data:`LEAVE_OUT_S`, to the source's end where it has one (a CSV, a script,
  an experiment; a host stream runs until PARK). Left out: ENGAGING and PARKING (the leg-space moves
  of engage and park), the first :data:`LEAVE_OUT_S` of ENGAGED (what the end of the engage move
  leaves settling), anything after a fault, and the hold after a finite source's end.

Pure: arrays in, dicts out.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["LEAVE_OUT_S", "BASIS_TRUE", "BASIS_FK", "BASIS_NOTES", "AXIS_KEYS", "rms_max", "keyed",
           "source_window", "engaged_window", "summarize", "from_recording"]

#: Left out at the start of ENGAGED (s of the source's time).
LEAVE_OUT_S = 0.2
BASIS_TRUE, BASIS_FK = "true", "fk"
BASIS_NOTES = {BASIS_TRUE: "the simulated plant's true pose",
               BASIS_FK: "forward kinematics of the measured leg lengths (no true pose known)"}
AXIS_KEYS = ("surge_m", "sway_m", "heave_m", "roll_rad", "pitch_rad", "yaw_rad")
_ENGAGED = 3   # rtctl.executive.states.State.ENGAGED (not imported: the math stays apart from the executive)


def keyed(values: Any) -> dict[str, float | None]:
    """Six values as a dict keyed by :data:`AXIS_KEYS` (NaN becomes None, for JSON)."""
    return {k: (None if not math.isfinite(float(v)) else float(v)) for k, v in zip(AXIS_KEYS, values)}


def rms_max(error: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(rms, max |error|) per axis (6,) over the rows of ``error`` (n, 6) where ``mask``; NaN when none."""
    e = error if mask is None else error[mask]
    if e.shape[0] == 0:
        return np.full(6, np.nan), np.full(6, np.nan)
    return np.sqrt(np.mean(e * e, axis=0)), np.max(np.abs(e), axis=0)


def source_window(source_t_s: np.ndarray, t0_s: float = LEAVE_OUT_S, t1_s: float = math.inf) -> np.ndarray:
    """Rows with ``t0_s`` ≤ source time < ``t1_s`` (the default: the definition's window of a run whose
    rows are all ENGAGED, on the source's time)."""
    return (source_t_s >= t0_s - 1e-9) & (source_t_s < t1_s - 1e-9)


def engaged_window(t_s: np.ndarray, state: np.ndarray, source_duration_s: float | None = None,
                   leave_out_s: float = LEAVE_OUT_S) -> np.ndarray:
    """The definition's window over a recording's rows: each stretch of ENGAGED from its start plus
    ``leave_out_s`` to ``source_duration_s`` after its start (None: to its end)."""
    engaged = np.asarray(state).astype(int) == _ENGAGED
    mask = np.zeros(engaged.shape, dtype=bool)
    starts = np.flatnonzero(engaged & ~np.concatenate([[False], engaged[:-1]]))
    for s in starts:
        e = s
        while e < engaged.size and engaged[e]:
            e += 1
        src = t_s[s:e] - t_s[s]
        end = math.inf if source_duration_s is None else source_duration_s + 1e-9
        mask[s:e] = (src >= leave_out_s - 1e-9) & (src <= end)
    return mask


def summarize(pose: np.ndarray, target: np.ndarray | None, generator: np.ndarray, mask: np.ndarray,
              basis: str, window: str = "") -> dict[str, Any]:
    """The tracking summary: rms and max per axis against the source's target and against the
    generator's output, over the rows where ``mask``, with what the pose is and the window."""
    if basis not in BASIS_NOTES:
        raise ValueError(f"basis must be one of {', '.join(BASIS_NOTES)}, got {basis!r}")
    out: dict[str, Any] = {"pose": basis, "pose_note": BASIS_NOTES[basis], "cycles": int(np.count_nonzero(mask)),
                           "window": window or _WINDOW}
    for name, ref in (("target", target), ("generator", generator)):
        if ref is None:
            out[name] = None
            continue
        rms, mx = rms_max(pose - ref, mask)
        out[name] = {"rms": keyed(rms), "max": keyed(mx)}
    return out


_WINDOW = (f"ENGAGED while the source runs, less its first {LEAVE_OUT_S:g} s (engage, park, faults and the "
           f"hold after a finite source's end left out)")


def from_recording(d: dict[str, np.ndarray], true_pose: np.ndarray | None = None,
                   source_duration_s: float | None = None) -> dict[str, Any]:
    """:func:`summarize` of a recording as :func:`rtctl.executive.telemetry.load_recording` returns it
    (``rtctl run``'s, ``rtctl serve``'s): against its ``target_pose`` (absent in a recording made
    before it was recorded: None) and its ``ref_pose``; the pose is ``true_pose`` (n, 6) when given,
    else the recorded FK ``pose``."""
    mask = engaged_window(d["t_s"], d["state"], source_duration_s)
    basis = BASIS_FK if true_pose is None else BASIS_TRUE
    pose = d["pose"] if true_pose is None else np.asarray(true_pose)
    return summarize(pose, d.get("target_pose"), d["ref_pose"], mask, basis)
