"""rtctl sim sine and robustness: amplitude and phase at 1 Hz, +12 % payload, payload estimation."""

from __future__ import annotations

import pytest

from sim_helpers import experiment

ONE_HZ = ["surge_m", "heave_m", "roll_rad", "yaw_rad"]   # the 1 Hz sines of the paper


@pytest.fixture(scope="module")
def robust(tmp_path_factory):
    ex = experiment(tmp_path_factory.mktemp("robust"), ["pdgc", "pdgc_id"], dofs=[0, 2, 3, 5],
                    sine_window_s=1.0, hold_s=2.0, ss_window_s=(1.5, 2.0))
    return ex.robustness().summary["controllers"]


def test_pdgc_sine_tracking_at_1hz(robust) -> None:
    plain = robust["pdgc"]["tracking"]
    full = robust["pdgc_id"]["tracking"]
    # the paper's PDGC: within 0.5 dB and 0.1 rad except surge, which the 4.7 Hz surge/pitch oil-column
    # mode lifts by ~0.9 dB; the inverse-dynamics feed-forward (with the compressibility flow) brings
    # every 1 Hz DOF within the bounds
    for key in ONE_HZ:
        assert abs(full["amplitude_db"][key]) <= 0.5, key
        assert abs(full["phase_rad"][key]) <= 0.1, key
        assert abs(plain["phase_rad"][key]) <= 0.1, key
    for key in ("heave_m", "roll_rad", "yaw_rad"):
        assert abs(plain["amplitude_db"][key]) <= 0.5, key
    assert full["rms"]["surge_m"] < plain["rms"]["surge_m"]


def test_payload_112_percent_barely_moves_pdgc(robust) -> None:
    r = robust["pdgc"]["robustness"]
    assert r["payload_factor"] == pytest.approx(1.12)
    for key in ONE_HZ:
        assert abs(r["amplitude_change_db"][key]) <= 0.1, key
        assert abs(r["phase_change_rad"][key]) <= 0.05, key


def test_payload_estimation_removes_the_loaded_steady_state_error(tmp_path) -> None:
    # on the product's path the estimate starts from the nominal mass at each ENGAGE and is averaged
    # in over τ = 1 s while slow: the steady state is judged once it has had those seconds
    ex = experiment(tmp_path, ["pdgc", "pdgc_payload"], dofs=[2], sine_window_s=1.0, hold_s=5.0,
                    ss_window_s=(4.0, 5.0))
    res = ex.robustness().summary["controllers"]
    plain = res["pdgc"]["steady_state_error"]["heave_m"]
    est = res["pdgc_payload"]["steady_state_error"]["heave_m"]
    assert est < 0.25 * plain  # the leakage under the unmodelled 12 % is fed once the mass is fitted
    assert all(not v["faults"] for v in res.values())


def test_payload_estimate_is_not_the_parked_platforms(tmp_path) -> None:
    """A session starts from park: its first slow cycles are a platform on its blocked valves and
    static friction (a fit 6 % light on the default rig). The estimate does not keep them: at
    ENGAGED it is within 1 % of the nominal payload, and at +12 % it has taken most of the extra
    mass in after 3 s at the neutral pose."""
    import dataclasses

    from rtctl import config
    from rtctl.control import make_controller
    from rtctl.experiments.runner import VirtualSession, variant_config
    from rtctl.model import Platform
    from sim_backend.plant import HydraulicPlant

    base = config.load()
    _, cfg = variant_config(base, "pdgc_ff")
    for factor, at_engaged, after_3s in ((1.0, 0.01, 0.01), (1.12, None, 0.02)):
        plant_cfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, payload_mass_factor=factor))
        plant = HydraulicPlant(plant_cfg, seed=0)
        plant.reset()
        ctrl = make_controller(cfg, platform=Platform(cfg), valve_null_ma=plant.truth.valve_null_bias_ma)
        rig = VirtualSession(cfg, plant, ctrl, None)
        try:
            assert rig.engage() == ""
            if at_engaged is not None:
                assert abs(ctrl.payload_factor - factor) <= at_engaged * factor, ctrl.payload_factor
            rig.run_until(lambda: False, 3.0)
            assert rig.engaged and abs(ctrl.payload_factor - factor) <= after_3s * factor, (factor, ctrl.payload_factor)
        finally:
            rig.close()
