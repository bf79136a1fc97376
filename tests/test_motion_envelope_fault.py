"""``control.motion.envelope_action``: a target beyond the workspace is limited (the default, never a
fault) or, for rigs that want it, trips ENVELOPE and ends in the controlled settle with a black box."""

from __future__ import annotations

import numpy as np
import pytest

from rtctl.executive.states import Fault, State
from tests.executive_rig import JumpSource, Rig

#: 0.5 m of heave: far beyond the stroke of the default rig (the soft stroke allows ~0.2 m).
BEYOND = [0.0, 0.0, 0.5, 0.0, 0.0, 0.0]
#: 20 mm of surge: well inside it.
INSIDE = [0.02, 0.0, 0.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("action", ["limit", "fault"])
def test_a_target_beyond_the_workspace_is_limited_or_faulted_as_configured(tmp_path, action) -> None:
    rig = Rig(tmp_path, {"control": {"motion": {"envelope_action": action}}}, source=JumpSource(BEYOND, 0.2))
    try:
        rig.engage()
        t_engaged = rig.ex.t_s
        rig.run(3.0)
        if action == "fault":
            rig.run(30.0, until=lambda ex: ex.settle_finished)
        tl = np.array(rig.truth_lengths)
        g = rig.cfg.geometry
        assert tl.max() <= g.length_max_m and tl.min() >= g.length_min_m   # inside the stroke either way
        if action == "limit":
            assert rig.ex.fault_log == [] and rig.ex.state is State.ENGAGED, rig.ex.fault_log
            assert rig.ex.motion.envelope_limited >= 1
        else:
            assert [f for _, f, _ in rig.ex.fault_log][:1] == [Fault.ENVELOPE.name], rig.ex.fault_log
            cause = rig.ex.fault_log[0][2]
            assert "500.0) mm" in cause and "control.motion.envelope_action = fault" in cause, cause
            assert rig.ex.fault_log[0][0] - t_engaged < 0.2 + 0.01   # at the jump's first knot
            assert rig.ex.state is State.FAULT and rig.ex.settle_finished
            assert [e for e in rig.events() if e.get("event") == "settled"]
            rig.ex.writer.flush()
            assert list(rig.bb_dir.glob("blackbox-*-envelope.parquet")), list(rig.bb_dir.iterdir())
    finally:
        rig.close()


def test_a_target_inside_the_workspace_never_trips_envelope(tmp_path) -> None:
    rig = Rig(tmp_path, {"control": {"motion": {"envelope_action": "fault"}}}, source=JumpSource(INSIDE, 0.2))
    try:
        rig.engage()
        rig.run(2.0)
        assert rig.ex.fault_log == [] and rig.ex.state is State.ENGAGED, rig.ex.fault_log
        assert np.abs(rig.ex.pose - INSIDE).max() < 1e-3
    finally:
        rig.close()
