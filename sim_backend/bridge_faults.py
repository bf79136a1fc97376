"""Wire-fault injection of the bridge emulator: what a bad cable, a noisy bus or a dying bridge
controller does to the frames the bridge sends.

One fault at a time, active in the window [start_s, start_s + duration_s) counted from the host's
first command (or from when a test sets the fault), hitting each outgoing frame with probability
``rate``:

=============  ===============================================================================
drop           the frame is not sent
delay          the frame is sent ``delay_s`` late
duplicate      the frame is sent twice
corrupt        CAN: an error frame instead (the bus CRC caught it); serial: one bit flipped
wrong_length   CAN: one data byte short; serial: one byte longer, with a valid CRC
wrong_id       CAN: sent under an identifier nobody expects; serial: an unknown message type
silent         nothing is sent (the bridge still runs its plant and watchdog)
crash          the bridge stops: no frames, no plant, no watchdog (in a process: it exits)
=============  ===============================================================================
"""

from __future__ import annotations

import random
from dataclasses import dataclass

__all__ = ["FAULT_MODES", "WireFault"]

FAULT_MODES = ("none", "drop", "delay", "duplicate", "corrupt", "wrong_length", "wrong_id", "silent", "crash")


@dataclass
class WireFault:
    mode: str = "none"
    rate: float = 1.0
    start_s: float = 0.0
    duration_s: float = float("inf")
    delay_s: float = 0.003
    seed: int = 0

    def __post_init__(self) -> None:
        if self.mode not in FAULT_MODES:
            raise ValueError(f"unknown wire fault {self.mode!r}; one of {', '.join(FAULT_MODES)}")
        if not 0.0 <= self.rate <= 1.0:
            raise ValueError(f"wire fault rate must be within [0, 1], got {self.rate!r}")
        if not self.delay_s >= 0.0:
            raise ValueError(f"wire fault delay must be >= 0 s, got {self.delay_s!r}")
        self._rng = random.Random(self.seed)

    def active(self, t_s: float) -> bool:
        return self.mode != "none" and self.start_s <= t_s < self.start_s + self.duration_s

    def hits(self, t_s: float) -> bool:
        """True if the frame sent at run time ``t_s`` is hit."""
        return self.active(t_s) and (self.rate >= 1.0 or self._rng.random() < self.rate)
