"""The batch kernel against a float64 two-pass reference (issue 3's accuracy targets).

Reference per window: ``np.cov(bias=True)`` (mean first, then deviations: two passes) and
LAPACK ``np.linalg.eigh``, eq. 5 corrected written out here. Tolerances are 1e-9 relative:
``K`` to ``K_max``, axes to ``sigma_max``, covariances to the window's largest variance.
Both the one-thread and the threaded kernel are checked.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from wiggle.method.covariance import windowed_covariance
from wiggle.method.kernel import PIECE_ROWS, stiffness_batch
from wiggle.params import MethodParams

M = MethodParams()
L = 100
REL = 1e-9


def reference(p: np.ndarray, window: int) -> tuple[np.ndarray, ...]:
    """(cov (N,3,3), K, axes) of every complete window by np.cov + eigh; NaN for warm-up."""
    n = len(p)
    cov = np.full((n, 3, 3), np.nan)
    k = np.full((n, 3, 3), np.nan)
    axes = np.full((n, 3), np.nan)
    for i in range(window - 1, n):
        c = np.cov(p[i - window + 1 : i + 1].T, bias=True)
        lam, q = np.linalg.eigh(c)
        sigma = np.sqrt(np.maximum(lam, 0.0))
        gamma = np.where(
            sigma <= M.sigma_min_m,
            M.k_max_n_per_m,
            np.where(
                sigma >= M.sigma_max_m,
                M.k_min_n_per_m,
                M.k_max_n_per_m
                - (M.k_max_n_per_m - M.k_min_n_per_m)
                * (sigma - M.sigma_min_m)
                / (M.sigma_max_m - M.sigma_min_m),
            ),
        )
        cov[i] = c
        k[i] = q @ np.diag(gamma) @ q.T
        axes[i] = np.sort(np.clip(sigma, M.sigma_min_m, M.sigma_max_m))[::-1]
    return cov, k, axes


def family(kind: str, n: int = 700, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 100.0
    if kind == "random":
        return rng.normal(scale=0.15, size=(n, 3)) * [1.5, 1.0, 0.4]
    if kind == "planar":
        r = Rotation.random(random_state=seed).as_matrix()
        xy = np.column_stack(
            [0.3 * np.sin(2 * np.pi * 1.3 * t), 0.12 * np.sin(2 * np.pi * 2.1 * t + 1), 0 * t]
        )
        return xy @ r.T
    if kind == "single-axis":
        u = rng.normal(size=3)
        return np.outer(0.25 * np.sin(2 * np.pi * 1.7 * t), u / np.linalg.norm(u))
    if kind == "zero-motion":
        return np.tile(rng.normal(size=3), (n, 1))
    if kind == "repeated":  # a circle: two equal variances exactly, in a rotated plane
        r = Rotation.random(random_state=seed).as_matrix()
        c = np.column_stack([0.2 * np.cos(2 * np.pi * t), 0.2 * np.sin(2 * np.pi * t), 0 * t])
        return c @ r.T
    if kind == "offset":  # device held 1 m off centre, sub-millimetre wiggles
        return np.array([1.0, -1.0, 0.5]) + rng.normal(scale=3e-4, size=(n, 3))
    if kind == "offset-large-wiggle":  # 1 m off centre with wiggles inside [sigma_min, sigma_max]
        return np.array([1.0, -1.0, 0.5]) + rng.normal(scale=0.12, size=(n, 3)) * [1.6, 1.0, 0.3]
    raise ValueError(kind)


KINDS = [
    "random",
    "planar",
    "single-axis",
    "zero-motion",
    "repeated",
    "offset",
    "offset-large-wiggle",
]


def check(p: np.ndarray, threads: int, piece_rows: int = PIECE_ROWS) -> None:
    cov_ref, k_ref, axes_ref = reference(p, L)
    b = stiffness_batch(p, L, M, threads=threads, piece_rows=piece_rows)
    v = b.valid
    assert np.array_equal(v, ~np.isnan(cov_ref[:, 0, 0]))
    assert np.abs(b.stiffness[v] - k_ref[v]).max() <= REL * M.k_max_n_per_m
    assert np.abs(b.axes[v] - axes_ref[v]).max() <= REL * M.sigma_max_m
    # the principal frame is a rotation that rebuilds K
    f = b.frame[v]
    np.testing.assert_allclose(np.linalg.det(f), 1.0, atol=1e-12)
    rebuilt = np.einsum("nik,nk,njk->nij", f, b.gains[v], f)
    assert np.abs(rebuilt - k_ref[v]).max() <= REL * M.k_max_n_per_m
    # covariances, relative to the window's own scale
    c6 = windowed_covariance(p, L)[v]
    ref6 = cov_ref[v][:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    # Below (1e-7 |p|)^2 a variance is the reference's own rounding noise (np.cov of a
    # constant 1 m off centre gives ~1e-31 m^2, ours exactly 0).
    floor = (1e-7 * np.abs(p).max()) ** 2 + 1e-300
    scale = np.maximum(np.abs(ref6[:, :3]).max(axis=1, keepdims=True), floor)
    assert (np.abs(c6 - ref6) / scale).max() <= REL


@pytest.mark.parametrize("path", ["one piece", "threaded pieces"])
@pytest.mark.parametrize("kind", KINDS)
def test_kernel_within_1e9_of_two_pass_reference(kind, path):
    p = family(kind)
    if path == "one piece":
        check(p, threads=1)
    else:  # pieces of 2 windows over 2 threads
        check(np.concatenate([p] * 3), threads=2, piece_rows=2 * L)


def test_pieces_and_threads_do_not_change_a_bit():
    """The rows are the same bit for bit however the work is cut up."""
    p = family("offset-large-wiggle", n=23 * L + 13)
    one = stiffness_batch(p, L, M, threads=1)
    for threads, piece_rows in [(1, 3 * L), (2, L), (3, 4 * L + 7), (5, 2 * L), (2, 10**6)]:
        many = stiffness_batch(p, L, M, threads=threads, piece_rows=piece_rows)
        for name in ("stiffness", "axes", "frame", "gains", "valid"):
            np.testing.assert_array_equal(
                getattr(one, name), getattr(many, name), err_msg=f"{name} {threads} {piece_rows}"
            )


@settings(max_examples=40, deadline=None)
@given(
    dims=st.integers(0, 3),
    equal=st.booleans(),
    amp=st.floats(0.01, 0.6),
    offset=st.floats(-2.0, 2.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_degenerate_wiggles(dims, equal, amp, offset, seed):
    """0-3 wiggle directions, equal amplitudes (repeated eigenvalues) or not, any offset."""
    rng = np.random.default_rng(seed)
    n = 260
    t = np.arange(n) / 100.0
    r = Rotation.random(random_state=seed).as_matrix()
    comps = np.zeros((n, 3))
    for d in range(dims):
        a = amp if equal else amp * rng.uniform(0.3, 1.0)
        comps[:, d] = a * np.sin(2 * np.pi * (1.0 + 0.5 * d) * t + rng.uniform(0, 2 * np.pi))
    p = offset + comps @ r.T
    check(p, threads=1)
