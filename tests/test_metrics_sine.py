"""Known answers for metrics.sine_response: the sine tests elsewhere bound it from above only, so a
metric that returned 0 dB and 0 rad would pass them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rtctl.experiments.metrics import sine_response


@pytest.mark.parametrize("gain, delay_s, f_hz", [(0.5, 0.010, 2.0), (1.0, 0.0, 0.5), (2.0, 0.050, 1.0),
                                                 (0.1, 0.002, 10.0)])
def test_gain_and_pure_delay(gain, delay_s, f_hz) -> None:
    t = np.arange(0.0, 4.0, 1e-3)
    w = 2 * math.pi * f_hz
    ref = 0.03 * np.sin(w * t + 0.3) + 0.1                   # an offset on both: fitted out
    resp = gain * 0.03 * np.sin(w * (t - delay_s) + 0.3) - 0.02
    db, phase = sine_response(t, ref, resp, f_hz, 1.0, 3.0)
    assert db == pytest.approx(20 * math.log10(gain), abs=1e-12)  # measured <= 2.2e-14
    assert phase == pytest.approx(w * delay_s, abs=1e-12)    # positive: the response lags


def test_first_order_lag_against_its_transfer_function() -> None:
    """y' = (u - y)/T driven by a sine: |G| = 1/sqrt(1 + (wT)^2), lag atan(wT); exact discretization."""
    tau, f_hz, dt = 0.05, 3.0, 1e-4
    t = np.arange(0.0, 3.0, dt)
    w = 2 * math.pi * f_hz
    u = np.sin(w * t)
    y = np.zeros_like(u)
    a = math.exp(-dt / tau)
    for k in range(1, len(t)):  # zero-order hold of u over each step: exact for a piecewise-constant input
        y[k] = a * y[k - 1] + (1 - a) * u[k - 1]
    db, phase = sine_response(t, u, y, f_hz, 1.0, 3.0)       # the transient (tau = 50 ms) is gone by 1 s
    # the hold adds a half-step delay: w dt / 2 = 0.94 mrad
    assert db == pytest.approx(-10 * math.log10(1 + (w * tau) ** 2), abs=2e-5)  # measured 1.3e-6 dB
    assert phase == pytest.approx(math.atan(w * tau) + w * dt / 2, abs=4e-6)  # measured 3.1e-7 rad


def test_no_reference_or_non_finite_response_gives_nan() -> None:
    t = np.arange(0.0, 2.0, 1e-3)
    ref = np.sin(2 * math.pi * t)
    assert all(math.isnan(v) for v in sine_response(t, 0 * ref, ref, 1.0, 0.0, 2.0))
    bad = ref.copy()
    bad[500] = math.nan
    assert all(math.isnan(v) for v in sine_response(t, ref, bad, 1.0, 0.0, 2.0))
