"""The Moog MB-E-6DOF interface (issue 25; docs/host-moog.md, "MB-E-6DOF"): a host client written
from the document alone (struct only, no rtctl import) drives ENGAGE → DOF motion → DISENGAGE on the
simulated rig in virtual time, at 60 Hz and at 1000 Hz, the feedback checked against the plant's
true pose; the stopped stream's COMM fault and soft park; what is dropped; the fault words."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from rtctl import config
from rtctl.executive.states import State
from rtctl.experiments.host_random import HostRig
from rtctl.service.hoststream import HostPoseSource, HostStreamReceiver
from rtctl.service.loop_link import LoopLink, StatusSnapshot

HOST = ("127.0.0.1", 40000)
DEG = math.pi / 180


class MBEHost:
    """docs/host-moog.md's MB-E host: ``>4I`` header, ``>II6fI`` command body (message 100),
    responses parsed by the document's table; the axes of the 2000E table in the MB-E order."""

    NULL, ENGAGE, DISENGAGE, RESET, START = 0, 1, 2, 3, 4
    POWER_UP, IDLE, STANDBY, ENGAGED, SETTLING, FAULT1, FAULT2 = 0, 1, 2, 3, 4, 8, 9

    def __init__(self, rig: HostRig, rate_hz: int = 60) -> None:
        self.rig = rig
        self.rate_hz = rate_hz
        self.seq = 0
        self.r: dict = {}

    @staticmethod
    def mbe_of(p):   # rtctl (x, y, z, roll, pitch, yaw) -> (roll, pitch, yaw, longitudinal, lateral, heave)
        x, y, z, r, pi, ya = p
        return (r, -pi, -ya, x, -y, -z)

    def datagram(self, mcw, values, effects: bytes = b"") -> bytes:
        self.seq += 1
        body = struct.pack(">II6f", mcw, (self.rate_hz << 16) | (0x4 << 4), *values) + effects + struct.pack(">I", 0)
        return struct.pack(">4I", len(body), self.seq, 0, 100) + body

    def send(self, mcw, values=(0.0,) * 6, effects: bytes = b"") -> dict:
        self.rig.rx.handle(self.datagram(mcw, values, effects), HOST, self.rig.t_s)
        data = self.rig.rx.reply()
        length, seq, _, msg = struct.unpack_from(">4I", data)
        word, dio, f1, f2, f3, code = struct.unpack_from(">6I", data, 16)
        assert msg == 200 and length == len(data) - 16 and code == 1 and len(data) == 68, (msg, length, code)
        fb = struct.unpack_from(">6f", data, 40)
        assert struct.unpack_from(">I", data, 64) == (0,)
        self.r = {"state": word & 0xF, "mode": (word >> 4) & 0x3, "rate": word >> 16, "dio": dio,
                  "faults": (f1, f2, f3), "fb": fb}
        return self.r

    def frames(self, mcw, values, seconds: float, until=None, effects: bytes = b"") -> None:
        every = max(1, round(1000 / self.rate_hz))
        for n in range(int(round(seconds / self.rig.dt))):
            if n % every == 0:
                self.send(mcw, values(self.rig.t_s) if callable(values) else values, effects)
                if until is not None and until(self):
                    return
            self.rig.cycle()


def _rig(**host) -> HostRig:
    return HostRig(1, {"service": {"host": {"enabled": True, "protocol": "moog-mbe", **host}}})


