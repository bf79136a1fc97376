"""Joint layout of the Gough–Stewart platform from Table 1 of the paper.

Frames (shared/notes/paper-notes.md): base frame {L} and body frame {B} coincide at pose 0, the
neutral pose with every leg at the neutral length l0. The origin is the centre of the upper joint
plane in that pose; the base joints lie at z = -h0.

Layout: upper pairs centred at azimuth 0°, 120°, 240°, lower pairs at 60°, 180°, 300°; each joint
half a pair angle from its pair's centre (pair angle 2·asin(d / 2R)); each leg joins an upper
joint to the nearer joint of the neighbouring lower pair. Leg i's upper joint sits at azimuth
120°·(i // 2) ∓ half the upper pair angle (− for even i).

Pure numpy, no I/O.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["table1_joints", "neutral_height_m"]


def _azimuths(radius_m: float, spacing_m: float) -> float:
    """Half the pair angle in rad: each joint sits this far from its pair's centre."""
    return math.asin(spacing_m / (2.0 * radius_m))


def neutral_height_m(upper_radius_m: float, lower_radius_m: float, upper_spacing_m: float,
                     lower_spacing_m: float, neutral_leg_length_m: float) -> float:
    """Height h0 of the upper joint plane above the base joint plane at pose 0, in m.

    Raises ValueError when the legs cannot reach (horizontal offset ≥ neutral length).
    """
    a, b = _joint_xy(upper_radius_m, lower_radius_m, upper_spacing_m, lower_spacing_m)
    horizontal_sq = float(np.sum((a[:, 0] - b[:, 0]) ** 2))
    if horizontal_sq >= neutral_leg_length_m**2:
        raise ValueError(
            f"neutral leg length {neutral_leg_length_m} m is shorter than the horizontal joint "
            f"offset {math.sqrt(horizontal_sq):.4f} m"
        )
    return math.sqrt(neutral_leg_length_m**2 - horizontal_sq)


def _joint_xy(upper_radius_m: float, lower_radius_m: float, upper_spacing_m: float,
              lower_spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal joint coordinates, (3, 6) each with z = 0."""
    if not (0 < upper_spacing_m < 2 * upper_radius_m and 0 < lower_spacing_m < 2 * lower_radius_m):
        raise ValueError("a joint spacing must be positive and shorter than the joint circle's diameter")
    hu = _azimuths(upper_radius_m, upper_spacing_m)
    hd = _azimuths(lower_radius_m, lower_spacing_m)
    a = np.zeros((3, 6))
    b = np.zeros((3, 6))
    for i in range(6):
        pair = i // 2
        sign = -1.0 if i % 2 == 0 else 1.0
        az_u = math.radians(120.0 * pair) + sign * hu
        # even legs lean to the lower pair at -60°, odd legs to the one at +60°
        az_d = math.radians(120.0 * pair + sign * 60.0) - sign * hd
        a[:, i] = (upper_radius_m * math.cos(az_u), upper_radius_m * math.sin(az_u), 0.0)
        b[:, i] = (lower_radius_m * math.cos(az_d), lower_radius_m * math.sin(az_d), 0.0)
    return a, b


def table1_joints(upper_radius_m: float, lower_radius_m: float, upper_spacing_m: float,
                  lower_spacing_m: float, neutral_leg_length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint coordinates from Table 1's parameters.

    Returns (A, B), each (3, 6) in m: A the upper joints in the body frame (z = 0), B the lower
    joints in the base frame (z = -h0).
    """
    a, b = _joint_xy(upper_radius_m, lower_radius_m, upper_spacing_m, lower_spacing_m)
    b[2, :] = -neutral_height_m(upper_radius_m, lower_radius_m, upper_spacing_m, lower_spacing_m,
                                neutral_leg_length_m)
    return a, b
