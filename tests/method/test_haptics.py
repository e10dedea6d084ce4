"""Haptic feedback (eqs. 6-9) and the device mapping (eq. 1) against hand computations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from wiggle.method.haptics import (
    haptic_stiffness,
    marker_from_device,
    perturbation_from_device,
    restoring_force,
)
from wiggle.params import DeviceParams, HapticParams, MethodParams

M = MethodParams()
H = HapticParams()  # x_hd 0.05 m, f_hd 0.2-0.8 N, clamp 0.88 N

# The touch preset written out from DESIGN.md section 3: x_d -> -y, y_d -> z, z_d -> -x.
E = np.eye(3)
TOUCH_R = np.column_stack([-E[1], E[2], -E[0]])


def k_s_by_hand(k: np.ndarray, kmin=100.0, kmax=1000.0, fmin=0.2, fmax=0.8, xhd=0.05):
    """Eqs. 6-8 via an eigen-decomposition of K."""
    k_hd_min, k_hd_max = fmin / xhd, fmax / xhd  # eq. 6: 4 and 16 N/m
    gamma, q = np.linalg.eigh(k)
    ks = k_hd_min + (k_hd_max - k_hd_min) * (gamma - kmin) / (kmax - kmin)  # eq. 7
    return q @ np.diag(ks) @ q.T  # eq. 8


def random_k(rng) -> np.ndarray:
    q = Rotation.random(random_state=rng).as_matrix()
    return q @ np.diag(rng.uniform(100, 1000, 3)) @ q.T


def test_eq6_values():
    assert H.k_hd_min == pytest.approx(4.0)
    assert H.k_hd_max == pytest.approx(16.0)


def test_k_s_extremes_hand_computed():
    np.testing.assert_allclose(haptic_stiffness(1000.0 * np.eye(3), M, H), 16.0 * np.eye(3))
    np.testing.assert_allclose(haptic_stiffness(100.0 * np.eye(3), M, H), 4.0 * np.eye(3))
    np.testing.assert_allclose(
        haptic_stiffness(np.diag([100.0, 550.0, 1000.0]), M, H), np.diag([4.0, 10.0, 16.0])
    )


@pytest.mark.parametrize("seed", range(5))
def test_k_s_matches_eigen_decomposition(seed):
    rng = np.random.default_rng(seed)
    k = random_k(rng)
    np.testing.assert_allclose(haptic_stiffness(k, M, H), k_s_by_hand(k), atol=1e-10)


def test_k_s_batched_and_other_params():
    rng = np.random.default_rng(7)
    ks = np.stack([random_k(rng) for _ in range(6)]).reshape(2, 3, 3, 3)
    m = MethodParams(k_min_n_per_m=200.0, k_max_n_per_m=1500.0)
    h = HapticParams(max_deviation_m=0.04, force_min_n=0.1, force_max_n=1.0, force_limit_n=2.0)
    got = haptic_stiffness(ks, m, h)
    assert got.shape == (2, 3, 3, 3)
    for idx in np.ndindex(2, 3):
        want = k_s_by_hand(ks[idx], 200.0, 1500.0, 0.1, 1.0, 0.04)
        np.testing.assert_allclose(got[idx], want, atol=1e-10)
    # the input is not modified
    assert not np.shares_memory(got, ks)


def test_force_is_restoring():
    k_s = np.diag([4.0, 10.0, 16.0])
    d = np.array([0.01, -0.02, 0.005])
    f = restoring_force(k_s, d, np.eye(3), force_limit_n=10.0)
    np.testing.assert_allclose(f, [-0.04, 0.2, -0.08])
    assert f @ d < 0  # pulls back toward zero


def test_zero_deviation_gives_zero_force():
    f = restoring_force(16.0 * np.eye(3), np.zeros(3), TOUCH_R, 0.88)
    np.testing.assert_array_equal(f, np.zeros(3))


@pytest.mark.parametrize("frame", ["touch", "quat"])
def test_force_in_device_frame(frame):
    rng = np.random.default_rng(3)
    r = TOUCH_R if frame == "touch" else Rotation.random(random_state=rng).as_matrix()
    k_s = k_s_by_hand(random_k(rng))
    d = rng.normal(scale=0.01, size=(20, 3))
    f = restoring_force(k_s, d, r, force_limit_n=100.0)
    want = np.array([-(r.T @ k_s @ r @ di) for di in d])
    np.testing.assert_allclose(f, want, atol=1e-12)
    assert np.all(np.einsum("ni,ni->n", f, d) < 0)  # restoring in any frame


def test_touch_frame_anisotropic_direction():
    """Stiff only along base x, which the touch device frame maps from -z_d."""
    k_s = np.diag([16.0, 0.0, 0.0])
    f = restoring_force(k_s, np.array([0.0, 0.0, 0.01]), TOUCH_R, 10.0)  # z_d -> -x base
    np.testing.assert_allclose(f, [0.0, 0.0, -0.16], atol=1e-15)
    f = restoring_force(k_s, np.array([0.01, 0.0, 0.0]), TOUCH_R, 10.0)  # x_d -> -y: no force
    np.testing.assert_allclose(f, [0.0, 0.0, 0.0], atol=1e-15)


def test_force_clamped_to_limit():
    k_s = 16.0 * np.eye(3)
    d = np.array([[0.3, 0.4, 0.0], [0.01, 0.0, 0.0], [0.055, 0.0, 0.0]])
    f = restoring_force(k_s, d, np.eye(3), force_limit_n=0.88)
    # 16 * 0.5 = 8 N -> clamped to 0.88 N, same direction
    np.testing.assert_allclose(np.linalg.norm(f[0]), 0.88)
    np.testing.assert_allclose(f[0] / 0.88, [-0.6, -0.8, 0.0])
    np.testing.assert_allclose(f[1], [-0.16, 0.0, 0.0])  # below the limit: untouched
    np.testing.assert_allclose(f[2], [-0.88, 0.0, 0.0])  # exactly at the limit


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-4, 1e-2, 0.05, 1.0]),
    limit=st.floats(0.1, 5.0),
)
def test_force_never_exceeds_limit(seed, scale, limit):
    rng = np.random.default_rng(seed)
    r = Rotation.random(random_state=rng).as_matrix()
    k_s = k_s_by_hand(random_k(rng))
    d = rng.normal(scale=scale, size=(10, 3))
    f = restoring_force(k_s, d, r, limit)
    unclamped = np.array([-(r.T @ k_s @ r @ di) for di in d])
    norms = np.linalg.norm(unclamped, axis=1)
    assert np.all(np.linalg.norm(f, axis=1) <= limit * (1 + 1e-12))
    for fi, ui, ni in zip(f, unclamped, norms, strict=True):
        if ni <= limit:
            np.testing.assert_allclose(fi, ui, atol=1e-12)
        else:
            np.testing.assert_allclose(fi, ui * limit / ni, atol=1e-12)


@pytest.mark.parametrize("frame", ["identity", "touch", (0.0, 0.0, np.sin(0.3), np.cos(0.3))])
def test_perturbation_is_minus_s_r_d(frame):
    rng = np.random.default_rng(1)
    dev = DeviceParams(frame=frame, scale=8.0)
    if frame == "identity":
        r = np.eye(3)
    elif frame == "touch":
        r = TOUCH_R
    else:  # rotation by 0.6 rad about z, written out
        a = 0.6
        r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(dev.rotation, r, atol=1e-12)
    d = rng.normal(scale=0.01, size=(7, 3))
    ee = rng.normal(size=(7, 3))
    p = perturbation_from_device(d, dev)
    np.testing.assert_allclose(p, np.array([-8.0 * r @ di for di in d]), atol=1e-14)
    x_m = marker_from_device(ee, d, dev)
    np.testing.assert_allclose(x_m, ee + np.array([8.0 * r @ di for di in d]), atol=1e-14)
    np.testing.assert_allclose(ee - x_m, p, atol=1e-14)  # eq. 1