@pytest.mark.parametrize("rate_hz", [60, 1000])
def test_an_mbe_host_written_from_the_doc_engages_moves_and_disengages(rate_hz) -> None:
    rig = _rig()
    host = MBEHost(rig, rate_hz)
    plant = rig.plant
    try:
        host.frames(host.NULL, (0.0,) * 6, 1.0, until=lambda h: h.r["state"] == h.IDLE and h.r["dio"] & 0x2)
        assert host.r["state"] == host.IDLE and host.r["mode"] == 1 and host.r["rate"] == rate_hz, host.r
        # ENGAGE off neutral: refused, nothing moves
        host.frames(host.ENGAGE, (0.0, 0.0, 0.0, 0.05, 0.0, 0.0), 0.2)
        assert rig.ex.state is State.IDLE and rig.rx.adapter.refused > 0
        host.frames(host.ENGAGE, (0.0,) * 6, 12.0, until=lambda h: h.r["state"] == h.ENGAGED)
        assert host.r["state"] == host.ENGAGED, (host.r, rig.ex.fault_log)
        target = (1.5 * DEG, -1.0 * DEG, 2.0 * DEG, 0.04, 0.025, -0.03)   # heave down -0.03: 30 mm up
        host.frames(host.NULL, target, 2.0)
        fb = np.array(host.r["fb"])
        true = np.array(host.mbe_of(plant.truth.pose))
        lin, ang = [3, 4, 5], [0, 1, 2]
        assert np.abs(fb - true)[lin].max() < 2e-4 and np.abs(fb - true)[ang].max() < 0.01 * DEG, (fb, true)
        assert np.abs(true - target)[lin].max() < 1e-3 and np.abs(true - target)[ang].max() < 0.05 * DEG, (true, target)
        assert plant.truth.pose[2] > 0.029, "heave is down in the interface: -0.03 is up"
        assert host.r["faults"] == (0, 0, 0)
        # the reply is the newest cycle's: its pose is the loop's own of the cycle just run
        host.send(host.NULL, target)
        assert np.allclose(host.r["fb"], host.mbe_of(tuple(rig.ex.pose)), atol=1e-6)
        host.frames(host.DISENGAGE, target, 12.0, until=lambda h: h.r["state"] == h.IDLE)
        assert host.r["state"] == host.IDLE and rig.ex.state is State.IDLE and not rig.ex.fault_log
    finally:
        rig.ex.shutdown()


def test_a_stopped_mbe_stream_latches_comm_parks_softly_and_reads_fault2_until_reset() -> None:
    rig = _rig()
    host = MBEHost(rig)
    try:
        host.frames(host.NULL, (0.0,) * 6, 1.0, until=lambda h: h.r["state"] == h.IDLE)
        host.frames(host.ENGAGE, (0.0,) * 6, 12.0, until=lambda h: h.r["state"] == h.ENGAGED)
        assert host.r["state"] == host.ENGAGED
        for _ in range(int(0.6 / rig.dt)):
            rig.rx.check_timeout(rig.t_s)
            rig.cycle()
        assert rig.ex.state is State.PARKING and not rig.ex.fault_log
        host.seq += 1000   # a host that restarts sooner continues above its last sequence anyway
        host.send(host.NULL)
        assert host.r["state"] == host.FAULT2 and host.r["faults"][0] & 0x1, host.r
        host.frames(host.NULL, (0.0,) * 6, 12.0, until=lambda h: rig.ex.state is State.IDLE)
        host.frames(host.ENGAGE, (0.0,) * 6, 0.2)
        assert rig.ex.state is State.IDLE, "ENGAGE with COMM latched must be refused"
        host.send(host.RESET)
        assert host.r["state"] == host.IDLE and host.r["faults"] == (0, 0, 0), host.r
    finally:
        rig.ex.shutdown()


def _bare_rx():
    cfg = config.load_dict({"service": {"host": {"enabled": True, "protocol": "moog-mbe"}}})
    link = LoopLink()
    link.publish_status(StatusSnapshot(state="IDLE", settled=True))
    from rtctl.model import Platform
    from rtctl.service.hosts.route import fk_solver

    rx = HostStreamReceiver(cfg.service.host, link, HostPoseSource(0.0), fk=fk_solver(Platform(cfg), cfg),
                            geometry=cfg.geometry)
    return rx, link


