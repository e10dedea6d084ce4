"""Sliding-window covariance (eq. 2): batch and streaming against per-window np.cov."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ref_cov
from hypothesis import given, settings
from hypothesis import strategies as st

from wiggle.method import covariance
from wiggle.method.covariance import (
    COMPONENTS,
    BlockCovariance,
    StreamingCovariance,
    to_components,
    to_matrices,
    windowed_covariance,
)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| relative to max |b| (both finite)."""
    scale = float(np.max(np.abs(b)))
    return float(np.max(np.abs(a - b))) / (scale if scale > 0 else 1.0)


def test_components_order_and_round_trip():
    m = np.array([[1.0, 4.0, 5.0], [4.0, 2.0, 6.0], [5.0, 6.0, 3.0]])
    c6 = to_components(m)
    assert c6.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]  # xx, yy, zz, xy, xz, yz
    assert COMPONENTS == ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    np.testing.assert_array_equal(to_matrices(c6), m)
    batch = np.stack([m, 2 * m])
    np.testing.assert_array_equal(to_matrices(to_components(batch)), batch)


@pytest.mark.parametrize("window", [3, 7, 100])
@pytest.mark.parametrize("extra", [0, 1, 55, 250])
def test_batch_matches_np_cov(window, extra):
    rng = np.random.default_rng(window * 1000 + extra)
    p = rng.normal(scale=[0.2, 0.05, 0.1], size=(window + extra, 3)) + np.array([0.3, -0.1, 0.7])
    got = to_matrices(windowed_covariance(p, window))
    want = ref_cov(p, window)
    assert np.isnan(got[: window - 1]).all()
    assert np.isfinite(got[window - 1 :]).all()
    np.testing.assert_allclose(got[window - 1 :], want[window - 1 :], rtol=0, atol=1e-12)


def test_population_form_hand_computed():
    # window [0, 1, 2] along x: mean 1, population variance (1 + 0 + 1) / 3 = 2/3
    p = np.zeros((3, 3))
    p[:, 0] = [0.0, 1.0, 2.0]
    p[:, 1] = [0.0, 0.0, 3.0]  # var: mean 1, (1 + 1 + 4)/3 = 2; cov xy: ((-1)(-1)+0+(1)(2))/3 = 1
    c = windowed_covariance(p, 3)[2]
    np.testing.assert_allclose(c, [2 / 3, 2.0, 0.0, 1.0, 0.0, 0.0], atol=1e-15)


def test_fewer_samples_than_window_is_all_nan():
    p = np.random.default_rng(0).normal(size=(9, 3))
    c = windowed_covariance(p, 10)
    assert c.shape == (9, 6)
    assert np.isnan(c).all()


def test_offset_far_from_centre_is_accurate():
    """Device held 1 m off centre with sub-mm wiggles: no cancellation (1e-9 relative)."""
    rng = np.random.default_rng(5)
    n, window = 1234, 100
    p = np.array([1.0, -0.7, 0.4]) + rng.normal(scale=2e-4, size=(n, 3))
    got = to_matrices(windowed_covariance(p, window))[window - 1 :]
    want = ref_cov(p, window)[window - 1 :]
    assert rel_err(got, want) < 1e-9


