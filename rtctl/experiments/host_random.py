"""Random host behaviour in simulated time (issue 13): whatever a host sends, the platform follows it
and never faults.

:class:`RandomHost` draws a host from a seed: steps and teleports to anywhere in the pose box a host
may send (often beyond the legs' stroke), smooth multi-axis motion, pauses shorter than the stream
timeout, each segment at its own rate in 30–1000 Hz, with send jitter, 3 % of datagrams dropped and
a network delay that reorders what overlaps. :func:`run_episode` plays it through the real datagram
receiver (:class:`~rtctl.service.hoststream.HostStreamReceiver`) into the executive on the default
simulated rig, in virtual time, and measures on every cycle what the properties are about: the
state, the commanded and true legs against the stroke and the leg velocity and acceleration limits,
and, for every target held for ``HOLD_S``, the true pose against it (or against the reachable pose
nearest to it along the path when it lies outside the envelope). ``tests/test_motion_property.py``
asserts the properties; ``rtctl bench motion`` reports the figures of longer runs.
"""

from __future__ import annotations

import heapq
import io
import math
import tempfile
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rtctl import config as rconfig

__all__ = ["HOLD_S", "RandomHost", "EpisodeResult", "HostRig", "run_episode"]

#: A target is "held" when the host sends it for at least this long; it must be reached by then.
HOLD_S = 2.0
#: Reached: within these of the (reachable) target, m and rad.
REACH_M, REACH_RAD = 1e-3, math.radians(0.05)


class RandomHost:
    """The datagrams of one random host: ``datagrams`` as (send time, arrival time, pose), sorted by
    send time (the sequence number is the send order), and ``holds``: (first send time, pose) of the
    targets sent for at least ``HOLD_S``. Times are on the loop's clock from ``t0_s``."""

    def __init__(self, seed: int, duration_s: float, t0_s: float = 0.0) -> None:
        rng = np.random.default_rng(seed)
        self.datagrams: list[tuple[float, float, tuple[float, ...]]] = []
        self.holds: list[tuple[float, np.ndarray]] = []
        self.counts = {"segments": 0, "teleports": 0, "holds": 0, "smooth": 0, "pauses": 0, "dropped": 0}
        t = t0_s + 0.3
        end = t0_s + duration_s - HOLD_S - 0.5
        deg = math.pi / 180.0
        while t < end:
            rate = float(np.exp(rng.uniform(math.log(30.0), math.log(1000.0))))
            kind = str(rng.choice(["hold", "teleport", "smooth", "pause"], p=[0.3, 0.25, 0.35, 0.1]))
            self.counts["segments"] += 1
            if kind == "pause":   # nothing sent for less than the stream timeout (0.5 s)
                self.counts["pauses"] += 1
                t += float(rng.uniform(0.05, 0.4))
                continue
            if kind in ("hold", "teleport"):
                pose = np.concatenate([rng.uniform(-0.2, 0.2, 2), rng.uniform(-0.3, 0.3, 1),
                                       rng.uniform(-0.25, 0.25, 3)])
                seg_s = HOLD_S + 0.6 if kind == "hold" else float(rng.uniform(0.05, 1.5))
                self.counts["holds" if kind == "hold" else "teleports"] += 1
                if kind == "hold":
                    self.holds.append((t, pose.copy()))
                fn = _constant(pose)
            else:
                self.counts["smooth"] += 1
                seg_s = float(rng.uniform(2.0, 5.0))
                base = rng.uniform(-0.5, 0.5, 6) * np.array([0.1, 0.1, 0.1, 0.15, 0.15, 0.2])
                amp = rng.uniform(0.0, 1.0, 6) * np.array([0.05, 0.05, 0.04, 4 * deg, 4 * deg, 5 * deg])
                fn = _sines(base, amp, rng.uniform(0.1, 1.5, 6), rng.uniform(0.0, 2 * math.pi, 6), t)
            n = max(1, int(seg_s * rate))
            for k in range(n):
                send = t + k / rate + float(rng.normal(0.0, 0.15 / rate))
                if rng.random() < 0.03:
                    self.counts["dropped"] += 1
                    continue
                arrival = send + float(rng.exponential(0.0015))
                self.datagrams.append((send, arrival, tuple(float(v) for v in fn(t + k / rate))))
            t += seg_s
        self.datagrams.sort(key=lambda d: d[0])


