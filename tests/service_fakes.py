"""A stand-in control loop for the service tests: the executive's command rules on a 1 kHz thread.

It uses the LoopLink exactly as the executive does (poll once per cycle, answer each command,
beat, publish a snapshot every 10 cycles) so the service side can be tested on its own.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time

from rtctl.service.loop_link import LoopLink, StatusSnapshot

RAMP_S = 0.05  # ENGAGING -> ENGAGED and PARKING -> IDLE take this long


@contextlib.contextmanager
def executive_switch_interval():
    """The GIL switch interval the executive sets while its loop runs (executive.switch_interval_s)."""
    from rtctl import config

    old = sys.getswitchinterval()
    sys.setswitchinterval(config.load().executive.switch_interval_s)
    try:
        yield
    finally:
        sys.setswitchinterval(old)


class FakeLoop:
    def __init__(self, link: LoopLink, state: str = "IDLE", period_s: float = 1e-3,
                 ramp_s: float = RAMP_S, source=None, pose=(0.0,) * 6, rt_priority: int = 0,
                 helper_rt_priority: int = 0) -> None:
        self.link = link
        self.rt_priority = rt_priority  # SCHED_FIFO for the loop thread, as the executive asks for
        # SCHED_FIFO for the process's other threads while the loop runs (executive.helper_rt_priority)
        self.helper_rt_priority = helper_rt_priority
        self.helpers_applied: list[str] = []
        self.source = source  # a setpoint source sampled every cycle, like the executive's
        self.pose = tuple(pose)
        self.lateness_s: list[float] = []  # wake-up lateness of every cycle
        self.missed = 0  # periods skipped after an overrun
        self.ramp_s = ramp_s
        self.state = state
        self.faults: tuple[str, ...] = ()
        self.recording: str | None = None
        self.period_s = period_s
        self.stalled = threading.Event()
        self.cycles = 0
        self.transitions: list[tuple[str, str]] = []
        self._since = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def refusal(self, name: str, args: dict) -> str | None:
        s = self.state
        if name == "engage" and s != "IDLE":
            return f"ENGAGE is accepted only from IDLE with the platform settled (state {s})"
        if name == "park" and s not in ("ENGAGING", "ENGAGED", "PARKING"):
            return f"PARK is accepted only from ENGAGING or ENGAGED (state {s})"
        if name == "reset" and s != "FAULT":
            return f"RESET clears a latched fault; there is none (state {s})"
        if name == "record":
            if args["action"] == "start" and self.recording:
                return f"already recording to {self.recording}"
            if args["action"] == "stop" and not self.recording:
                return "not recording"
        return None

    def apply(self, name: str, args: dict, now: float) -> None:
        if name == "engage":
            self._go("ENGAGING", now)
        elif name == "park" and self.state != "PARKING":
            self._go("PARKING", now)
        elif name in ("estop", "fault"):
            self.faults = ("ESTOP",) if name == "estop" else ("REQUESTED",)
            self._go("FAULT", now)
        elif name == "reset":
            self.faults = ()
            self._go("IDLE", now)
        elif name == "record":
            self.recording = (args.get("path") or "rec") if args["action"] == "start" else None

    def _go(self, state: str, now: float) -> None:
        self.transitions.append((self.state, state))
        self.state, self._since = state, now

    def _run(self) -> None:
        from rtctl.executive.timing import RtSetup, restore_helper_threads, setup_helper_threads

        helpers = RtSetup()
        if self.rt_priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
            except (OSError, AttributeError):
                pass  # not permitted here: the measurement is noisier, not wrong
            else:
                if self.helper_rt_priority:   # as the executive does at the start of its run
                    setup_helper_threads(helpers, self.helper_rt_priority, None)
                    self.helpers_applied = list(helpers.applied)
        try:
            self._cycles()
        finally:
            restore_helper_threads(helpers)

    def _cycles(self) -> None:
        nxt = time.monotonic()
        out = [0.0] * 6
        while not self._stop.is_set():
            nxt += self.period_s
            time.sleep(max(0.0, nxt - time.monotonic()))
            if self.stalled.is_set():
                nxt = time.monotonic()
                continue
            now = time.monotonic()
            self.lateness_s.append(now - nxt)
            if now - nxt > self.period_s:  # skip the missed periods, never burst
                k = int((now - nxt) / self.period_s)
                self.missed += k
                nxt += k * self.period_s
            if self.source is not None:
                self.source.sample(now, out)
            for cmd in self.link.poll_commands():
                reason = self.refusal(cmd.name, cmd.args)
                if reason is None:
                    self.apply(cmd.name, cmd.args, now)
                    cmd.accept(f"{self.state}")
                else:
                    cmd.refuse(reason)
            if self.state in ("ENGAGING", "PARKING") and now - self._since > self.ramp_s:
                self._go("ENGAGED" if self.state == "ENGAGING" else "IDLE", now)
            self.link.beat()
            self.cycles += 1
            if self.cycles % 10 == 1:
                settled = self.state == "IDLE" or (self.state == "FAULT" and now - self._since > self.ramp_s)
                self.link.publish_status(StatusSnapshot(settled=settled,
                    state=self.state, faults=self.faults, cycle=self.cycles, pose=self.pose,
                    setpoint_source="HostSetpointSource" if self.source is not None else "",
                    timing={"lateness_us": {"p50": 3.0, "p99": 40.0, "p99.9": 90.0, "max": 300.0}, "overruns": 0},
                    health={"sensor_rejects": 0}, calibration="none", recording=self.recording))

    def force(self, state: str) -> None:
        """Put the loop in ``state`` and keep it there (no ramps finish)."""
        self.stalled.set()
        time.sleep(3 * self.period_s)
        self.state, self._since = state, time.monotonic() + 3600.0
        self.faults = ("ESTOP",) if state == "FAULT" else ()
        self.stalled.clear()
        assert self.wait_state(state)

    def measure(self, seconds: float) -> tuple[float, float]:
        """(median, 90th percentile) of the wake-up lateness in s over the next ``seconds``."""
        mark = self.mark()
        time.sleep(seconds)
        return self.since(mark)

    def mark(self) -> int:
        return len(self.lateness_s)

    def since(self, mark: int) -> tuple[float, float]:
        late = sorted(self.lateness_s[mark:])
        return late[len(late) // 2], late[int(len(late) * 0.9)]

    def start(self) -> "FakeLoop":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def wait_state(self, state: str, timeout_s: float = 2.0) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            snap = self.link.snapshot()
            if snap is not None and snap.state == state:
                return True
            time.sleep(0.005)
        return False
