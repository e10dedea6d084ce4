"""Trial metrics (DESIGN section 5, paper eqs. 10-14), pinned with hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from wiggle.study.metrics import (
    TRIAXIAL_MAX_ERROR_RAD,
    orientation_accuracy,
    orientation_error,
    size_accuracy,
    size_error,
)
from wiggle.study.references import plane_frame

CIGAR = np.array([0.46, 0.08, 0.08])
OVAL = np.array([0.46, 0.23, 0.08])
CIRCLE = np.array([0.46, 0.46, 0.08])
SPHERE = np.array([0.2, 0.2, 0.2])


def rot(axis: str | np.ndarray, deg: float) -> np.ndarray:
    """Rotation matrix by ``deg`` about a named base axis or a vector."""
    v = (
        {"x": [1.0, 0, 0], "y": [0, 1.0, 0], "z": [0, 0, 1.0]}[axis]
        if isinstance(axis, str)
        else axis
    )
    v = np.asarray(v, dtype=float)
    return Rotation.from_rotvec(np.radians(deg) * v / np.linalg.norm(v)).as_matrix()


def err_deg(ref_axes, ref_frame, com_axes, com_frame, **kw) -> float:
    return float(np.degrees(orientation_error(ref_axes, ref_frame, com_axes, com_frame, **kw)))


# --- size, eqs. 10-11 ----------------------------------------------------------------------


def test_exact_match_scores_perfectly():
    f = plane_frame("vertical", 45.0)
    assert size_error(OVAL, OVAL) == 0.0
    assert size_accuracy(OVAL, OVAL) == 100.0
    for mode in ("symmetric", "paper"):
        alpha = orientation_error(OVAL, f, OVAL, f, mode=mode)
        assert alpha == pytest.approx(0.0, abs=1e-12)
        assert orientation_accuracy(alpha) == pytest.approx(100.0)


def test_size_pairs_axes_by_rank():
    # By hand: ranked com = [0.40, 0.10, 0.08] against [0.46, 0.08, 0.08]:
    # |diff| = 0.06, 0.02, 0 -> s = 0.08/3; relative 0.06/0.46, 0.25, 0.
    com = np.array([0.08, 0.40, 0.10])
    assert size_error(CIGAR, com) == pytest.approx(0.08 / 3)
    assert size_accuracy(CIGAR, com) == pytest.approx(100 - (0.06 / 0.46 + 0.25) / 3 * 100)
    assert size_error(CIGAR[::-1], com[::-1]) == pytest.approx(0.08 / 3)


def test_size_accuracy_floors_at_zero():
    # Raw eq. 11 would give 100 - (2 + 2.75 + 2.75)/3 * 100 = -150 %.
    assert size_accuracy(CIGAR, [1.38, 0.30, 0.30]) == 0.0
    assert size_accuracy(CIGAR, CIGAR * 1.5) == pytest.approx(50.0)


def test_size_metrics_vectorise_and_validate():
    ref = np.array([CIGAR, OVAL, CIRCLE])
    com = ref * np.array([[1.1], [0.9], [1.0]])
    np.testing.assert_allclose(size_accuracy(ref, com), [90.0, 90.0, 100.0])
    np.testing.assert_allclose(size_error(ref, com), np.mean(np.abs(ref - com), axis=1))
    with pytest.raises(ValueError, match="positive"):
        size_accuracy([0.4, 0.0, 0.1], CIGAR)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        size_error([0.4, 0.1], CIGAR)


# --- orientation, eqs. 12-14 ---------------------------------------------------------------


def test_cigar_turned_about_its_long_axis_scores_zero():
    ref = plane_frame("horizontal", 45.0)
    long_axis = ref[:, 0]
    for deg in (10.0, 37.0, 90.0, 170.0):
        com = rot(long_axis, deg) @ ref
        assert err_deg(CIGAR, ref, CIGAR, com) == pytest.approx(0.0, abs=1e-9)
    # The paper's eqs. 12-13 do count that turn (folded): 37 -> 37, 170 -> 10.
    assert err_deg(CIGAR, ref, CIGAR, rot(long_axis, 37.0) @ ref, mode="paper") == pytest.approx(
        37.0
    )
    assert err_deg(CIGAR, ref, CIGAR, rot(long_axis, 170.0) @ ref, mode="paper") == pytest.approx(
        10.0
    )


def test_cigar_long_axis_tilted_30_scores_30():
    ref = np.eye(3)
    com = rot("y", 30.0)  # long axis x tilted toward -z
    assert err_deg(CIGAR, ref, CIGAR, com) == pytest.approx(30.0)
    # ...whatever the commanded ellipsoid's own shape and spin about its long axis.
    assert err_deg(CIGAR, ref, OVAL, com @ rot("x", 50.0)) == pytest.approx(30.0)
    # and 150 degrees is the line at 30 degrees.
    assert err_deg(CIGAR, ref, CIGAR, rot("z", 150.0)) == pytest.approx(30.0)


def test_oval_turned_45_in_its_plane_scores_45():
    for plane in ("horizontal", "vertical"):
        ref, com = plane_frame(plane, 90.0), plane_frame(plane, 135.0)
        assert err_deg(OVAL, ref, OVAL, com) == pytest.approx(45.0)
        assert err_deg(OVAL, ref, OVAL, com, mode="paper") == pytest.approx(45.0)
    # 135 degrees away in the plane is 45 the other way (Rz(pi) symmetry).
    assert err_deg(
        OVAL, plane_frame("horizontal", 0.0), OVAL, plane_frame("horizontal", 135.0)
    ) == (pytest.approx(45.0))


def test_circle_counts_only_its_normal():
    ref = plane_frame("vertical", 0.0)  # normal along x
    assert err_deg(CIRCLE, ref, CIRCLE, rot("x", 70.0) @ ref) == pytest.approx(0.0, abs=1e-9)
    assert err_deg(CIRCLE, ref, CIRCLE, rot("z", 20.0) @ ref) == pytest.approx(20.0)
    assert err_deg(CIRCLE, ref, CIRCLE, rot("z", 160.0) @ ref) == pytest.approx(20.0)


def test_sphere_scores_zero():
    assert err_deg(SPHERE, np.eye(3), OVAL, rot([1, 2, 3], 77.0)) == 0.0


def test_sign_flips_and_reflections_do_not_matter():
    ref = rot([0.3, -1.0, 0.5], 40.0)
    tilted = ref @ rot("z", 20.0)
    for shape in (CIGAR, OVAL, CIRCLE):
        for flips in ([-1, 1, 1], [1, -1, 1], [1, 1, -1], [-1, -1, 1], [-1, -1, -1]):
            com = tilted * np.array(flips, dtype=float)  # negate columns; det may be -1
            assert err_deg(shape, ref, shape, com) == pytest.approx(
                20.0 if shape is not CIRCLE else 0.0
            )
    # a fully reflected frame (det -1) of an exact match
    assert err_deg(OVAL, ref, OVAL, -ref) == pytest.approx(0.0, abs=1e-9)
    assert err_deg(OVAL, ref, OVAL, -ref, mode="paper") == pytest.approx(0.0, abs=1e-9)


def test_axes_in_any_order_pair_by_rank():
    ref = plane_frame("horizontal", 30.0)
    perm = [2, 0, 1]
    com_axes, com_frame = OVAL[perm], ref[:, perm]  # same ellipsoid, listed short axis first
    assert err_deg(OVAL, ref, com_axes, com_frame) == pytest.approx(0.0, abs=1e-9)
    assert err_deg(OVAL, ref, com_axes, com_frame, mode="paper") == pytest.approx(0.0, abs=1e-9)


def test_triaxial_d2_elements_score_zero():
    ref = rot([1.0, 2.0, -0.5], 63.0)
    for g in (np.eye(3), rot("x", 180.0), rot("y", 180.0), rot("z", 180.0)):
        assert err_deg(OVAL, ref, OVAL, ref @ g) == pytest.approx(0.0, abs=1e-7)


def test_triaxial_worst_case_is_a_cyclic_permutation_at_120():
    # Columns (y, z, x): 120 degrees about (1, 1, 1); no D2 element does better.
    cyclic = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert err_deg(OVAL, np.eye(3), OVAL, cyclic) == pytest.approx(120.0)
    assert math.degrees(TRIAXIAL_MAX_ERROR_RAD) == pytest.approx(120.0)
    # A swap of the two long axes (90 degrees about z, with Rx(pi) etc. no better) scores 90.
    assert err_deg(OVAL, np.eye(3), OVAL, rot("z", 90.0)) == pytest.approx(90.0)
    # The paper's fold maps the 120-degree turn to 60.
    assert err_deg(OVAL, np.eye(3), OVAL, cyclic, mode="paper") == pytest.approx(60.0)


def test_equal_axes_tolerance():
    near_cigar = np.array([0.46, 0.082, 0.08])  # short axes 2.4 % apart
    com = rot("x", 40.0)  # turned about the long axis
    assert err_deg(near_cigar, np.eye(3), near_cigar, com) == pytest.approx(0.0, abs=1e-9)
    assert err_deg(near_cigar, np.eye(3), near_cigar, com, rel_tol=0.01) == pytest.approx(40.0)
    assert err_deg(near_cigar, np.eye(3), near_cigar, com, rel_tol=0.0) == pytest.approx(40.0)


def test_orientation_accuracy_eq14_floors_at_zero():
    assert orientation_accuracy(0.0) == 100.0
    assert orientation_accuracy(math.pi / 4) == pytest.approx(50.0)
    assert orientation_accuracy(math.pi / 2) == pytest.approx(0.0, abs=1e-12)
    assert orientation_accuracy(TRIAXIAL_MAX_ERROR_RAD) == 0.0
    np.testing.assert_allclose(orientation_accuracy(np.radians([0.0, 9.0, 100.0])), [100, 90, 0])


def test_orientation_validates_input():
    with pytest.raises(ValueError, match="mode"):
        orientation_error(OVAL, np.eye(3), OVAL, np.eye(3), mode="quaternion")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="orthonormal"):
        orientation_error(OVAL, np.eye(3) * 2, OVAL, np.eye(3))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        orientation_error(OVAL, np.eye(3), OVAL, [0.0, 0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="rel_tol"):
        orientation_error(OVAL, np.eye(3), OVAL, np.eye(3), rel_tol=-0.1)


def test_orientation_vectorises_and_broadcasts():
    rng = np.random.default_rng(3)
    n = 50
    ref_axes = np.array([CIGAR, OVAL, CIRCLE, SPHERE, [0.3, 0.2, 0.1]])[rng.integers(0, 5, n)]
    com_axes = rng.uniform(0.05, 0.5, (n, 3))
    ref_frames = Rotation.random(n, random_state=1).as_matrix()
    com_frames = Rotation.random(n, random_state=2).as_matrix()
    for mode in ("symmetric", "paper"):
        batch = orientation_error(ref_axes, ref_frames, com_axes, com_frames, mode=mode)
        loop = [
            orientation_error(ref_axes[i], ref_frames[i], com_axes[i], com_frames[i], mode=mode)
            for i in range(n)
        ]
        assert batch.shape == (n,)
        np.testing.assert_allclose(batch, loop, atol=1e-12)
    # one reference against many commanded ellipsoids, and a (2, 25) batch
    one = orientation_error(OVAL, np.eye(3), com_axes, com_frames)
    each = [orientation_error(OVAL, np.eye(3), com_axes[i], com_frames[i]) for i in range(n)]
    np.testing.assert_allclose(one, each, atol=1e-12)
    grid = orientation_error(
        ref_axes.reshape(2, 25, 3),
        ref_frames.reshape(2, 25, 3, 3),
        com_axes.reshape(2, 25, 3),
        com_frames.reshape(2, 25, 3, 3),
    )
    assert grid.shape == (2, 25)


# --- properties ----------------------------------------------------------------------------

quaternions = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(4)]).filter(
    lambda q: np.linalg.norm(q) > 0.1
)
directions = st.tuples(*[st.floats(-1.0, 1.0) for _ in range(3)]).filter(
    lambda v: np.linalg.norm(v) > 0.1
)
ratios = st.floats(1.1, 5.0)  # well beyond the 5 % equal-axes tolerance


def frame(q) -> np.ndarray:
    return Rotation.from_quat(np.asarray(q) / np.linalg.norm(q)).as_matrix()


@st.composite
def shapes(draw, kind: str) -> np.ndarray:
    short = draw(st.floats(0.02, 0.2))
    r1, r2 = draw(ratios), draw(ratios)
    if kind == "cigar":
        return np.array([short * r1, short, short])
    if kind == "circle":
        return np.array([short * r1, short * r1, short])
    return np.array([short * r1 * r2, short * r2, short])


@settings(max_examples=200, deadline=None)
@given(kind=st.sampled_from(["cigar", "circle"]), axes=st.data(), q1=quaternions, q2=quaternions)
def test_symmetric_error_of_cigars_and_circles_is_within_90(kind, axes, q1, q2):
    a = axes.draw(shapes(kind))
    alpha = orientation_error(a, frame(q1), a, frame(q2))
    assert 0.0 <= alpha <= math.pi / 2 + 1e-12


@settings(max_examples=300, deadline=None)
@given(axes=shapes("triaxial"), q1=quaternions, q2=quaternions)
def test_symmetric_triaxial_error_is_the_d2_minimum_within_120(axes, q1, q2):
    r1, r2 = frame(q1), frame(q2)
    alpha = orientation_error(axes, r1, axes, r2)
    assert 0.0 <= alpha <= TRIAXIAL_MAX_ERROR_RAD + 1e-12
    d2 = [np.eye(3), rot("x", 180.0), rot("y", 180.0), rot("z", 180.0)]
    brute = min(Rotation.from_matrix(r1.T @ r2 @ g).magnitude() for g in d2)
    assert alpha == pytest.approx(brute, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(
    kind=st.sampled_from(["cigar", "circle", "triaxial"]),
    axes=st.data(),
    q1=quaternions,
    q2=quaternions,
    q3=quaternions,
)
def test_symmetric_error_is_symmetric_and_invariant_to_a_common_rotation(kind, axes, q1, q2, q3):
    a = axes.draw(shapes(kind))
    r1, r2, common = frame(q1), frame(q2), frame(q3)
    alpha = orientation_error(a, r1, a, r2)
    assert orientation_error(a, r2, a, r1) == pytest.approx(alpha, abs=1e-9)
    assert orientation_error(a, common @ r1, a, common @ r2) == pytest.approx(alpha, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(axes=shapes("triaxial"), q1=quaternions, direction=directions, deg=st.floats(0.0, 89.0))
def test_paper_and_symmetric_agree_for_distinct_axes_and_small_errors(axes, q1, direction, deg):
    ref = frame(q1)
    com = ref @ rot(np.asarray(direction), deg)
    sym = err_deg(axes, ref, axes, com)
    paper = err_deg(axes, ref, axes, com, mode="paper")
    assert sym == pytest.approx(deg, abs=1e-6)
    assert paper == pytest.approx(deg, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(q1=quaternions, q2=quaternions)
def test_paper_mode_is_eqs_12_13_as_printed(q1, q2):
    r1, r2 = frame(q1), frame(q2)
    qr, qc = Rotation.from_matrix(r1).as_quat(), Rotation.from_matrix(r2).as_quat()
    phi = math.acos(min(abs(float(qr @ qc)), 1.0))  # eq. 12
    alpha = math.pi - 2 * phi if 2 * phi > math.pi / 2 else 2 * phi  # eq. 13
    assert orientation_error(OVAL, r1, OVAL, r2, mode="paper") == pytest.approx(alpha, abs=1e-6)
