"""Tests for wiggle.method.eig3.eigh3, checked against LAPACK (numpy.linalg.eigh) as the reference."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from wiggle.method.eig3 import eigh3

# Order of the unique components: (xx, yy, zz, xy, xz, yz).
_ROW = np.array([0, 1, 2, 0, 0, 1])
_COL = np.array([0, 1, 2, 1, 2, 2])

# Tolerances relative to the size of each matrix. The solver reaches a few 1e-15; these leave
# room without hiding a loss of half the digits (sqrt(eps) ~ 1e-8) that naive formulas suffer.
EIG_TOL = 1e-12
REC_TOL = 1e-12
ORTHO_TOL = 1e-12
VEC_TOL = 1e-10


def full(a6: np.ndarray) -> np.ndarray:
    """(..., 6) unique components -> (..., 3, 3) symmetric matrices."""
    a6 = np.asarray(a6, dtype=float)
    m = np.empty((*a6.shape[:-1], 3, 3))
    m[..., _ROW, _COL] = a6
    m[..., _COL, _ROW] = a6
    return m


def six(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6), symmetrising first so rounding cannot make the input asymmetric."""
    m = 0.5 * (m + np.swapaxes(m, -1, -2))
    return m[..., _ROW, _COL]


def rotations(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) from quaternions (N, 4) of any nonzero norm."""
    q = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    a, b, c, d = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)], -1),
            np.stack([2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)], -1),
            np.stack([2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d], -1),
        ],
        -2,
    )


def random_rotations(n: int, seed: int) -> np.ndarray:
    return rotations(np.random.default_rng(seed).standard_normal((n, 4)))


def with_spectrum(lam: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """Unique components of R diag(lam) R^T for each row."""
    return six(np.einsum("nij,nj,nkj->nik", rot, lam, rot))


def row_scale(x: np.ndarray) -> np.ndarray:
    """Largest absolute value over the trailing axes, with 1 for all-zero rows."""
    s = np.max(np.abs(x.reshape(x.shape[0], -1)), axis=1)
    return np.where(s > 0, s, 1.0)


def check_against_lapack(a6: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Assert every property that does not depend on the choice of eigenvector basis."""
    a6 = np.asarray(a6, dtype=float)
    A = full(a6)
    w, v = eigh3(a6)
    w_ref = np.linalg.eigh(A)[0]

    assert w.shape == (a6.shape[0], 3) and v.shape == (a6.shape[0], 3, 3)
    assert np.isfinite(w).all() and np.isfinite(v).all()
    assert (np.diff(w, axis=1) >= 0).all(), "eigenvalues not ascending"

    escale = row_scale(w_ref)
    ascale = row_scale(a6)
    np.testing.assert_array_less(np.max(np.abs(w - w_ref), axis=1) / escale, EIG_TOL)

    gram = np.einsum("nki,nkj->nij", v, v)
    np.testing.assert_array_less(np.max(np.abs(gram - np.eye(3)), axis=(1, 2)), ORTHO_TOL)
    np.testing.assert_allclose(np.linalg.det(v), 1.0, atol=ORTHO_TOL)

    # Scale before multiplying so that matrices near the overflow threshold stay finite.
    As = A / ascale[:, None, None]
    ws = w / ascale[:, None]
    rec = np.einsum("nik,nk,njk->nij", v, ws, v)
    np.testing.assert_array_less(np.max(np.abs(rec - As), axis=(1, 2)), REC_TOL)
    resid = np.einsum("nij,njk->nik", As, v) - v * ws[:, None, :]
    np.testing.assert_array_less(np.max(np.linalg.norm(resid, axis=1), axis=1), REC_TOL)
    return w, v


def check_vectors_match(v: np.ndarray, v_ref: np.ndarray, tol: float = VEC_TOL) -> None:
    """Columns agree with the reference up to the sign of each column."""
    sign = np.sign(np.einsum("nik,nik->nk", v, v_ref))
    sign[sign == 0] = 1.0
    err = np.max(np.abs(v - v_ref * sign[:, None, :]), axis=(1, 2))
    np.testing.assert_array_less(err, tol)


def check_spectral_function(a6: np.ndarray) -> None:
    """exp(A / s) from eigh3 equals the one from LAPACK, however degenerate the spectrum."""
    A = full(a6)
    s = row_scale(np.linalg.eigvalsh(A))
    w, v = eigh3(a6)
    w_ref, v_ref = np.linalg.eigh(A)
    f = np.einsum("nik,nk,njk->nij", v, np.exp(w / s[:, None]), v)
    f_ref = np.einsum("nik,nk,njk->nij", v_ref, np.exp(w_ref / s[:, None]), v_ref)
    np.testing.assert_array_less(np.max(np.abs(f - f_ref), axis=(1, 2)), 1e-12 * np.e)


