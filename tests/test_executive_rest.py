"""A parked platform left idle: with its valves off it sinks by leakage onto its bottom cushions,
and must stay settled there — engageable, no hard-limit fault from the cushion's compression."""

from __future__ import annotations

import numpy as np

from rtctl.executive.states import State
from tests.executive_rig import Rig


def test_idle_platform_sinks_onto_its_cushions_and_can_still_be_engaged(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        rig.run(0.05)
        assert rig.ex.state is State.IDLE and rig.ex.settled
        # valves off: leakage lowers it onto the bottom end cushions, past the park position and a
        # hair beyond the stroke (the cushion compresses under the weight)
        rig.run(15.0)
        lengths = rig.plant.truth.lengths_m
        g = rig.cfg.geometry
        assert np.all(lengths < rig.ex.park_lengths - rig.cfg.executive.settled_tolerance_m), lengths
        assert np.any(lengths < g.length_min_m), lengths       # resting on the cushions
        assert rig.ex.state is State.IDLE and rig.ex.settled and rig.ex.fault.name == "NONE"
        rig.engage()                                            # from the cushions: no HARD_LIMIT
        assert rig.ex.fault.name == "NONE"
    finally:
        rig.close()


def test_a_leg_beyond_the_overtravel_allowance_is_still_a_hard_limit(tmp_path) -> None:
    rig = Rig(tmp_path)
    try:
        ch = rig.ex.checks
        lengths = rig.ex.park_lengths.copy()
        lengths[2] = ch.stroke_lo - 0.5 * rig.cfg.safety.hard_limit_overtravel_m
        ok = ch.check(lengths, 0.0, np.zeros(6), np.zeros(6))
        lengths[2] = ch.stroke_lo - 2.0 * rig.cfg.safety.hard_limit_overtravel_m
        ch.reset()
        bad = ch.check(lengths, 1.0, np.zeros(6), np.zeros(6))
        assert ok[0].name == "NONE" and bad[0].name == "HARD_LIMIT", (ok, bad)
        assert "hard_limit_overtravel_m" in bad[1]
    finally:
        rig.close()
