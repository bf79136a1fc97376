"""Kinematics: IK→FK round trips (hypothesis, ≥ 10 000 poses), Jacobian vs finite differences,
FK's explicit failures, input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rtctl import config
from rtctl.model import ModelInputError, Platform
from rtctl.model.workspace import dof_extents, pull_into_stroke

from model_poses import POSE_BOX, perturbed, random_poses

PLATFORM = Platform(config.load())


def _into_workspace(p: Platform, pose: np.ndarray) -> np.ndarray:
    """Pull a pose towards 0 until every leg is inside the stroke (keeps poses near the edges)."""
    return pull_into_stroke(p, pose)


def _pose_strategy(box=POSE_BOX):
    return st.tuples(*[st.floats(-float(b), float(b), allow_nan=False) for b in box]).map(np.array)


# The whole workspace: the largest single-DOF excursions (≈ 0.79 / 0.67 / 0.43 m, 42° / 58° / 72°).
WORKSPACE_BOX = np.abs(dof_extents(PLATFORM)).max(axis=1)


# Each hypothesis example is checked in ten sign patterns of its DOFs (the first the pose itself):
# 1 000 examples give the 10 000 poses, at a tenth of hypothesis's per-example overhead (~1 ms).
SIGN_PATTERNS = np.array([
    [1, 1, 1, 1, 1, 1], [-1, -1, -1, -1, -1, -1], [1, -1, 1, -1, 1, -1], [-1, 1, -1, 1, -1, 1],
    [1, 1, -1, -1, 1, 1], [-1, -1, 1, 1, -1, -1], [1, -1, -1, 1, 1, -1], [-1, 1, 1, -1, -1, 1],
    [1, 1, 1, -1, -1, -1], [-1, -1, -1, 1, 1, 1],
], dtype=float)


@settings(max_examples=1_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_pose_strategy(WORKSPACE_BOX))
def test_ik_fk_round_trip_cold(raw) -> None:
    """Cold start from pose 0 anywhere in the workspace (poses outside are pulled in to the stroke
    boundary), 10 000 poses in all. Far from pose 0 the same six lengths can belong to another
    assembly of the platform, and Newton may find that one: it must then be a true solution, and
    it may only happen outside the central region of ±0.3 m / ±20° / ±25°."""
    for signs in SIGN_PATTERNS:
        pose = _into_workspace(PLATFORM, signs * raw)
        lengths = PLATFORM.inverse_kinematics(pose)
        result = PLATFORM.forward_kinematics(lengths)
        assert result.converged, (pose, result.message)
        assert result.residual_m <= 1e-10
        assert np.max(np.abs(PLATFORM.inverse_kinematics(result.pose) - lengths)) <= 1e-10
        if np.all(np.abs(pose) <= POSE_BOX):
            assert result.iterations <= 8, (pose, result)
            assert np.max(np.abs(result.pose - pose)) <= 1e-8, (pose, result)


@settings(max_examples=200, deadline=None)
@given(_pose_strategy(), st.tuples(*[st.floats(-1, 1)] * 6).map(np.array))
def test_fk_warm_start_converges_in_two_iterations(raw, direction) -> None:
    """Warm start from the pose one 1 ms step of a 1 Hz, 0.1 m / 5° sine earlier (at most
    2π·0.1 m/s · 1 ms ≈ 0.63 mm and 0.03°), in the operating region (±0.3 m, ±20°, ±25° yaw,
    pulled in to the stroke): the same pose in ≤ 2 Newton iterations (quadratic convergence of
    the exact Euler-angle Newton step). At the far edge of the workspace (pitch ≈ 57°), where J is
    poorly conditioned, a third iteration can be needed."""
    step = direction * np.array([6.3e-4] * 3 + [math.radians(5) * 2 * math.pi * 1e-3] * 3)
    for signs in SIGN_PATTERNS:
        pose = _into_workspace(PLATFORM, signs * raw)
        result = PLATFORM.forward_kinematics(PLATFORM.inverse_kinematics(pose), guess=pose - step)
        assert result.converged and result.iterations <= 2, (pose, result)
        assert np.max(np.abs(result.pose - pose)) <= 1e-9, (pose, result)


def test_round_trip_vectorised_sample() -> None:
    """A second, seeded sample over the whole box (independent of hypothesis's choices)."""
    for pose in random_poses(PLATFORM, 2000, seed=11):
        result = PLATFORM.forward_kinematics(PLATFORM.inverse_kinematics(pose))
        assert result.converged
        np.testing.assert_allclose(result.pose, pose, atol=1e-8)


def test_jacobian_matches_finite_differences_of_ik() -> None:
    eps = 1e-6
    for pose in random_poses(PLATFORM, 40, seed=5):
        J = PLATFORM.jacobian(pose)
        for k in range(6):
            plus, minus = perturbed(pose, k, eps)
            fd = (PLATFORM.inverse_kinematics(plus) - PLATFORM.inverse_kinematics(minus)) / (2 * eps)
            np.testing.assert_allclose(J[:, k], fd, atol=1e-8)


def test_neutral_pose_has_every_leg_at_neutral_length() -> None:
    np.testing.assert_allclose(PLATFORM.inverse_kinematics(np.zeros(6)), 1.830, atol=1e-12)
    A, B = PLATFORM.joints()
    assert A.shape == B.shape == (3, 6)
    np.testing.assert_allclose(np.hypot(A[0], A[1]), 0.56)
    np.testing.assert_allclose(np.hypot(B[0], B[1]), 1.2)


# --- FK failures are explicit -------------------------------------------------------------------

def test_fk_rejects_nonfinite_lengths_naming_the_leg() -> None:
    lengths = np.full(6, 1.83)
    lengths[4] = math.nan
    result = PLATFORM.forward_kinematics(lengths)
    assert not result.converged and result.status == "nonfinite_input"
    assert "lengths[4]" in result.message
    assert result.iterations == 0


def test_fk_rejects_nonfinite_guess() -> None:
    guess = np.zeros(6)
    guess[5] = math.inf
    result = PLATFORM.forward_kinematics(np.full(6, 1.83), guess=guess)
    assert result.status == "nonfinite_input" and "guess[5] (yaw)" in result.message


def test_fk_checks_the_stroke_before_iterating() -> None:
    lengths = np.full(6, 1.83)
    lengths[2] = 1.83 + 0.371
    result = PLATFORM.forward_kinematics(lengths)
    assert result.status == "out_of_stroke" and result.iterations == 0
    assert "lengths[2]" in result.message and "[1.46, 2.2] m" in result.message


def test_fk_reports_a_near_singular_jacobian() -> None:
    p = Platform(config.load_dict({"fk": {"max_condition_number": 10.0}}))  # neutral: cond₁ ≈ 17
    result = p.forward_kinematics(p.inverse_kinematics(np.array([0.01, 0, 0, 0, 0, 0])))
    assert result.status == "singular" and not result.converged
    assert "fk.max_condition_number" in result.message


def test_fk_iteration_cap() -> None:
    p = Platform(config.load_dict({"fk": {"max_iterations": 1}}))
    result = p.forward_kinematics(p.inverse_kinematics(np.array([0.2, -0.1, 0.1, 0.1, 0.1, 0.2])))
    assert result.status == "max_iterations" and result.iterations == 1
    assert result.residual_m > 1e-10
    np.testing.assert_array_equal(result.pose, np.zeros(6))  # the guess, not a half-way pose


@settings(max_examples=300, deadline=None)
@given(st.tuples(*[st.floats(1.46, 2.2)] * 6).map(np.array))
def test_fk_never_reports_success_with_a_bad_pose(lengths) -> None:
    """Arbitrary length sets inside the stroke: either a true solution or an explicit failure."""
    result = PLATFORM.forward_kinematics(lengths)
    if result.converged:
        assert np.all(np.isfinite(result.pose))
        np.testing.assert_allclose(PLATFORM.inverse_kinematics(result.pose), lengths, atol=1e-10)
    else:
        assert result.status in ("singular", "max_iterations", "diverged"), result


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda p: p.inverse_kinematics([0, 0, 0, math.nan, 0, 0]), "pose[3] (roll) is nan"),
        (lambda p: p.jacobian([0, 0, 0]), "pose: expected 6 values"),
        (lambda p: p.forward_kinematics([1.83] * 5), "lengths: expected 6 leg lengths"),
        (lambda p: p.inverse_dynamics(np.zeros(6), [0, 0, 0, 0, math.inf, 0], np.zeros(6)), "velocity[4] (wy)"),
        (lambda p: p.inverse_dynamics(np.zeros(6), np.zeros(6), np.zeros(7)), "acceleration: expected 6"),
        (lambda p: p.gravity_forces("level"), "pose: expected numbers"),
        (lambda p: p.forward_kinematics([1.83] * 6, guess=[0] * 5), "guess: expected 6 values"),
    ],
)
def test_bad_model_input_names_the_argument(call, words) -> None:
    with pytest.raises(ModelInputError) as info:
        call(PLATFORM)
    assert words in str(info.value)


