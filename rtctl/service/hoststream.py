"""The host pose stream: a UDP receiver thread and the interpolating setpoint source the loop samples.

:class:`HostStreamReceiver` (service thread) accepts datagrams only from the configured source
address, drops and counts garbage, bad CRCs, NaN, out-of-range poses, duplicates and out-of-order
sequence numbers, answers every datagram from the host with a reply (state, fault bits, measured
pose), turns ENGAGE / PARK words into link commands, and asks the loop to park when the stream
goes silent for ``stream_timeout_s`` while the platform is engaged.

:class:`HostPoseSource` (loop thread) interpolates the accepted poses linearly to the control rate,
``interpolation_delay_s`` behind the newest one, on the host's own timestamps mapped to the local
monotonic clock (or as far behind as the stream needs: ``adaptive_delay``). Past the newest pose it
holds it, or with ``extrapolate`` (rendered ``interpolation_delay_s`` behind, not adapted) carries
it on along the host's own velocity for up to one host period, when the host moves smoothly. The
executive's motion generator (rtctl.control.motion) shapes what it renders.
"""

from __future__ import annotations

import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, MutableSequence
from typing import Any

from rtctl.config.schema import HostStreamConfig

from . import hostproto as hp
from .loop_link import QueueFull, LoopLink

__all__ = ["HostPoseSource", "HostSetpointSource", "HostStreamReceiver", "DROP_REASONS"]

DROP_REASONS = ("foreign_source", "malformed", "bad_crc", "non_finite", "out_of_range", "duplicate",
                "out_of_order")
_RESET = None  # marker on the hand-off queue: a new stream starts, forget the old poses


