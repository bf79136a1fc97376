"""Model-based plausibility of the load-pressure channels (issue 24): a reading inside its range can
still be wrong. Three checks, one compiled call per fresh frame, each a SENSOR_PRESSURE fault:

* **disagrees** — while ENGAGED, the reading against what the 13-body model needs at the measured
  pose, velocity and acceleration (eq. 8 solved for the leg forces, plus the nominal friction at
  the measured leg speed, over the piston area): the residual, low-passed at ``filter_hz``, beyond
  ``tol_pa + tol_fraction·|p_model|`` for ``persist_s``. The tolerance takes the payload the
  controller does not know (the campaign's +30 % payload is 11 bar of 36) and the oil column's
  transients; an offset or a swapped channel is far outside it.
* **flat** — while ENGAGED, over the last ``window_s``, the model's value moved more than
  ``flat_model_swing_pa`` and the reading less than ``flat_fraction`` of that threshold (a live
  transducer moves with the load, and its noise alone spans more): a stuck transducer inside its
  range. Against the threshold, not the model's own swing: a transient of the model after a late
  frame made a live reading that swung 90 bar look "flat" beside it.
* **spikes** — a second difference |p_k − 2p_{k−1} + p_{k−2}| above ``spike_pa`` is no pressure the
  oil can make in a millisecond (the valve's spool at 120 Hz limits p̈ to ~10 bar/ms², a full-scale
  step); ``spike_count`` of them within ``window_s`` trips (a lone electrical glitch does not).

The velocity and acceleration come from a critically damped second-order state-variable filter of
the FK pose at ``filter_hz`` (Euler rates, then ω = T(q)·q̇ and ω̇ ≈ T(q)·q̈ as the tracking kernel
has them). Pure: times and periods are arguments.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from rtctl.model import kernels as mk

from .states import Fault

__all__ = ["PressureCheck", "pressure_check"]

# lim layout
(L_DT, L_WF, L_TOL, L_TOLF, L_PERSIST_N, L_FLAT_SWING, L_FLAT_FRAC, L_SPIKE, L_SPIKE_N, L_BLOCK_N, L_AREA, L_VISC,
 L_COUL, L_DISAGREE_ON, L_LP) = range(15)
N_LIM = 15
# result codes (leg in the low byte)
_OK, _DISAGREE, _FLAT, _SPIKE = 0, 1, 2, 3
N_BLOCKS = 10


@njit(cache=True)
def pressure_check(params, A, B, pose, press, t_s, tms, lim, st, filt, resid, counts, blocks, spikes, k, disagree_on,
                   work, model_out):
    """One fresh frame: ``pose`` its FK pose, ``press`` its load pressures (Pa). ``st`` (5, 6):
    filter state (pose estimate, its rate, its second derivative, the two previous readings), ``filt``
    (2, 6) scratch (ω, ω̇ / the forces), ``resid`` (6,) low-passed residual, ``counts`` (2, 6): frames
    the residual was out / spikes in the window, ``blocks`` (N_BLOCKS, 4, 6): per block of frames
    the min and max of the reading and of the model, ``spikes`` (N_BLOCKS, 6) spikes per block,
    ``k`` the frame number since the check (re)started, ``model_out`` (6,) the model's pressures.
    ``t_s``: the frame's sample time; ``tms`` (2,): the two before it (a second difference is
    taken only over frames a period apart: after a late or a skipped frame the reading has moved
    for longer, which is no spike). Returns code·256 + leg (0: plausible)."""
    dt = lim[L_DT]
    w = lim[L_WF]
    # the filter steps by the frames' own spacing (a late frame has moved for longer), exactly: an
    # Euler step of 20 ms (w·dt = 1.26) rang the pose noise of a platform at rest up to 0.3 m/s² and
    # the model's pressures by 20 bar, which made a live reading look flat beside them
    fdt = t_s - tms[0] if k > 0 else dt
    if fdt <= 0.0:
        fdt = dt
    # critically damped 2nd-order state-variable filter of the pose: x'' = w²(u − x) − 2w·x'
    if k == 0:
        for i in range(6):
            st[0, i] = pose[i]
            st[1, i] = 0.0
            st[2, i] = 0.0
            st[3, i] = press[i]
            st[4, i] = press[i]
    # the exact step for an input held over fdt: with e = x − u, e(t) = (e₀ + c·t)·e^(−wt) and
    # ẋ(t) = (ẋ₀ − w·c·t)·e^(−wt), c = ẋ₀ + w·e₀; ẍ = −w²·e − 2w·ẋ at the new state
    decay = math.exp(-w * fdt)
    for i in range(6):
        e0 = st[0, i] - pose[i]
        v0 = st[1, i]
        c = v0 + w * e0
        e1 = (e0 + c * fdt) * decay
        v1 = (v0 - w * c * fdt) * decay
        st[0, i] = pose[i] + e1
        st[1, i] = v1
        st[2, i] = -w * w * e1 - 2.0 * w * v1
    vel = filt[0]
    acc = filt[1]
    for i in range(3):
        vel[i] = st[1, i]
        acc[i] = st[2, i]
    mk.omega_into(st[0], st[1, 3:6], vel[3:6])   # the whole pose: T(q) reads pitch and yaw at [4], [5]
    mk.omega_into(st[0], st[2, 3:6], acc[3:6])
    forces = work[0:6]
    wk = work[6:]
    mk.inverse_dynamics_into(params, A, B, st[0], vel, acc, forces, wk)
    # leg speeds for the friction: J·(ċ, ω) (the Jacobian the dynamics left in the work array)
    J = wk[78:114].reshape((6, 6))
    area = lim[L_AREA]
    hit = 0
    even = k >= 2 and abs(t_s - tms[0] - dt) < 0.25 * dt and abs(tms[0] - tms[1] - dt) < 0.25 * dt
    tms[1] = tms[0]
    tms[0] = t_s
    bslot = (k // int(lim[L_BLOCK_N])) % N_BLOCKS
    if k % int(lim[L_BLOCK_N]) == 0:
        for i in range(6):
            blocks[bslot, 0, i] = 1e300
            blocks[bslot, 1, i] = -1e300
            blocks[bslot, 2, i] = 1e300
            blocks[bslot, 3, i] = -1e300
            counts[1, i] -= spikes[bslot, i]
            spikes[bslot, i] = 0
    for i in range(6):
        v = 0.0
        for j in range(6):
            v += J[i, j] * vel[j]
        fr = lim[L_VISC] * v + lim[L_COUL] * math.tanh(v / 1e-2)   # 10 mm/s: no flips on a leg at rest
        pm = (forces[i] + fr) / area
        model_out[i] = pm
        p = press[i]
        # disagreement
        resid[i] += lim[L_LP] * ((p - pm) - resid[i])
        if disagree_on and k > 4 * int(lim[L_PERSIST_N]) and abs(resid[i]) > lim[L_TOL] + lim[L_TOLF] * abs(pm):
            counts[0, i] += 1
            if counts[0, i] >= lim[L_PERSIST_N] and hit == 0:
                hit = _DISAGREE * 256 + i
        else:
            counts[0, i] = 0
        # block extremes of the reading and of the model
        if p < blocks[bslot, 0, i]:
            blocks[bslot, 0, i] = p
        if p > blocks[bslot, 1, i]:
            blocks[bslot, 1, i] = p
        if pm < blocks[bslot, 2, i]:
            blocks[bslot, 2, i] = pm
        if pm > blocks[bslot, 3, i]:
            blocks[bslot, 3, i] = pm
        # spikes: the second difference
        if even and abs(p - 2.0 * st[3, i] + st[4, i]) > lim[L_SPIKE]:
            spikes[bslot, i] += 1
            counts[1, i] += 1
            if counts[1, i] >= lim[L_SPIKE_N] and hit == 0:
                hit = _SPIKE * 256 + i
        st[4, i] = st[3, i]
        st[3, i] = p
    # flat: over the full window of blocks
    if hit == 0 and disagree_on and k >= N_BLOCKS * int(lim[L_BLOCK_N]):
        for i in range(6):
            lo, hi, mlo, mhi = 1e300, -1e300, 1e300, -1e300
            for b in range(N_BLOCKS):
                lo = min(lo, blocks[b, 0, i])
                hi = max(hi, blocks[b, 1, i])
                mlo = min(mlo, blocks[b, 2, i])
                mhi = max(mhi, blocks[b, 3, i])
            swing = mhi - mlo
            # the reading's range also under the fraction of the threshold swing itself: a transient of
            # the model (its filter after a late frame) must not make a live reading look flat
            if swing > lim[L_FLAT_SWING] and hi - lo < lim[L_FLAT_FRAC] * min(swing, lim[L_FLAT_SWING]):
                hit = _FLAT * 256 + i
                break
    return hit


class PressureCheck:
    """The check's limits and state for one executive (see the module docstring)."""

    def __init__(self, config: Any, period_s: float) -> None:
        pc, h = config.safety.pressure_model, config.hydraulics
        self.cfg = pc
        self.enabled = pc.enabled
        self.period_s = period_s
        block_n = max(1, int(round(pc.window_s / N_BLOCKS / period_s)))
        self.lim = np.zeros(N_LIM)
        self.lim[L_DT] = period_s
        self.lim[L_WF] = 2.0 * math.pi * pc.filter_hz
        self.lim[L_TOL], self.lim[L_TOLF] = pc.tolerance_pa, pc.tolerance_fraction
        self.lim[L_PERSIST_N] = max(1, int(math.ceil(pc.persist_s / period_s)))
        self.lim[L_FLAT_SWING], self.lim[L_FLAT_FRAC] = pc.flat_model_swing_pa, pc.flat_fraction
        self.lim[L_SPIKE], self.lim[L_SPIKE_N] = pc.spike_pa, pc.spike_count
        self.lim[L_BLOCK_N] = block_n
        self.lim[L_AREA], self.lim[L_VISC], self.lim[L_COUL] = h.piston_area_m2, h.viscous_friction_ns_per_m, \
            h.coulomb_friction_n
        self.lim[L_LP] = 1.0 - math.exp(-2.0 * math.pi * pc.filter_hz * period_s)
        self.params = mk.dynamics_params(config)
        self.st = np.zeros((5, 6))
        self.filt = np.zeros((2, 6))
        self.resid = np.zeros(6)
        self.counts = np.zeros((2, 6), dtype=np.int64)
        self.blocks = np.zeros((N_BLOCKS, 4, 6))
        self.spikes = np.zeros((N_BLOCKS, 6), dtype=np.int64)
        self.work = np.zeros(6 + mk.WORK_SIZE)
        self.model_pa = np.zeros(6)
        self.tms = np.zeros(2)
        self.k = 0
        self.window_s = N_BLOCKS * block_n * period_s

    def reset(self) -> None:
        self.k = 0
        self.resid[:] = 0.0
        self.counts[:] = 0
        self.spikes[:] = 0

    def warm_up(self, A: np.ndarray, B: np.ndarray, pose: np.ndarray) -> None:
        pressure_check(self.params, A, B, pose, np.zeros(6), 0.0, self.tms.copy(), self.lim, self.st.copy(), self.filt.copy(),
                       self.resid.copy(), self.counts.copy(), self.blocks.copy(), self.spikes.copy(), 0, True,
                       self.work.copy(), self.model_pa.copy())

    def check(self, A: np.ndarray, B: np.ndarray, pose: np.ndarray, press: np.ndarray, t_s: float,
              disagree_on: bool) -> int:
        r = pressure_check(self.params, A, B, pose, press, t_s, self.tms, self.lim, self.st, self.filt, self.resid, self.counts,
                           self.blocks, self.spikes, self.k, disagree_on, self.work, self.model_pa)
        self.k += 1
        return r

    def describe(self, r: int, press: np.ndarray) -> tuple[Fault, str]:
        code, leg = divmod(int(r), 256)
        pc = self.cfg
        p, pm = float(press[leg]) / 1e5, float(self.model_pa[leg]) / 1e5
        if code == _DISAGREE:
            msg = (f"leg {leg} load pressure reads {p:.1f} bar, the 13-body model needs {pm:.1f} bar at the measured "
                   f"motion: off by {self.resid[leg] / 1e5:+.1f} bar for {pc.persist_s:g} s "
                   f"(safety.pressure_model.tolerance_pa, tolerance_fraction, persist_s)")
        elif code == _FLAT:
            msg = (f"leg {leg} load pressure reading stayed flat at {p:.1f} bar over {self.window_s:g} s while the "
                   f"model's value moved more than {pc.flat_model_swing_pa / 1e5:g} bar "
                   f"(safety.pressure_model.flat_model_swing_pa, flat_fraction): a stuck transducer")
        else:
            msg = (f"leg {leg} load pressure reading spiked {pc.spike_count} times within {self.window_s:g} s "
                   f"(second difference above safety.pressure_model.spike_pa = {pc.spike_pa / 1e5:g} bar): no "
                   "pressure the oil can make")
        return Fault.SENSOR_PRESSURE, msg
