"""From perturbation covariance to stiffness and compliance ellipsoid (paper eqs. 3-5).

``Sigma = Q Lambda Q^T`` (eq. 3), ``sigma_i = sqrt(max(lambda_i, 0))``,
``K = Q diag(gamma(sigma_i)) Q^T`` (eq. 4) with the inverse linear map of eq. 5 in its
corrected direction (small wiggles give high stiffness; the printed case labels are
swapped, the text and Fig. 3 fix the direction)::

    gamma = K_max                                                     sigma <= sigma_min
    gamma = K_max - (K_max - K_min)(sigma - sigma_min)/(sigma_max - sigma_min)   between
    gamma = K_min                                                     sigma >= sigma_max

``K`` is a spectral function of ``Sigma``: where eigenvalues repeat, the eigenvector
choice does not change it. The compliance ellipsoid has the principal directions ``Q`` and
semi-axes ``c_i = clip(sigma_i, sigma_min, sigma_max)`` (the wiggle standard deviation that
commands that stiffness, ``c = gamma^-1(gamma)``), ordered long axis first; its principal
frame is a rotation (det +1) whose columns follow that order. Quaternions are (x, y, z, w).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wiggle.method.eig3 import CHUNK, N_WORK_ROWS, solve_components
from wiggle.method.rotations import SHEPPERD_WORK_ROWS, shepperd_components
from wiggle.params import MethodParams


def stiffness_gain(sigma: np.ndarray, method: MethodParams) -> np.ndarray:
    """gamma(sigma), eq. 5 corrected: wiggle std. deviation (m) -> stiffness (N/m), any shape.

    Computed as ``K_max - slope (clip(sigma, sigma_min, sigma_max) - sigma_min)`` with
    ``slope = (K_max - K_min) / (sigma_max - sigma_min)``: exactly ``K_max`` at and below
    sigma_min. The batch kernel and the live path do the same operations in place.
    """
    c = np.clip(np.asarray(sigma, dtype=np.float64), method.sigma_min_m, method.sigma_max_m)
    return method.k_max_n_per_m - gain_slope(method) * (c - method.sigma_min_m)


def gain_slope(method: MethodParams) -> float:
    """(K_max - K_min) / (sigma_max - sigma_min), N/m per m: the slope of eq. 5 between its bounds."""
    return (method.k_max_n_per_m - method.k_min_n_per_m) / (method.sigma_max_m - method.sigma_min_m)


def compliance_semi_axes(gamma: np.ndarray, method: MethodParams) -> np.ndarray:
    """gamma^-1: stiffness (N/m) -> compliance semi-axis (m), in [sigma_min, sigma_max], any shape."""
    frac = (method.k_max_n_per_m - np.asarray(gamma)) / (
        method.k_max_n_per_m - method.k_min_n_per_m
    )
    return method.sigma_min_m + (method.sigma_max_m - method.sigma_min_m) * np.clip(frac, 0.0, 1.0)


@dataclass(frozen=True)
class StiffnessBatch:
    """The method's output for N samples.

    Attributes
    ----------
    stiffness : (N, 3, 3) K in N/m, base frame.
    axes : (N, 3) compliance semi-axes c in m, descending (long axis first).
    frame : (N, 3, 3) principal frame, rotation matrices (det +1) whose columns are the
        directions of ``axes`` in order; None in a batch made without it
        (``empty_batch(n, frame=False)``: ``compute`` stores ``rotation`` only).
    gains : (N, 3) principal stiffnesses gamma in N/m, in the order of ``axes`` (ascending).
    valid : (N,) False for warm-up samples (window not yet full: K = K_max I).
    covariance : (N, 3, 3) the window covariance Sigma in m^2 (eq. 2) that gave ``K``;
        zeros where not valid (no window).
    rotation : (N, 4) ``frame`` as quaternions (x, y, z, w), w >= 0 (Shepperd's method,
        computed in the kernel's pass from the frame it builds).
    """

    stiffness: np.ndarray
    axes: np.ndarray
    frame: np.ndarray | None
    gains: np.ndarray
    valid: np.ndarray
    covariance: np.ndarray
    rotation: np.ndarray


def empty_batch(n: int, frame: bool = True) -> StiffnessBatch:
    """An uninitialised batch of ``n`` rows, to be filled with ``out=``; without the
    frames (``frame=None``) if not ``frame``."""
    return StiffnessBatch(
        np.empty((n, 3, 3)),
        np.empty((n, 3)),
        np.empty((n, 3, 3)) if frame else None,
        np.empty((n, 3)),
        np.empty(n, bool),
        np.empty((n, 3, 3)),
        np.empty((n, 4)),
    )


def batch_rows(batch: StiffnessBatch, lo: int, hi: int) -> StiffnessBatch:
    """Rows ``lo:hi`` of ``batch`` as views, to be written with ``out=``."""
    return StiffnessBatch(
        batch.stiffness[lo:hi],
        batch.axes[lo:hi],
        None if batch.frame is None else batch.frame[lo:hi],
        batch.gains[lo:hi],
        batch.valid[lo:hi],
        batch.covariance[lo:hi],
        batch.rotation[lo:hi],
    )


def fill_warm_up(
    out: StiffnessBatch, method: MethodParams, rows: slice | np.ndarray = slice(None)
) -> None:
    """Write the output of a window that does not exist (yet) into ``rows`` of ``out``.

    ``K = K_max I`` (the robot stays stiff), spherical axes sigma_min, identity frame, not
    valid. ``rows``: a slice or a boolean mask.
    """
    k_max = method.k_max_n_per_m
    out.stiffness[rows] = k_max * np.eye(3)
    if out.frame is not None:
        out.frame[rows] = np.eye(3)
    out.gains[rows] = k_max
    out.axes[rows] = method.sigma_min_m
    out.valid[rows] = False
    out.covariance[rows] = 0.0
    out.rotation[rows] = (0.0, 0.0, 0.0, 1.0)  # the identity frame


def stiffness_from_covariance(
    cov: np.ndarray, method: MethodParams, out: StiffnessBatch | None = None
) -> StiffnessBatch:
    """Stiffness, compliance axes and principal frames from window covariances (eqs. 3-5).

    Parameters
    ----------
    cov : (N, 6) covariance components (xx, yy, zz, xy, xz, yz) in m^2; rows that are not
        finite (NaN marks warm-up) get ``K = K_max I`` and are not valid (the robot stays
        stiff until a full window exists).
    method : the method's parameters.
    out : a batch of N rows with C-contiguous arrays to write into (see
        :func:`empty_batch`), or None.

    Returns
    -------
    StiffnessBatch (``out`` when given)
    """
    cov = np.asarray(cov, dtype=np.float64)
    n = cov.shape[0]
    if out is None:
        out = empty_batch(n)
    elif not all(
        a is None or a.flags.c_contiguous
        for a in (
            out.stiffness, out.axes, out.frame, out.gains, out.valid, out.covariance, out.rotation
        )
    ):  # fmt: skip
        raise ValueError("out: arrays must be C-contiguous (see empty_batch)")
    work = np.empty((WORK_ROWS, min(n, CHUNK)))
    for lo in range(0, n, CHUNK):
        hi = min(lo + CHUNK, n)
        stiffness_from_components(cov[lo:hi].T, method, work, batch_rows(out, lo, hi))
    return out


#: Rows of the work buffer of :func:`stiffness_from_components`: the eigensolver's, then ours.
WORK_ROWS = N_WORK_ROWS + 21

#: The six components (xx, yy, zz, xy, xz, yz) in row-major 3x3 order.
_SIGMA9 = [0, 3, 4, 3, 1, 5, 4, 5, 2]

#: Components of K computed together: (rows of the row-major k9, rows i, rows j).
_K_GROUPS = (
    (slice(0, 9, 4), slice(0, 3), slice(0, 3)),  # xx, yy, zz
    (slice(1, 3), slice(0, 1), slice(1, 3)),  # xy, xz
    (slice(5, 6), slice(1, 2), slice(2, 3)),  # yz
)


def stiffness_from_components(
    c6: np.ndarray, method: MethodParams, work: np.ndarray, out: StiffnessBatch
) -> None:
    """:func:`stiffness_from_covariance` on component-major covariances (the batch kernel).

    Parameters
    ----------
    c6 : (6, n) covariance components (xx, yy, zz, xy, xz, yz) in m^2, one row per
        component, n <= ``work.shape[1]``; columns that are not finite (NaN: warm-up) get
        ``K = K_max I`` and are not valid.
    method : the method's parameters.
    work : (:data:`WORK_ROWS`, >= n) float64 scratch buffer, C-contiguous, overwritten.
        Reused from call to call, so that the kernel allocates nothing large (fresh memory
        costs page faults, more than the arithmetic here).
    out : n rows to write.

    Notes
    -----
    The eigen-decomposition is the closed-form solver of :mod:`wiggle.method.eig3`; everything
    after it works on one component per contiguous array, and each output is written once,
    by one transposing copy.
    """
    n = c6.shape[1]
    lam, v = solve_components(c6, work)  # NaN (warm-up) columns stay NaN, overwritten below
    own = work[N_WORK_ROWS:WORK_ROWS, :n]
    frac, gains, a0, a1, k9 = own[0:3], own[3:6], own[6:9], own[9:12], own[12:21]
    valid = out.valid
    # A NaN or infinity anywhere in the window reaches its coordinate's variance, so a
    # finite trace is a finite window.
    trace = frac[0]
    np.add(c6[0], c6[1], out=trace)
    trace += c6[2]
    np.isfinite(trace, out=valid)
    k_max, s_min = method.k_max_n_per_m, method.sigma_min_m
    # Long axis first: descending sigma is descending lambda, the reverse of eigh's order.
    np.maximum(lam[::-1], 0.0, out=frac)
    np.sqrt(frac, out=frac)  # sigma, descending
    np.clip(frac, s_min, method.sigma_max_m, out=frac)  # c = clip(sigma, sigma_min, sigma_max)
    out.axes[:] = frac.T
    # gamma (eq. 5, corrected): stiffness_gain's operations, in place.
    np.subtract(frac, s_min, out=gains)
    gains *= -gain_slope(method)
    gains += k_max
    out.gains[:] = gains.T
    # K = sum_c gamma_c v_c v_c^T = g_l I + sum_{c != l} (g_c - g_l) v_c v_c^T, with l the
    # long axis (the solver's last column): two outer products instead of three.
    g_long = gains[0]
    gains[1:] -= g_long  # the solver's columns 1 and 0
    np.multiply(v[:, 0], gains[2], out=a0)
    np.multiply(v[:, 1], gains[1], out=a1)
    # k_ij = a0_i v_j0 + a1_i v_j1 (+ g_l on the diagonal), in three groups of components
    # (diagonal; xy, xz; yz) rather than one by one: with two threads every numpy call is
    # a chance to queue for the GIL. frac is free again and holds the second product.
    for k, i, j in _K_GROUPS:
        kij = k9[k]
        tk = frac[: len(kij)]
        np.multiply(a0[i], v[j, 0], out=kij)
        np.multiply(a1[i], v[j, 1], out=tk)
        kij += tk
    k9[0::4] += g_long
    np.copyto(k9[3:7:3], k9[1:3])  # K is symmetric: (1, 0), (2, 0) = (0, 1), (0, 2)
    np.copyto(k9[7], k9[5])  # (2, 1) = (1, 2)
    out.stiffness.reshape(n, 9)[:] = k9.T
    # The solver's frames have det +1; reversing the column order flips it, so the (new)
    # third column is negated to keep a rotation. Built component-major, then written by one
    # transposing copy (a strided multiply into the output costs several times more).
    f = k9.reshape(3, 3, n)  # [component, column, row]
    np.copyto(f[:, 0], v[:, 2])
    np.copyto(f[:, 1], v[:, 1])
    np.negative(v[:, 0], out=f[:, 2])
    if out.frame is not None:
        out.frame.reshape(n, 9)[:] = k9.T
    # The quaternions from the frame while it is in cache, component-major: f[r, c] = m_rc.
    # The solver's rows are free now (its eigenvectors are copied into f).
    q = work[0:4, :n]
    shepperd_components(
        f[0, 0], f[1, 1], f[2, 2], f[0, 1], f[1, 0], f[0, 2], f[2, 0], f[1, 2], f[2, 1],
        out=q, work=work[4 : 4 + SHEPPERD_WORK_ROWS],
    )  # fmt: skip
    out.rotation[:] = q.T
    out.covariance.reshape(n, 9)[:] = c6[_SIGMA9].T
    if not valid.all():
        fill_warm_up(out, method, ~valid)


@dataclass(frozen=True)
class StiffnessSample:
    """The method's output for one sample (the live loop). Fields as :class:`StiffnessBatch`,
    without the leading dimension: stiffness (3, 3), axes (3,), frame (3, 3), gains (3,)."""

    stiffness: np.ndarray
    axes: np.ndarray
    frame: np.ndarray | None
    gains: np.ndarray
    valid: bool


def stiffness_sample(cov: tuple[float, ...] | None, method: MethodParams) -> StiffnessSample:
    """:func:`stiffness_from_covariance` for one covariance (xx, yy, zz, xy, xz, yz), or None in warm-up.

    The same rule on one matrix, with none of the batch path's per-call overhead (the live
    loop runs it every tick). Eigen-decomposition by LAPACK, so it is accurate for any
    spectrum; K is a spectral function, so the eigenvector choice cannot change it.
    """
    if cov is None:
        k_max = method.k_max_n_per_m
        return StiffnessSample(
            k_max * np.eye(3), np.full(3, method.sigma_min_m), np.eye(3), np.full(3, k_max), False
        )
    xx, yy, zz, xy, xz, yz = cov
    lam, q = np.linalg.eigh(np.array(((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))))
    # Scalar arithmetic from here on: on three numbers it is several times faster than
    # numpy calls, and it is the same rule as stiffness_gain / compliance_semi_axes.
    k_max, s_min, s_max = method.k_max_n_per_m, method.sigma_min_m, method.sigma_max_m
    slope = gain_slope(method)
    gains, axes = [], []
    for value in lam.tolist()[::-1]:  # descending: long axis first
        c = min(max(math.sqrt(max(value, 0.0)), s_min), s_max)  # as stiffness_gain
        gains.append(k_max - slope * (c - s_min))
        axes.append(c)
    g = np.array(gains)
    frame = q[:, ::-1].copy()
    (a, b, c), (d, e, f), (h, i, j) = frame.tolist()
    if a * (e * j - f * i) - b * (d * j - f * h) + c * (d * i - e * h) < 0:
        frame[:, 2] = -frame[:, 2]
    return StiffnessSample((frame * g) @ frame.T, np.array(axes), frame, g, True)


def principal_from_stiffness(
    stiffness: np.ndarray, method: MethodParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Principal stiffnesses, frame and compliance semi-axes of K made directly (a blend,
    a smoothing), not from a window: eq. 4 read backwards, eq. 5 inverted.

    Parameters
    ----------
    stiffness : (..., 3, 3) symmetric K in N/m.

    Returns
    -------
    (gains, frame, axes): gains (..., 3) ascending N/m; frame (..., 3, 3) with the
    eigenvectors as columns in that order, det +1; axes (..., 3) m, descending (the
    compliance semi-axes ``gamma^-1(gains)``, clipped to ``[sigma_min, sigma_max]``).
    """
    k = np.asarray(stiffness, dtype=np.float64)
    gains, frame = np.linalg.eigh(0.5 * (k + np.swapaxes(k, -1, -2)))
    # det +1: reversing the last column leaves the ellipsoid as it is.
    frame[..., :, 2] *= np.sign(np.linalg.det(frame))[..., None]
    return gains, frame, compliance_semi_axes(gains, method)
