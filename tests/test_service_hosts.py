"""The host interfaces (issue 25): the newest-cycle slot the replies are built from, each protocol's
adapter through the shared receiver into the executive on the simulated rig (virtual time), the
allow-list on every interface, length mode, freeze and the effects overlay."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from rtctl import config
from rtctl.executive.states import State
from rtctl.experiments.host_random import HostRig
from rtctl.service import hostproto as hp
from rtctl.service.hoststream import HostPoseSource, HostStreamReceiver
from rtctl.service.loop_link import LoopLink

HOST = ("127.0.0.1", 40000)
FOREIGN = ("127.0.0.2", 40000)
N60 = 17   # cycles between datagrams of a ~60 Hz host on the 1 kHz loop


def _rig(protocol: str = "rtctl", **host) -> HostRig:
    return HostRig(1, {"service": {"host": {"enabled": True, "protocol": protocol, **host}}})


# ---- the newest-cycle slot --------------------------------------------------------------------------
def test_the_slot_holds_every_cycle_and_a_reader_never_sees_a_torn_row() -> None:
    from rtctl.executive.latest import L_CYCLE, L_POSE, LatestState, latest_write

    rig = _rig()
    try:
        ex = rig.ex
        for _ in range(30):
            rig.cycle()
            v = ex.latest.read()
            assert v is not None and v.cycle == ex.cycle - 1, (v, ex.cycle)   # the cycle just run
            assert v.pose == tuple(ex.pose.tolist()) and v.state == int(ex.state)
    finally:
        ex.shutdown()
    # a write in progress (odd counter) is never read; a row changed under the reader is read again
    from rtctl.executive import cycle as kc

    slot = LatestState()
    vec = np.zeros((kc.N_VEC, 6))
    vec[kc.V_POSE] = 1.0
    latest_write(slot.buf, slot.seq, vec, 7, 0.0, 0.0, 1, 0, True)
    row = np.zeros(slot.buf.shape)
    slot.seq[0] += 1          # as if the writer had begun the next row
    assert not slot.read_into(row, tries=3) and slot.retries == 3
    slot.seq[0] += 1
    assert slot.read_into(row) and row[L_CYCLE] == 7 and list(row[L_POSE]) == [1.0] * 6


def _reply_pose_rtctl(rx: HostStreamReceiver) -> float:
    return hp.decode_reply(rx.reply()).pose[2]


@pytest.mark.parametrize("protocol", ["rtctl", "moog-2000e", "moog-mbe"])
def test_a_60_hz_host_sees_1_mm_of_reported_motion_within_40_ms(protocol) -> None:
    """The issue's measurement, in virtual time: a host streams rest, then a 20 mm heave step, and
    reads the reply to each datagram (every 17 ms). The reply's pose is the newest cycle's (at most
    one cycle old), so the host sees 1 mm at its first datagram after the platform has moved 1 mm;
    the platform is there within two host periods (the short-move jerk, docs/motion.md "Short
    steps"), so the host reads it in the reply to its third datagram: within the issue's 40 ms
    (51 ms before: 1 mm at 34 ms, just after the third datagram)."""
    d = host_reported_delay(protocol)
    print(f"{protocol}: host-measured delay to 1 mm reported: {d['reported_1mm_ms']:.1f} ms; true 1 mm "
          f"{d['true_1mm_ms']:.1f} ms; reply pose age {d['reply_age_cycles']} cycles")
    assert d["faults"] == 0 and d["reply_age_cycles"] <= 1 and d["reply_vs_newest_m"] <= 1e-6, d
    assert d["reported_1mm_ms"] <= d["true_1mm_ms"] + N60 + 1.0, d
    assert d["true_1mm_ms"] < 2 * N60 and d["reported_1mm_ms"] <= 40.0, d


def host_reported_delay(protocol: str) -> dict:
    from rtctl.commands.bench_hosts import reported_delay

    return reported_delay(protocol)


# ---- Moog 6DOF2000E: a host written from docs/host-moog.md alone ------------------------------------
class MoogHost:
    """A host client from docs/host-moog.md only: ``>I6fI`` commands, ``>III6fI`` responses, the
    axis table, MCW numbers and state codes as the document gives them (no rtctl import)."""

    DISABLE, PARK, ENGAGE, START, LENGTH_MODE, DOF_MODE, RESET, INHIBIT, MDA_MODE, NEW_POSITION = \
        220, 210, 180, 175, 172, 170, 160, 150, 140, 130
    IDLE, STANDBY, ENGAGED, PARKING, FAULT1, FAULT2 = 1, 2, 3, 7, 8, 9
    COMM, ENVELOPE, ESTOP = 0x08, 0x02, 0x8000

    def __init__(self, rig: HostRig) -> None:
        self.rig = rig
        self.last = None

    @staticmethod
    def moog_of(p):   # rtctl (x, y, z, roll, pitch, yaw) -> (roll, pitch, heave, surge, yaw, lateral)
        x, y, z, r, pi, ya = p
        return (r, -pi, 0.0 - z, x, -ya, -y)

    def send(self, mcw: int, values=(0.0,) * 6) -> tuple:
        data = struct.pack(">I6fI", mcw, *values, 0)
        self.rig.rx.handle(data, HOST, self.rig.t_s)
        out = self.rig.rx.reply()
        assert len(out) == 40
        self.last = struct.unpack(">III6fI", out)
        return self.last

    @property
    def state(self) -> int:
        return self.last[2] & 0x0F

    @property
    def mode_bits(self) -> int:
        return self.last[2] & 0x60

    def frames(self, mcw: int, values, seconds: float, until=None) -> None:
        """Send at ~60 Hz for ``seconds`` of loop time (or until ``until(self)``)."""
        for n in range(int(round(seconds / self.rig.dt))):
            if n % N60 == 0:
                self.send(mcw, values(self.rig.t_s) if callable(values) else values)
                if until is not None and until(self):
                    return
            self.rig.cycle()


def test_a_moog_host_written_from_the_doc_engages_moves_and_parks() -> None:
    rig = _rig("moog-2000e")
    host = MoogHost(rig)
    plant = rig.plant
    try:
        host.frames(host.DOF_MODE, (0.0,) * 6, 1.0, until=lambda h: h.state == h.IDLE and h.last[1] & 0x01)
        assert host.state == host.IDLE and host.mode_bits == 0x20 and host.last[1] & 0x01, host.last
        # ENGAGE with a DOF off neutral is refused: nothing moves
        host.frames(host.ENGAGE, (0.0, 0.0, 0.0, 0.05, 0.0, 0.0), 0.2)
        assert host.state == host.IDLE and rig.ex.state is State.IDLE and rig.rx.adapter.refused > 0
        # START with a raised start pose (heave is down: -0.02 m is 20 mm up), held until ENGAGED
        start = (0.0, 0.0, -0.02, 0.0, 0.0, 0.0)
        host.frames(host.START, start, 12.0, until=lambda h: h.state == h.ENGAGED)
        assert host.state == host.ENGAGED, (host.last, rig.ex.fault_log)
        host.frames(host.NEW_POSITION, start, 1.5)
        assert abs(host.last[5] - start[2]) < 1e-3, host.last       # at the start pose
        # DOF motion: a multi-axis target, held 2 s; the feedback is the plant's true pose in the
        # document's axes, and the platform is where the host asked
        deg = math.pi / 180
        target = (1.5 * deg, -1.0 * deg, -0.03, 0.04, 2.0 * deg, 0.025)
        host.frames(host.NEW_POSITION, target, 2.0)
        fb = np.array(host.last[3:9])
        true = np.array(host.moog_of(plant.truth.pose))
        lin, ang = [2, 3, 5], [0, 1, 4]
        assert np.abs(fb - true)[lin].max() < 2e-4 and np.abs(fb - true)[ang].max() < 0.01 * deg, (fb, true)
        assert np.abs(true - target)[lin].max() < 1e-3 and np.abs(true - target)[ang].max() < 0.05 * deg, (true, target)
        assert host.last[0] == 0
        # PARK every frame until IDLE
        host.frames(host.PARK, target, 12.0, until=lambda h: h.state == h.IDLE)
        assert host.state == host.IDLE and rig.ex.state is State.IDLE and not rig.ex.fault_log
        # a stream that stops while engaged: COMM latched, a soft park, FAULT2 until RESET
        host.frames(host.ENGAGE, (0.0,) * 6, 12.0, until=lambda h: h.state == h.ENGAGED)
        assert host.state == host.ENGAGED
        for _ in range(int(0.6 / rig.dt)):
            rig.rx.check_timeout(rig.t_s)
            rig.cycle()
        assert rig.ex.state is State.PARKING and not rig.ex.fault_log
        host.send(host.NEW_POSITION, (0.0,) * 6)
        assert host.state == host.FAULT2 and host.last[0] & host.COMM, host.last
        host.frames(host.NEW_POSITION, (0.0,) * 6, 12.0, until=lambda h: rig.ex.state is State.IDLE)
        host.frames(host.ENGAGE, (0.0,) * 6, 0.2)
        assert rig.ex.state is State.IDLE, "ENGAGE with COMM latched must be refused"
        host.send(host.RESET)
        assert host.state == host.IDLE and host.last[0] == 0, host.last
    finally:
        rig.ex.shutdown()


# ---- template hosts (FlyPT Mover, SimTools, SimHub) ----------------------------------------------
def _template_cfg(**tpl):
    return config.load_dict({"service": {"host": {"enabled": True, "protocol": "template",
                                                  "template": tpl}}})


def _stroke_values(cfg, legs, full_scale):
    g = cfg.geometry
    return [round((l - g.length_min_m) / (g.length_max_m - g.length_min_m) * full_scale) for l in legs]


def test_flypt_binary_actuators_drive_the_platform_to_the_pose_they_stand_for() -> None:
    """FlyPT Mover's binary 16-bit actuator string (the preset) from IK of a pose: the start string
    engages, the platform reaches the pose (LENGTH mode: forward kinematics, the envelope and the
    generator's bounds), a short packet is dropped and counted and never applied, the stop string
    parks."""
    rig = _rig("template", template={"preset": "flypt-binary16", "start": "<START>", "stop": "<STOP>"})
    rx, ex = rig.rx, rig.ex
    try:
        deg = math.pi / 180
        target = np.array([0.03, -0.02, 0.04, 1.0 * deg, -1.5 * deg, 2.0 * deg])

        def packet(pose):
            vals = _stroke_values(rig.cfg, rig.platform.inverse_kinematics(pose), 65535)
            return b"\xff\xff" + b"".join(v.to_bytes(2, "big") for v in vals)

        while rig.t_s < 0.5 and ex.state is not State.IDLE:
            rig.cycle()
        assert rx.handle(b"<START>", HOST, rig.t_s) == "accepted"
        for n in range(int(12.0 / rig.dt)):
            if n % N60 == 0:
                rx.handle(packet(np.zeros(6)), HOST, rig.t_s)
            rig.cycle()
            if ex.state is State.ENGAGED:
                break
        assert ex.state is State.ENGAGED, ex.fault_log
        full = packet(target)
        for n in range(int(2.5 / rig.dt)):
            if n % N60 == 0:
                assert rx.handle(full, HOST, rig.t_s) == "accepted"
                assert rx.handle(full[:-1], HOST, rig.t_s) == "short"       # cut off: never half-applied
                assert rx.handle(full + b"\x00", HOST, rig.t_s) == "malformed"
            rig.cycle()
        err = np.abs(np.array(rig.plant.truth.pose) - target)
        # the 16-bit quantisation of a 0.74 m stroke is 11 µm a leg
        assert err[:3].max() < 1e-3 and err[3:].max() < 0.05 * deg, err
        assert rx.counters["short"] > 100 and rx.counters["malformed"] > 100
        assert "template.packets" in rx.status_counters()
        assert rx.handle(b"<STOP>", HOST, rig.t_s) == "accepted"
        rig.cycle()
        assert ex.state is State.PARKING, ex.state
    finally:
        ex.shutdown()


@pytest.mark.parametrize("preset", ["simtools-decimal", "simhub-binary16"])
def test_the_simtools_and_simhub_presets_decode_to_the_legs_they_encode(preset) -> None:
    from rtctl.service.hosts.command import HostStatus
    from rtctl.service.hosts.template import TemplateAdapter, encode_packet

    cfg = _template_cfg(preset=preset)
    ad = TemplateAdapter(cfg.service.host, cfg.geometry)
    t = ad.template
    vals = [0, 1, t.full_scale(2) // 2, t.full_scale(3) - 1, t.full_scale(4), 7]
    data = encode_packet(t, vals)
    if preset == "simtools-decimal":   # A<Axis1a>B...F<Axis6a>X, 10-bit decimal
        assert data == b"A0B1C511D1022E1023F7X"
    else:                              # <255><255><Axis1a><Axis1b>...: two bytes an axis, MSB first
        assert data[:2] == b"\xff\xff" and data[2 + 2 * 4:2 + 2 * 5] == b"\xff\xff" and len(data) == 14
    cmd = ad.decode(data, 1.0, HostStatus(state="ENGAGED"))
    g = cfg.geometry
    want = [g.length_min_m + v / t.full_scale(k) * (g.length_max_m - g.length_min_m) for k, v in enumerate(vals)]
    assert cmd.mode == "LENGTH" and cmd.target == pytest.approx(want, abs=1e-12)
    with pytest.raises(Exception) as exc:
        ad.decode(data[:5], 1.0, HostStatus())
    assert exc.value.reason == "short"


def test_pose_space_template_and_a_bad_template_names_the_option() -> None:
    from rtctl.config import ConfigError
    from rtctl.service.hosts.command import HostStatus
    from rtctl.service.hosts.template import TemplateAdapter

    cfg = _template_cfg(preset="custom", format="P<Axis1a>,<Axis2a>,<Axis3a>,<Axis4a>,<Axis5a>,<Axis6a><13>",
                        bits=12, encoding="hex", space="pose", pose_range_m_rad=[0.1, 0.1, 0.1, 0.2, 0.2, 0.2])
    ad = TemplateAdapter(cfg.service.host, cfg.geometry)
    cmd = ad.decode(b"PFFF,000,800,FFF,000,7FF\r", 0.0, HostStatus())
    assert cmd.mode == "DOF"
    assert cmd.target == pytest.approx([0.1, -0.1, 0.1 * (2 * 0x800 / 4095 - 1), 0.2, -0.2,
                                        0.2 * (2 * 0x7FF / 4095 - 1)])
    with pytest.raises(ConfigError, match=r"service\.host\.template\.format: no field for axis 6"):
        _template_cfg(preset="custom", format="<Axis1a><Axis2a><Axis3a><Axis4a><Axis5a>")


def test_a_template_host_on_a_serial_line_pty() -> None:
    """The serial transport on a pty: packets split out of the byte stream however it is cut, the
    start and stop strings, a lost byte resynchronised on the next header and counted."""
    import os
    import tty

    from rtctl.service.hostserial import SerialHostReader
    from rtctl.service.hosts.template import encode_packet

    master, slave = os.openpty()
    tty.setraw(slave)
    try:
        cfg = _template_cfg(preset="flypt-binary16", start="S!", stop="E!", transport="serial",
                            serial_device=os.ttyname(slave))
        link = LoopLink()
        src = HostPoseSource(0.0)
        from rtctl.service.hosts.route import fk_solver
        from rtctl.model import Platform

        rx = HostStreamReceiver(cfg.service.host, link, src, fk=fk_solver(Platform(cfg), cfg), geometry=cfg.geometry,
                                clock=lambda: 1.0)
        link.publish_status(__import__("rtctl.service.loop_link", fromlist=["StatusSnapshot"]).StatusSnapshot(
            state="IDLE", settled=True))
        reader = SerialHostReader(rx)
        reader.open()
        t = rx.adapter.template
        mid = encode_packet(t, [32768] * 6)
        cut = encode_packet(t, [1000] * 6)[:7]
        stream = b"S!" + mid * 3 + cut + mid * 2 + b"E!"   # a packet cut short in the middle
        for k in range(len(stream)):     # byte by byte: a cut packet's wrong match may end a read
            os.write(master, stream[k:k + 1])
            reader.poll()
        for _ in range(5):
            reader.poll()
        c = rx.counters
        assert c["accepted"] == 2 + 5, (c, rx.last_drop)     # start, five whole packets, stop
        assert rx.adapter.resyncs >= 1
        assert [cmd.name for cmd in link.poll_commands()] == ["engage"]   # stop: only when moving
        out = [0.0] * 6   # every pose pushed is mid-stroke (about neutral): the cut packet never applied
        while src._incoming:
            item = src._incoming.popleft()
            if item is not None:
                assert max(abs(v) for v in item[1]) < 2e-3, item
        reader.stop()
    finally:
        os.close(master)
        os.close(slave)


# ---- who may drive the rig ------------------------------------------------------------------------
def _engage_and_pose(protocol: str, cfg) -> list[bytes]:
    if protocol == "rtctl":
        return [hp.encode_command(hp.CMD_ENGAGE, 1, 10, (0.0,) * 6),
                hp.encode_command(hp.CMD_NEW_POSE, 2, 20, (0.0, 0.0, 0.05, 0.0, 0.0, 0.0))]
    if protocol == "moog-2000e":
        return [struct.pack(">I6fI", 180, *(0.0,) * 6, 0), struct.pack(">I6fI", 130, 0, 0, -0.05, 0, 0, 0, 0)]
    if protocol == "moog-mbe":
        from rtctl.service.hosts.moogmbe import encode_command

        return [encode_command(1, (0.0,) * 6, 1), encode_command(0, (0, 0, 0, 0, 0, -0.05), 2)]
    return [b"S!", b"\xff\xff" + b"\x90\x00" * 6]


@pytest.mark.parametrize("protocol", ["rtctl", "moog-2000e", "template", "moog-mbe"])
def test_a_foreign_source_cannot_engage_or_move_and_is_never_answered(protocol) -> None:
    """ENGAGE and a pose from 127.0.0.2 (on loopback) to a receiver that allows 127.0.0.1: dropped,
    counted, no command reaches the loop, no pose the source, no datagram back; the same datagrams
    from the allowed host are accepted."""
    import socket
    import time

    from rtctl.service.loop_link import StatusSnapshot

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = config.load_dict({"service": {"host": {"enabled": True, "protocol": protocol, "port": port,
                                                 "allowed_sources": ["127.0.0.1/32"],
                                                 "template": {"start": "S!"}}}})
    link = LoopLink()
    link.publish_status(StatusSnapshot(state="IDLE", settled=True))
    src = HostPoseSource(0.0)
    from rtctl.model import Platform
    from rtctl.service.hosts.route import fk_solver

    fk = fk_solver(Platform(cfg), cfg)
    fk(tuple(Platform(cfg).inverse_kinematics(np.zeros(6))))   # compiled first: the 2 s below are the receiver's
    rx = HostStreamReceiver(cfg.service.host, link, src, fk=fk, geometry=cfg.geometry)
    rx.start()
    msgs = _engage_and_pose(protocol, cfg)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as foreign:
            foreign.bind(("127.0.0.2", 0))
            foreign.settimeout(0.3)
            for m in msgs * 3:
                foreign.sendto(m, ("127.0.0.1", port))
            with pytest.raises(socket.timeout):
                foreign.recvfrom(2048)
        assert rx.counters["foreign_source"] == 6 and rx.counters["accepted"] == 0, rx.counters
        assert link.pending() == 0 and not src._incoming
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as host:
            host.bind(("127.0.0.1", 0))
            host.settimeout(1.0)
            for m in msgs:
                host.sendto(m, ("127.0.0.1", port))
            if rx.adapter.replies:
                assert len(host.recvfrom(2048)[0]) in (40, 68, hp.REPLY_SIZE)
            deadline = time.monotonic() + 2.0
            while rx.counters["accepted"] < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
        assert rx.counters["accepted"] == 2 and [c.name for c in link.poll_commands()] == ["engage"]
    finally:
        rx.stop()
        link.close()


def test_a_non_loopback_bind_without_an_allow_list_refuses_to_start(tmp_path) -> None:
    """One line on stderr naming the option, exit 2, before anything opens."""
    import os
    import subprocess
    import sys

    cfgfile = tmp_path / "rig.yaml"
    cfgfile.write_text("service:\n  host:\n    enabled: true\n    protocol: moog-2000e\n    bind_address: 0.0.0.0\n")
    r = subprocess.run([sys.executable, "-m", "rtctl", "serve", "--config", str(cfgfile)], capture_output=True,
                       text=True, timeout=60, env={**os.environ, "HOME": str(tmp_path)})
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "service.host.allowed_sources" in lines[0] and "Traceback" not in r.stderr, r.stderr
    with pytest.raises(config.ConfigError, match=r"service\.host\.allowed_sources\[0\]"):
        config.load_dict({"service": {"host": {"allowed_sources": ["not-an-address"]}}})


# ---- length mode, freeze, effects ------------------------------------------------------------------
def _engaged_rtctl_rig() -> tuple[HostRig, list]:
    rig = _rig()
    seq = [0]
    while rig.t_s < 0.5 and rig.ex.state is not State.IDLE:
        rig.cycle()
    rig.ex.request("engage")
    while rig.ex.state is not State.ENGAGED and rig.t_s < 12.0:
        rig.cycle()
    assert rig.ex.state is State.ENGAGED, rig.ex.fault_log
    return rig, seq


def _stream(rig, seq, values, seconds, mode=hp.MODE_DOF, freeze=False, record=None):
    for n in range(int(round(seconds / rig.dt))):
        if n % N60 == 0:
            seq[0] += 1
            v = values(rig.t_s) if callable(values) else values
            r = rig.rx.handle(hp.encode_command(hp.CMD_NEW_POSE, seq[0], int(rig.t_s * 1e6), v, mode, freeze),
                              HOST, rig.t_s)
            assert r == "accepted", (r, rig.rx.last_drop)
        rig.cycle()
        if record is not None:
            record.append((np.array(rig.plant.truth.pose), rig.plant.true_legs()[0].copy()))


def test_length_mode_over_rtch_reaches_the_pose_the_legs_stand_for_and_the_envelope_applies() -> None:
    """RTCH mode 1: six leg lengths. The platform goes where forward kinematics puts them; a set of
    lengths beyond the stroke is brought to the envelope, never past it: no fault, legs inside."""
    deg = math.pi / 180
    pose = np.array([0.02, 0.03, -0.03, -1.0 * deg, 1.0 * deg, 2.5 * deg])
    rig, seq = _engaged_rtctl_rig()
    try:
        legs = tuple(rig.platform.inverse_kinematics(pose).tolist())
        _stream(rig, seq, legs, 2.0, mode=hp.MODE_LENGTH)
        err = np.abs(np.array(rig.plant.truth.pose) - pose)
        assert err[:3].max() < 1e-3 and err[3:].max() < 0.05 * deg, err
        g = rig.cfg.geometry
        beyond = tuple([g.length_max_m + 0.05] * 3 + [g.length_min_m + 0.05] * 3)   # no pose has these
        seq[0] += 1
        assert rig.rx.handle(hp.encode_command(hp.CMD_NEW_POSE, seq[0], int(rig.t_s * 1e6), beyond, hp.MODE_LENGTH),
                             HOST, rig.t_s) == "length_unsolvable"
        far = tuple([g.length_max_m - 0.001] * 6)   # all six near full extension: past the soft margins
        rec = []
        _stream(rig, seq, far, 2.0, mode=hp.MODE_LENGTH, record=rec)
        tl = np.array([legs for _, legs in rec])
        assert rig.ex.state is State.ENGAGED and not rig.ex.fault_log
        assert tl.max() <= g.length_max_m and tl.min() >= g.length_min_m
    finally:
        rig.ex.shutdown()


def test_freeze_holds_where_it_is_and_resumes_smoothly_no_fault_no_park() -> None:
    """A host sine (30 mm heave, 0.5 Hz): freeze mid-motion, the platform comes to rest and holds;
    unfrozen, it rejoins the sine. Never a fault or a park; the true legs stay within the leg
    acceleration limit throughout (no jerk of a teleport)."""
    rig, seq = _engaged_rtctl_rig()
    sine = lambda t: (0.0, 0.0, 0.03 * math.sin(math.pi * t), 0.0, 0.0, 0.0)  # noqa: E731
    try:
        rec: list = []
        _stream(rig, seq, sine, 1.3, record=rec)
        _stream(rig, seq, sine, 1.5, freeze=True, record=rec)
        held = np.array([p[2] for p, _ in rec[-500:]])
        assert np.ptp(held) < 2e-4, np.ptp(held)          # at rest while the host's sine goes on
        assert rig.rx.status().frozen and hp.decode_reply(rig.rx.reply()).flags & 8
        _stream(rig, seq, sine, 2.5, record=rec)
        z = np.array([p[2] for p, _ in rec])
        t_end = rig.t_s
        assert abs(z[-1] - sine(t_end)[2]) < 2e-3, (z[-1], sine(t_end)[2])   # back on the sine
        assert rig.ex.state is State.ENGAGED and not rig.ex.fault_log
        legs = np.array([l for _, l in rec])
        acc = np.abs(np.diff(legs, 2, axis=0)).max() / rig.dt ** 2
        assert acc <= rig.cfg.safety.leg_acceleration_max_mps2, acc
    finally:
        rig.ex.shutdown()


def test_effects_are_band_limited_fade_in_zero_when_frozen_and_stay_inside_the_envelope() -> None:
    from rtctl.service.hosts.command import Effects
    from rtctl.service.hosts.effects import NOISE_RATE_HZ, EffectsPlayer

    fx = EffectsPlayer(Effects(sines=((2, 0.002, 8.0), (2, 0.001, 15.0), (3, 0.002, 5.0)),
                               noise_rms=(0.0, 0.0, 0.001, 0.0, 0.0, 0.0), noise_cutoff_hz=20.0, fade_s=0.5))
    spec = np.abs(np.fft.rfft(fx.noise[2]))
    f = np.fft.rfftfreq(fx.noise.shape[1], 1 / NOISE_RATE_HZ)
    assert spec[f > 20.0].max() < 1e-9 * spec.max() and np.sqrt(np.mean(fx.noise[2] ** 2)) == pytest.approx(1e-3)
    with pytest.raises(ValueError, match=r"effects\.sines\[0\]: DOF 7"):
        EffectsPlayer(Effects(sines=((7, 0.001, 1.0),)))
    src = HostPoseSource(0.0)
    src.push(0.0, (0.0,) * 6)
    src.set_effects(fx)
    out = np.zeros(6)
    zs = []
    for k in range(2000):
        src.set_freeze(k >= 1200)
        assert src.sample(k * 1e-3, out)
        zs.append(out[2])
    zs = np.array(zs)
    assert np.abs(zs[:50]).max() < 0.2 * np.abs(zs[600:1200]).max()       # faded in
    assert np.abs(zs[600:1200]).max() > 0.003                             # the sines and the noise
    assert np.all(zs[1800:] == zs[1800])                                  # frozen: faded out, held
    # beyond the generator's bounds an effect is refused, naming the bound
    from rtctl.service.hosts.effects import generator_bounds

    bounds = generator_bounds(config.load_dict({}).control.motion)
    with pytest.raises(ValueError, match=r"DOF 2: peak acceleration 5.05 m/s² is beyond .*control\.motion"):
        EffectsPlayer(Effects(sines=((2, 0.002, 8.0),)), bounds=bounds)
    # on the rig: a 5 mm 3 Hz heave effect over a host pose plays at its amplitude; over a pose
    # beyond the envelope it cannot drive a leg past the stroke
    for z0, plays in ((0.1, True), (0.33, False)):
        rig, seq = _engaged_rtctl_rig()
        try:
            g = rig.cfg.geometry
            rig.poses.set_effects(EffectsPlayer(Effects(sines=((2, 0.005, 3.0),), fade_s=0.2), bounds=bounds))
            rec: list = []
            _stream(rig, seq, (0.0, 0.0, z0, 0.0, 0.0, 0.0), 3.0, record=rec)
            tl = np.array([l for _, l in rec])
            assert rig.ex.state is State.ENGAGED and not rig.ex.fault_log
            assert tl.max() <= g.length_max_m, tl.max()
            z = np.array([p[2] for p, _ in rec[-1000:]])
            if plays:
                assert 0.008 < np.ptp(z) < 0.012 and abs(z.mean() - z0) < 1e-3, (np.ptp(z), z.mean())
            # beyond the envelope the generator takes each changed knot as a jump and stops where it
            # is (safe; motion.py's rule, docs/host-protocol.md "Effects": a known limitation)
        finally:
            rig.ex.shutdown()


# ---- the daemon as the docs start it ------------------------------------------------------------
def test_rtctl_serve_with_the_moog_protocol_answers_from_the_newest_cycle(tmp_path) -> None:
    """``rtctl serve --host-protocol moog-2000e --host-port P``: 40-byte responses with the state
    word, counters in the status, freeze over the control socket, SIGTERM exits 0. Prints the reply
    latency (the host's send to its receive, loopback)."""
    import os
    import signal
    import socket
    import subprocess
    import sys
    import time

    from rtctl.service.client import ControlClientError, request

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sock = str(tmp_path / "ctl.sock")
    p = subprocess.Popen([sys.executable, "-m", "rtctl", "serve", "--socket", sock, "--host-protocol", "moog-2000e",
                          "--host-port", str(port)], cwd=tmp_path, env={**os.environ, "HOME": str(tmp_path)},
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end:
            try:
                a = request(sock, {"cmd": "status"})
                if a.get("status", {}).get("state") in ("IDLE", "FAULT"):
                    break
            except ControlClientError:
                assert p.poll() is None, p.stderr.read()
            time.sleep(0.1)
        lat = []
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as host:
            host.settimeout(2.0)
            for _ in range(30):
                t0 = time.perf_counter()
                host.sendto(struct.pack(">I6fI", 170, *(0.0,) * 6, 0), ("127.0.0.1", port))
                data = host.recv(256)
                lat.append(time.perf_counter() - t0)
                assert len(data) == 40
                time.sleep(1 / 60)
        faults, dio, word = struct.unpack(">III6fI", data)[:3]
        assert word & 0x0F == 1 and word & 0x60 == 0x20 and dio & 0x01, (faults, dio, word)   # IDLE, DOF, home
        lat_ms = np.array(lat) * 1e3
        print(f"moog-2000e reply latency over loopback: median {np.median(lat_ms):.2f} ms, max {lat_ms.max():.2f} ms")
        a = request(sock, {"cmd": "freeze"})
        assert a["ok"] and a["detail"] == "frozen", a
        bad = request(sock, {"cmd": "effects", "effects": {"sines": [[2, 0.002, 8.0]]}})
        assert not bad["ok"] and "peak acceleration" in bad["error"], bad
        hs = request(sock, {"cmd": "status"})["service"]["host_stream"]
        assert hs["protocol"] == "moog-2000e" and hs["accepted"] == 30 and hs["frozen"] is True, hs
        assert hs["moog-2000e.words"] == {"DOF_MODE": 30}, hs
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=60) == 0, p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


# ---- random host behaviour on each interface (CI length; rtctl bench hosts --property-s: 10 min each)
@pytest.mark.parametrize("protocol", ["moog-2000e", "template", "moog-mbe"])
def test_random_host_behaviour_on_each_interface_is_followed_never_faulted(protocol) -> None:
    """The RTCH property run (tests/test_motion_property.py) through the Moog and template
    receivers: steps, teleports beyond the envelope, smooth motion, pauses, 30–1000 Hz, drops and
    reordering; no fault, legs inside the stroke and the rate limits, every held target reached."""
    from rtctl.experiments.host_random import run_episode

    r = run_episode(1, 20.0, None, protocol)   # seed 1: five held targets, one beyond the envelope
    cfg = config.load_dict({})
    g, sf = cfg.geometry, cfg.safety
    print(f"{protocol}: {r.as_dict()}")
    assert not r.faults and not r.misses and not r.edge_errors, (r.faults, r.misses, r.edge_errors)
    assert r.checked_holds >= 3 and r.counts["accepted"] > 1000, r.as_dict()
    assert g.length_min_m <= r.true_leg_min_m and r.true_leg_max_m <= g.length_max_m
    assert r.true_v_max_mps <= sf.leg_velocity_max_mps and r.true_a_max_mps2 <= sf.leg_acceleration_max_mps2
    assert r.cmd_v_max_mps <= sf.leg_velocity_max_mps * (1 + 1e-9)


def test_moog_length_mode_mda_refusal_inhibit_and_disable() -> None:
    """LENGTH_MODE (only in IDLE): extensions from the shortest leg, through FK, feedback in
    extensions with bit 7; MDA_MODE: every position refused with the reason; INHIBIT and DISABLE
    park and latch their state words; RESET clears INHIBITED, not DISABLED."""
    from rtctl.model import Platform
    from rtctl.service.hosts.route import MDA_REFUSAL, fk_solver
    from rtctl.service.loop_link import StatusSnapshot

    cfg = config.load_dict({"service": {"host": {"enabled": True, "protocol": "moog-2000e"}}})
    link = LoopLink()
    src = HostPoseSource(0.0)
    pl = Platform(cfg)
    rx = HostStreamReceiver(cfg.service.host, link, src, fk=fk_solver(pl, cfg), geometry=cfg.geometry)
    g = cfg.geometry
    lmin = g.length_min_m

    def send(mcw, vals=(0.0,) * 6, state="IDLE"):
        link.publish_status(StatusSnapshot(state=state, settled=True, pose=(0.0,) * 6))
        r = rx.handle(struct.pack(">I6fI", mcw, *vals, 0), HOST, 1.0)
        return r, struct.unpack(">III6fI", rx.reply())

    r, out = send(172)                                   # LENGTH_MODE in IDLE
    assert out[2] & 0x60 == 0x00 and out[2] & 0x80, hex(out[2])
    ext0 = g.neutral_leg_length_m - lmin
    r, out = send(180, (ext0 + 0.01,) * 6)               # ENGAGE off neutral: refused
    assert [c.name for c in link.poll_commands()] == [] and "neutral" in rx.adapter.last_refusal
    r, out = send(180, (ext0,) * 6)
    assert [c.name for c in link.poll_commands()] == ["engage"]
    deg = math.pi / 180
    pose = np.array([0.01, -0.02, 0.03, 1 * deg, 0.5 * deg, -1 * deg])
    ext = tuple((pl.inverse_kinematics(pose) - lmin).tolist())
    r, out = send(130, ext, state="ENGAGED")
    assert r == "accepted"
    item = src._incoming[-1]
    assert np.allclose(item[1], pose, atol=2e-6), (item[1], pose)   # f32 extensions, then FK
    r, out = send(170, state="ENGAGED")                  # DOF_MODE while engaged: refused
    assert out[2] & 0x60 == 0x00 and "only in IDLE" in rx.adapter.last_refusal
    # MDA without a washout filter
    send(140)
    r, out = send(130, (0.1,) * 6, state="ENGAGED")
    assert r == "mda_refused" and MDA_REFUSAL in rx.last_drop and out[2] & 0x60 == 0x40
    send(170)
    # INHIBIT parks, reads INHIBITED, refuses ENGAGE until RESET
    r, out = send(150, state="ENGAGED")
    assert [c.name for c in link.poll_commands()] == ["park"]
    r, out = send(180)
    assert out[2] & 0x0F == 0xC and not link.poll_commands()
    r, out = send(160)
    assert out[2] & 0x0F == 0x1
    # DISABLE: every word ignored until a restart
    r, out = send(220)
    assert out[2] & 0x0F == 0xB
    send(160)
    r, out = send(180)
    assert out[2] & 0x0F == 0xB and not link.poll_commands()
    link.close()


def test_every_executive_fault_maps_onto_a_moog_fault_bit() -> None:
    from rtctl.executive.states import Fault
    from rtctl.service.hosts.moog2000e import FAULT, FAULT_MAP

    assert sorted(FAULT_MAP) == sorted(f.name for f in Fault if f is not Fault.NONE)
    assert set(FAULT_MAP.values()) <= set(FAULT)


def test_csv_playback_in_length_mode_goes_through_forward_kinematics(tmp_path) -> None:
    from rtctl.executive.setpoints import csv_source
    from rtctl.model import Platform
    from rtctl.trajectory import TrajectoryError

    cfg = config.load_dict({})
    pl = Platform(cfg)
    deg = math.pi / 180
    poses = [np.zeros(6), np.array([0.01, 0.0, 0.02, 0.0, 1 * deg, 0.0]), np.array([0.0, -0.01, 0.0, 1 * deg, 0.0, 2 * deg])]
    rows = ["t,leg1,leg2,leg3,leg4,leg5,leg6"] + [
        ",".join([f"{t:.1f}"] + [f"{l:.9f}" for l in pl.inverse_kinematics(p)]) for t, p in zip((0.0, 1.0, 2.0), poses)]
    f = tmp_path / "legs.csv"
    f.write_text("\n".join(rows) + "\n")
    src = csv_source(f, cfg, pl)
    out = np.zeros(6)
    for t, p in zip((0.0, 1.0, 2.0), poses):
        src.sample(t, out)
        assert np.allclose(out, p, atol=1e-8), (t, out, p)
    bad = tmp_path / "bad.csv"
    bad.write_text(rows[0] + "\n0.0," + ",".join(["9.0"] * 6) + "\n")
    with pytest.raises(TrajectoryError, match=r"bad\.csv: row 2: no pose has these leg lengths"):
        csv_source(bad, cfg, pl)


def test_replies_go_to_the_configured_host_address_else_to_the_sender() -> None:
    import socket

    from rtctl.service.loop_link import StatusSnapshot

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as host:
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(2.0)
        host.bind(("127.0.0.1", 0))
        host.settimeout(0.3)
        for configured in (True, False):
            extra = {"reply_address": "127.0.0.1", "reply_port": listener.getsockname()[1]} if configured else {}
            cfg = config.load_dict({"service": {"host": {"enabled": True, "protocol": "moog-2000e", "port": port,
                                                         **extra}}})
            link = LoopLink()
            link.publish_status(StatusSnapshot(state="IDLE", settled=True))
            rx = HostStreamReceiver(cfg.service.host, link, HostPoseSource(0.0), geometry=cfg.geometry)
            rx.start()
            try:
                host.sendto(struct.pack(">I6fI", 170, *(0.0,) * 6, 0), ("127.0.0.1", port))
                if configured:
                    assert len(listener.recv(256)) == 40
                    with pytest.raises(socket.timeout):
                        host.recv(256)
                else:
                    assert len(host.recv(256)) == 40
            finally:
                rx.stop()
                link.close()
