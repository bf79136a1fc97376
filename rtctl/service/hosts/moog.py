"""What the two Moog host interfaces share (docs/host-moog.md): the aerospace axes, the neutral
reference of heave, the actuator extensions of LENGTH mode, ENGAGE only in IDLE at neutral, START
with a raised heave, a repeated command word passed on at most every :data:`REPEAT_S`, the command
mode chosen in IDLE, and COMM latched by a stream that stopped while the platform moved.

:class:`MoogAdapter` holds these rules; the 6DOF2000E (:mod:`.moog2000e`) and the MB-E
(:mod:`.moogmbe`) adapters supply their wire formats, command words and fault words.
"""

from __future__ import annotations

from typing import Any

from .base import HostAdapter
from .command import DOF, LENGTH, MDA, HostCommand, HostStatus

__all__ = ["MoogAdapter", "NEUTRAL_TOL", "REPEAT_S", "frame_from_moog", "frame_to_moog"]

#: Neutral within this (m, rad) counts as "every DOF at 0" for ENGAGE (f32 rounding and host noise).
NEUTRAL_TOL = 1e-4
#: A repeated ENGAGE / START / PARK word (hosts send them until the state changes) is passed on at
#: most this often, s: the loop answers well within it.
REPEAT_S = 0.2


def frame_from_moog(surge: float, lateral: float, heave: float, roll: float, pitch: float, yaw: float,
                    neutral_heave_m: float) -> tuple[float, ...]:
    """The interfaces' frame (x forward, y right, z down; heave from ``neutral_heave_m``) → rtctl's
    (x, y, z, roll, pitch, yaw): a half turn about x."""
    return (surge, -lateral, neutral_heave_m - heave, roll, -pitch, -yaw)


def frame_to_moog(p: tuple[float, ...], neutral_heave_m: float) -> dict[str, float]:
    """rtctl's (x, y, z, roll, pitch, yaw) → the interfaces' named values."""
    x, y, z, roll, pitch, yaw = p
    return {"roll": roll, "pitch": -pitch, "yaw": -yaw, "surge": x, "lateral": -y, "heave": neutral_heave_m - z}


class MoogAdapter(HostAdapter):
    """The Moog conventions (module docstring). Subclasses decode their datagrams into a command
    word name and values and call :meth:`engage_word`, :meth:`park_word`, :meth:`reset_word`,
    :meth:`set_mode`, :meth:`position`."""

    def __init__(self, cfg: Any, geometry: Any = None) -> None:
        super().__init__(cfg, geometry)
        self.neutral_heave_m = float(cfg.moog_neutral_heave_m)
        self.mode = DOF
        self.latched = 0           # the protocol's own latched bits (COMM, command range, invalid frame)
        self.inhibited = False     # INHIBIT: until RESET (6DOF2000E)
        self._sent: dict[str, float] = {}
        self.words: dict[str, int] = {}

    #: The subclass's bit for a stream that stopped while moving.
    COMM_BIT = 0

    @property
    def lmin_m(self) -> float:
        """The shortest leg (m): LENGTH-mode extensions are measured from it."""
        g = self.geometry
        return g.neutral_leg_length_m + g.stroke_min_m

    def from_icd(self, values: tuple[float, ...]) -> tuple[float, ...]:
        """The six values of a command, in the interface's order → (x, y, z, roll, pitch, yaw)."""
        raise NotImplementedError

    def to_icd(self, pose: tuple[float, ...]) -> tuple[float, ...]:
        """(x, y, z, roll, pitch, yaw) → the six feedback values in the interface's order."""
        raise NotImplementedError

    def target(self, values: tuple[float, ...]) -> tuple[float, ...]:
        """A command's six values as :class:`HostCommand` wants them in the present mode: a pose
        (DOF), leg lengths (LENGTH: shortest leg + extension), the cues as they are (MDA)."""
        if self.mode == LENGTH:
            lmin = self.lmin_m
            return tuple(lmin + v for v in values)
        if self.mode == MDA:
            return values
        return self.from_icd(values)

    def feedback(self, status: HostStatus) -> tuple[float, ...]:
        if self.mode == LENGTH:
            lmin = self.lmin_m
            return tuple(l - lmin for l in status.legs)
        return self.to_icd(status.pose)

    def _neutral(self, target: tuple[float, ...], heave_free: bool) -> bool:
        if self.mode == LENGTH:
            return all(abs(v - self.geometry.neutral_leg_length_m) <= NEUTRAL_TOL for v in target)
        return all(abs(v) <= NEUTRAL_TOL for i, v in enumerate(target) if not (i == 2 and heave_free))

    def once(self, word: str, now_s: float) -> bool:
        """True at most every :data:`REPEAT_S` per word."""
        last = self._sent.get(word)
        if last is not None and now_s - last < REPEAT_S:
            return False
        self._sent[word] = now_s
        return True

    def engage_refusal(self) -> str:
        """Why ENGAGE is refused before the pose is looked at ("" : it is not)."""
        if self.inhibited:
            return "INHIBITED"
        if self.latched & self.COMM_BIT:
            return "COMM fault latched"
        return ""

    def engage_word(self, name: str, values: tuple[float, ...], now_s: float, status: HostStatus) -> HostCommand:
        """ENGAGE (every DOF at neutral) or START (heave may be raised), only in IDLE; START's values
        are the first target once ENGAGED (the host holds them until then)."""
        start = name == "START"
        engage = False
        target = self.target(values)
        if status.state == "IDLE":
            why = self.engage_refusal()
            if why:
                self.refuse(f"{name} refused: {why}; send RESET first")
            elif not self._neutral(target, heave_free=start and self.mode == DOF):
                self.refuse(f"{name} refused: every DOF must be at neutral"
                            f"{' (START: heave may be raised)' if start else ''}")
            elif start and self.mode == DOF and target[2] < -NEUTRAL_TOL:
                self.refuse("START refused: the start heave must be at or above neutral (heave is down)")
            else:
                engage = self.once("ENGAGE", now_s)
        return HostCommand(self.mode, target if start else None, now_s, engage=engage)

    def park_word(self, now_s: float, status: HostStatus) -> HostCommand:
        return HostCommand(self.mode, park=status.state in ("ENGAGING", "ENGAGED") and self.once("PARK", now_s))

    def reset_word(self, status: HostStatus) -> HostCommand:
        """Clears the protocol's latched bits and INHIBITED; in FAULT, RESET of the executive."""
        self.latched = 0
        self.inhibited = False
        return HostCommand(self.mode, reset=status.state == "FAULT")

    def set_mode(self, name: str, want: str, status: HostStatus) -> bool:
        """The command mode, changed only in IDLE or POWER_UP (else refused, counted). True: ``want``
        is the mode now."""
        if want != self.mode:
            if status.state not in ("IDLE", "POWER_UP"):
                self.refuse(f"{name} is accepted only in IDLE (state {status.state})")
                return False
            self.mode = want
        return True

    def position(self, values: tuple[float, ...], now_s: float) -> HostCommand:
        if self.inhibited:
            return HostCommand(self.mode)
        return HostCommand(self.mode, self.target(values), now_s)

    def stream_lost(self, engaged: bool) -> None:
        if engaged:
            self.latched |= self.COMM_BIT

    def count(self, name: str) -> None:
        self.words[name] = self.words.get(name, 0) + 1

    def counters(self) -> dict[str, Any]:
        return {**super().counters(), "mode": self.mode, "words": dict(self.words), "inhibited": self.inhibited,
                "latched_faults": self.latched}