# --- generic matrices ------------------------------------------------------------------------


def test_random_matrices_match_lapack() -> None:
    a6 = np.random.default_rng(0).standard_normal((3000, 6))
    _, v = check_against_lapack(a6)
    w_ref, v_ref = np.linalg.eigh(full(a6))
    gap = np.min(np.diff(w_ref, axis=1), axis=1) / row_scale(w_ref)
    sep = gap > 1e-3  # eigenvectors are only determined up to O(eps / gap)
    assert sep.sum() > 2500
    check_vectors_match(v[sep], v_ref[sep])


def test_well_separated_rotated_spectra_give_lapack_vectors() -> None:
    rng = np.random.default_rng(1)
    lam = np.sort(rng.uniform(-1, 1, (500, 3)), axis=1)
    lam[:, 1] = lam[:, 0] + 0.1 + rng.uniform(0, 1, 500)
    lam[:, 2] = lam[:, 1] + 0.1 + rng.uniform(0, 1, 500)
    a6 = with_spectrum(lam, random_rotations(500, 2))
    _, v = check_against_lapack(a6)
    check_vectors_match(v, np.linalg.eigh(full(a6))[1], tol=1e-13)


def test_spectral_function_of_random_matrices() -> None:
    check_spectral_function(np.random.default_rng(3).standard_normal((1000, 6)))


# --- degenerate and badly scaled families, each checked explicitly -----------------------------

N_ROT = 400
_rng = np.random.default_rng(4)
_u = _rng.standard_normal((N_ROT, 3))

FAMILIES = {
    "diag(1,1,2)": np.array([[1.0, 1.0, 2.0, 0.0, 0.0, 0.0]]),
    "diag(1,2,2)": np.array([[1.0, 2.0, 2.0, 0.0, 0.0, 0.0]]),
    "diag(1,2,1)": np.array([[1.0, 2.0, 1.0, 0.0, 0.0, 0.0]]),
    "rotated (1,1,2)": with_spectrum(
        np.tile([1.0, 1.0, 2.0], (N_ROT, 1)), random_rotations(N_ROT, 5)
    ),
    "rotated (-2,1,1)": with_spectrum(
        np.tile([-2.0, 1, 1], (N_ROT, 1)), random_rotations(N_ROT, 6)
    ),
    "diag(1,1+1e-9,2)": np.array([[1.0, 1.0 + 1e-9, 2.0, 0.0, 0.0, 0.0]]),
    "rotated (1,1+1e-9,2)": with_spectrum(
        np.tile([1.0, 1.0 + 1e-9, 2.0], (N_ROT, 1)), random_rotations(N_ROT, 7)
    ),
    "rotated (1,2-1e-13,2)": with_spectrum(
        np.tile([1.0, 2.0 - 1e-13, 2.0], (N_ROT, 1)), random_rotations(N_ROT, 8)
    ),
    "rotated near triple": with_spectrum(
        np.tile([1.0, 1.0 + 1e-12, 1.0 + 3e-12], (N_ROT, 1)), random_rotations(N_ROT, 9)
    ),
    "zero": np.zeros((3, 6)),
    "multiples of I": np.array([[c, c, c, 0.0, 0.0, 0.0] for c in (1.0, -3.5, 0.1, 1e-300, 1e300)]),
    "rotated 0.1 I": with_spectrum(np.full((N_ROT, 3), 0.1), random_rotations(N_ROT, 10)),
    "rank 1 u u^T": six(_u[:, :, None] * _u[:, None, :]),
    "rank 1 rotated (0,0,-3)": with_spectrum(
        np.tile([-3.0, 0.0, 0.0], (N_ROT, 1)), random_rotations(N_ROT, 11)
    ),
    "rank 2 planar (0,a,b)": with_spectrum(
        np.c_[np.zeros(N_ROT), _rng.standard_normal((N_ROT, 2))], random_rotations(N_ROT, 12)
    ),
    "rank 2 planar (0,1,1)": with_spectrum(
        np.tile([0.0, 1.0, 1.0], (N_ROT, 1)), random_rotations(N_ROT, 13)
    ),
    "equal gaps (-1,0,1)": with_spectrum(
        np.tile([-1.0, 0.0, 1.0], (N_ROT, 1)), random_rotations(N_ROT, 14)
    ),
    "tiny entries 1e-8": 1e-8 * _rng.standard_normal((N_ROT, 6)),
    "huge entries 1e6": 1e6 * _rng.standard_normal((N_ROT, 6)),
    "extreme entries 1e-300": 1e-300 * _rng.standard_normal((N_ROT, 6)),
    "extreme entries 1e300": 1e300 * _rng.standard_normal((N_ROT, 6)),
    "1e6 I + O(1)": np.array([1e6, 1e6, 1e6, 0.0, 0.0, 0.0]) + _rng.standard_normal((N_ROT, 6)),
    "I + 1e-200 off-diagonal": np.array([[1.0, 1.0, 1.0, 1e-200, 0.0, 0.0]]),
    "diagonal, mixed magnitudes": np.array([[1e10, 1.0, 1e-10, 0.0, 0.0, 0.0]]),
}


