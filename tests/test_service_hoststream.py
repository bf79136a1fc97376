"""Host UDP pose stream: wire format, filtering and counting, interpolation, hold and park."""

from __future__ import annotations

import json
import math
import socket
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from rtctl import config
from rtctl.service import hostproto as hp
from rtctl.service.loop_link import LoopLink, StatusSnapshot
from rtctl.service.hoststream import DROP_REASONS, HostPoseSource, HostStreamReceiver

from service_fakes import FakeLoop, executive_switch_interval

POSE = (0.01, -0.02, 0.03, 0.01, -0.02, 0.05)


def _cfg(**host):
    return config.load_dict({"service": {"host": {"enabled": True, **host}}}).service.host


def _rx(**host):
    link = LoopLink()
    cfg = _cfg(**host)
    src = HostPoseSource(cfg.interpolation_delay_s)
    return HostStreamReceiver(cfg, link, src), link, src


HOST = ("127.0.0.1", 40000)


def test_command_round_trip_and_every_single_bit_flip_is_caught() -> None:
    data = hp.encode_command(hp.CMD_NEW_POSE, 7, 123456, POSE)
    assert len(data) == hp.COMMAND_SIZE == 72
    msg = hp.decode_command(data)
    assert (msg.command, msg.sequence, msg.timestamp_us, msg.pose) == (hp.CMD_NEW_POSE, 7, 123456, POSE)
    for bit in range(len(data) * 8):
        bad = bytearray(data)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(hp.DatagramError):
            hp.decode_command(bytes(bad))


def test_reply_round_trip_carries_state_faults_and_pose() -> None:
    data = hp.encode_reply("FAULT", ["ESTOP", "HARD_LIMIT", "mystery"], 9, 3, 55, 4, POSE, flags=1)
    r = hp.decode_reply(data)
    assert r.state == hp.STATE_CODES["FAULT"]
    assert r.fault_bits == (1 << hp.FAULT_BITS["ESTOP"]) | (1 << hp.FAULT_BITS["HARD_LIMIT"]) | (1 << 31)
    assert (r.sequence, r.reply_sequence, r.timestamp_us, r.dropped, r.flags, r.pose) == (9, 3, 55, 4, 1, POSE)


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("!I", zlib.crc32(body))


def test_each_kind_of_bad_datagram_is_dropped_and_counted() -> None:
    rx, link, src = _rx()
    good = hp.encode_command(hp.CMD_NEW_POSE, 10, 1_000_000, POSE)
    assert rx.handle(good, HOST, 1.0) == "accepted"
    nan_body = struct.pack("!4sBBHIQ6d", b"RTCH", 1, 3, 0, 11, 1_001_000, 0, 0, math.nan, 0, 0, 0)
    cases = {
        "foreign_source": (good, ("127.0.0.2", 40000)),
        "malformed": (b"hello", HOST),
        "bad_crc": (good[:-1] + bytes([good[-1] ^ 0xFF]), HOST),
        "non_finite": (_with_crc(nan_body), HOST),
        "out_of_range": (hp.encode_command(hp.CMD_NEW_POSE, 11, 1_001_000, (0, 0, 0.6, 0, 0, 0)), HOST),
        "duplicate": (good, HOST),
        "out_of_order": (hp.encode_command(hp.CMD_NEW_POSE, 9, 1_002_000, POSE), HOST),
    }
    for reason, (data, addr) in cases.items():
        assert rx.handle(data, addr, 1.001) == reason, reason
    inf_pose = _with_crc(struct.pack("!4sBBHIQ6d", b"RTCH", 1, 3, 0, 12, 1_003_000, math.inf, 0, 0, 0, 0, 0))
    assert rx.handle(inf_pose, HOST, 1.002) == "non_finite"
    wrong_version = _with_crc(struct.pack("!4sBBHIQ6d", b"RTCH", 2, 3, 0, 12, 1_003_000, *POSE))
    assert rx.handle(wrong_version, HOST, 1.002) == "malformed"
    unknown_word = _with_crc(struct.pack("!4sBBHIQ6d", b"RTCH", 1, 9, 0, 12, 1_003_000, *POSE))
    assert rx.handle(unknown_word, HOST, 1.002) == "malformed"
    assert {r: rx.counters[r] for r in DROP_REASONS} == {
        "foreign_source": 1, "malformed": 3, "bad_crc": 1, "non_finite": 2, "out_of_range": 1,
        "duplicate": 1, "out_of_order": 1}
    assert rx.counters["accepted"] == 1 and rx.dropped == 10
    assert rx.handle(hp.encode_command(hp.CMD_NEW_POSE, 11, 1_004_000, POSE), HOST, 1.003) == "accepted"
    assert link.pending() == 0  # poses are not commands


