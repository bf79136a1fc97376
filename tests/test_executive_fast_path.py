"""The fused ENGAGED cycle (``rtctl.executive.cycle.engaged_pdgc``) against the separate calls it
replaces: the same rig run both ways gives the same numbers in every ring column (all but the
timing ones) and the same controller terms, cycle by cycle, through engage, tracking, a sensor
fault, a following-error trip and an e-stop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.control.pdgc import PDGC
from rtctl.executive.states import Fault, State
from sim_backend.faults import Fault as PlantFault
from tests.executive_rig import RAW_REFERENCES, Rig, Sine

_TIMING = ("lateness_us", "compute_us", "plant_us")


class _StepAt:
    """The sine, then at ``t_step_s`` a multi-axis step far beyond what the legs can follow."""

    def __init__(self, t_step_s: float) -> None:
        self.sine, self.t_step_s = Sine(0.5), t_step_s

    def sample(self, t_s: float, out: np.ndarray) -> bool:
        if t_s < self.t_step_s:
            return self.sine.sample(t_s, out)
        out[:] = [0.08, -0.05, 0.10, math.radians(6), math.radians(-4), math.radians(3)]
        return True

    def done(self, t_s: float) -> bool:
        return False


def _run(tmp_path, fast_path: bool, scenario: str) -> tuple[Rig, np.ndarray, np.ndarray]:
    # the step trips the following error only as a raw reference: the motion generator would shape it
    rig = Rig(tmp_path / ("fast" if fast_path else "separate"), RAW_REFERENCES if scenario == "step" else None,
              source=_StepAt(1.5 if scenario == "step" else 1e9), fast_path=fast_path)
    terms = []
    rig.engage()
    k0 = rig.k
    for _ in range(2000):
        rig.run(0.001)
        terms.append(rig.controller.terms.array.copy())
        if scenario == "estop" and rig.k - k0 == 800:
            rig.ex.request("estop")
        if scenario == "sensor" and rig.k - k0 == 800:
            rig.plant.inject(PlantFault.sensor_dropped("length", 2))
    rows = rig.ex.ring.last(rig.k - k0)
    return rig, rows, np.array(terms)


@pytest.mark.parametrize("scenario, fault", [("estop", Fault.ESTOP), ("step", Fault.FOLLOWING_ERROR),
                                             ("sensor", None)])
def test_the_fused_cycle_gives_the_numbers_of_the_separate_calls(tmp_path, scenario: str, fault) -> None:
    fast, rows_f, terms_f = _run(tmp_path, True, scenario)
    sep, rows_s, terms_s = _run(tmp_path, False, scenario)
    try:
        assert fast.ex._fused is not None and sep.ex._fused is None
        assert fast.ex.fault_log == sep.ex.fault_log
        if fault is not None:
            assert fast.ex.fault is fault, fast.ex.fault_log
        else:
            assert fast.ex.state is State.FAULT and fast.ex.fault.name.startswith("SENSOR"), fast.ex.fault_log
        sl = fast.ex.ring.slices
        keep = np.ones(rows_f.shape[1], dtype=bool)
        for name in _TIMING:
            keep[sl[name]] = False
        np.testing.assert_array_equal(rows_f[:, keep], rows_s[:, keep])
        np.testing.assert_array_equal(terms_f, terms_s)
        assert int(np.sum(rows_f[:, sl["state"]] == int(State.ENGAGED))) > 500   # the fast path ran
    finally:
        fast.close()
        sep.close()


def test_only_plain_pdgc_takes_the_fast_path(tmp_path) -> None:
    """Another controller (PID) or a PDGC subclass with its own update runs through update()."""
    class Traced(PDGC):
        calls = 0

        def update(self, *a, **k):
            Traced.calls += 1
            return super().update(*a, **k)

    pid = Rig(tmp_path / "pid", {"control": {"controller": "pid"}}, source=Sine(0.2))
    rig = Rig(tmp_path / "traced", source=Sine(0.2))
    traced = Rig(tmp_path / "t2", controller=Traced(rig.cfg, platform=rig.platform,
                                                     valve_null_ma=rig.plant.truth.valve_null_bias_ma),
                 source=Sine(0.2))
    try:
        assert pid.ex._fused is None and traced.ex._fused is None and rig.ex._fused is not None
        traced.engage()
        n = Traced.calls
        traced.run(0.2)
        assert Traced.calls - n == 200 and traced.ex.state is State.ENGAGED
    finally:
        for r in (pid, rig, traced):
            r.close()


def test_the_bound_hot_path_gives_the_numbers_of_the_dispatcher(tmp_path, monkeypatch) -> None:
    """The executive binds its per-cycle kernels to its own arrays (rtctl.jit.bound: no per-call type
    resolution), lets the driver read into its measurement rows and binds the motion generator's
    one-call cycle. The same rig with none of that (the dispatcher, copies) must give the same
    numbers in every ring column but the timing ones, through engage, tracking and an e-stop."""
    from rtctl.executive import cycle as kc
    from rtctl.executive.loop import Executive

    bound, rows_b, terms_b = _run(tmp_path / "b", True, "estop")
    monkeypatch.setattr(Executive, "_bind_hot_path", lambda self: None)
    plain, rows_p, terms_p = _run(tmp_path / "p", True, "estop")
    try:
        ex = bound.ex
        assert ex._k_engaged is not kc.engaged_pdgc and ex._k_record is not kc.record_packed
        assert ex.driver.read().lengths_m is ex.meas_lengths and ex.motion._bound_out is ex.pose_target
        assert plain.ex._k_engaged is kc.engaged_pdgc and plain.ex.motion._bound_out is None
        assert bound.ex.fault_log == plain.ex.fault_log and bound.ex.fault is Fault.ESTOP
        sl = ex.ring.slices
        keep = np.ones(rows_b.shape[1], dtype=bool)
        for name in _TIMING:
            keep[sl[name]] = False
        np.testing.assert_array_equal(rows_b[:, keep], rows_p[:, keep])
        np.testing.assert_array_equal(terms_b, terms_p)
        assert int(np.sum(rows_b[:, sl["state"]] == int(State.ENGAGED))) > 500
    finally:
        bound.close()
        plain.close()