class HostPoseSource:
    """Linear interpolation of host poses at the control rate. Loop side: :meth:`sample` only.

    Poses arrive through :meth:`push` (receiver thread) as ``(t_local_s, pose)`` on a bounded deque;
    the loop drains it. ``pose`` is (x, y, z, roll, pitch, yaw) in m and rad.

    The render time is ``delay_s`` behind the loop's clock, or with ``adaptive`` the delay the
    stream needs, measured by the receiver thread: the 90th percentile over the last ``window``
    poses of how long after the pose before it each one arrived (``arrival − t_previous``: its
    period plus its lateness), plus ``ADAPT_MARGIN_S``, never below ``delay_s``. A pose later than
    that (a dropped or very late datagram) is held for; the delay does not follow it. The loop
    slews to a new delay at ``DELAY_SLEW`` of real time, so that the rendered pose never jumps.

    ``extrapolate_accel`` (6 values, m/s² and rad/s², or None: off): the render time is ``delay_s``
    behind the clock, not adapted (default 0: the newest pose is rendered as soon as it is there);
    past the newest pose it moves on along the host's last segment velocity, for at most one host
    period (the 90th percentile of the gaps; held there for one more, then brought back to the
    newest pose over a third), but only while the host moves smoothly: its last two segment
    velocities differ by no more than these accelerations allow. A step, a teleport or a stop is
    never carried on: the newest pose is held.

    ``holding`` (the reply's flag bit 1): the next pose is overdue — the render time is past the
    newest pose by more than the stream's own gap (with interpolation: past it at all).
    """

    #: Added to the measured need (s): the loop's own wake-up scatter.
    ADAPT_MARGIN_S = 0.002
    #: The delay changes by at most this share of the time that passes (render time runs at 0.9–1.1×).
    DELAY_SLEW = 0.1
    #: The delay at the start of a stream, before five poses have been measured (s).
    START_DELAY_S = 0.05

    def __init__(self, delay_s: float, capacity: int = 256, adaptive: bool = False, window: int = 100,
                 extrapolate_accel: Any = None) -> None:
        self.delay_s = float(delay_s)
        self.adaptive = bool(adaptive)
        self.extrapolate = extrapolate_accel is not None
        self._gate = [float(a) for a in extrapolate_accel] if self.extrapolate else [0.0] * 6
        self._v = [0.0] * 6          # loop: the newest segment's velocity (per s), carried on when smooth
        self._v_prev = [0.0] * 6
        self._smooth = False
        self._have_v = False
        self._adapts = self.adaptive and not self.extrapolate   # extrapolating renders at delay_s
        self._incoming: deque[Any] = deque(maxlen=capacity)
        self._pending: deque[tuple[float, tuple[float, ...]]] = deque()
        self._a: tuple[float, tuple[float, ...]] | None = None
        self.holding = True  # loop-owned; true while past the newest pose (or none yet)
        self.samples_used = 0
        # receiver thread: the adaptive delay's statistics
        self._gaps: deque[float] = deque(maxlen=window)
        self._prev_t: float | None = None
        self.needed_delay_s = self.delay_s if not self._adapts else max(self.delay_s, self.START_DELAY_S)
        self.needed_gap_s = self.START_DELAY_S   # the stream's gap (p90): the horizon, and when a pose is overdue
        # loop thread: the delay in use
        self.current_delay_s = self.needed_delay_s
        self._target_delay_s = self.needed_delay_s
        self._gap_s = self.needed_gap_s
        self._last_sample_s: float | None = None

    @classmethod
    def from_config(cls, host_cfg: Any, motion: Any = None) -> "HostPoseSource":
        """The source ``service.host`` asks for (``interpolation_delay_s``, ``adaptive_delay``,
        ``extrapolate``, gated by the accelerations of ``motion``, the ``control.motion`` section:
        a host moving within what the generator commands moves smoothly)."""
        gate = None
        if host_cfg.extrapolate:
            if motion is None:
                raise ValueError("service.host.extrapolate needs control.motion for its acceleration gate")
            gate = [motion.linear_acceleration_mps2] * 3 + [motion.angular_acceleration_radps2] * 3
        return cls(host_cfg.interpolation_delay_s, adaptive=host_cfg.adaptive_delay, extrapolate_accel=gate)

    @staticmethod
    def _p90(values: deque[float]) -> float:
        v = sorted(values)
        return v[min(len(v) - 1, int(0.9 * len(v)))]

    # receiver thread
    def push(self, t_local_s: float, pose: tuple[float, ...], arrival_s: float | None = None) -> None:
        if arrival_s is not None:
            if self._prev_t is not None:
                self._gaps.append(arrival_s - self._prev_t)
            self._prev_t = t_local_s
            if len(self._gaps) >= 5:
                self.needed_gap_s = self._p90(self._gaps)
                if self._adapts:
                    self.needed_delay_s = max(self.delay_s, self.needed_gap_s + self.ADAPT_MARGIN_S)
        self._incoming.append((t_local_s, pose, self.needed_delay_s, self.needed_gap_s))

    def restart(self) -> None:
        self._gaps.clear()
        self._prev_t = None
        self.needed_gap_s = self.START_DELAY_S
        if self._adapts:
            self.needed_delay_s = max(self.delay_s, self.START_DELAY_S)
        self._incoming.append(_RESET)

    # loop thread
    def sample(self, t_s: float, out: MutableSequence[float]) -> bool:
        """Write the pose for local time ``t_s`` into ``out`` (6 values); False while no pose yet."""
        q, pending = self._incoming, self._pending
        while q:
            item = q.popleft()
            if item is _RESET:
                pending.clear()
                self._a = None
                self._smooth = self._have_v = False
                self.current_delay_s = self._target_delay_s = self.needed_delay_s
            else:
                pending.append((item[0], item[1]))
                self._target_delay_s = item[2]
                self._gap_s = item[3]
        if self._last_sample_s is not None and self.current_delay_s != self._target_delay_s:
            step = self.DELAY_SLEW * max(t_s - self._last_sample_s, 0.0)
            d = self._target_delay_s - self.current_delay_s
            self.current_delay_s += max(-step, min(step, d))
        self._last_sample_s = t_s
        t_r = t_s - self.current_delay_s
        while pending and pending[0][0] <= t_r:
            self._advance(pending.popleft())
        a = self._a
        if a is None:
            if not pending:
                return False
            p = pending[0][1]  # the render time has not reached the first pose yet: hold it
            for i in range(6):
                out[i] = p[i]
            self.holding = True
            return True
        if pending:
            b = pending[0]
            w = (t_r - a[0]) / (b[0] - a[0])
            pa, pb = a[1], b[1]
            for i in range(6):
                out[i] = pa[i] + w * (pb[i] - pa[i])
            self.holding = False
        else:
            pa = a[1]
            ahead = t_r - a[0]
            gap = self._gap_s
            if self._smooth and ahead < 3.0 * gap:
                # carried on along the host's velocity for one gap, held there for one more (a
                # datagram lost), then brought back to the newest pose over a third: a host that
                # stopped sending is left where it said it was
                h = ahead if ahead <= gap else gap if ahead <= 2.0 * gap else 3.0 * gap - ahead
                v = self._v
                for i in range(6):
                    out[i] = pa[i] + v[i] * h
            else:
                for i in range(6):
                    out[i] = pa[i]
            self.holding = ahead > gap if self.extrapolate else True
        return True

    def _advance(self, b: tuple[float, tuple[float, ...]]) -> None:
        """``b`` becomes the newest pose the render time has passed; with extrapolation, its
        segment's velocity and whether the host moves smoothly (no allocation: lists in place)."""
        a, self._a = self._a, b
        self.samples_used += 1
        if not self.extrapolate:
            return
        v, vp = self._v, self._v_prev
        vp[:] = v
        if a is None or b[0] <= a[0]:
            self._smooth = self._have_v = False
            return
        dt = b[0] - a[0]
        smooth = self._have_v   # two segments are needed to judge the host's acceleration
        pa, pb, gate = a[1], b[1], self._gate
        for i in range(6):
            v[i] = (pb[i] - pa[i]) / dt
            if abs(v[i] - vp[i]) > gate[i] * dt:
                smooth = False
        self._smooth, self._have_v = smooth, True


