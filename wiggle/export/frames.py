"""A principal stiffness frame that is continuous in time.

``K = R diag(k) Rᵀ`` has many valid ``(R, k)``: the columns of ``R`` may be permuted (with
``k``) and negated. ``eigh`` picks one per sample by sorting eigenvalues, so a raw frame jumps
by 90° where two stiffnesses cross and by 180° where the solver flips a sign — harmless to
``K`` but not to a controller that is sent the frame and per-axis values (KUKA frame +
CartDOF, libfranka ``setK`` + ``setCartesianImpedance``).

Tracking, sample to sample: among the 24 proper (det +1) signed permutations of the
eigenvector basis, take the frame closest to the previous one (largest ``trace(R_prevᵀ R)``,
i.e. the smallest rotation). Where eigenvalues coincide (relative gap below
:data:`DEGENERATE_RTOL`) the eigenspace gives a continuum of valid frames; there the frame is
the orthogonal-Procrustes projection of the previous frame onto it, so an isotropic or
cigar-shaped stiffness never spins the frame. The first sample is tracked from the identity
(a diagonal K gives ``R = I``, ``k = diag K``). Quaternions keep their hemisphere
(``q_i · q_{i−1} ≥ 0``, the first with ``w ≥ 0``).

Consequences: columns of ``R`` and ``k_1, k_2, k_3`` follow the axes through crossings; they
are *not* sorted by stiffness. Where two stiffnesses are near-equal (relative gap below
:data:`NEAR_EQUAL_RTOL`) the axes in their plane are poorly determined by ``K`` and may turn
quickly; such samples are flagged (the turn changes ``K`` by at most that gap).

Conventions: ``R`` (N, 3, 3), columns are the axes in the base frame, det +1; quaternions
(N, 4) in (x, y, z, w) order (scipy's); stiffness N/m.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from wiggle.method.rotations import continuous_quaternions

#: Eigenvalues closer than this (relative to the larger) count as equal: the frame is free.
DEGENERATE_RTOL = 1e-9
#: Eigenvalues closer than this (relative to the larger) are flagged as near-equal.
NEAR_EQUAL_RTOL = 1e-2


def _signed_permutations() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 24 proper signed permutations P as (perm, signs, flat index into C = R_prevᵀ V).

    ``R = V P`` has column ``j`` equal to ``signs[j] · V[:, perm[j]]``, so
    ``trace(R_prevᵀ R) = Σ_j signs[j] · C[j, perm[j]]``.
    """
    perms, signs = [], []
    for perm in itertools.permutations(range(3)):
        for sg in itertools.product((1.0, -1.0), repeat=3):
            p = np.zeros((3, 3))
            for j in range(3):
                p[perm[j], j] = sg[j]
            if np.linalg.det(p) > 0:
                perms.append(perm)
                signs.append(sg)
    perm_a = np.array(perms, dtype=np.int64)
    sign_a = np.array(signs)
    flat = np.arange(3)[None, :] * 3 + perm_a
    return perm_a, sign_a, flat


_PERM, _SIGN, _FLAT = _signed_permutations()


@dataclass(frozen=True)
class PrincipalFrames:
    """Tracked principal frames of a stiffness profile.

    Attributes
    ----------
    rotation : (N, 3, 3) R, det +1, columns the principal axes (base frame).
    quaternion : (N, 4) R as (x, y, z, w), hemisphere-continuous.
    stiffness : (N, 3) k_j along column j of R, N/m (``K = R diag(k) Rᵀ``).
    near_equal : (N,) bool, two principal stiffnesses within :data:`NEAR_EQUAL_RTOL`.
    """

    rotation: np.ndarray
    quaternion: np.ndarray
    stiffness: np.ndarray
    near_equal: np.ndarray

    def per_axis(self, m: np.ndarray) -> np.ndarray:
        """Diagonal of ``Rᵀ M R``: a (N, 3, 3) matrix (e.g. damping) along the axes, (N, 3)."""
        return np.einsum("nij,nik,nkj->nj", self.rotation, m, self.rotation)


def track_frames(stiffness: np.ndarray) -> PrincipalFrames:
    """Continuous principal frames of ``stiffness`` (N, 3, 3) SPD, N/m (module docstring)."""
    from scipy.spatial.transform import Rotation

    k = np.asarray(stiffness, dtype=float)
    n = len(k)
    lam, vec = np.linalg.eigh(k)
    # a right-handed eigenvector basis, so that proper signed permutations give det +1
    vec[..., :, 2] *= np.sign(np.linalg.det(vec))[:, None]
    top = np.maximum(np.abs(lam[:, 1:]), np.finfo(float).tiny)
    gaps = (lam[:, 1:] - lam[:, :-1]) / top  # (N, 2) relative gaps, ascending eigenvalues
    degenerate = gaps <= DEGENERATE_RTOL
    near_equal = (gaps <= NEAR_EQUAL_RTOL).any(axis=1)

    rot = np.empty((n, 3, 3))
    kk = np.empty((n, 3))
    prev = np.eye(3)
    for i in range(n):
        if degenerate[i].any():
            r, ks = _degenerate_frame(k[i], lam[i], vec[i], degenerate[i], prev)
        else:
            c = prev.T @ vec[i]
            b = int(np.argmax((c.ravel()[_FLAT] * _SIGN).sum(axis=1)))
            r = vec[i][:, _PERM[b]] * _SIGN[b]
            ks = lam[i][_PERM[b]]
        rot[i] = r
        kk[i] = ks
        prev = r
    quat = Rotation.from_matrix(rot).as_quat()
    return PrincipalFrames(rot, continuous_quaternions(quat), kk, near_equal)


def _degenerate_frame(
    k: np.ndarray, lam: np.ndarray, vec: np.ndarray, degenerate: np.ndarray, prev: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The frame closest to ``prev`` among all that diagonalise ``k`` with repeated eigenvalues.

    ``degenerate[j]``: eigenvalues j and j + 1 (ascending) coincide.
    """
    if degenerate.all():
        # isotropic: every frame diagonalises K; keep the previous one
        return prev.copy(), np.einsum("ij,ik,kj->j", prev, k, prev)
    single = 2 if degenerate[0] else 0
    pair = [0, 1] if degenerate[0] else [1, 2]
    v = vec[:, single]
    vc = vec[:, pair]
    best: tuple[float, np.ndarray] | None = None
    for j in range(3):  # the previous axis that becomes the single one
        others = [c for c in range(3) if c != j]
        dot = float(v @ prev[:, j])
        col = v if dot >= 0 else -v
        u, s, wt = np.linalg.svd(vc.T @ prev[:, others])
        w = u @ wt
        r = np.empty((3, 3))
        r[:, j] = col
        r[:, others] = vc @ w
        if np.linalg.det(r) < 0:
            # flip whichever column costs least alignment with the previous frame
            if 2.0 * abs(dot) < 2.0 * s[1]:
                r[:, j] = -col
            else:
                r[:, others] = vc @ (u @ np.diag([1.0, -1.0]) @ wt)
        score = float(np.trace(prev.T @ r))
        if best is None or score > best[0]:
            best = (score, r)
    assert best is not None
    r = best[1]
    return r, np.einsum("ij,ik,kj->j", r, k, r)