def test_what_an_mbe_receiver_drops_and_counts() -> None:
    from rtctl.service.hosts.moogmbe import encode_command

    rx, link = _bare_rx()
    try:
        ok = encode_command(0, (0.0,) * 6, 1)
        assert rx.handle(ok, HOST, 1.0) == "accepted"
        cases = {
            "short": ok[:40],
            "length field": struct.pack(">I", 7) + encode_command(0, (0.0,) * 6, 2)[4:],
            "message 150": encode_command(0, (0.0,) * 6, 3, message=150),
            "rate 2000 Hz": encode_command(0, (0.0,) * 6, 4, rate_hz=2000),
            "rate 0": encode_command(0, (0.0,) * 6, 5, rate_hz=0),
            "MCW 9": encode_command(9, (0.0,) * 6, 6),
            "effect code 42": encode_command(0, (0.0,) * 6, 7, effects=struct.pack(">I", 42)),
            "buffet cut short": encode_command(0, (0.0,) * 6, 8, effects=struct.pack(">II", 3, 1) + b"\0" * 20),
            "bytes after the end": encode_command(0, (0.0,) * 6, 9) + b"\0\0\0\1",
        }
        for what, data in cases.items():
            assert rx.handle(data, HOST, 1.0) == "malformed", what
        assert rx.handle(encode_command(0, (math.nan,) + (0.0,) * 5, 20), HOST, 1.0) == "non_finite"
        assert rx.handle(encode_command(0, (0.0,) * 6, 20), HOST, 1.0) == "accepted"
        assert rx.handle(encode_command(0, (0.0,) * 6, 20), HOST, 1.0) == "duplicate"
        assert rx.handle(encode_command(0, (0.0,) * 6, 19), HOST, 1.0) == "out_of_order"
        assert rx.handle(encode_command(0, (0.0,) * 6, 21, message=102), HOST, 1.0) == "mda_refused"
        assert rx.handle(encode_command(0, (0.0, 0.0, 0.0, 0.0, 0.0, -0.9), 22), HOST, 1.0) == "out_of_range"
        c = rx.counters
        assert c["malformed"] == len(cases) and c["accepted"] == 2 and c["duplicate"] == 1, c
        from rtctl.service.hosts.moogmbe import decode_response

        r = decode_response(rx.reply())
        assert r["faults"][1] & (1 << 6), r     # the command range exceeded: latched
        rx.handle(encode_command(3, (0.0,) * 6, 23), HOST, 1.0)
        assert decode_response(rx.reply())["faults"] == (0, 0, 0)
    finally:
        link.close()


def test_every_executive_fault_maps_onto_an_mbe_fault_bit() -> None:
    from rtctl.executive.states import Fault
    from rtctl.service.hosts.moogmbe import FAULT, FAULT_MAP, MoogMBEAdapter

    assert sorted(FAULT_MAP) == sorted(f.name for f in Fault if f is not Fault.NONE)
    assert all(set(v) <= set(FAULT) for v in FAULT_MAP.values())
    cfg = config.load_dict({"service": {"host": {"enabled": True, "protocol": "moog-mbe"}}})
    ad = MoogMBEAdapter(cfg.service.host, cfg.geometry)
    seen = set()
    for f in FAULT_MAP:
        words = ad.fault_words((f,))
        assert any(words), f
        seen.add(tuple(words))
    assert ad.fault_words(("ESTOP",)) == [0, 1 << 16, 0] and len(seen) >= 6


def test_an_mbe_buffet_plays_at_its_frequency_and_an_empty_chain_ends_it() -> None:
    """Special effect 3 (buffet): 3 mm at 4 Hz along the interface's Z (down) from a host at
    60 Hz that repeats it in every command: the platform's true heave has that component (DFT),
    the overlay is handed on once, and commands without it fade it out."""
    rig = _rig()
    host = MBEHost(rig)
    dt = rig.dt
    waves = [(4.0, 0.0, 0.0, 0.003)] + [(0.0, 0.0, 0.0, 0.0)] * 9
    buffet = struct.pack(">II", 3, 1) + b"".join(struct.pack(">4f", *w) for w in waves)
    try:
        host.frames(host.NULL, (0.0,) * 6, 1.0, until=lambda h: h.r["state"] == h.IDLE)
        host.frames(host.ENGAGE, (0.0,) * 6, 12.0, until=lambda h: h.r["state"] == h.ENGAGED)
        pose = (0.0, 0.0, 0.0, 0.0, 0.0, -0.05)
        host.frames(host.NULL, pose, 1.0)
        host.frames(host.NULL, pose, 3.0, effects=buffet)     # faded in, settled
        z = []
        for n in range(2000):
            if n % 17 == 0:
                host.send(host.NULL, pose, buffet)
            rig.cycle()
            z.append(rig.plant.truth.pose[2])
        z = np.array(z)
        t = np.arange(z.size) * dt
        a = float(2.0 / z.size * abs(np.sum((z - z.mean()) * np.exp(-2j * math.pi * 4.0 * t))))   # the DFT at 4 Hz
        assert 0.0027 < a < 0.0033 and abs(z.mean() - 0.05) < 3e-4, (a, z.mean())
        ad = rig.rx.adapter
        assert ad.effects_set == 1 and rig.rx.router.effects_refused == "", ad.counters()
        host.frames(host.NULL, pose, 1.5)                       # no buffet in the chain: faded out
        tail = np.array([rig.plant.truth.pose[2]])
        for _ in range(500):
            rig.cycle()
            tail = np.append(tail, rig.plant.truth.pose[2])
        assert np.ptp(tail) < 2e-4 and ad.effects_set == 2, (np.ptp(tail), ad.counters())
        assert not rig.ex.fault_log
    finally:
        rig.ex.shutdown()