def test_sequence_wraps_and_engage_park_words_become_commands() -> None:
    rx, link, _ = _rx()
    assert rx.handle(hp.encode_command(hp.CMD_ENGAGE, 0xFFFFFFFF, 10, POSE), HOST, 0.0) == "accepted"
    assert rx.handle(hp.encode_command(hp.CMD_PARK, 0, 20, POSE), HOST, 0.01) == "accepted"
    cmds = link.poll_commands()
    assert [(c.name, c.source) for c in cmds] == [("engage", "host"), ("park", "host")]


def test_interpolation_follows_the_line_through_the_host_samples() -> None:
    delay = 0.035
    src = HostPoseSource(delay)
    rx = HostStreamReceiver(_cfg(interpolation_delay_s=delay), LoopLink(), src)
    rate = 60.0
    slope = (0.02, -0.01, 0.03, 0.004, -0.002, 0.006)  # per s
    t0_host = 5.0  # host clock; local clock = host + 100 s + network delay 0..3 ms
    out = [0.0] * 6
    errs = []
    k = 0
    for cycle in range(600):  # 0.6 s at 1 kHz
        t = 100.0 + t0_host + cycle * 1e-3
        while (t0_host + k / rate) + 100.0 + 0.003 * ((k * 7) % 4) / 3 <= t:  # datagrams that arrived by t
            ts_us = int(round((t0_host + k / rate) * 1e6))
            th = ts_us * 1e-6
            pose = tuple(s * (th - t0_host) for s in slope)
            assert rx.handle(hp.encode_command(hp.CMD_NEW_POSE, k + 1, ts_us, pose), HOST,
                             100.0 + th + 0.003 * ((k * 7) % 4) / 3) == "accepted"
            k += 1
        if src.sample(t, out) and cycle > 100:
            # the offset estimate is the smallest network delay seen (0 here): render time in host
            # clock is t - 100 - delay
            th = t - 100.0 - delay - t0_host
            errs.append(max(abs(o - s * th) for o, s in zip(out, slope)))
            assert not src.holding
    # the clock-offset estimate may creep by 200 ppm between the fastest datagrams (4/60 s): <= 13 µs
    # of time, 0.4 µm at these slopes; one control period of error would be 30 µm
    assert errs and max(errs) < 1e-6


def test_past_the_newest_pose_the_source_holds_it() -> None:
    src = HostPoseSource(0.01)
    out = [9.0] * 6
    assert not src.sample(0.0, out) and out == [9.0] * 6  # nothing yet: caller keeps its own reference
    src.push(1.0, (0.0,) * 6)
    src.push(1.02, POSE)
    assert src.sample(1.02, out) and out == pytest.approx([p / 2 for p in POSE])
    for t in (1.05, 1.5, 10.0):
        assert src.sample(t, out) and out == list(POSE) and src.holding


def test_stream_that_stops_holds_then_parks_once() -> None:
    rx, link, src = _rx(stream_timeout_s=0.2)
    link.publish_status(StatusSnapshot(state="ENGAGED", setpoint_source="host"))
    for k in range(10):
        rx.handle(hp.encode_command(hp.CMD_NEW_POSE, k, k * 20_000, POSE), HOST, k * 0.02)
    out = [0.0] * 6
    t_last = 9 * 0.02
    assert not rx.check_timeout(t_last + 0.15)
    assert link.pending() == 0
    src.sample(t_last + 0.15, out)
    assert src.holding and out == list(POSE)  # hold
    assert rx.check_timeout(t_last + 0.21)  # then park
    (cmd,) = link.poll_commands()
    assert cmd.name == "park" and "silent" in cmd.args["cause"]
    assert not rx.check_timeout(t_last + 1.0)  # once
    assert rx.counters["stream_timeouts"] == 1 and rx.counters["park_requests"] == 1
    # a restarted host may start from any sequence number
    assert rx.handle(hp.encode_command(hp.CMD_NEW_POSE, 1, 50, POSE), HOST, t_last + 1.1) == "accepted"