@pytest.mark.parametrize("name", list(FAMILIES))
def test_degenerate_family(name: str) -> None:
    a6 = FAMILIES[name]
    check_against_lapack(a6)
    check_spectral_function(a6)


@pytest.mark.parametrize(
    "diag",
    [
        (1.0, 1.0, 2.0),
        (2.0, 1.0, 2.0),
        (1.0, 1.0 + 1e-9, 2.0),
        (3.0, 1.0, 2.0),
        (1e10, 1.0, 1e-10),
        (0.0, 0.0, 0.0),
        (5.0, 5.0, 5.0),
    ],
)
def test_diagonal_input_gives_canonical_vectors(diag: tuple[float, float, float]) -> None:
    w, v = eigh3(np.array([*diag, 0.0, 0.0, 0.0]))
    # Accuracy is normwise, like LAPACK's bound: small eigenvalues carry absolute errors of
    # order eps * max|a| (1e-10 next to 1e10 is not resolved to full relative precision).
    atol = 4e-16 * max(1.0, max(diag))
    np.testing.assert_allclose(w, np.sort(diag), rtol=0, atol=atol)
    # Each column is a signed unit vector e_j whose diagonal entry is the eigenvalue.
    np.testing.assert_allclose(np.abs(v) @ np.ones(3), 1.0, atol=1e-13)
    np.testing.assert_allclose(np.max(np.abs(v), axis=0), 1.0, atol=1e-13)
    np.testing.assert_allclose(np.array(diag)[np.argmax(np.abs(v), axis=0)], w, rtol=0, atol=atol)


def test_well_separated_eigenvectors_of_degenerate_neighbours() -> None:
    """The isolated eigenvector of a (nearly) double eigenvalue still matches LAPACK."""
    for lam, seed in (([1.0, 1.0, 2.0], 15), ([1.0, 1.0 + 1e-9, 2.0], 16), ([-3.0, 0.0, 0.0], 17)):
        a6 = with_spectrum(np.tile(lam, (N_ROT, 1)), random_rotations(N_ROT, seed))
        _, v = eigh3(a6)
        v_ref = np.linalg.eigh(full(a6))[1]
        k = 2 if lam[2] - lam[1] > lam[1] - lam[0] else 0
        check_vectors_match(v[:, :, k : k + 1], v_ref[:, :, k : k + 1], tol=1e-13)


# --- randomised spectra with repeats, near repeats and zeros -------------------------------------


@st.composite
def structured_matrices(draw: st.DrawFn) -> np.ndarray:
    # Magnitudes are kept away from the subnormal range, where the input itself carries only a
    # few significant bits and no solver can meet relative tolerances.
    base = st.one_of(st.just(0.0), st.floats(1e-6, 1.0), st.floats(-1.0, -1e-6))
    x, y, z = draw(base), draw(base), draw(base)
    delta = draw(st.sampled_from([0.0, 1e-15, 1e-12, 1e-9, 1e-6, 1e-3]))
    kind = draw(st.sampled_from(["generic", "pair", "triple", "zero", "zero pair"]))
    lam = {
        "generic": [x, y, z],
        "pair": [x, x + delta, y],
        "triple": [x, x + delta, x + 2 * delta],
        "zero": [0.0, y, z],
        "zero pair": [0.0, delta, z],
    }[kind]
    scale = 10.0 ** draw(st.integers(-8, 8))
    quat = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(4)])
    if np.linalg.norm(quat) < 1e-3:
        quat = np.array([1.0, 0.0, 0.0, 0.0])
    return with_spectrum(scale * np.array([lam]), rotations(quat[None]))


@settings(max_examples=300, deadline=None)
@given(structured_matrices())
def test_structured_spectra_against_lapack(a6: np.ndarray) -> None:
    check_against_lapack(a6)
    check_spectral_function(a6)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=6, max_size=6),
    st.integers(-300, 300),
)
def test_arbitrary_components_against_lapack(comp: list[float], exponent: int) -> None:
    assume(max(map(abs, comp)) > 1e-3)
    check_against_lapack(np.array([comp]) * 10.0**exponent)


# --- scale invariance ----------------------------------------------------------------------------


