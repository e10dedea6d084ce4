"""Stiffness, compliance axes and principal frame (eqs. 3-5) against an independent computation."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import method_args, ref_gamma, ref_stiffness, ref_window
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.spatial.transform import Rotation

from wiggle.method.kernel import LiveStiffness, stiffness_batch
from wiggle.method.stiffness import compliance_semi_axes, stiffness_from_covariance, stiffness_gain
from wiggle.params import MethodParams

M = MethodParams()  # the paper's values: sigma 0.0707-0.3 m, K 100-1000 N/m, 100 Hz, 1 s
ARGS = method_args(M)
KMIN, KMAX = M.k_min_n_per_m, M.k_max_n_per_m
K_ATOL = 1e-8 * KMAX


def random_rotation(rng) -> np.ndarray:
    return Rotation.random(random_state=rng).as_matrix()


def perturbations(kind: str, n: int, seed: int) -> np.ndarray:
    """Perturbation arrays of the kinds the method must handle."""
    rng = np.random.default_rng(seed)
    if kind == "random":
        return rng.normal(scale=[0.25, 0.12, 0.05], size=(n, 3)) @ random_rotation(rng).T
    if kind == "planar":  # motion in the plane spanned by two random directions
        r = random_rotation(rng)
        uv = rng.normal(scale=[0.2, 0.1], size=(n, 2))
        return uv @ r[:, :2].T + 0.3 * r[:, 2]
    if kind == "single-axis":
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        return np.outer(0.2 * np.sin(np.arange(n) * 0.37) + 0.1, axis)
    if kind == "zero":
        return np.tile([0.1, -0.2, 0.3], (n, 1))
    raise ValueError(kind)


# --------------------------------------------------------------------------------------
# eq. 5 and its inverse
# --------------------------------------------------------------------------------------


def test_gain_hand_computed_values():
    sigma = np.array([0.0, 0.0707, 0.1, 0.172611, 0.3, 0.5])
    want = [ref_gamma(s, *ARGS) for s in sigma]
    np.testing.assert_allclose(stiffness_gain(sigma, M), want, rtol=1e-12)
    # eq. 5 corrected: small wiggles -> K_max, large wiggles -> K_min
    assert stiffness_gain(np.array(0.0), M) == KMAX
    assert stiffness_gain(np.array(1.0), M) == KMIN
    assert stiffness_gain(np.array(0.172611), M) == pytest.approx(600.0, abs=1e-3)
    # midpoint of the sigma range gives the midpoint of the stiffness range
    mid = (M.sigma_min_m + M.sigma_max_m) / 2
    assert stiffness_gain(np.array(mid), M) == pytest.approx((KMIN + KMAX) / 2, rel=1e-12)


def test_semi_axes_invert_gain_on_the_range():
    sigma = np.linspace(M.sigma_min_m, M.sigma_max_m, 50)
    np.testing.assert_allclose(compliance_semi_axes(stiffness_gain(sigma, M), M), sigma, atol=1e-12)
    assert compliance_semi_axes(np.array(KMAX + 10), M) == pytest.approx(M.sigma_min_m)
    assert compliance_semi_axes(np.array(KMIN - 10), M) == pytest.approx(M.sigma_max_m)


# --------------------------------------------------------------------------------------
# K, axes, frame, quaternion vs the independent computation
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["random", "planar", "single-axis", "zero"])
@pytest.mark.parametrize("seed", [0, 1])
def test_stiffness_matches_reference(kind, seed):
    window, n = 100, 260
    p = perturbations(kind, n, seed)
    b = stiffness_batch(p, window, M)
    want = ref_stiffness(p, window, *ARGS)
    np.testing.assert_allclose(b.stiffness, want, rtol=0, atol=K_ATOL)
    for i in range(window - 1, n, 23):
        ref = ref_window(p[i - window + 1 : i + 1], *ARGS)
        np.testing.assert_allclose(b.axes[i], ref.c, atol=1e-9)
        assert np.all(np.diff(b.axes[i]) <= 1e-15)  # descending


def test_planar_motion_is_stiff_across_the_plane():
    p = perturbations("planar", 200, 3)
    b = stiffness_batch(p, 100, M)
    normal = np.cross(p[5] - p[0], p[9] - p[0])
    normal /= np.linalg.norm(normal)
    for i in range(99, 200, 10):
        np.testing.assert_allclose(b.stiffness[i] @ normal, KMAX * normal, atol=1e-6)
        assert b.axes[i, 2] == pytest.approx(M.sigma_min_m)


def test_single_axis_hand_computed():
    """Wiggle along x only, population std 0.172611 m: K = diag(600, 1000, 1000)."""
    n = 100
    sigma = 0.172611
    x = np.sqrt(2) * sigma * np.sin(2 * np.pi * np.arange(n) / n)  # one full period
    p = np.column_stack([x, np.zeros(n), np.zeros(n)])
    b = stiffness_batch(p, n, M)
    gamma_x = 1000.0 - 900.0 * (sigma - 0.0707) / (0.3 - 0.0707)
    np.testing.assert_allclose(b.stiffness[-1], np.diag([gamma_x, 1000.0, 1000.0]), atol=1e-6)
    np.testing.assert_allclose(b.axes[-1], [sigma, 0.0707, 0.0707], atol=1e-9)
    assert abs(b.frame[-1][:, 0] @ [1.0, 0.0, 0.0]) == pytest.approx(1.0, abs=1e-12)


def test_zero_motion_is_k_max():
    p = perturbations("zero", 150, 0)
    b = stiffness_batch(p, 100, M)
    np.testing.assert_array_equal(b.valid[99:], True)
    np.testing.assert_allclose(b.stiffness[99:], np.broadcast_to(KMAX * np.eye(3), (51, 3, 3)))
    np.testing.assert_allclose(b.axes[99:], M.sigma_min_m)


def test_huge_wiggle_is_k_min():
    rng = np.random.default_rng(2)
    p = rng.normal(scale=5.0, size=(120, 3))
    b = stiffness_batch(p, 100, M)
    np.testing.assert_allclose(
        b.stiffness[99:], np.broadcast_to(KMIN * np.eye(3), (21, 3, 3)), atol=1e-9
    )
    np.testing.assert_allclose(b.axes[99:], M.sigma_max_m)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_principal_frame(seed):
    window, n = 100, 180
    p = perturbations("random", n, seed)
    b = stiffness_batch(p, window, M)
    for i in range(window - 1, n, 9):
        ref = ref_window(p[i - window + 1 : i + 1], *ARGS)
        r = b.frame[i]
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        lam_desc = ref.lam[::-1]
        for k in range(3):  # column k: eigenvector of the window covariance for axis k
            np.testing.assert_allclose(ref.cov @ r[:, k], lam_desc[k] * r[:, k], atol=1e-12)
        np.testing.assert_allclose(
            b.axes[i],
            np.clip(np.sqrt(np.maximum(lam_desc, 0)), M.sigma_min_m, M.sigma_max_m),
            atol=1e-9,
        )
        gamma_of_axes = np.array([ref_gamma(c, *ARGS) for c in b.axes[i]])
        np.testing.assert_allclose(r @ np.diag(gamma_of_axes) @ r.T, b.stiffness[i], atol=K_ATOL)
        np.testing.assert_allclose(b.gains[i], gamma_of_axes, atol=1e-9)


def test_quaternions_match_frame():
    p = perturbations("random", 250, 4)
    b = stiffness_batch(p, 100, M)
    q = b.rotation
    assert q.shape == (250, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # (x, y, z, w): scipy's order; rebuilding the matrix gives the frame
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), b.frame, atol=1e-10)
    assert np.all(q[:, 3] >= 0)
    # warm-up rows have the identity frame: (0, 0, 0, 1)
    np.testing.assert_allclose(q[:99], np.tile([0.0, 0.0, 0.0, 1.0], (99, 1)), atol=1e-15)


# --------------------------------------------------------------------------------------
# Warm-up
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("window", [3, 10, 100])
def test_warm_up(window):
    rng = np.random.default_rng(window)
    p = rng.normal(scale=0.2, size=(window + 30, 3))
    b = stiffness_batch(p, window, M)
    assert not b.valid[: window - 1].any()
    assert b.valid[window - 1 :].all()
    assert int(np.argmax(b.valid)) == window - 1
    np.testing.assert_array_equal(
        b.stiffness[: window - 1], np.broadcast_to(KMAX * np.eye(3), (window - 1, 3, 3))
    )
    # the first valid sample is already the full window's stiffness
    ref = ref_window(p[:window], *ARGS)
    np.testing.assert_allclose(b.stiffness[window - 1], ref.k, atol=K_ATOL)


def test_shorter_than_a_window_is_all_warm_up():
    p = np.random.default_rng(0).normal(scale=0.3, size=(40, 3))
    b = stiffness_batch(p, 100, M)
    assert not b.valid.any()
    np.testing.assert_array_equal(b.stiffness, np.broadcast_to(KMAX * np.eye(3), (40, 3, 3)))


def test_empty_input():
    b = stiffness_from_covariance(np.zeros((0, 6)), M)
    assert b.stiffness.shape == (0, 3, 3) and b.valid.shape == (0,)
    assert b.rotation.shape == (0, 4)


# --------------------------------------------------------------------------------------
# Streaming (live) path == batch path
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "offset,scale",
    [(np.zeros(3), 0.15), (np.array([1.0, 0.0, 0.0]), 3e-4)],
    ids=["centred", "offset-1m"],
)
def test_live_equals_batch(offset, scale):
    rng = np.random.default_rng(9)
    window, n = 100, 333
    p = offset + rng.normal(scale=scale, size=(n, 3)) * [1.0, 0.6, 0.3]
    # make parts of it large enough to be in the interpolation range
    p[150:260] += rng.normal(scale=0.2, size=(110, 3))
    batch = stiffness_batch(p, window, M)
    live = LiveStiffness(window, M)
    assert live.window == window
    rows = [live.push(x) for x in p]
    # one sample per push (a one-row batch or a single sample: either shape is accepted)
    k = np.array([np.reshape(r.stiffness, (3, 3)) for r in rows])
    valid = np.array([bool(np.reshape(r.valid, ())) for r in rows])
    axes = np.array([np.reshape(r.axes, 3) for r in rows])
    frame = np.array([np.reshape(r.frame, (3, 3)) for r in rows])
    np.testing.assert_array_equal(valid, batch.valid)
    assert np.max(np.abs(k - batch.stiffness)) <= 1e-9 * KMAX
    assert np.max(np.abs(axes - batch.axes)) <= 1e-9 * M.sigma_max_m
    np.testing.assert_allclose(k, ref_stiffness(p, window, *ARGS), rtol=0, atol=K_ATOL)
    # the live frame is a rotation, long axis first, rebuilding K
    np.testing.assert_allclose(np.linalg.det(frame), 1.0, atol=1e-12)
    for i in range(window - 1, n, 17):
        gamma = np.array([ref_gamma(c, *ARGS) for c in axes[i]])
        np.testing.assert_allclose(frame[i] @ np.diag(gamma) @ frame[i].T, k[i], atol=K_ATOL)


# --------------------------------------------------------------------------------------
# Properties
# --------------------------------------------------------------------------------------

quaternions = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=30, deadline=None)
@given(q=quaternions, seed=st.integers(0, 2**32 - 1))
def test_rotation_equivariance(q, seed):
    """Perturbations rotated by R give R K R^T."""
    r = Rotation.from_quat(np.array(q) / np.linalg.norm(q)).as_matrix()
    rng = np.random.default_rng(seed)
    window, n = 20, 45
    p = rng.normal(scale=rng.uniform(0.02, 0.4, size=3), size=(n, 3)) + rng.normal(size=3)
    k = stiffness_batch(p, window, M).stiffness
    k_rot = stiffness_batch(p @ r.T, window, M).stiffness
    want = np.einsum("ij,njk,lk->nil", r, k, r)
    assert np.max(np.abs(k_rot - want)) <= 1e-7 * KMAX


def _perturbation_arrays():
    """Arbitrary (N, 3) arrays: random, offsets, constant, repeated rows, planar, tiny, huge."""
    n = st.integers(1, 40)

    def build(args):
        kind, rows, seed, offset, scale = args
        rng = np.random.default_rng(seed)
        if kind == "random":
            p = rng.normal(scale=scale, size=(rows, 3))
        elif kind == "constant":
            p = np.zeros((rows, 3))
        elif kind == "two-values":
            p = rng.integers(0, 2, size=(rows, 3)) * scale
        elif kind == "planar":
            p = rng.normal(scale=scale, size=(rows, 3))
            p[:, rng.integers(0, 3)] = 0.0
        else:  # line
            p = np.outer(rng.normal(size=rows), rng.normal(size=3)) * scale
        return p + offset

    return st.tuples(
        st.sampled_from(["random", "constant", "two-values", "planar", "line"]),
        n,
        st.integers(0, 2**32 - 1),
        hnp.arrays(np.float64, 3, elements=st.floats(-1e3, 1e3)),
        st.sampled_from([1e-6, 1e-3, 0.05, 0.2, 1.0, 100.0]),
    ).map(build)


@settings(max_examples=80, deadline=None)
@given(p=_perturbation_arrays(), window=st.integers(3, 12))
def test_k_is_spd_with_eigenvalues_in_range(p, window):
    b = stiffness_batch(p, window, M)
    k = b.stiffness
    assert np.isfinite(k).all()
    np.testing.assert_allclose(k, np.swapaxes(k, 1, 2), rtol=0, atol=1e-9 * KMAX)
    w = np.linalg.eigvalsh(k)
    assert np.all(w >= KMIN * (1 - 1e-9))
    assert np.all(w <= KMAX * (1 + 1e-9))
    assert np.all(w > 0)
    assert np.all(b.axes >= M.sigma_min_m * (1 - 1e-9))
    assert np.all(b.axes <= M.sigma_max_m * (1 + 1e-9))
    want = ref_stiffness(p, window, *ARGS)
    assert np.max(np.abs(k - want)) <= 1e-6 * KMAX


@pytest.mark.parametrize("kind", ["circle", "octahedron"])
def test_repeated_eigenvalues(kind):
    """Equal variances: K is still well defined and the frame still a rotation rebuilding K."""
    if kind == "circle":  # x-y circle, 0.2 m radius: variances 0.02, 0.02, 0
        a = 2 * np.pi * np.arange(100) / 100
        p = np.column_stack([0.2 * np.cos(a), 0.2 * np.sin(a), np.zeros(100)])
        sigma = 0.2 / np.sqrt(2)
        g = 1000.0 - 900.0 * (sigma - 0.0707) / (0.3 - 0.0707)
        want_k, want_axes = np.diag([g, g, 1000.0]), [sigma, sigma, 0.0707]
    else:  # +-a along each axis: covariance a^2/3 I
        a = 0.3
        p = np.tile(np.vstack([a * np.eye(3), -a * np.eye(3)]), (5, 1))
        sigma = a / np.sqrt(3)
        g = 1000.0 - 900.0 * (sigma - 0.0707) / (0.3 - 0.0707)
        want_k, want_axes = g * np.eye(3), [sigma] * 3
    b = stiffness_batch(p, len(p), M)
    np.testing.assert_allclose(b.stiffness[-1], want_k, atol=1e-6)
    np.testing.assert_allclose(b.axes[-1], want_axes, atol=1e-9)
    r = b.frame[-1]
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    gamma = np.array([ref_gamma(c, *ARGS) for c in b.axes[-1]])
    np.testing.assert_allclose(r @ np.diag(gamma) @ r.T, want_k, atol=1e-6)
    np.testing.assert_allclose(Rotation.from_quat(b.rotation[-1]).as_matrix(), r, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(
    arr=hnp.arrays(
        np.float64,
        st.tuples(st.integers(3, 30), st.just(3)),
        elements=st.floats(-2.0, 2.0, allow_subnormal=False),
    ),
    window=st.integers(3, 8),
)
def test_hypothesis_matches_reference(arr, window):
    assume(len(arr) >= window)
    b = stiffness_batch(arr, window, M)
    want = ref_stiffness(arr, window, *ARGS)
    assert np.max(np.abs(b.stiffness - want)) <= 1e-7 * KMAX


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_non_finite_sample_makes_its_windows_invalid_and_stiff(axis, bad):
    """Any coordinate: the windows holding the sample are not valid and get K = K_max I."""
    window, n = 10, 120
    p = np.random.default_rng(axis).normal(scale=0.05, size=(n, 3))
    p[40, axis] = bad
    b = stiffness_batch(p, window, M)
    holding = np.arange(40, 40 + window)
    assert not b.valid[holding].any()
    stiff = b.stiffness[~b.valid]
    np.testing.assert_array_equal(stiff, np.broadcast_to(M.k_max_n_per_m * np.eye(3), stiff.shape))
    assert np.isfinite(b.stiffness).all() and np.isfinite(b.frame).all()
    assert b.valid[window - 1 : 40].all() and b.valid[80:].all()


def test_out_must_be_c_contiguous():
    cov = np.tile([1e-3, 2e-3, 3e-3, 0.0, 0.0, 0.0], (4, 1))
    out = stiffness_from_covariance(cov, M)  # fills a fresh batch
    strided = type(out)(
        out.stiffness.copy(),
        out.axes.copy(),
        np.zeros((4, 3, 3)).transpose(0, 2, 1),
        out.gains.copy(),
        out.valid.copy(),
        out.covariance.copy(),
        out.rotation.copy(),
    )
    with pytest.raises(ValueError, match="C-contiguous"):
        stiffness_from_covariance(cov, M, out=strided)


def test_the_batch_carries_the_window_covariance_it_came_from():
    """Sigma per row against numpy's own covariance of the window (population form)."""
    from wiggle.method.kernel import stiffness_batch

    rng = np.random.default_rng(5)
    p = rng.normal(scale=[0.2, 0.05, 0.1], size=(700, 3))
    L = 100
    batch = stiffness_batch(p, L, M, threads=1, piece_rows=256)
    for i in (L - 1, L, 333, 699):
        want = np.cov(p[i - L + 1 : i + 1].T, bias=True)
        np.testing.assert_allclose(batch.covariance[i], want, rtol=1e-10, atol=1e-15)
    assert not batch.covariance[: L - 1].any()  # warm-up: no window, zeros