def test_long_session_does_not_accumulate_error():
    rng = np.random.default_rng(6)
    n, window = 60_000, 50
    p = 0.5 + rng.normal(scale=1e-3, size=(n, 3)) + np.linspace(0, 3, n)[:, None]
    got = to_matrices(windowed_covariance(p, window))
    for i in (window - 1, n // 2 + 17, n - 1):
        want = np.cov(p[i - window + 1 : i + 1].T, bias=True)
        assert rel_err(got[i], want) < 1e-9, i


def _stream(p: np.ndarray, window: int) -> np.ndarray:
    sc = StreamingCovariance(window)
    rows = []
    for x in p:
        r = sc.push(x)
        rows.append(np.full(6, np.nan) if r is None else r)
    return np.array(rows)


@pytest.mark.parametrize("window,n", [(3, 20), (10, 10), (10, 95), (100, 437)])
def test_streaming_equals_batch(window, n):
    rng = np.random.default_rng(n)
    p = rng.normal(scale=0.1, size=(n, 3)) + np.array([0.2, 0.0, -0.3])
    s = _stream(p, window)
    b = windowed_covariance(p, window)
    assert np.isnan(s[: window - 1]).all()
    assert rel_err(s[window - 1 :], b[window - 1 :]) < 1e-9
    # and both against np.cov
    assert rel_err(to_matrices(s[window - 1 :]), ref_cov(p, window)[window - 1 :]) < 1e-9


def test_streaming_offset_input_equals_batch_and_np_cov():
    rng = np.random.default_rng(11)
    n, window = 555, 100
    p = np.array([1.0, 0.0, 0.0]) + rng.normal(scale=3e-4, size=(n, 3))
    s = _stream(p, window)[window - 1 :]
    b = windowed_covariance(p, window)[window - 1 :]
    assert rel_err(s, b) < 1e-9
    assert rel_err(to_matrices(s), ref_cov(p, window)[window - 1 :]) < 1e-9


def test_streaming_full_flag_and_count():
    sc = StreamingCovariance(4)
    assert not sc.full
    for k in range(3):
        assert sc.push(np.array([k, 0.0, 0.0])) is None
        assert not sc.full
    assert sc.push(np.array([3.0, 0.0, 0.0])) is not None
    assert sc.full and sc.count == 4


def test_streaming_rejects_empty_window():
    with pytest.raises(ValueError):
        StreamingCovariance(0)


def test_prepending_one_window_gives_the_same_rows():
    """A chunk starting at a multiple of L with the L samples before it prepended."""
    rng = np.random.default_rng(8)
    window, n = 20, 333
    p = rng.normal(size=(n, 3))
    whole = windowed_covariance(p, window)
    start = 5 * window
    part = windowed_covariance(p[start - window :], window)[window:]
    np.testing.assert_allclose(part, whole[start:], rtol=1e-12, atol=1e-15)


@settings(max_examples=40, deadline=None)
@given(
    window=st.integers(3, 12),
    extra=st.integers(0, 40),
    seed=st.integers(0, 2**32 - 1),
    offset=st.floats(-50, 50),
    scale=st.sampled_from([1e-4, 1e-2, 1.0]),
)
def test_hypothesis_batch_and_streaming_match_np_cov(window, extra, seed, offset, scale):
    rng = np.random.default_rng(seed)
    p = offset + rng.normal(scale=scale, size=(window + extra, 3))
    want = ref_cov(p, window)[window - 1 :]
    b = to_matrices(windowed_covariance(p, window))[window - 1 :]
    s = to_matrices(_stream(p, window))[window - 1 :]
    tol = 1e-9 * scale**2 + 1e-12 * scale**2
    assert np.max(np.abs(b - want)) <= max(1e-9 * np.max(np.abs(want)), tol)
    assert np.max(np.abs(s - want)) <= max(1e-9 * np.max(np.abs(want)), tol)


@pytest.mark.parametrize("extra", [0, 1, 157])
def test_rows_across_groups_and_a_partial_last_block_match_np_cov(extra):
    """Windows on both sides of the internal group borders, and in a padded last block."""
    window = 100
    step = (covariance.GROUP_SAMPLES // window) * window
    n = window + 2 * step + extra
    rng = np.random.default_rng(extra)
    p = np.array([0.9, -0.4, 0.2]) + rng.normal(scale=[3e-3, 1e-3, 2e-3], size=(n, 3))
    got = to_matrices(windowed_covariance(p, window))
    rows = np.r_[window - 1 : window + 3, step - 2 : step + 203, n - 150 : n]
    want = np.stack([np.cov(p[i - window + 1 : i + 1].T, bias=True) for i in rows])
    assert rel_err(got[rows], want) < 1e-9


def test_block_covariance_refuses_a_segment_longer_than_its_buffers():
    bc = BlockCovariance(10, 50)
    p = np.zeros((61, 3))
    with pytest.raises(ValueError, match="at most 50 rows"):
        bc(p, np.empty((6, 51)))
    with pytest.raises(ValueError):
        bc(p[:10], np.empty((6, 0)))  # no window ends after the first block
    np.testing.assert_array_equal(bc(p[:60], np.empty((6, 50))), 0.0)
