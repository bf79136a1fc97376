"""The host interface: a UDP receiver thread and the interpolating setpoint source the loop samples.

:class:`HostStreamReceiver` (service thread) holds the policy every host protocol shares: it
accepts datagrams only from ``service.host.allowed_sources`` (others are dropped, counted, never
answered), hands each to the protocol's adapter (:mod:`rtctl.service.hosts`: RTCH, Moog 6DOF2000E,
output-string templates), which turns it into one ``HostCommand`` or a drop reason (garbage, bad
CRCs, NaN, duplicates, out-of-order sequence numbers, short packets), range-checks the pose, lets
the router (:class:`~rtctl.service.hosts.route.HostRouter`) carry it out (link commands, poses,
LENGTH through FK, freeze, effects), answers with the protocol's reply built from the newest cycle
(:class:`rtctl.executive.latest.LatestState`), and asks the loop to park when the stream goes silent
for ``stream_timeout_s`` while the platform is engaged.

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
import time
from collections import deque
from collections.abc import Callable, MutableSequence
from typing import Any

import numpy as np

from rtctl.config.schema import HostStreamConfig
from rtctl.executive.latest import L_CLOCK, L_CYCLE, L_FAULT, L_LEGS, L_POSE, L_SETTLED, L_STATE
from rtctl.executive.latest import WIDTH as LATEST_WIDTH
from rtctl.executive.states import Fault, State

from . import hostproto as hp
from .hostthread import HostThread
from .hosts import PROTOCOLS, HostAdapter, HostCommand, HostStatus
from .hosts.route import HostRouter
from .loop_link import LoopLink

__all__ = ["HostPoseSource", "HostSetpointSource", "HostStreamReceiver", "DROP_REASONS", "MORE_DROP_REASONS",
           "make_adapter"]

DROP_REASONS = ("foreign_source", "malformed", "bad_crc", "non_finite", "out_of_range", "duplicate",
                "out_of_order")
#: Drops of the other protocols and modes: a short template frame, a length set no pose has, MDA
#: without a washout filter.
MORE_DROP_REASONS = ("short", "length_unsolvable", "mda_refused")
_STATE_NAMES = {int(s): s.name for s in State}
_FAULT_NAMES = {int(f): f.name for f in Fault}
_NO_STATUS = HostStatus()   # for adapters whose decoding does not depend on the state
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
        # freeze and special effects (set by the receiver thread, one reference each; played here)
        self.frozen = False
        self._was_frozen = False
        self._held = [0.0] * 6
        self._fx: Any = None
        self.fx_gain = 0.0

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

    def set_freeze(self, on: bool) -> None:
        """Hold the rendered pose where it is (True) or resume the stream (False); receiver side.
        Not a fault and not a park: on resume the generator moves smoothly to the stream's pose."""
        self.frozen = bool(on)

    def set_effects(self, player: Any) -> None:
        """A new effects overlay (:class:`~rtctl.service.hosts.effects.EffectsPlayer`, None: none);
        it fades in from the present gain, and the old one ends at once."""
        self._fx = player

    def restart(self) -> None:
        self._gaps.clear()
        self._prev_t = None
        self.needed_gap_s = self.START_DELAY_S
        if self._adapts:
            self.needed_delay_s = max(self.delay_s, self.START_DELAY_S)
        self._incoming.append(_RESET)

    # loop thread
    def sample(self, t_s: float, out: MutableSequence[float]) -> bool:
        """Write the pose for local time ``t_s`` into ``out`` (6 values); False while no pose yet.
        While :attr:`frozen` the pose rendered when the freeze began is held; the effects overlay
        (fading in, or out while frozen; from zero after a pause in sampling: a park) is added."""
        last = self._last_sample_s
        ok = self._sample(t_s, out)
        if not ok:
            return False
        if self.frozen:
            held = self._held
            if not self._was_frozen:
                self._was_frozen = True
                for i in range(6):
                    held[i] = out[i]
            else:
                for i in range(6):
                    out[i] = held[i]
        elif self._was_frozen:
            self._was_frozen = False
        fx = self._fx
        if fx is not None:
            dt = 0.0 if last is None else t_s - last
            if dt > 0.1:
                self.fx_gain = 0.0   # not sampled for a while (parked): fade in again
            rate = dt / fx.fade_s if fx.fade_s > 0.0 else 1.0
            g = self.fx_gain
            g = max(0.0, g - rate) if self.frozen else min(1.0, g + rate)
            self.fx_gain = g
            if g > 0.0:
                fx.add(t_s, g, out)
        return True

    def _sample(self, t_s: float, out: MutableSequence[float]) -> bool:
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


