"""Small-signal analysis of the simulated plant, for tests and ``rtctl bench plant`` (not the 1 ms path).

- :func:`oil_column_frequencies_hz`: the textbook estimate, the eigenvalues of M*⁻¹·Jᵀ·K_h·J with
  K_h = 4·E·A²/V_t per leg (the platform on six oil springs, valves closed).
- :func:`linearised_modes`: the plant's own equations linearised by central finite differences
  about its present state and command, and their eigenvalues.
- :func:`oscillation_frequency_hz`: the frequency of a recorded free response, from its zero
  crossings.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernel as kn

__all__ = ["oil_column_frequencies_hz", "linearised_modes", "mechanical_frequencies_hz", "oscillation_frequency_hz"]


def oil_column_frequencies_hz(plant, pose=None) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies in Hz ascending, mode shapes as columns in (ċ, ω)) of M*⁻¹·Jᵀ·K_h·J at ``pose``
    (default: the plant's present pose), for the plant's true payload and per-leg stiffness."""
    p = plant.truth.pose if pose is None else np.asarray(pose, dtype=float)
    M = plant.platform.mass_matrix(p)
    J = plant.platform.jacobian(p)
    hp = plant._hp
    kh = hp[:, kn.H_AREA] ** 2 * hp[:, kn.H_STIFF]   # 4·E·A²/V_t
    w2, vecs = np.linalg.eig(np.linalg.solve(M, J.T @ (kh[:, None] * J)))
    order = np.argsort(w2.real)
    return np.sqrt(np.maximum(w2.real[order], 0.0)) / (2 * math.pi), vecs[:, order].real


def linearised_modes(plant, rel_step: float = 1e-6) -> np.ndarray:
    """Eigenvalues (1/s) of the plant's 30 dynamic states linearised about the present state,
    holding the present D/A command. Energy accumulators are excluded."""
    y0 = plant._y.copy()
    hp, gp = plant._hp, plant._gp
    u = (plant._command - hp[:, kn.H_BIAS]) / hp[:, kn.H_IRATED]
    w = kn.new_scratch()
    n = kn.S_E
    scale = np.concatenate([np.full(12, 1e-3), np.full(6, 1e6), np.full(12, 1e-2)]) * rel_step * 1e3
    jac = np.zeros((n, n))
    dyp, dym = np.zeros(kn.N_STATE), np.zeros(kn.N_STATE)
    for j in range(n):
        yp, ym = y0.copy(), y0.copy()
        yp[j] += scale[j]
        ym[j] -= scale[j]
        kn.rhs_into(yp, u, hp, gp, plant._dyn, plant._A, plant._B, w, dyp)
        kn.rhs_into(ym, u, hp, gp, plant._dyn, plant._A, plant._B, w, dym)
        jac[:, j] = (dyp[:n] - dym[:n]) / (2.0 * scale[j])
    return np.linalg.eigvals(jac)


def mechanical_frequencies_hz(eigenvalues: np.ndarray, max_hz: float) -> np.ndarray:
    """Undamped natural frequencies |λ|/2π (Hz, ascending) of the oscillatory modes below
    ``max_hz``, one per complex-conjugate pair."""
    lam = eigenvalues[(eigenvalues.imag > 1e-6) & (np.abs(eigenvalues) < 2 * math.pi * max_hz)]
    return np.sort(np.abs(lam)) / (2 * math.pi)


def oscillation_frequency_hz(t_s: np.ndarray, signal: np.ndarray) -> float:
    """Mean frequency (Hz) of an oscillation from its upward zero crossings (linear interpolation).

    The signal's mean is removed first; needs at least two crossings."""
    x = np.asarray(signal, dtype=float) - np.mean(signal)
    idx = np.flatnonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))
    if idx.size < 2:
        raise ValueError("oscillation_frequency_hz: fewer than two upward zero crossings")
    tc = t_s[idx] - x[idx] * (t_s[idx + 1] - t_s[idx]) / (x[idx + 1] - x[idx])
    return float((idx.size - 1) / (tc[-1] - tc[0]))