def test_the_kernel_quaternions_are_those_of_its_frames_bit_for_bit():
    """Fused into the kernel's pass, the quaternions are the same bits as
    quaternion_from_matrix of the frames it writes (and scipy agrees to rounding)."""
    from scipy.spatial.transform import Rotation

    from wiggle.method.kernel import stiffness_batch
    from wiggle.method.rotations import quaternion_from_matrix

    rng = np.random.default_rng(9)
    p = (
        rng.normal(scale=[0.2, 0.1, 0.05], size=(5000, 3))
        @ Rotation.random(random_state=3).as_matrix()
    )
    batch = stiffness_batch(p, 100, M, threads=2, piece_rows=700)
    np.testing.assert_array_equal(batch.rotation, quaternion_from_matrix(batch.frame))
    want = Rotation.from_matrix(batch.frame).as_quat()
    want *= np.where(want[:, 3:] < 0, -1.0, 1.0)
    np.testing.assert_allclose(batch.rotation, want, atol=1e-12)


@pytest.mark.parametrize("from_row", [0, 1, 99, 100])
def test_the_kernel_leaves_the_rows_before_from_row_and_computes_the_rest_the_same(from_row):
    """compute discards a chunk's lead rows (the window before it), so the kernel need not
    compute them; the rows it does compute are the same bits as with every row."""
    from wiggle.method.kernel import BatchKernel
    from wiggle.method.stiffness import empty_batch

    rng = np.random.default_rng(11)
    p = rng.normal(scale=[0.2, 0.1, 0.05], size=(3000, 3))
    with BatchKernel(100, M, 1, piece_rows=700) as kernel:
        full = kernel(p, empty_batch(len(p)))
        out = empty_batch(len(p))
        for a in (out.stiffness, out.axes, out.gains, out.covariance, out.rotation, out.frame):
            a[...] = np.nan
        kernel(p, out, from_row=from_row)
    for name in ("stiffness", "axes", "gains", "covariance", "rotation", "frame", "valid"):
        got, want = getattr(out, name), getattr(full, name)
        assert got[from_row:].tobytes() == want[from_row:].tobytes(), name
        if name != "valid":
            assert np.isnan(got[:from_row]).all(), name
    with pytest.raises(ValueError, match="from_row"):
        BatchKernel(100, M, 1)(p, empty_batch(len(p)), from_row=101)