def _constant(pose: np.ndarray):
    p = pose.copy()
    return lambda s: p


def _sines(base, amp, freq, phase, t_seg):
    return lambda s: base + amp * np.sin(2 * math.pi * freq * (s - t_seg) + phase)


@dataclass
class EpisodeResult:
    """What one episode measured (SI units; ``reach_*``: the worst true-pose error at a hold's end)."""

    seed: int
    duration_s: float
    faults: list[str] = field(default_factory=list)
    cmd_leg_min_m: float = math.inf
    cmd_leg_max_m: float = -math.inf
    true_leg_min_m: float = math.inf
    true_leg_max_m: float = -math.inf
    cmd_v_max_mps: float = 0.0
    cmd_a_max_mps2: float = 0.0
    true_v_max_mps: float = 0.0
    true_a_max_mps2: float = 0.0
    reach_m: float = 0.0
    reach_rad: float = 0.0
    misses: list[str] = field(default_factory=list)      # holds not reached, as text
    edge_errors: list[str] = field(default_factory=list)  # envelope-limited goals not on the edge
    checked_holds: int = 0
    limited_holds: int = 0
    counts: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items()}


class _Source:
    """The executive's setpoint-source face of the receiver's pose source, on the virtual clock."""

    def __init__(self, poses: Any, now) -> None:
        self.poses, self.now = poses, now

    def sample(self, t_s: float, out) -> bool:
        return self.poses.sample(self.now(), out)

    def done(self, t_s: float) -> bool:
        return False


class HostRig:
    """The simulated rig (seeded nulls, parameter scatter, calibrated nulls) with the executive in
    virtual time and a host stream through the real receiver: ``cycle()`` runs one period,
    ``send(pose, sequence, t_send_s, t_arrival_s)`` hands the receiver one datagram."""

    def __init__(self, seed: int, override: dict | None = None, blackbox_dir: str | None = None) -> None:
        from rtctl.control import make_controller
        from rtctl.executive.loop import Executive
        from rtctl.model import Platform
        from rtctl.service.hoststream import HostPoseSource, HostStreamReceiver
        from rtctl.service.loop_link import LoopLink
        from rtctl.backends import SIMULATED, backend_class
        from sim_backend.plant import HydraulicPlant

        self.cfg = cfg = rconfig.load_dict(override or {})
        self.platform = Platform(cfg)
        self.plant = HydraulicPlant(cfg, seed=seed)
        self.plant.reset()
        controller = make_controller(cfg, platform=self.platform, valve_null_ma=self.plant.truth.valve_null_bias_ma)
        self.dt = cfg.executive.period_s
        self.k = 0
        from rtctl.service.hosts.effects import generator_bounds
        from rtctl.service.hosts.route import fk_solver

        self.poses = HostPoseSource.from_config(cfg.service.host, cfg.control.motion)
        self.link = LoopLink()
        self.ex = Executive(cfg, backend_class(SIMULATED)(cfg, self.plant), controller, self.platform,
                            source=_Source(self.poses, lambda: self.k * self.dt), log_stream=io.StringIO(),
                            blackbox_dir=blackbox_dir or tempfile.mkdtemp(prefix="rtctl-host-rig-"))
        # the receiver as rtctl serve builds it (the newest-cycle slot, FK for LENGTH mode), on the
        # loop's virtual clock; ``link``: the commands a host sends reach the loop
        self.rx = HostStreamReceiver(cfg.service.host, self.link, self.poses, clock=lambda: self.t_s,
                                     latest=self.ex.latest, fk=fk_solver(self.platform, cfg), geometry=cfg.geometry,
                                     loop_clock=lambda: self.t_s,
                                     effect_bounds=generator_bounds(cfg.control.motion))
        self.ex.link = self.link
        self._addr = (cfg.service.host.source_address, 40000)
        self.ex.start()

    @property
    def t_s(self) -> float:
        return self.k * self.dt

    def cycle(self) -> None:
        self.ex.step(self.k * self.dt)
        self.k += 1

    def send(self, pose: tuple[float, ...], sequence: int, t_send_s: float, t_arrival_s: float) -> str:
        """One datagram of the configured protocol for ``pose`` (rtctl's frame), through the receiver."""
        return self.rx.handle(self.encode(pose, sequence, t_send_s), self._addr, now_s=t_arrival_s)

    def encode(self, pose: tuple[float, ...], sequence: int, t_send_s: float) -> bytes:
        protocol = self.cfg.service.host.protocol
        if protocol == "moog-2000e":
            from rtctl.service.hosts.moog2000e import COMMAND, MCW, to_moog

            return COMMAND.pack(MCW["NEW_POSITION"], *to_moog(pose, self.cfg.service.host.moog_neutral_heave_m), 0)
        if protocol == "moog-mbe":   # a DOF command, its update rate declared from the send gap
            from rtctl.service.hosts.moogmbe import MCW as MBE_MCW
            from rtctl.service.hosts.moogmbe import encode_command
            from rtctl.service.hosts.moog import frame_to_moog

            gap = t_send_s - getattr(self, "_mbe_last_send", -1.0)
            self._mbe_last_send = t_send_s
            rate = min(1000, max(1, round(1.0 / gap))) if gap > 0 else 1000
            m = frame_to_moog(pose, self.cfg.service.host.moog_neutral_heave_m)
            return encode_command(MBE_MCW["NULL"], (m["roll"], m["pitch"], m["yaw"], m["surge"], m["lateral"],
                                                    m["heave"]), sequence & 0xFFFFFFFF, rate)
        if protocol == "template":   # pose space (PROPERTY_TEMPLATE): each axis across its full scale
            from rtctl.service.hosts.template import encode_packet

            ad = self.rx.adapter
            t = ad.template
            vals = [min(t.full_scale(k), max(0, round((v / r + 1.0) / 2.0 * t.full_scale(k))))
                    for k, (v, r) in enumerate(zip(pose, ad.pose_range))]
            return encode_packet(t, vals)
        from rtctl.service import hostproto as hp

        return hp.encode_command(hp.CMD_NEW_POSE, sequence, int(t_send_s * 1e6), pose)

    def engage(self, timeout_s: float = 10.0) -> bool:
        """Power up, ENGAGE, run until ENGAGED (True) or a fault or the timeout (False)."""
        from rtctl.executive.states import State

        ex = self.ex
        while self.t_s < 1.0 and ex.state is not State.IDLE:
            self.cycle()
        ex.request("engage")
        while ex.state is not State.ENGAGED and self.t_s < timeout_s and ex.state is not State.FAULT:
            self.cycle()
        return ex.state is State.ENGAGED


