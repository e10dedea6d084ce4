"""Trial metrics: how well a commanded ellipsoid matches its reference (DESIGN section 5).

Pure functions on arrays; every argument may carry leading (batch) dimensions, which
broadcast. Ellipsoids are given as compliance semi-axes ``(..., 3)`` in metres and principal
frames ``(..., 3, 3)`` whose columns are the axes' directions in the order of the axes. Axes
need not be sorted and frames may be reflections (det -1) or carry eigenvector sign flips:
every function pairs the axes by rank (long axis with long axis) itself.

Equation numbers are the paper's (Schol et al., ICAR 2021, section III-C):

- (10) size error ``s = (1/3) sum_i |c_ref,i - c_com,i|`` in m;
- (11) size accuracy ``s_acc = 100 - (1/3) sum_i |c_ref,i - c_com,i| / c_ref,i * 100`` in %;
- (12)-(13) orientation error ``alpha`` in rad;
- (14) orientation accuracy ``alpha_acc = 100 - alpha (2/pi) 100`` in %.

Both accuracies are floored at 0 % (the paper presents them as 0-100 % scores; a commanded
axis three times the reference's would otherwise score -100 %).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

#: Default relative tolerance within which two reference axes count as equal (see
#: :func:`orientation_error`).
EQUAL_AXES_RTOL = 0.05

#: Largest symmetric orientation error of a triaxial reference: 120 degrees, a rotation by
#: 2 pi / 3 about a diagonal, which permutes the axes cyclically (see :func:`orientation_error`).
TRIAXIAL_MAX_ERROR_RAD = 2.0 * math.pi / 3.0

_ORTHO_TOL = 1e-6


def _ranked_axes(axes: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(axes, dtype=float)
    if a.ndim < 1 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return -np.sort(-a, axis=-1)


def size_error(ref_axes: np.ndarray, com_axes: np.ndarray) -> np.ndarray:
    """Absolute average size error, eq. (10).

    .. math:: s = \\frac{1}{3} \\sum_{i=1}^{3} |c_{ref,i} - c_{com,i}|   \\qquad (10)

    Parameters
    ----------
    ref_axes : (..., 3) reference semi-axes in m, any order.
    com_axes : (..., 3) commanded semi-axes in m, any order.

    Returns
    -------
    (...) size error in m; the axes are paired by rank (each sorted descending first).
    A 0-d result is a numpy scalar.
    """
    r = _ranked_axes(ref_axes, "ref_axes")
    c = _ranked_axes(com_axes, "com_axes")
    return np.mean(np.abs(r - c), axis=-1)[()]


def size_accuracy(ref_axes: np.ndarray, com_axes: np.ndarray) -> np.ndarray:
    """Relative average size accuracy, eq. (11), floored at 0.

    .. math:: s_{acc} = \\max\\Big(0,\\; 100 - \\frac{1}{3} \\sum_{i=1}^{3}
              \\frac{|c_{ref,i} - c_{com,i}|}{c_{ref,i}} \\cdot 100\\Big)   \\qquad (11)

    Parameters
    ----------
    ref_axes : (..., 3) reference semi-axes in m, positive, any order.
    com_axes : (..., 3) commanded semi-axes in m, any order.

    Returns
    -------
    (...) accuracy in %, in [0, 100]; axes paired by rank.

    Raises
    ------
    ValueError
        if a reference axis is not positive.
    """
    r = _ranked_axes(ref_axes, "ref_axes")
    c = _ranked_axes(com_axes, "com_axes")
    if np.any(r <= 0):
        raise ValueError("ref_axes must be positive")
    acc = 100.0 - np.mean(np.abs(r - c) / r, axis=-1) * 100.0
    return np.maximum(acc, 0.0)[()]


def _ranked_frame(axes: np.ndarray, frame: np.ndarray, name: str) -> np.ndarray:
    """The frame's columns in descending order of ``axes``, made a proper rotation."""
    a = np.asarray(axes, dtype=float)
    f = np.asarray(frame, dtype=float)
    if f.ndim < 2 or f.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3), got {f.shape}")
    if not np.all(np.isfinite(f)):
        raise ValueError(f"{name} must be finite")
    gram = np.swapaxes(f, -1, -2) @ f
    if np.any(np.abs(gram - np.eye(3)) > _ORTHO_TOL):
        raise ValueError(f"{name} must be orthonormal (columns the axes' unit directions)")
    a, f = np.broadcast_arrays(a[..., None, :], f)
    order = np.argsort(-a[..., 0, :], axis=-1, kind="stable")
    f = np.take_along_axis(f, order[..., None, :], axis=-1)
    # A reflection (det -1: an odd column permutation, or one eigenvector's sign flipped)
    # describes the same ellipsoid as the rotation with its third column negated.
    sign = np.where(np.linalg.det(f) < 0, -1.0, 1.0)
    f = f.copy()
    f[..., :, 2] *= sign[..., None]
    return f


