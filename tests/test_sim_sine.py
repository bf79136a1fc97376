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
