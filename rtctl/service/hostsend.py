"""A small host: streams poses of a trajectory to the daemon's UDP port (``rtctl host-send``).

It is also the reference client of docs/host-protocol.md: sequence numbers from 1, timestamps from
the host's monotonic clock in µs, ENGAGE first (the host holds the first pose until engaged), PARK
at the end, every reply read and checked.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from . import hostproto as hp

__all__ = ["HostSender", "SendSummary"]

_STATE_NAMES = {v: k for k, v in hp.STATE_CODES.items()}


@dataclass
class SendSummary:
    sent: int = 0
    replies: int = 0
    bad_replies: int = 0
    last_state: str = "?"
    last_fault_bits: int = 0
    dropped_by_daemon: int = 0
    last_pose: tuple[float, ...] = field(default_factory=tuple)


class HostSender:
    """UDP sender to ``(address, port)``; replies are read without blocking after every send."""

    def __init__(self, address: str, port: int, bind_address: str = "", clock: Callable[[], float] = time.monotonic):
        self.addr = (address, port)
        self.sock = socket.socket(socket.AF_INET6 if ":" in address else socket.AF_INET, socket.SOCK_DGRAM)
        if bind_address:
            self.sock.bind((bind_address, 0))
        self.sock.setblocking(False)
        self.clock = clock
        # start from the clock in ms: at <= 1000 datagrams/s a later run starts above an earlier run's
        # last number, so the daemon takes it as the same stream going on, not as old datagrams
        self.seq = int(clock() * 1000) & 0xFFFFFFFF
        self.summary = SendSummary()

    def send(self, command: int, pose: Sequence[float]) -> None:
        self.seq = (self.seq + 1) & 0xFFFFFFFF
        self.sock.sendto(hp.encode_command(command, self.seq, int(self.clock() * 1e6), pose), self.addr)
        self.summary.sent += 1
        self.read_replies()

    def read_replies(self) -> None:
        s = self.summary
        while True:
            try:
                data = self.sock.recv(512)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:  # ICMP port unreachable: nobody listens (yet)
                return
            try:
                r = hp.decode_reply(data)
            except hp.DatagramError:
                s.bad_replies += 1
                continue
            s.replies += 1
            s.last_state = _STATE_NAMES.get(r.state, f"code {r.state}")
            s.last_fault_bits, s.dropped_by_daemon, s.last_pose = r.fault_bits, r.dropped, r.pose

    def wait_state(self, states: Sequence[str], pose: Sequence[float], rate_hz: float, timeout_s: float) -> bool:
        """Keep sending ``pose`` (as NEW_POSE, a keep-alive) until a reply shows one of ``states``."""
        end = self.clock() + timeout_s
        while self.clock() < end:
            if self.summary.last_state in states:
                return True
            self.send(hp.CMD_NEW_POSE, pose)
            time.sleep(1.0 / rate_hz)
        self.read_replies()
        return self.summary.last_state in states

    def stream(self, poses_at: Callable[[float], Sequence[float]], duration_s: float, rate_hz: float) -> None:
        """Send NEW_POSE ``poses_at(t)`` for t in [0, duration] at ``rate_hz`` on absolute deadlines."""
        period = 1.0 / rate_hz
        t0 = self.clock()
        k = 0
        while k * period <= duration_s + 1e-9:
            delay = t0 + k * period - self.clock()
            if delay > 0:
                time.sleep(delay)
            self.send(hp.CMD_NEW_POSE, poses_at(k * period))
            k += 1

    def close(self) -> None:
        self.sock.close()