def test_silence_while_idle_does_not_park() -> None:
    rx, link, _ = _rx(stream_timeout_s=0.1)
    link.publish_status(StatusSnapshot(state="IDLE", settled=True))
    rx.handle(hp.encode_command(hp.CMD_NEW_POSE, 1, 0, POSE), HOST, 0.0)
    assert rx.check_timeout(0.5)
    assert link.pending() == 0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_over_loopback_flood_of_garbage_is_counted_and_the_loop_keeps_its_period() -> None:
    cfg = _cfg(port=_free_udp_port())
    link = LoopLink()
    src = HostPoseSource(cfg.interpolation_delay_s)
    # a 1 kHz stand-in for the loop, started after the receiver as the daemon starts its loop after
    # its service threads: it raises them to executive.helper_rt_priority (deploy/examples/rig.yaml)
    loop = FakeLoop(link, state="ENGAGED", source=src, pose=POSE, rt_priority=10, helper_rt_priority=1)
    rx = HostStreamReceiver(cfg, link, src)
    addr = rx.start()
    loop.start()
    try:  # the host and a foreign sender in another process, as on a real rig
        with executive_switch_interval():
            p50_base, p90_base = loop.measure(0.4)  # this shared machine is busy anyway
            mark = loop.mark()
            r = subprocess.run([sys.executable, str(Path(__file__).with_name("service_flood.py")), "udp",
                                str(addr[1]), "200"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        p50_flood, p90_flood = loop.since(mark)
        cycles = len(loop.lateness_s) - mark
    finally:
        loop.stop()
        rx.stop()
    out = json.loads(r.stdout)
    elapsed = out["elapsed_s"]
    assert cycles + loop.missed >= 0.9 * elapsed / 1e-3  # the loop ran through the flood
    # the flood (3 bad datagrams and a foreign one per good one, 2000 datagrams/s) must not make the
    # loop wake later than it did without it, beyond what other processes on this shared machine cause
    # anyway (median and 90th percentile: robust to their spikes)
    assert p50_flood <= p50_base + 150e-6, (p50_base, p50_flood)
    assert p90_flood <= p90_base + 500e-6, (p90_base, p90_flood)
    c = rx.counters
    assert c["accepted"] == 200
    assert c["foreign_source"] == 200
    assert c["duplicate"] + c["out_of_order"] == 200
    assert c["malformed"] + c["bad_crc"] == 200  # 72 bytes of 0xff have the right size, a bad CRC
    assert out["replies"] == 600  # every datagram from the host is answered, none to the foreign one
    last = out["last"]
    assert last["state"] == hp.STATE_CODES["ENGAGED"] and tuple(last["pose"]) == POSE
    assert last["sequence"] == 200 and rx.dropped == 600
    assert 599 <= last["dropped"] <= 600  # the last foreign datagram may come after the last reply


def test_every_executive_fault_has_its_own_reply_bit() -> None:
    from rtctl.executive.states import Fault

    names = [f.name for f in Fault if f is not Fault.NONE]
    assert sorted(hp.FAULT_BITS) == sorted(names)
    bits = [hp.FAULT_BITS[n] for n in names]
    assert len(set(bits)) == len(bits) and max(bits) < hp.FAULT_OTHER_BIT


# ---- extrapolation (service.host.extrapolate, the default) ---------------------------------------
GATE = (4.0, 4.0, 4.0, 4.0, 4.0, 4.0)   # control.motion's accelerations, m/s² and rad/s²


def _feed(src: HostPoseSource, pose_at, rate_hz: float, t_end_s: float, until_s: float | None = None,
          jitter_s=lambda k: 0.0):
    """A host at ``rate_hz`` (datagram k stamped k/rate, arriving ``jitter_s(k)`` later) sampled every
    1 ms up to ``t_end_s``; it stops sending at ``until_s``. Yields (t, rendered pose, holding)."""
    out, k = [0.0] * 6, 0
    for c in range(int(round(t_end_s * 1000))):
        t = c * 1e-3
        while k / rate_hz + jitter_s(k) <= t and (until_s is None or k / rate_hz < until_s):
            src.push(k / rate_hz, tuple(pose_at(k / rate_hz)), arrival_s=k / rate_hz + jitter_s(k))
            k += 1
        if src.sample(t, out):
            yield t, list(out), src.holding


def test_a_smooth_host_is_rendered_at_its_present_pose_not_a_period_late() -> None:
    """A 60 Hz host on a ramp: the render runs on the ramp at the present time (interpolating 17 ms
    behind, before: 0.5 mm behind at 30 mm/s), and the reply's holding flag stays clear."""
    slope = np.array([0.03, -0.02, 0.01, 0.02, -0.01, 0.005])
    src = HostPoseSource(0.0, extrapolate_accel=GATE)
    errs = [np.abs(np.array(p) - slope * t).max() for t, p, holding in _feed(src, lambda t: slope * t, 60.0, 1.0)
            if t > 0.1 and not holding]
    assert len(errs) > 850 and max(errs) < 1e-9, (len(errs), max(errs))


def test_a_step_or_a_teleport_is_held_never_carried_on() -> None:
    """Rest, then a 20 mm step: the step pose is rendered at once and held exactly (carrying the
    step's 1.2 m/s on for a period would overshoot it by 20 mm)."""
    src = HostPoseSource(0.0, extrapolate_accel=GATE)
    step = lambda t: [0.0, 0.0, 0.02 if t >= 0.5 else 0.0, 0.0, 0.0, 0.0]  # noqa: E731
    seen = [(t, p[2]) for t, p, _ in _feed(src, step, 60.0, 1.0)]
    after = [z for t, z in seen if t >= 0.5 + 1 / 60]
    assert max(z for _, z in seen) <= 0.02 + 1e-12 and after and min(after) == 0.02


def test_a_host_that_stops_sending_is_brought_back_to_its_last_pose() -> None:
    """A smooth host that falls silent: carried on one period, then back to the pose it sent last;
    flagged holding once the next pose is overdue."""
    slope = np.array([0.03, 0.0, 0.0, 0.0, 0.0, 0.0])
    src = HostPoseSource(0.0, extrapolate_accel=GATE)
    rows = list(_feed(src, lambda t: slope * t, 50.0, 1.0, until_s=0.5))
    last_t = max(k / 50.0 for k in range(100) if k / 50.0 < 0.5)
    gap = 1 / 50.0
    ahead = [(t - last_t, p[0], h) for t, p, h in rows if t > last_t]
    peak = max(x for _, x, _ in ahead)
    assert peak == pytest.approx(slope[0] * (last_t + gap), abs=1e-6)   # one gap on, no further
    assert all(x == pytest.approx(slope[0] * last_t, abs=1e-12) for dt, x, _ in ahead if dt >= 3 * gap)
    assert not any(h for dt, _, h in ahead if dt < gap - 1e-9) and all(h for dt, _, h in ahead if dt > gap + 1e-9)


def test_a_jittery_smooth_host_is_followed_closer_than_by_interpolation() -> None:
    """A 60 Hz sine with up to 3 ms of arrival jitter: the render is nearer the host's present pose
    with extrapolation than with the adaptive interpolation delay (what the reference lags by)."""
    amp, f = 0.05, 0.8
    pose_at = lambda t: [amp * math.sin(2 * math.pi * f * t)] + [0.0] * 5  # noqa: E731
    jitter = lambda k: 0.003 * ((k * 7) % 4) / 3  # noqa: E731

    def worst(src: HostPoseSource) -> float:
        return max(abs(p[0] - pose_at(t)[0]) for t, p, _ in _feed(src, pose_at, 60.0, 3.0, jitter_s=jitter)
                   if t > 1.5)

    extrapolating = worst(HostPoseSource(0.0, extrapolate_accel=GATE))
    interpolating = worst(HostPoseSource(0.0, adaptive=True))
    # interpolating ~20 ms behind at up to 0.25 m/s: ~5 mm; extrapolating: the curvature over a
    # period and the jitter, under 1 mm
    assert extrapolating < 1e-3 and interpolating > 3 * extrapolating, (extrapolating, interpolating)