def _axis_angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle in [0, pi/2] between the lines along unit vectors u and v (sign-free).

    atan2(|u x v|, |u . v|) rather than arccos(|u . v|): accurate for small angles too.
    """
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.abs(np.sum(u * v, axis=-1)))


def _relative_quat(ref_frame: np.ndarray, com_frame: np.ndarray) -> np.ndarray:
    """(..., 4) quaternion (x, y, z, w) of R_ref^T R_com, the commanded frame seen from the
    reference's."""
    from scipy.spatial.transform import Rotation

    m = np.swapaxes(ref_frame, -1, -2) @ com_frame
    shape = m.shape[:-2]
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat()
    return q.reshape((*shape, 4))


def _equal_axes(a: np.ndarray, b: np.ndarray, rel_tol: float) -> np.ndarray:
    """a >= b > 0: equal within rel_tol of the larger."""
    return (a - b) <= rel_tol * a


def orientation_error(
    ref_axes: np.ndarray,
    ref_frame: np.ndarray,
    com_axes: np.ndarray,
    com_frame: np.ndarray,
    mode: Literal["symmetric", "paper"] = "symmetric",
    rel_tol: float = EQUAL_AXES_RTOL,
) -> np.ndarray:
    """Orientation error alpha between a reference and a commanded ellipsoid, eqs. (12)-(13).

    Both frames are first brought to rank order (columns sorted by descending axis, so the
    long axis is paired with the long axis) and made proper rotations (a frame with det -1
    has its third column negated). ``M = R_ref^T R_com`` is the commanded frame seen from the
    reference's, ``theta(M)`` its rotation angle.

    ``mode="symmetric"`` (default): the smallest rotation that takes the reference ellipsoid's
    principal frame to the commanded one, modulo the reference's symmetry. With the reference
    axes ``a1 >= a2 >= a3`` and ``a_i ~ a_j`` meaning ``a_i - a_j <= rel_tol * a_i``:

    - three distinct axes: the symmetry group is D2 = {I, Rx(pi), Ry(pi), Rz(pi)}, applied on
      the right (``R_com g``: each flips the signs of two eigenvectors)::

          alpha = min_{g in D2} theta(M g) = 2 atan2(sqrt(1 - m^2), m),
          m = max(|q_x|, |q_y|, |q_z|, |q_w|), q the quaternion of M,

      because right-multiplying by the D2 elements permutes the components of q up to sign.
      Since ``m >= 1/2``, ``alpha`` lies in [0, 2 pi / 3]; 2 pi / 3 (120 degrees) is reached by
      a cyclic permutation of the axes (120 degrees about a diagonal).
    - ``a2 ~ a3`` only (prolate, the study's "cigar"): invariant to any rotation about the
      long axis; ``alpha`` = the angle between the long axes as lines, in [0, pi/2].
    - ``a1 ~ a2`` only (oblate, the study's "circle"): invariant to any rotation about the
      short axis; ``alpha`` = the angle between the short axes (the circle's normals) as
      lines, in [0, pi/2].
    - ``a1 ~ a2 ~ a3`` (a sphere): 0.

    Only the reference's symmetry counts: the commanded frame is the eigenvector frame of
    ``K``, taken as given (with its axes paired by rank). The tolerance only decides which
    formula applies; for the study's references (axes equal, or a factor of 2 or more apart)
    any ``rel_tol`` in (0, 0.5) gives the same results. The default 5 % treats axes a viewer
    cannot tell apart as equal, so a reference read from noisy data (e.g. a recorded
    demonstration) keeps its intended symmetry.

    ``mode="paper"``: eqs. (12)-(13) as printed,

    .. math:: \\phi = \\arccos(|q_{ref} \\cdot q_{com}|)   \\qquad (12)

    .. math:: \\alpha = \\pi - 2\\phi \\text{ if } 2\\phi > \\pi/2 \\text{, else } 2\\phi
              \\qquad (13)

    with ``q_ref``, ``q_com`` the quaternions of the (rank-ordered, proper) frames. Since
    ``|q_ref . q_com| = cos(theta(M)/2)``, ``2 phi = theta(M)``, which is what is computed
    (accurately for small angles). It ignores the reference's symmetry except for the fold
    (which removes 180-degree turns), so it depends on the eigenvectors' signs and scores a
    cigar turned about its own long axis as an error; it is kept to compare with the paper.

    Parameters
    ----------
    ref_axes : (..., 3) reference semi-axes in m, any order.
    ref_frame : (..., 3, 3) reference frame, columns the directions of ``ref_axes`` in order.
    com_axes : (..., 3) commanded semi-axes in m, any order.
    com_frame : (..., 3, 3) commanded frame, columns the directions of ``com_axes``.
    mode : ``"symmetric"`` or ``"paper"``.
    rel_tol : relative tolerance for equal reference axes (``symmetric`` only), >= 0.

    Returns
    -------
    (...) alpha in rad: in [0, pi/2] for ``paper`` and for references with two (or three)
    equal axes, in [0, 2 pi / 3] for triaxial references in ``symmetric`` mode.

    Raises
    ------
    ValueError
        for an unknown mode, a negative ``rel_tol``, bad shapes or non-orthonormal frames.
    """
    if mode not in ("symmetric", "paper"):
        raise ValueError(f"mode must be 'symmetric' or 'paper', got {mode!r}")
    if not rel_tol >= 0:
        raise ValueError(f"rel_tol must be >= 0, got {rel_tol!r}")
    ra = _ranked_axes(ref_axes, "ref_axes")
    _ranked_axes(com_axes, "com_axes")
    rf = _ranked_frame(ref_axes, ref_frame, "ref_frame")
    cf = _ranked_frame(com_axes, com_frame, "com_frame")
    rf, cf = np.broadcast_arrays(rf, cf)
    q = np.abs(_relative_quat(rf, cf))

    if mode == "paper":
        theta = 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), q[..., 3])  # = 2 phi
        return np.where(theta > np.pi / 2, np.pi - theta, theta)[()]

    # Triaxial: the D2 element that brings the largest |component| of q into w.
    # (The norm of the three others directly, not sqrt(1 - m^2): exact near 0 degrees too.)
    q = np.sort(q, axis=-1)
    triaxial = 2.0 * np.arctan2(np.linalg.norm(q[..., :3], axis=-1), q[..., 3])
    prolate = _axis_angle(rf[..., :, 0], cf[..., :, 0])
    oblate = _axis_angle(rf[..., :, 2], cf[..., :, 2])

    ra = np.broadcast_to(ra, (*triaxial.shape, 3))
    eq12 = _equal_axes(ra[..., 0], ra[..., 1], rel_tol)
    eq23 = _equal_axes(ra[..., 1], ra[..., 2], rel_tol)
    alpha = np.where(eq12 & eq23, 0.0, np.where(eq23, prolate, np.where(eq12, oblate, triaxial)))
    return alpha[()]


def orientation_accuracy(alpha_rad: np.ndarray) -> np.ndarray:
    """Orientation accuracy, eq. (14), floored at 0.

    .. math:: \\alpha_{acc} = \\max\\Big(0,\\; 100 - \\alpha \\frac{2}{\\pi} \\cdot 100\\Big)
              \\qquad (14)

    Parameters
    ----------
    alpha_rad : (...) orientation error in rad (:func:`orientation_error`).

    Returns
    -------
    (...) accuracy in %, in [0, 100] (0 for errors of 90 degrees or more, which triaxial
    references in ``symmetric`` mode can reach).
    """
    a = np.asarray(alpha_rad, dtype=float)
    return np.maximum(100.0 - a * (2.0 / np.pi) * 100.0, 0.0)[()]