#: The template host of the property runs: pose space, 24-bit binary fields (0.06 µm, 0.07 µrad a step).
PROPERTY_TEMPLATE = {"preset": "custom", "format": "<255><Axis1a><Axis2a><Axis3a><Axis4a><Axis5a><Axis6a>",
                     "bits": 24, "encoding": "binary", "space": "pose",
                     "pose_range_m_rad": [0.5, 0.5, 0.5, 0.6, 0.6, 0.6]}


def protocol_override(protocol: str) -> dict:
    """The ``service.host`` override of a property run of ``protocol``."""
    host: dict[str, Any] = {"protocol": protocol}
    if protocol == "template":
        host["template"] = PROPERTY_TEMPLATE
    return {"service": {"host": host}}


def run_episode(seed: int, duration_s: float, override: dict | None = None, protocol: str = "rtctl") -> EpisodeResult:
    """Play :class:`RandomHost` ``seed`` for ``duration_s`` of simulated motion through the receiver
    of ``protocol`` (its own datagrams: Moog's carry no sequence, so a reordered one is applied as it
    arrives) into the executive on the simulated rig (:class:`HostRig`); every cycle measured. The
    episode stops at the first fault."""
    from rtctl.control.motion import S_KP, MotionBounds
    from rtctl.executive.states import State

    from rtctl.commands.bench_hosts import _merge

    # RandomHost's pauses are meant to be shorter than the stream timeout, but a 0.4 s pause between
    # two 30 Hz segments with a datagram dropped leaves up to 0.63 s of silence (seeds 4 and 5): with
    # the receiver knowing the state (the newest-cycle slot) that is a timeout and a park. The runs
    # are about following a host, so they give the stream 1 s (the timeout park is tested on its own).
    override = _merge({"service": {"host": {"stream_timeout_s": 1.0}}}, override or {})
    if protocol != "rtctl":
        override = _merge(override, protocol_override(protocol))
    rig = HostRig(seed, override)
    cfg, platform, plant, ex, rx, dt = rig.cfg, rig.platform, rig.plant, rig.ex, rig.rx, rig.dt
    res = EpisodeResult(seed, duration_s)
    try:
        if not rig.engage():
            res.faults.append(f"engage: {ex.state.name} {ex.fault_cause}")
            return res
        t0 = rig.t_s
        host = RandomHost(seed, duration_s, t0)
        res.counts = dict(host.counts, datagrams=len(host.datagrams))
        arrivals = [(a, i) for i, (_, a, _) in enumerate(host.datagrams)]
        heapq.heapify(arrivals)
        holds = list(host.holds)
        lim, b = ex.leg_limiter, MotionBounds.from_config(cfg)   # its envelope (the generator may be off)
        n_cycles = int(round(duration_s / dt))
        # every cycle's commanded and true legs, judged at the end (one copy a cycle here)
        cmd_l, true_l, true_v = (np.full((n_cycles, 6), np.nan) for _ in range(3))
        done = 0
        for n in range(n_cycles):
            t = rig.t_s
            while arrivals and arrivals[0][0] <= t:
                a, i = heapq.heappop(arrivals)
                send, _, pose = host.datagrams[i]   # sequence: the send order (a reordered one is old)
                rig.send(pose, i + 1, send, a)
            rig.cycle()
            if ex.state is not State.ENGAGED:
                res.faults.append(f"{t:.3f} s: {ex.state.name} {ex.fault.name} {ex.fault_cause}")
                break
            cmd_l[n] = lim.x
            true_l[n], true_v[n] = plant.true_legs()
            done = n + 1
            while holds and t >= holds[0][0] + HOLD_S:
                t_sent, target = holds.pop(0)
                inside = _inside(platform, b, target)
                goal = target if inside or ex.motion is None else ex.motion.st[S_KP].copy()
                err = np.abs(np.asarray(plant.truth.pose) - goal)
                res.checked_holds += 1
                res.reach_m = max(res.reach_m, float(err[:3].max()))
                res.reach_rad = max(res.reach_rad, float(err[3:].max()))
                if err[:3].max() > REACH_M or err[3:].max() > REACH_RAD:
                    gen = np.abs((ex.motion.x if ex.motion is not None else ex.pose_limiter.x) - goal)
                    res.misses.append(f"target sent at {t_sent - t0:.3f} s {np.round(target, 4).tolist()}: "
                                      f"{err[:3].max() * 1e3:.3f} mm / {math.degrees(err[3:].max()):.4f} deg off "
                                      f"(the generator {gen[:3].max() * 1e3:.3f} mm / "
                                      f"{math.degrees(gen[3:].max()):.4f} deg)")
                if not inside:
                    res.limited_holds += 1
                    # on the envelope's edge, on the way from the start to the target
                    if _inside(platform, b, goal + 0.01 * (target - goal)):
                        res.edge_errors.append(f"target sent at {t_sent - t0:.3f} s: goal inside, not on the edge")
        if done:
            c, tl, tv = cmd_l[:done], true_l[:done], true_v[:done]
            cv = np.diff(c, axis=0) / dt
            res.cmd_leg_min_m, res.cmd_leg_max_m = float(c.min()), float(c.max())
            res.true_leg_min_m, res.true_leg_max_m = float(tl.min()), float(tl.max())
            res.cmd_v_max_mps = float(np.abs(cv).max()) if len(cv) else 0.0
            res.cmd_a_max_mps2 = float(np.abs(np.diff(cv, axis=0)).max()) / dt if len(cv) > 1 else 0.0
            res.true_v_max_mps = float(np.abs(tv).max())
            res.true_a_max_mps2 = float(np.abs(np.diff(tv, axis=0)).max()) / dt if done > 1 else 0.0
        res.counts.update(accepted=rx.counters["accepted"], out_of_order=rx.counters["out_of_order"],
                          **{k: v for k, v in ex.motion_status().items() if k != "limited_now"})
        return res
    finally:
        ex.shutdown()


def _inside(platform: Any, bounds: Any, pose: np.ndarray) -> bool:
    if np.any(np.abs(pose) > bounds.pose_limit):
        return False
    legs = platform.inverse_kinematics(pose)
    return bool(legs.min() >= bounds.leg_min_m and legs.max() <= bounds.leg_max_m)
