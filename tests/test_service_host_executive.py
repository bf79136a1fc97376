"""The host stream driving the real executive (simulated plant, virtual time): poses are tracked
through the reference limits, a stream that stops is held, then parked; garbage changes nothing."""

from __future__ import annotations

import math

import numpy as np

from rtctl import config
from rtctl.executive.states import State
from rtctl.service import hostproto as hp
from rtctl.service.loop_link import LoopLink
from rtctl.service.hoststream import HostPoseSource, HostSetpointSource, HostStreamReceiver
from tests.executive_rig import Rig

HOST = ("127.0.0.1", 40000)


def test_host_stream_tracks_then_holds_then_parks(tmp_path) -> None:
    clock = [0.0]
    svc = config.load_dict({"service": {"host": {"enabled": True, "stream_timeout_s": 0.3,
                                                 "interpolation_delay_s": 0.035}}}).service
    poses = HostPoseSource(svc.host.interpolation_delay_s)
    rig = Rig(tmp_path, source=HostSetpointSource(poses, clock=lambda: clock[0]))
    link = LoopLink()
    rig.ex.link = link
    rx = HostStreamReceiver(svc.host, link, poses, clock=lambda: clock[0])
    dt = rig.cfg.executive.period_s
    amp, f_hz, rate = 0.02, 0.5, 60.0

    def heave(t: float) -> float:
        return amp * math.sin(2 * math.pi * f_hz * t)

    seq = [0]

    def step(seconds: float, stream: bool, garbage: bool = False, hold_zero: bool = False) -> list[float]:
        z = []
        for _ in range(int(round(seconds / dt))):
            t = rig.k * dt
            clock[0] = t
            if stream and (rig.k % int(1000 / rate) == 0):
                seq[0] += 1
                z_host = 0.0 if hold_zero else heave(t)
                data = hp.encode_command(hp.CMD_NEW_POSE, seq[0], int(t * 1e6), (0, 0, z_host, 0, 0, 0))
                assert rx.handle(data, HOST, t) == "accepted"
                if garbage:  # the same datagram again, a NaN pose and junk: all dropped
                    assert rx.handle(data, HOST, t) == "duplicate"
                    assert rx.handle(b"\x00" * 72, HOST, t) in ("bad_crc", "malformed")
                    assert rx.handle(hp.encode_command(hp.CMD_NEW_POSE, seq[0] + 1, int(t * 1e6) + 1,
                                                       (0, 0, 5.0, 0, 0, 0)), HOST, t) == "out_of_range"
            rx.check_timeout(t)
            rig.run(dt)
            z.append(float(rig.ex.pose_target[2]))
        return z

    try:
        rig.run(0.05)
        assert rig.ex.state is State.IDLE
        seq[0] += 1
        clock[0] = rig.k * dt
        assert rx.handle(hp.encode_command(hp.CMD_ENGAGE, seq[0], int(clock[0] * 1e6), (0,) * 6), HOST,
                         clock[0]) == "accepted"
        # engage; like a motion-base host, hold every DOF at zero until engaged
        step(5.0, stream=True, hold_zero=True)
        assert rig.ex.state is State.ENGAGED, rig.ex.status()
        assert rx.counters["park_requests"] == 0
        t0 = rig.k * dt
        z = step(2.0, stream=True, garbage=True)
        # tracking: the target is the host sine, linearly interpolated 35 ms behind
        ts = t0 + np.arange(len(z)) * dt
        want = np.array([heave(t - 0.035) for t in ts])
        settled = slice(200, None)  # after the first host poses have arrived
        # chord error of 60 Hz samples of this sine: amp·(ω·Δt)²/8 = 7 µm; 1 ms of timing error would be 63 µm
        assert np.max(np.abs(np.array(z)[settled] - want[settled])) < 1.5e-5
        assert rx.counters["duplicate"] > 0 and rx.counters["out_of_range"] > 0 and rx.dropped > 0
        # the stream stops: the target holds the last host pose ...
        last = heave(rig.k * dt - 0.035)
        z = step(0.25, stream=False)
        assert rig.ex.state is State.ENGAGED
        assert np.ptp(z[60:]) == 0.0 and abs(z[-1] - last) < 2e-3
        # ... and after stream_timeout_s the platform parks
        step(0.1, stream=False)
        assert rx.counters["stream_timeouts"] == 1 and rx.counters["park_requests"] == 1
        assert rig.ex.state is State.PARKING, rig.ex.status()
        rig.run(6.0, until=lambda ex: ex.state is not State.PARKING)
        assert rig.ex.state is State.IDLE and rig.ex.settled, rig.ex.fault_log
        assert not rig.ex.fault_log
    finally:
        rig.close()
        link.close()
