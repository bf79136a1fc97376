"""A stall watcher: a separate process that sleeps ``period`` at a time at real-time priority,
pinned to one CPU, and records each wake-up later than ``threshold`` as a stall (its start and
length on CLOCK_MONOTONIC, which every process of the host shares).

At a real-time priority above the loop's on the loop's CPU, nothing on this host can keep it from
running: a gap it sees is time that CPU was not given to anyone (a virtual machine's host ran
something else), and a loop pinned there was frozen as long. A test asks :meth:`StallWatch.overlapping`
whether such a stall explains a fault at a given time; the measurement comes from outside the
process that faulted, so that process's own slowness can never excuse it.

``python -m sim_backend.stall_watch --cpu 0`` prints one JSON line when it is stopped (SIGTERM,
SIGINT): ``{"stalls": [[start_s, length_s], ...], "wakeups": n, "max_gap_s": g}``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections import deque

__all__ = ["StallWatch", "overlapping", "watch"]

MAX_STALLS = 10000   # the newest kept


def watch(period_s: float, threshold_s: float, stop: list[bool]) -> tuple[list[tuple[float, float]], int, float]:
    """Sleep ``period_s`` at a time until ``stop[0]``; the (start, length) of each oversleep beyond
    ``threshold_s``, the number of wake-ups, and the longest oversleep (s)."""
    stalls: deque[tuple[float, float]] = deque(maxlen=MAX_STALLS)
    n, worst = 0, 0.0
    last = time.monotonic()
    while not stop[0]:
        time.sleep(period_s)
        now = time.monotonic()
        late = now - last - period_s
        if late > threshold_s:
            stalls.append((last + period_s, late))
        worst = max(worst, late)
        last = now
        n += 1
    return list(stalls), n, worst


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m sim_backend.stall_watch", description=__doc__.split("\n\n")[0])
    p.add_argument("--cpu", type=int, help="pin to this CPU (default: no pinning)")
    p.add_argument("--priority", type=int, default=90, help="SCHED_FIFO priority (default 90; 0: normal)")
    p.add_argument("--period-ms", type=float, default=1.0, help="sleep per wake-up, ms (default 1)")
    p.add_argument("--threshold-ms", type=float, default=2.0, help="a later wake-up is a stall, ms (default 2)")
    a = p.parse_args(argv)
    stop = [False]

    def on_signal(signum: int, frame: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    notes = []
    if a.cpu is not None:
        try:
            os.sched_setaffinity(0, {a.cpu})
        except (OSError, ValueError) as exc:
            notes.append(f"CPU {a.cpu} refused: {exc}")
    if a.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(a.priority))
        except (OSError, AttributeError) as exc:
            notes.append(f"SCHED_FIFO {a.priority} refused: {exc}")
    print(json.dumps({"ready": True, "notes": notes}), flush=True)
    stalls, n, worst = watch(a.period_ms * 1e-3, a.threshold_ms * 1e-3, stop)
    print(json.dumps({"stalls": [[round(t, 6), round(d, 6)] for t, d in stalls], "wakeups": n,
                      "max_gap_s": round(worst, 6), "notes": notes}), flush=True)
    return 0


class StallWatch:
    """``with StallWatch(cpu=0) as w: ...``; afterwards ``w.stalls`` ([(start_s, length_s)], on
    CLOCK_MONOTONIC) and ``w.overlapping(t_from_s, t_to_s, min_length_s)``."""

    def __init__(self, cpu: int | None = None, priority: int = 90, threshold_ms: float = 2.0) -> None:
        self.args = [sys.executable, "-m", "sim_backend.stall_watch", "--priority", str(priority),
                     "--threshold-ms", str(threshold_ms)] + ([] if cpu is None else ["--cpu", str(cpu)])
        self.cpu = cpu
        self.stalls: list[tuple[float, float]] = []
        self.max_gap_s = 0.0
        self.notes: list[str] = []
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "StallWatch":
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"the stall watcher did not start: {self.proc.stderr.read()[-500:]}")
        self.notes = json.loads(line)["notes"]
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc is None:
            return
        self.proc.terminate()
        out, err = self.proc.communicate(timeout=10)
        lines = [x for x in out.splitlines() if x.startswith("{")]
        if not lines:
            raise RuntimeError(f"the stall watcher printed nothing: {err[-500:]}")
        d = json.loads(lines[-1])
        self.stalls = [(float(t), float(s)) for t, s in d["stalls"]]
        self.max_gap_s = float(d["max_gap_s"])

    def overlapping(self, t_from_s: float, t_to_s: float, min_length_s: float = 0.0) -> list[tuple[float, float]]:
        """The stalls at least ``min_length_s`` long that overlap [t_from_s, t_to_s]."""
        return overlapping(self.stalls, t_from_s, t_to_s, min_length_s)


def overlapping(stalls, t_from_s: float, t_to_s: float, min_length_s: float = 0.0) -> list[tuple[float, float]]:
    """Of (start, length) ``stalls``, those at least ``min_length_s`` long overlapping [t_from_s, t_to_s]."""
    return [(t, d) for t, d in stalls if d >= min_length_s and t <= t_to_s and t + d >= t_from_s]


if __name__ == "__main__":
    sys.exit(main())