def test_pull_into_stroke_lands_on_the_stroke_boundary() -> None:
    pose = np.array([0.5, 0.3, 0.3, 0.3, 0.2, 0.4])
    assert not PLATFORM.in_stroke(pose)
    pulled = pull_into_stroke(PLATFORM, pose)
    lengths = PLATFORM.inverse_kinematics(pulled)
    assert PLATFORM.in_stroke(pulled)
    # one leg sits at a stroke end (within the bisection's resolution)
    assert min(np.min(np.abs(lengths - 1.46)), np.min(np.abs(lengths - 2.2))) < 1e-9
    inside = np.array([0.01, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(pull_into_stroke(PLATFORM, inside), inside)


def test_workspace_is_mirror_symmetric_where_the_layout_is() -> None:
    """The Table 1 layout is symmetric under the mirror y → −y, which flips sway, roll and yaw;
    the 3-fold layout is not symmetric in surge or pitch."""
    ext = dof_extents(PLATFORM)
    for axis in (1, 3, 5):
        assert ext[axis, 0] == pytest.approx(-ext[axis, 1], abs=1e-8)
    assert abs(ext[0, 0] + ext[0, 1]) > 0.05
    with pytest.raises(ValueError, match="outside the stroke"):
        dof_extents(PLATFORM, base=[0, 0, 1.0, 0, 0, 0])
