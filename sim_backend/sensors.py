"""The simulated rig's converter boards: valve-command D/A and transducer A/D (issue 3, item 3).

D/A: bipolar, ``bits`` bits over ± rated current, code 2^(bits−1) is 0 mA (so null is exact),
LSB = 2·I_rated/2^bits, codes clipped to [0, 2^bits − 1] (the top code is I_rated − LSB).

A/D, leg length: unipolar over [length_min_m, length_max_m], LSB = range/2^bits.
A/D, load pressure: bipolar over ± full scale, LSB = 2·FS/2^bits, code 2^(bits−1) is 0 Pa.
Each reading is true value + per-sensor offset + Gaussian noise, then quantised and clipped to
the converter's range (a saturated input reads the end code). A *dropped* channel reads code 0
or the top code; a *stuck* channel repeats its last code; a *spiking* one adds a spike now and
then (see ``sim_backend.faults``).

Scalar numba functions plus :func:`measure_into`, the one kernel ``HydraulicPlant.measure()``
calls.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["dac_quantise_ma", "adc_code", "adc_value", "measure_into",
           "CH_OK", "CH_STUCK", "CH_DROPPED_ZERO", "CH_DROPPED_FULL", "CH_SPIKING"]

# channel states (per sensor, columns of the fault table)
CH_OK = 0
CH_STUCK = 1
CH_DROPPED_ZERO = 2
CH_DROPPED_FULL = 3
CH_SPIKING = 4


@njit(cache=True)
def dac_quantise_ma(current_ma: float, rated_ma: float, bits: int) -> float:
    """The current in mA the D/A actually puts out for a commanded ``current_ma``."""
    half = 1 << (bits - 1)
    lsb = rated_ma / half
    code = math.floor(current_ma / lsb + 0.5) + half
    top = 2 * half - 1
    if code < 0:
        code = 0
    elif code > top:
        code = top
    return (code - half) * lsb


@njit(cache=True)
def adc_code(value: float, lo: float, hi: float, bits: int) -> int:
    """A/D code of ``value`` on a converter spanning [lo, hi) in 2^bits steps, clipped."""
    n = 1 << bits
    code = math.floor((value - lo) / (hi - lo) * n + 0.5)
    if code < 0:
        return 0
    if code > n - 1:
        return n - 1
    return int(code)


@njit(cache=True)
def adc_value(code: int, lo: float, hi: float, bits: int) -> float:
    """The engineering value a code stands for."""
    return lo + code * (hi - lo) / (1 << bits)


@njit(cache=True)
def measure_into(true_lengths: np.ndarray, true_pressures: np.ndarray, offsets: np.ndarray,
                 noise_sigma: np.ndarray, normals: np.ndarray, uniforms: np.ndarray, row: int,
                 ranges: np.ndarray, bits: np.ndarray, channel_state: np.ndarray,
                 spike: np.ndarray, codes: np.ndarray, out: np.ndarray) -> None:
    """Readings of the 12 channels (6 lengths, then 6 pressures) into ``out`` (12,).

    offsets, noise_sigma, spike (amplitude, probability), codes (last codes, updated): per
    channel; normals, uniforms: (n, 12) blocks of random draws, of which row ``row`` is used.
    ranges: (12, 2) [lo, hi]; bits: (12,) ints; channel_state: CH_*.
    """
    for k in range(12):
        truth = true_lengths[k] if k < 6 else true_pressures[k - 6]
        lo = ranges[k, 0]
        hi = ranges[k, 1]
        b = bits[k]
        state = channel_state[k]
        if state == CH_STUCK:
            code = codes[k]
        elif state == CH_DROPPED_ZERO:
            code = 0
        elif state == CH_DROPPED_FULL:
            code = (1 << b) - 1
        else:
            v = truth + offsets[k] + noise_sigma[k] * normals[row, k]
            if state == CH_SPIKING and uniforms[row, k] < spike[k, 1]:
                v += spike[k, 0]
            code = adc_code(v, lo, hi, b)
        codes[k] = code
        out[k] = adc_value(code, lo, hi, b)
