"""Functions of symmetric (positive definite) 3x3 matrices, batched, through ``eigh``.

Every function takes and returns arrays of shape ``(..., 3, 3)``. Only the symmetric part of
the input is used (``eigh`` reads one triangle), so callers symmetrise first when it matters.
Going through the eigendecomposition keeps results exactly symmetric and, for ``sqrtm``,
``logm`` and ``expm`` of a symmetric matrix, positive definite: these are the operations the
export needs (damping ``K^(1/2)``, log-Euclidean interpolation ``expm(logm(.))``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def symmetrise(a: np.ndarray) -> np.ndarray:
    """``(A + Aᵀ) / 2`` over the last two axes."""
    return 0.5 * (a + np.swapaxes(a, -1, -2))


def spectral(a: np.ndarray, f: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``V f(Λ) Vᵀ`` for ``A = V Λ Vᵀ`` (a spectral function of a symmetric matrix)."""
    w, v = np.linalg.eigh(a)
    return symmetrise((v * f(w)[..., None, :]) @ np.swapaxes(v, -1, -2))


def sqrtm_spd(a: np.ndarray) -> np.ndarray:
    """Principal square root of SPD matrices (eigenvalues below 0 are treated as 0)."""
    return spectral(a, lambda w: np.sqrt(np.maximum(w, 0.0)))


def logm_spd(a: np.ndarray) -> np.ndarray:
    """Principal logarithm of SPD matrices (the caller guarantees positive eigenvalues)."""
    return spectral(a, np.log)


def expm_sym(a: np.ndarray) -> np.ndarray:
    """Exponential of symmetric matrices: always SPD."""
    return spectral(a, np.exp)


def eigvals_sym(a: np.ndarray) -> np.ndarray:
    """Eigenvalues ascending, shape ``(..., 3)``."""
    return np.linalg.eigvalsh(a)


def spectral_norm(a: np.ndarray) -> np.ndarray:
    """Largest absolute eigenvalue of symmetric matrices (the 2-norm), shape ``(...)``."""
    w = np.linalg.eigvalsh(symmetrise(a))
    return np.max(np.abs(w), axis=-1)


def congruence(w: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``W A Wᵀ`` for one ``(3, 3)`` matrix ``W`` and a batch ``A``."""
    return symmetrise(w @ a @ w.T)


def sym6(a: np.ndarray) -> np.ndarray:
    """The six independent entries ``(a00, a11, a22, a01, a02, a12)`` of symmetric
    ``(N, 3, 3)`` matrices as one contiguous ``(6, N)`` array (for :func:`lambda_max_sym6`)."""
    return np.ascontiguousarray(
        np.stack([a[:, 0, 0], a[:, 1, 1], a[:, 2, 2], a[:, 0, 1], a[:, 0, 2], a[:, 1, 2]])
    )


def lambda_max_sym6(c: np.ndarray) -> np.ndarray:
    """Largest eigenvalue of symmetric 3x3 matrices given as :func:`sym6` entries, closed form.

    The trigonometric solution of the characteristic cubic (Smith, CACM 4(4), 1961): with
    ``q = tr(A)/3``, ``p = sqrt(tr((A − qI)²)/6)`` and ``r = det((A − qI)/p)/2``,
    ``λ_max = q + 2p cos(arccos(r)/3)``. Much faster than batched ``eigvalsh``; the error
    grows to about ``sqrt(eps)·p`` where the two largest eigenvalues nearly coincide, so it
    serves searches, and final verdicts are taken with ``eigvalsh``.
    """
    a00, a11, a22, a01, a02, a12 = c
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    det = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    )
    safe = np.where(p > 0, p, 1.0)
    r = np.clip(det / (2.0 * safe**3), -1.0, 1.0)
    return np.where(p > 0, q + 2.0 * p * np.cos(np.arccos(r) / 3.0), q)