class HostSetpointSource:
    """The executive's setpoint-source face of a :class:`HostPoseSource`.

    The executive passes time since ENGAGED; host poses live on the monotonic clock the receiver
    stamps them with, so this reads that clock (one call, no allocation) instead. The stream never
    ends by itself: ``done`` is always False (a silent host leads to PARK, see the receiver).
    """

    def __init__(self, source: HostPoseSource, clock: Callable[[], float] = time.monotonic) -> None:
        self.poses = source
        self.clock = clock

    def sample(self, t_s: float, out: MutableSequence[float]) -> bool:
        return self.poses.sample(self.clock(), out)

    def done(self, t_s: float) -> bool:
        return False


class HostStreamReceiver:
    """UDP receiver of the host pose stream (a daemon thread; or call :meth:`handle` directly)."""

    def __init__(self, cfg: HostStreamConfig, link: LoopLink, source: HostPoseSource,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.link = link
        self.source = source
        self.clock = clock
        self.counters: dict[str, int] = {"received": 0, "accepted": 0, "replies": 0, "stream_timeouts": 0,
                                         "park_requests": 0, "commands_refused": 0,
                                         **{r: 0 for r in DROP_REASONS}}
        self.last_drop = ""
        self._last_seq: int | None = None
        self._last_ts: int | None = None
        self._last_valid_s: float | None = None
        self._offset_s: float | None = None  # local monotonic minus host clock, running minimum
        self._stream_live = False
        self._reply_seq = 0
        self._sock: socket.socket | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def dropped(self) -> int:
        return sum(self.counters[r] for r in DROP_REASONS)

    # ---- per datagram -----------------------------------------------------------------------------
    def handle(self, data: bytes, addr: tuple[str, int], now_s: float | None = None) -> str:
        """Process one datagram; returns ``"accepted"`` or the drop reason (a counter name)."""
        now = self.clock() if now_s is None else now_s
        self.counters["received"] += 1
        if addr[0] != self.cfg.source_address:
            return self._drop("foreign_source", f"from {addr[0]}")
        self.check_timeout(now)
        try:
            msg = hp.decode_command(data)
        except hp.DatagramError as exc:
            return self._drop(exc.reason, str(exc))
        lim = (self.cfg.max_translation_m,) * 3 + (self.cfg.max_rotation_rad,) * 3
        for i, (v, m) in enumerate(zip(msg.pose, lim)):
            if abs(v) > m:
                return self._drop("out_of_range", f"pose[{i}] = {v:g} beyond +/-{m:g}")
        if self._last_seq is not None:
            if msg.sequence == self._last_seq:
                return self._drop("duplicate", f"sequence {msg.sequence}")
            if not hp.seq_newer(msg.sequence, self._last_seq) or msg.timestamp_us <= (self._last_ts or 0):
                return self._drop("out_of_order", f"sequence {msg.sequence} after {self._last_seq}")
        if not self._stream_live:
            self._stream_live = True
            self._offset_s = None
            self.source.restart()
        dt = 0.0 if self._last_valid_s is None else now - self._last_valid_s
        self._last_seq, self._last_ts, self._last_valid_s = msg.sequence, msg.timestamp_us, now
        self.counters["accepted"] += 1
        t_host = msg.timestamp_us * 1e-6
        cand = now - t_host
        # network delay only adds to the offset, so keep its minimum; let it creep up by 200 ppm of
        # elapsed time so that a host clock running slow is followed
        self._offset_s = cand if self._offset_s is None else min(cand, self._offset_s + 2e-4 * dt)
        if msg.command == hp.CMD_NEW_POSE:
            self.source.push(t_host + self._offset_s, msg.pose, now)
        else:
            self._submit(hp.COMMAND_NAMES[msg.command], {"cause": "host command"})
        return "accepted"

    def check_timeout(self, now_s: float) -> bool:
        """Stream silent for ``stream_timeout_s``: forget it; park if engaged. True when it timed out."""
        if not self._stream_live or self._last_valid_s is None:
            return False
        if now_s - self._last_valid_s <= self.cfg.stream_timeout_s:
            return False
        self._stream_live = False
        self._last_seq = self._last_ts = None  # a restarted host may begin at any sequence
        self.counters["stream_timeouts"] += 1
        snap = self.link.snapshot()
        if snap is not None and snap.state in ("ENGAGING", "ENGAGED"):
            self.counters["park_requests"] += 1
            self._submit("park", {"cause": f"host stream silent for more than {self.cfg.stream_timeout_s:g} s"})
        return True

    def reply(self) -> bytes:
        snap = self.link.snapshot()
        self._reply_seq += 1
        flags = (1 if snap is not None and "host" in snap.setpoint_source.lower() else 0) | \
            (2 if self.source.holding else 0) | \
            (4 if snap is not None and snap.motion.get("limited_now") else 0)
        return hp.encode_reply(
            snap.state if snap else "POWER_UP", snap.faults if snap else (), self._last_seq or 0, self._reply_seq,
            int(self.clock() * 1e6), self.dropped, snap.pose if snap else (0.0,) * 6, flags)

    def _submit(self, name: str, args: dict[str, Any]) -> None:
        try:
            self.link.submit(name, args, source="host")
        except QueueFull:
            self.counters["commands_refused"] += 1

    def _drop(self, reason: str, detail: str) -> str:
        self.counters[reason] += 1
        self.last_drop = f"{reason}: {detail}"
        return reason

    # ---- thread -----------------------------------------------------------------------------------
    def open(self) -> tuple[str, int]:
        """Bind the socket (errors are OSError naming the address); returns the bound address."""
        s = socket.socket(socket.AF_INET6 if ":" in self.cfg.bind_address else socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.cfg.bind_address, self.cfg.port))
        except OSError as exc:
            s.close()
            raise OSError(exc.errno, f"cannot bind the host stream to {self.cfg.bind_address}:{self.cfg.port}: "
                                     f"{exc.strerror}") from exc
        s.setblocking(False)
        self._sock = s
        return s.getsockname()[:2]

    def serve_forever(self) -> None:
        assert self._sock is not None, "call open() first"
        sel = selectors.DefaultSelector()
        sel.register(self._sock, selectors.EVENT_READ)
        tick = max(0.005, min(0.05, self.cfg.stream_timeout_s / 4))
        try:
            while not self._stop.is_set():
                if sel.select(tick):
                    for _ in range(64):  # bounded burst, then check the timeout again
                        try:
                            data, addr = self._sock.recvfrom(2048)
                        except (BlockingIOError, InterruptedError):
                            break
                        self.handle(data, addr)
                        if addr[0] == self.cfg.source_address:
                            try:
                                self._sock.sendto(self.reply(), addr)
                                self.counters["replies"] += 1
                            except OSError:
                                pass
                self.check_timeout(self.clock())
        finally:
            sel.close()

    def start(self) -> tuple[str, int]:
        addr = self.open() if self._sock is None else self._sock.getsockname()[:2]
        self._thread = threading.Thread(target=self.serve_forever, name="rtctl-host-udp", daemon=True)
        self._thread.start()
        return addr

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None
