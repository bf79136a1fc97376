"""The reference the executive feeds its controller, on a smooth source, against the source's own
analytic derivatives: the velocity is the one at the pose's own instant (not half a period
behind), and the angular velocity is ω of the rotation (the whole pose into T(q))."""

from __future__ import annotations

import math

import numpy as np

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