def make_adapter(cfg: HostStreamConfig, geometry: Any = None) -> HostAdapter:
    """The adapter ``service.host.protocol`` names (one registry: :data:`rtctl.service.hosts.PROTOCOLS`)."""
    return PROTOCOLS[cfg.protocol](cfg, geometry)


class _AllowList:
    """``service.host.allowed_sources`` (addresses or networks; empty: ``source_address`` alone)."""

    def __init__(self, cfg: HostStreamConfig) -> None:
        import ipaddress

        entries = tuple(cfg.allowed_sources) or (cfg.source_address,)
        self.networks = [ipaddress.ip_network(e, strict=False) for e in entries]
        self._seen: dict[str, bool] = {}

    def __call__(self, address: str) -> bool:
        ok = self._seen.get(address)
        if ok is None:
            import ipaddress

            try:
                ip = ipaddress.ip_address(address.split("%")[0])
                ok = any(ip in n for n in self.networks)
            except ValueError:
                ok = False
            if len(self._seen) < 4096:   # a flood of forged sources is judged, not remembered
                self._seen[address] = ok
        return ok


class HostStreamReceiver(HostThread):
    """The host interface's receiver (a daemon thread; or call :meth:`handle` directly): the policy
    every protocol shares. Datagrams from a source the allow-list does not name are dropped, counted
    and never answered; the adapter (``service.host.protocol``, :mod:`rtctl.service.hosts`) turns
    the rest into one :class:`HostCommand` each, the router carries it out; a stream silent for
    ``stream_timeout_s`` while the platform moves asks for a park. Replies (protocols that answer)
    go to ``reply_address``:``reply_port``, or to the sender; they are built from the newest cycle
    (``latest``: :class:`rtctl.executive.latest.LatestState`), else from the status snapshot.
    """

    THREAD_NAME = "rtctl-host-udp"

    def __init__(self, cfg: HostStreamConfig, link: LoopLink, source: HostPoseSource,
                 clock: Callable[[], float] = time.monotonic, *, adapter: HostAdapter | None = None,
                 latest: Any = None, fk: Callable | None = None, washout: Any = None, geometry: Any = None,
                 loop_clock: Callable[[], float] = time.perf_counter, effect_bounds: Any = None) -> None:
        self.cfg = cfg
        self.link = link
        self.source = source
        self.clock = clock
        self.loop_clock = loop_clock
        self.adapter = adapter or make_adapter(cfg, geometry)
        self.latest = latest
        self.router = HostRouter(link, source, fk=fk, washout=washout, effect_bounds=effect_bounds)
        self.allowed = _AllowList(cfg)
        reasons = DROP_REASONS + MORE_DROP_REASONS
        self.drop_reasons = reasons + tuple(r for r in self.adapter.DROP_REASONS if r not in reasons)
        self.counters: dict[str, int] = {"received": 0, "accepted": 0, "replies": 0, "stream_timeouts": 0,
                                         "park_requests": 0, "commands_refused": 0,
                                         **{r: 0 for r in self.drop_reasons}}
        self.last_drop = ""
        self._last_valid_s: float | None = None
        self._stream_live = False
        self._row = np.zeros(LATEST_WIDTH)
        self._sock: socket.socket | None = None
        super().__init__()

    @property
    def dropped(self) -> int:
        return sum(self.counters[r] for r in self.drop_reasons)

    def status(self) -> HostStatus:
        """The newest cycle (or the snapshot) and this interface's counters, protocol-free."""
        snap = self.link.snapshot()
        state, faults, settled, pose, legs, cycle, age = "POWER_UP", (), False, (0.0,) * 6, (0.0,) * 6, 0, 0.0
        lt = self.latest
        if lt is not None and lt.read_into(self._row):
            r = self._row
            state = _STATE_NAMES.get(int(r[L_STATE]), "POWER_UP")
            f = int(r[L_FAULT])
            faults = (_FAULT_NAMES.get(f, "OTHER"),) if f else ()
            settled, pose, legs = bool(r[L_SETTLED]), tuple(r[L_POSE].tolist()), tuple(r[L_LEGS].tolist())
            cycle, age = int(r[L_CYCLE]), self.loop_clock() - float(r[L_CLOCK])
        elif snap is not None:
            state, faults, settled, pose, cycle = snap.state, tuple(snap.faults), snap.settled, tuple(snap.pose), \
                snap.cycle
        motion = snap.motion if snap is not None else {}
        return HostStatus(
            state=state, faults=faults, settled=settled, pose=pose, legs=legs, cycle=cycle, age_s=age,
            sequence=getattr(self.adapter, "last_seq", None) or 0, dropped=self.dropped,
            source_active=snap is not None and "host" in snap.setpoint_source.lower(),
            holding=self.source.holding, limited=bool(motion.get("limited_now")), frozen=self.source.frozen,
            mode=getattr(self.adapter, "mode", "DOF"), extra={"clock_us": int(self.clock() * 1e6)})

    # ---- per datagram -----------------------------------------------------------------------------
    def handle(self, data: bytes, addr: tuple[str, int] | None, now_s: float | None = None) -> str:
        """Process one message (``addr`` None: a serial line, which has no sender); returns
        ``"accepted"`` or the drop reason (a counter name)."""
        now = self.clock() if now_s is None else now_s
        self.counters["received"] += 1
        if addr is not None and not self.allowed(addr[0]):
            return self._drop("foreign_source", f"from {addr[0]}")
        self.check_timeout(now)
        try:
            cmd = self.adapter.decode(data, now, self.status() if self.adapter.needs_status else _NO_STATUS)
        except hp.DatagramError as exc:
            return self._drop(exc.reason, str(exc))
        pose, why = self.router.pose_of(cmd)
        if why:
            reason, _, detail = why.partition(": ")
            self.adapter.rejected(reason)
            return self._drop(reason, detail)
        if pose is not None:
            lim = (self.cfg.max_translation_m,) * 3 + (self.cfg.max_rotation_rad,) * 3
            for i, (v, m) in enumerate(zip(pose, lim)):
                if not abs(v) <= m:
                    self.adapter.rejected("out_of_range")
                    return self._drop("out_of_range", f"pose[{i}] = {v:g} beyond +/-{m:g}")
        self.adapter.accepted(cmd, now)
        if not self._stream_live:
            self._stream_live = True
            self.source.restart()
        self._last_valid_s = now
        self.counters["accepted"] += 1
        self.router.apply(cmd, pose, now, f"host ({self.adapter.name})")
        self.counters["commands_refused"] = self.router.commands_refused
        return "accepted"

    def check_timeout(self, now_s: float) -> bool:
        """Stream silent for ``stream_timeout_s``: forget it; park if engaged. True when it timed out."""
        if not self._stream_live or self._last_valid_s is None:
            return False
        if now_s - self._last_valid_s <= self.cfg.stream_timeout_s:
            return False
        self._stream_live = False
        self.counters["stream_timeouts"] += 1
        engaged = self.status().state in ("ENGAGING", "ENGAGED")
        self.adapter.stream_lost(engaged)
        if engaged:
            self.counters["park_requests"] += 1
            self.router.submit("park", f"host stream silent for more than {self.cfg.stream_timeout_s:g} s")
            self.counters["commands_refused"] = self.router.commands_refused
        return True

    def reply(self) -> bytes | None:
        """The protocol's answer, from the newest cycle (None: the protocol answers nothing)."""
        return self.adapter.encode_status(self.status())

    def reply_to(self, addr: tuple[str, int]) -> tuple[str, int]:
        return (self.cfg.reply_address or addr[0], self.cfg.reply_port or addr[1])

    def status_counters(self) -> dict[str, Any]:
        """For the daemon's status and the dashboard: the counters, the protocol's own, the last drop."""
        return {**self.counters, "protocol": self.adapter.name, "dropped": self.dropped, "last_drop": self.last_drop,
                "frozen": self.source.frozen, "effects_gain": round(self.source.fx_gain, 3),
                "effects_refused": self.router.effects_refused,
                **{f"{self.adapter.name}.{k}": v for k, v in self.adapter.counters().items()}}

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
        answers = self.adapter.replies
        try:
            while not self._stop.is_set():
                if sel.select(tick):
                    for _ in range(64):  # bounded burst, then check the timeout again
                        try:
                            data, addr = self._sock.recvfrom(2048)
                        except (BlockingIOError, InterruptedError):
                            break
                        r = self.handle(data, addr)
                        if answers and r != "foreign_source":
                            out = self.reply()
                            if out is not None:
                                try:
                                    self._sock.sendto(out, self.reply_to(addr))
                                    self.counters["replies"] += 1
                                except OSError:
                                    pass
                self.check_timeout(self.clock())
        finally:
            sel.close()

    def opened(self) -> tuple[str, int] | None:
        return None if self._sock is None else self._sock.getsockname()[:2]

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
