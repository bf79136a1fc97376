"""Special effects set by a host (issue 25): the RTCH EFFECTS datagram (docs/host-protocol.md)
through the receiver into the executive on the simulated rig, virtual time. The platform vibrates at
the frequency the host asked (the DFT of the plant's true pose), the effect fades in and out, is zero
while frozen and after PARK, a host's effect beyond the generator's bounds is refused, and over a
pose beyond the envelope no leg leaves its stroke."""

from __future__ import annotations

import math

import numpy as np

from rtctl.executive.states import State
from rtctl.experiments.host_random import HostRig
from rtctl.service import hostproto as hp

HOST = ("127.0.0.1", 40000)
N60 = 17


def dft_amplitude(x: np.ndarray, f_hz: float, dt: float) -> float:
    """The amplitude of ``x``'s component at ``f_hz`` (mean removed; a whole number of periods)."""
    t = np.arange(x.size) * dt
    return float(2.0 / x.size * abs(np.sum((x - x.mean()) * np.exp(-2j * math.pi * f_hz * t))))


class Host:
    """An RTCH host from docs/host-protocol.md: NEW_POSE at 60 Hz, EFFECTS when asked."""

    def __init__(self, rig: HostRig) -> None:
        self.rig = rig
        self.seq = 0
        self.true: list[np.ndarray] = []
        self.legs: list[np.ndarray] = []

    def _send(self, data: bytes) -> str:
        return self.rig.rx.handle(data, HOST, self.rig.t_s)

    def effects(self, **kw) -> str:
        self.seq += 1
        return self._send(hp.encode_effects(self.seq, int(self.rig.t_s * 1e6) + self.seq, **kw))

    def stream(self, pose, seconds: float, freeze: bool = False, command: int = hp.CMD_NEW_POSE) -> None:
        for n in range(int(round(seconds / self.rig.dt))):
            if n % N60 == 0:
                self.seq += 1
                r = self._send(hp.encode_command(command, self.seq, int(self.rig.t_s * 1e6) + self.seq, pose, freeze=freeze))
                assert r == "accepted", (r, self.rig.rx.last_drop)
            self.rig.cycle()
            self.true.append(np.array(self.rig.plant.truth.pose))
            self.legs.append(self.rig.plant.true_legs()[0].copy())


def _engaged() -> tuple[HostRig, Host]:
    from test_service_hosts import _engaged_rtctl_rig

    rig, _ = _engaged_rtctl_rig()
    return rig, Host(rig)


def test_a_host_sets_an_effect_the_platform_vibrates_at_its_frequency_fades_and_stops() -> None:
    rig, host = _engaged()
    dt = rig.dt
    pose = (0.0, 0.0, 0.05, 0.0, 0.0, 0.0)
    try:
        host.stream(pose, 1.5)
        # heave 3 mm at 4 Hz and roll 0.1° at 2.5 Hz, faded in over 0.3 s
        assert host.effects(sines=[(2, 0.003, 4.0), (3, math.radians(0.1), 2.5)], fade_s=0.3) == "accepted"
        k0 = len(host.true)
        host.stream(pose, 2.5)
        z = np.array(host.true)[:, 2]
        roll = np.array(host.true)[:, 3]
        steady = slice(k0 + 500, k0 + 2500)                    # 2 s: 8 periods of 4 Hz, 5 of 2.5 Hz
        a4 = dft_amplitude(z[steady], 4.0, dt)
        assert 0.0027 < a4 < 0.0033, a4                         # the host's 3 mm, at 4 Hz
        assert dft_amplitude(z[steady], 6.0, dt) < 0.05 * a4      # not elsewhere
        assert 0.8 * math.radians(0.1) < dft_amplitude(roll[steady], 2.5, dt) < 1.2 * math.radians(0.1)
        assert abs(z[steady].mean() - 0.05) < 3e-4               # around the host's pose
        first = dft_amplitude(z[k0:k0 + 250], 4.0, dt)           # the first period: the gain 0 -> 0.83
        assert first < 0.6 * a4, (first, a4)                      # faded in, not switched on
        # frozen: faded out and held (the platform still, though the effect is set)
        host.stream(pose, 1.5, freeze=True)
        zf = np.array(host.true)[-500:, 2]
        assert np.ptp(zf) < 2e-4, np.ptp(zf)
        # resumed: it plays again
        host.stream(pose, 1.5)
        assert np.ptp(np.array(host.true)[-500:, 2]) > 0.005
        # PARK: the source is not sampled, the effect is zero; parked, the platform is still
        host.stream(pose, 0.1, command=hp.CMD_PARK)
        for _ in range(12000):
            rig.cycle()
            if rig.ex.state is State.IDLE:
                break
        assert rig.ex.state is State.IDLE and not rig.ex.fault_log
        zp = []
        for _ in range(500):
            rig.cycle()
            zp.append(rig.plant.truth.pose[2])
        zp = np.array(zp)
        zp -= np.polyval(np.polyfit(np.arange(zp.size), zp, 2), np.arange(zp.size))   # the settling creep
        assert dft_amplitude(zp, 4.0, dt) < 0.01 * 0.003, dft_amplitude(zp, 4.0, dt)   # < 1 % of the effect
        # an empty EFFECTS datagram ends them; one beyond the generator's bounds is refused, named
        assert host.effects(sines=[(2, 0.004, 12.0)]) == "accepted"
        assert "is beyond" in rig.rx.router.effects_refused and "control.motion" in rig.rx.router.effects_refused
    finally:
        rig.ex.shutdown()


def test_a_host_effect_over_a_pose_beyond_the_envelope_never_drives_a_leg_past_its_stroke() -> None:
    rig, host = _engaged()
    g = rig.cfg.geometry
    try:
        assert host.effects(sines=[(2, 0.01, 1.5), (2, 0.003, 2.5)], noise_rms=(0, 0, 0.00005, 0, 0, 0),
                            noise_cutoff_hz=5.0, fade_s=0.2) == "accepted"
        assert rig.rx.router.effects_refused == "" and rig.poses._fx is not None   # within the bounds: set
        host.stream((0.0, 0.0, 0.33, 0.0, 0.0, 0.0), 4.0)    # heave 0.33 m: beyond the stroke
        legs = np.array(host.legs)
        assert rig.ex.state is State.ENGAGED and not rig.ex.fault_log, rig.ex.fault_log
        assert legs.max() <= g.length_max_m and legs.min() >= g.length_min_m, (legs.max(), g.length_max_m)
    finally:
        rig.ex.shutdown()


def test_what_an_effects_datagram_may_not_be() -> None:
    import pytest

    ok = hp.encode_effects(1, 10, [(2, 0.001, 3.0)])
    assert len(ok) == hp.effects_size(1) == 68
    assert hp.decode_command(ok).effects[0][0][0] == 2
    with pytest.raises(hp.DatagramError, match="bytes for 1 sines"):
        hp.decode_command(ok[:-8] + ok[-4:])
    bad = bytearray(ok)
    bad[30] ^= 1
    with pytest.raises(hp.DatagramError) as e:
        hp.decode_command(bytes(bad))
    assert e.value.reason == "bad_crc"
    with pytest.raises(hp.DatagramError) as e:
        hp.decode_command(hp.encode_effects(1, 10, [(2, math.nan, 3.0)]))
    assert e.value.reason == "non_finite"
    with pytest.raises(hp.DatagramError, match="at most 60"):
        hp.decode_command(hp.encode_effects(1, 10, [(0, 0.0, 1.0)] * 61))