@pytest.mark.parametrize("scale", [2.0**-1000, 1e-300, 1e-150, 1e-8, 1.0, 1e6, 1e150, 2.0**1000])
def test_scale_invariance(scale: float) -> None:
    rng = np.random.default_rng(18)
    lam = rng.choice([0.0, 1.0, 1.0 + 1e-9, -2.0], size=(300, 3))
    a6 = with_spectrum(lam, random_rotations(300, 19))
    w_ref = np.linalg.eigh(full(a6))[0]
    w, _ = eigh3(scale * a6)
    err = np.max(np.abs(w / scale - w_ref), axis=1)
    np.testing.assert_array_less(err, EIG_TOL * row_scale(w_ref))
    check_against_lapack(scale * a6)


def test_negation_reverses_spectrum() -> None:
    a6 = np.random.default_rng(20).standard_normal((500, 6))
    w_ref = np.linalg.eigh(full(a6))[0]
    w, _ = eigh3(-a6)
    np.testing.assert_allclose(w, -w_ref[:, ::-1], rtol=0, atol=EIG_TOL * np.abs(a6).max())


# --- batching, shapes and input handling ---------------------------------------------------------


def test_batches_spanning_several_chunks_with_mixed_special_rows() -> None:
    rng = np.random.default_rng(21)
    n = 20000  # more than two internal chunks
    a6 = rng.standard_normal((n, 6))
    special = rng.choice(n, 600, replace=False)
    a6[special[:100]] = 0.0
    a6[special[100:200]] = [2.5, 2.5, 2.5, 0.0, 0.0, 0.0]
    a6[special[200:300]] *= 1e-200
    a6[special[300:400]] *= 1e200
    a6[special[400:500]] = with_spectrum(
        np.tile([1.0, 1.0, 3.0], (100, 1)), random_rotations(100, 22)
    )
    a6[special[500:]] = [1.0, 1.0, 1.0, 1e-100, 0.0, 0.0]
    check_against_lapack(a6)


def test_output_shapes_dtype_and_layout() -> None:
    a6 = np.random.default_rng(23).standard_normal((7, 6))
    w, v = eigh3(a6)
    assert w.shape == (7, 3) and v.shape == (7, 3, 3)
    assert w.dtype == np.float64 and v.dtype == np.float64
    assert w.flags.c_contiguous and v.flags.c_contiguous

    w1, v1 = eigh3(a6[3])
    assert w1.shape == (3,) and v1.shape == (3, 3)
    w_ref = np.linalg.eigvalsh(full(a6[3]))
    np.testing.assert_allclose(w1, w_ref, atol=EIG_TOL * np.abs(w_ref).max())

    wb, vb = eigh3(a6[:6].reshape(2, 3, 6))
    assert wb.shape == (2, 3, 3) and vb.shape == (2, 3, 3, 3)

    w0, v0 = eigh3(np.empty((0, 6)))
    assert w0.shape == (0, 3) and v0.shape == (0, 3, 3)


def test_accepts_lists_integers_float32_and_strided_input() -> None:
    w, _ = eigh3([[2, 2, 3, 1, 0, 0]])
    np.testing.assert_allclose(w, [[1.0, 3.0, 3.0]], atol=1e-14)
    a6 = np.random.default_rng(24).standard_normal((40, 12))[:, ::2]
    w_ref = np.linalg.eigh(full(a6))[0]
    np.testing.assert_allclose(eigh3(a6)[0], w_ref, atol=1e-12 * np.abs(a6).max())
    w32, _ = eigh3(a6.astype(np.float32))
    assert w32.dtype == np.float64
    w_ref32 = np.linalg.eigh(full(a6.astype(np.float32).astype(np.float64)))[0]
    np.testing.assert_allclose(w32, w_ref32, atol=1e-12 * np.abs(a6).max())


def test_no_floating_point_warnings_for_finite_input() -> None:
    a6 = np.concatenate([FAMILIES[k] for k in FAMILIES])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        eigh3(a6)


def test_non_finite_rows_give_nan_and_leave_other_rows_alone() -> None:
    a6 = np.random.default_rng(25).standard_normal((6, 6))
    a6[1, 2] = np.nan
    a6[4, 0] = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        w, v = eigh3(a6)
    assert np.isnan(w[[1, 4]]).all() and np.isnan(v[[1, 4]]).all()
    good = [0, 2, 3, 5]
    check_against_lapack(a6[good])
    np.testing.assert_allclose(w[good], np.linalg.eigh(full(a6[good]))[0], atol=1e-13)


@pytest.mark.parametrize("bad", [np.ones(5), np.ones((4, 3, 3)), np.float64(1.0)])
def test_rejects_wrong_shapes(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="6"):
        eigh3(bad)


def test_rejects_complex_input() -> None:
    with pytest.raises(TypeError):
        eigh3(np.ones(6, dtype=complex))
