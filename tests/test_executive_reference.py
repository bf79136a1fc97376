"""The reference the executive feeds its controller, on a smooth source, against the source's own
analytic derivatives: the velocity is the one at the pose's own instant (not half a period
behind), and the angular velocity is ω of the rotation (the whole pose into T(q))."""

from __future__ import annotations

import math

import numpy as np

from rtctl import config
from rtctl.executive.states import State
from rtctl.trajectory import euler_rates_to_omega
from tests.executive_rig import Rig

#: surge, sway, heave (m); roll, pitch, yaw (rad): amplitude and frequency (Hz) of each DOF's sine
AMP = np.array([0.03, 0.02, 0.015, 0.02, 0.03, 0.025])
HZ = np.array([0.9, 1.1, 0.7, 1.3, 0.8, 1.2])


def _euler(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """q, q̇, q̈ of the source at source time ``t`` (a faded-in sine, at rest at 0 at t = 0)."""
    w = 2.0 * math.pi * HZ
    q, qd, qdd = AMP * (1.0 - np.cos(w * t)), AMP * w * np.sin(w * t), AMP * w * w * np.cos(w * t)
    return q, qd, qdd


class _Sines:
    def sample(self, t_s: float, out: np.ndarray) -> bool:
        out[:] = _euler(t_s)[0]
        return True

    def done(self, t_s: float) -> bool:
        return False


def test_the_reference_velocity_is_the_sources_at_the_references_instant(tmp_path) -> None:
    rig = Rig(tmp_path, source=_Sines())
    try:
        rig.engage()
        ex = rig.ex
        worst_lin, worst_ang, seen = 0.0, 0.0, 0
        for _ in range(2500):
            rig.run(ex.period_s)
            assert ex.state is State.ENGAGED
            ts = ex.t_s - ex._source_t0
            q, qd, qdd = _euler(ts)
            omega, _ = euler_rates_to_omega(q[None, 3:], qd[None, 3:], qdd[None, 3:])
            want = np.concatenate([qd[:3], omega[0]])
            if ts > 1.0:   # the generator has landed on the moving source
                np.testing.assert_allclose(ex.reference.pose, q, atol=1e-9)   # a feasible source passes as it is
                worst_lin = max(worst_lin, float(np.max(np.abs(ex.reference.velocity[:3] - want[:3]))))
                worst_ang = max(worst_ang, float(np.max(np.abs(ex.reference.velocity[3:] - want[3:]))))
                seen += 1
        assert seen > 1400
        # half a period behind, the linear velocity is off by up to a·dt/2 = 1.4e-3 m/s here; the
        # angles' slice into T(q) put up to 0.05 rad/s into ω
        assert worst_lin < 2e-5, worst_lin
        assert worst_ang < 1e-4, worst_ang
    finally:
        rig.close()


#: The shipped engage (tests.executive_rig.FAST engages 4x faster: the platform still rings at neutral,
#: and a fit there is 8 % light until the hold has averaged it out over seconds)
DEFAULT_ENGAGE = {"safety": {"engage_velocity_mps": config.load().safety.engage_velocity_mps,
                             "engage_acceleration_mps2": config.load().safety.engage_acceleration_mps2}}


def test_the_payload_is_fitted_on_the_engaged_platform_not_the_parked_one(tmp_path) -> None:
    """ENGAGE starts from the parked platform, which rests as the blocking manifold and friction
    left it: its load pressures carry part of the weight (fitted there: 18 % light on this seed, 5 %
    on the default rig, 9 % over the emulated CAN bridge, and the inertia feed-forward as short:
    0.23 mm rms of sway on a sum of sines, 0.06 mm fitted at neutral). The fit restarts once
    neutral is reached."""
    rig = Rig(tmp_path, DEFAULT_ENGAGE, source=_Sines())
    try:
        rig.run(0.05)
        rig.run(5.0, until=lambda ex: ex.state is State.IDLE)
        rig.ex.request("engage")
        rig.run(0.01)
        parked = rig.ex.controller.payload_factor     # the first slow cycle's fit: on the parked platform
        rig.run(10.0, until=lambda ex: ex.state is State.ENGAGED)
        rig.run(0.01)
        engaged = rig.ex.controller.payload_factor
        assert rig.ex.state is State.ENGAGED
        # the plant's true payload is the nominal one; at rest after the engage's upward move friction
        # still holds some 2-5 % of the weight (it averages out over a hold of seconds)
        assert abs(parked - 1.0) > 0.1, parked
        assert abs(engaged - 1.0) < 0.05, (parked, engaged)
    finally:
        rig.close()
