"""Export mathematics, checked against independent computations: damping models (hand-computed
and closed-loop modes), log-Euclidean resampling, the continuous principal frame, the
Kronander & Billard condition and the clamp."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation
from test_export_support import rot_x, rot_z

from wiggle.export.clamp import clamp_eigenvalues, clamp_profile
from wiggle.export.damping import (
    DampingModel,
    damping_double_diagonalisation,
    damping_scalar_mass,
)
from wiggle.export.frames import track_frames
from wiggle.export.resample import Samples, output_grid, resample, time_scaled
from wiggle.export.stability import kronander_billard
from wiggle.export.targets import TARGETS, markdown_table
from wiggle.method.spd import lambda_max_sym6, sym6


def random_spd(rng, n, lo=100.0, hi=1000.0):
    q = Rotation.random(n, random_state=rng).as_matrix()
    lam = rng.uniform(lo, hi, size=(n, 3))
    k = np.einsum("nij,nj,nkj->nik", q, lam, q)
    return 0.5 * (k + np.swapaxes(k, 1, 2))


# ---------------------------------------------------------------- damping


def test_damping_diagonal_k_by_hand():
    """Diagonal K: D = 2 ζ sqrt(m k_i) on the diagonal, zero elsewhere."""
    k = np.diag([100.0, 400.0, 900.0])[None]
    d = damping_scalar_mass(k, zeta=0.7, mass_kg=2.0)
    expected = np.diag(
        [2 * 0.7 * np.sqrt(2 * 100), 2 * 0.7 * np.sqrt(2 * 400), 2 * 0.7 * np.sqrt(2 * 900)]
    )
    np.testing.assert_allclose(d[0], expected, rtol=1e-13, atol=1e-12)


def test_double_diagonalisation_equals_scalar_formula_for_isotropic_mass():
    rng = np.random.default_rng(1)
    k = random_spd(rng, 50)
    for m in (0.5, 1.0, 3.0):
        a = damping_double_diagonalisation(k, m * np.eye(3), 0.8)
        b = damping_scalar_mass(k, 0.8, m)
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-9)


def test_double_diagonalisation_matches_generalised_eigenproblem():
    """D = Q^T diag(2 ζ sqrt(λ)) Q with Q = V^-1 from scipy.linalg.eigh(K, M), per sample."""
    rng = np.random.default_rng(2)
    k = random_spd(rng, 20)
    a = rng.normal(size=(3, 3))
    m = a @ a.T + 0.5 * np.eye(3)
    d = damping_double_diagonalisation(k, m, 0.6)
    for i in range(len(k)):
        lam, v = scipy.linalg.eigh(k[i], m)
        q = np.linalg.inv(v)
        expected = q.T @ np.diag(2 * 0.6 * np.sqrt(lam)) @ q
        np.testing.assert_allclose(d[i], expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("zeta", [0.3, 0.7, 1.0])
def test_closed_loop_modes_have_damping_ratio_zeta(zeta):
    """Eigenvalues of [[0, I], [-M^-1 K, -M^-1 D]]: each mode's -Re(s)/|s| equals ζ and
    |s| the generalised natural frequency sqrt(λ)."""
    rng = np.random.default_rng(3)
    a = rng.normal(size=(3, 3))
    m = a @ a.T + np.eye(3)
    k = random_spd(rng, 5)
    d = damping_double_diagonalisation(k, m, zeta)
    minv = np.linalg.inv(m)
    for i in range(len(k)):
        sysm = np.block([[np.zeros((3, 3)), np.eye(3)], [-minv @ k[i], -minv @ d[i]]])
        s = np.linalg.eigvals(sysm)
        omega = np.sort(np.sqrt(scipy.linalg.eigh(k[i], m, eigvals_only=True)))
        # critically damped modes are defective: eigenvalues split by ~sqrt(eps)
        tol = 1e-5 if zeta == 1.0 else 1e-9
        np.testing.assert_allclose(-s.real / np.abs(s), zeta, atol=tol)
        np.testing.assert_allclose(np.sort(np.abs(s))[::2], omega, rtol=tol)


def test_damping_model_unit_mass_and_rotational():
    model = DampingModel(damping_ratio=0.5, mass_kg=4.0)
    k = np.diag([100.0, 200.0, 300.0])[None]
    np.testing.assert_allclose(model.unit_mass(k)[0], k[0] / 4.0)
    assert model.rotational_damping(16.0) == pytest.approx(2 * 0.5 * 4.0)


# ---------------------------------------------------------------- resampling


def _samples(t, k, position=None):
    n = len(t)
    if position is None:
        position = np.column_stack([t, 2 * t, -t])
    return Samples(t, position, k, k / 10.0, np.ones(n, dtype=bool), np.arange(n))


def test_log_euclidean_midpoint_is_the_geometric_mean():
    k = np.stack([np.diag([100.0, 400.0, 900.0]), np.diag([400.0, 100.0, 900.0])])
    r = resample(_samples(np.array([0.0, 1.0]), k), rate_hz=2.0)
    assert len(r) == 3
    np.testing.assert_allclose(r.stiffness[1], np.diag([200.0, 200.0, 900.0]), rtol=1e-12)
    np.testing.assert_allclose(r.position[1], [0.5, 1.0, -0.5])


def test_resampling_stays_spd_and_hits_source_samples_exactly():
    rng = np.random.default_rng(4)
    n = 60
    t = np.arange(n) / 100.0
    k = random_spd(rng, n, 100.0, 1000.0)
    s = _samples(t, k)
    r = resample(s, rate_hz=1000.0)
    assert len(r) == (n - 1) * 10 + 1
    lam = np.linalg.eigvalsh(r.stiffness)
    assert lam.min() > 0
    # eigenvalues stay within the neighbours' range (up to rounding)
    assert lam.min() >= np.linalg.eigvalsh(k).min() * (1 - 1e-12)
    assert lam.max() <= np.linalg.eigvalsh(k).max() * (1 + 1e-12)
    np.testing.assert_array_equal(r.stiffness, np.swapaxes(r.stiffness, 1, 2))
    hits = r.source_index >= 0
    assert hits.sum() == n
    np.testing.assert_array_equal(r.source_index[hits], np.arange(n))
    # bit-for-bit copies: time, position, stiffness
    np.testing.assert_array_equal(r.t[hits], t)
    np.testing.assert_array_equal(r.position[hits], s.position)
    np.testing.assert_array_equal(r.stiffness[hits], k)
    assert np.all(np.diff(r.t) > 0)


def test_time_scale_slows_down_and_grid_hits_scaled_samples():
    t = np.arange(11) / 100.0
    k = np.repeat(np.eye(3)[None] * 500.0, 11, axis=0)
    s = time_scaled(_samples(t, k), 2.0)
    np.testing.assert_allclose(s.t, 2.0 * t)
    r = resample(s, rate_hz=100.0)  # grid every 0.01 s, scaled samples every 0.02 s
    assert len(r) == 21
    assert (r.source_index >= 0).sum() == 11
    assert output_grid(np.array([0.0, 0.0299999999]), 100.0).tolist() == [0.0, 0.01, 0.02, 0.03]


# ---------------------------------------------------------------- principal frames


def crossing_rotating_profile(n=401):
    """K = Rz(θ) diag(k1, 500, 900) Rz(θ)ᵀ: k1 rises through 500 (exactly at i = 300) while
    the frame turns by 3.5 rad (past 180°)."""
    i = np.arange(n)
    theta = 3.5 * i / (n - 1)
    k1 = 200.0 + 400.0 * i / (n - 1)
    k = np.stack(
        [
            rot_z(th) @ np.diag([a, 500.0, 900.0]) @ rot_z(th).T
            for th, a in zip(theta, k1, strict=True)
        ]
    )
    return theta, k1, k


def _angle(a, b):
    return np.degrees(Rotation.from_matrix(np.swapaxes(a, -1, -2) @ b).magnitude())


def test_frames_follow_axes_through_a_crossing_and_half_turn():
    theta, k1, k = crossing_rotating_profile()
    f = track_frames(k)
    np.testing.assert_allclose(np.linalg.det(f.rotation), 1.0, atol=1e-12)
    rebuilt = np.einsum("nij,nj,nkj->nik", f.rotation, f.stiffness, f.rotation)
    np.testing.assert_allclose(rebuilt, k, atol=1e-9 * 900)
    # the frame is Rz(θ) itself: no permutation, no sign flip, at any sample (at the exact
    # crossing, i = 300, any frame in the x-y plane is valid and the previous one is kept)
    expected = np.stack([rot_z(th) for th in theta])
    off = _angle(f.rotation, expected)
    assert off.max() < 0.6 and np.delete(off, 300).max() < 1e-6
    np.testing.assert_allclose(f.stiffness[:, 0], k1, atol=1e-7)
    np.testing.assert_allclose(f.stiffness[:, 1], 500.0, atol=1e-7)
    # consecutive frames turn by one step (0.5°; two right after the held crossing sample),
    # quaternions keep their hemisphere
    assert _angle(f.rotation[1:], f.rotation[:-1]).max() < 1.01
    assert np.all(np.einsum("ij,ij->i", f.quaternion[1:], f.quaternion[:-1]) > 0.999)
    np.testing.assert_allclose(Rotation.from_quat(f.quaternion).as_matrix(), f.rotation, atol=1e-12)
    # what it prevents: the sorted eigh frame jumps by 90° at the crossing
    _, v = np.linalg.eigh(k)
    v[..., :, 2] *= np.sign(np.linalg.det(v))[:, None]
    assert _angle(v[1:], v[:-1]).max() > 45.0
    assert f.near_equal[300] and not f.near_equal[0]


def test_frames_keep_previous_frame_when_isotropic_and_start_at_identity():
    r0 = rot_z(0.4) @ rot_x(0.2)
    aniso = r0 @ np.diag([150.0, 400.0, 800.0]) @ r0.T
    cigar = r0 @ np.diag([150.0, 800.0, 800.0]) @ r0.T
    k = np.stack(
        [
            np.diag([300.0, 200.0, 100.0]),
            1000.0 * np.eye(3),
            aniso,
            1000.0 * np.eye(3),
            cigar,
            cigar,
        ]
    )
    f = track_frames(k)
    np.testing.assert_allclose(f.rotation[0], np.eye(3), atol=1e-12)  # diagonal K: R = I
    np.testing.assert_allclose(f.stiffness[0], [300.0, 200.0, 100.0])
    np.testing.assert_allclose(f.rotation[1], f.rotation[0], atol=1e-12)  # isotropic: kept
    np.testing.assert_allclose(f.rotation[3], f.rotation[2], atol=1e-12)
    np.testing.assert_allclose(f.rotation[5], f.rotation[4], atol=1e-12)  # cigar: no spin
    rebuilt = np.einsum("nij,nj,nkj->nik", f.rotation, f.stiffness, f.rotation)
    np.testing.assert_allclose(rebuilt, k, atol=1e-6)


# ---------------------------------------------------------------- stability


def _unit(k, zeta=1.0):
    return k, damping_scalar_mass(k, zeta, 1.0)


def brute_force_margin(t, k, d, alphas):
    """max over intervals and both ends of λ_max(K̇ + αḊ − 2αK), minimised over a grid."""
    dt = np.diff(t)[:, None, None]
    kd, dd = np.diff(k, axis=0) / dt, np.diff(d, axis=0) / dt
    best = np.inf
    for a in alphas:
        m = max(
            np.linalg.eigvalsh(kd + a * dd - 2 * a * k[:-1])[:, -1].max(),
            np.linalg.eigvalsh(kd + a * dd - 2 * a * k[1:])[:, -1].max(),
        )
        best = min(best, m)
    return best


def test_constant_profile_is_stable_with_the_expected_margin():
    t = np.arange(50) / 100.0
    k, d = _unit(np.repeat(np.diag([100.0, 300.0, 900.0])[None], 50, axis=0))
    res = kronander_billard(t, k, d)
    assert res.stable
    # K̇ = Ḋ = 0: margin −2α λ_min(K), best at α → λ_min(D) = 2 sqrt(100) = 20
    assert res.alpha_max == pytest.approx(20.0)
    assert res.margin == pytest.approx(-2 * 20.0 * 100.0, rel=1e-5)


def test_search_finds_the_best_alpha_of_a_varying_profile():
    rng = np.random.default_rng(5)
    n = 80
    t = np.arange(n) / 100.0
    g = 400 + 300 * np.sin(np.linspace(0, 6, n))[:, None] * np.array([1.0, -0.5, 0.2])
    q = Rotation.random(1, random_state=rng).as_matrix()[0]
    k, d = _unit(np.einsum("ij,nj,kj->nik", q, g, q))
    res = kronander_billard(t, k, d)
    grid = np.linspace(res.alpha_max * 1e-6, res.alpha_max * (1 - 1e-6), 400)
    assert res.margin <= brute_force_margin(t, k, d, grid) + 1e-6 * abs(res.margin)
    assert 0 < res.alpha < res.alpha_max


def test_a_stiffness_jump_breaks_the_condition_and_the_clamp_repairs_it():
    t = np.arange(100) / 100.0
    g = np.where(t < 0.5 - 1e-9, 200.0, 1000.0)
    k = g[:, None, None] * np.eye(3)
    res = kronander_billard(t, *_unit(k))
    assert not res.stable
    assert np.flatnonzero(res.interval_margin >= 0).tolist() == [49]  # [0.49, 0.50]
    grid = np.linspace(res.alpha_max * 1e-6, res.alpha_max * (1 - 1e-6), 200)
    assert brute_force_margin(t, *_unit(k), grid) > 0  # no α works: not a search failure
    model = DampingModel()
    fixed, rep = clamp_profile(t, k, model, 100.0, 1000.0)
    assert kronander_billard(t, *_unit(fixed)).stable
    assert rep.clamped_samples == 0
    assert rep.limited_samples > 0 and rep.limited_spans[0].start_s == pytest.approx(0.5)
    changed = np.flatnonzero(np.abs(fixed - k).max(axis=(1, 2)) > 0)
    assert rep.limited_samples == len(changed)
    assert rep.max_change_n_per_m == pytest.approx(
        np.linalg.norm(fixed - k, ord=2, axis=(1, 2)).max()
    )
    # rate limiting only slows the increase: monotone, never above the target, reaches it
    kxx = fixed[:, 0, 0]
    assert np.all(np.diff(kxx) >= -1e-9) and np.all(kxx <= g + 1e-9)
    assert kxx[-1] == pytest.approx(1000.0)
    np.testing.assert_array_equal(fixed[:50], k[:50])


def test_clamp_eigenvalues_only_touches_samples_out_of_bounds():
    r = rot_z(0.3)
    k = np.stack(
        [r @ np.diag([50.0, 500.0, 1200.0]) @ r.T, r @ np.diag([150.0, 500.0, 900.0]) @ r.T]
    )
    out, changed = clamp_eigenvalues(k, 100.0, 1000.0)
    assert changed.tolist() == [True, False]
    np.testing.assert_allclose(np.linalg.eigvalsh(out[0]), [100.0, 500.0, 1000.0])
    np.testing.assert_array_equal(out[1], k[1])


def test_closed_form_lambda_max_matches_eigvalsh():
    rng = np.random.default_rng(6)
    a = rng.normal(size=(2000, 3, 3)) * 1e3
    a = a + np.swapaxes(a, 1, 2)
    a[:5] = 7.0 * np.eye(3)
    a[5:10] = np.diag([1.0, 3.0, 3.0])
    np.testing.assert_allclose(
        lambda_max_sym6(sym6(a)), np.linalg.eigvalsh(a)[:, -1], atol=1e-8 * 1e3
    )


# ---------------------------------------------------------------- targets


def test_targets_carry_their_figures_and_sources():
    assert set(TARGETS) == {"generic", "franka", "franka-internal", "kuka", "fzi", "mayr", "icube"}
    f, fi, k, z = TARGETS["franka"], TARGETS["franka-internal"], TARGETS["kuka"], TARGETS["fzi"]
    # franka_ros compliance_param.cfg (example controller) vs libfranka's internal impedance
    assert (f.k_min_n_per_m, f.k_max_n_per_m, f.k_rot_max, f.rate_hz) == (0.0, 400.0, 30.0, 1000.0)
    assert (fi.k_min_n_per_m, fi.k_max_n_per_m, fi.k_rot_min, fi.k_rot_max) == (
        10.0,
        3000.0,
        1.0,
        300.0,
    )
    assert fi.constant_only and not f.constant_only
    assert f.command_filter.step == 0.005 and f.command_filter.tick_hz == 1000.0
    assert (k.k_min_n_per_m, k.k_max_n_per_m) == (0.0, 5000.0)
    assert z.diagonal_only and k.diagonal_only and f.diagonal_only
    assert (z.k_min_n_per_m, z.k_max_n_per_m, z.k_rot_min, z.k_rot_max) == (
        100.0,
        5000.0,
        5.0,
        200.0,
    )
    assert "ComplianceController.cfg" in " ".join(z.sources)
    m = TARGETS["mayr"]
    # its rate: the robot loop that updates it (a Franka's 1 kHz), not its 500 Hz default
    assert (m.k_max_n_per_m, m.k_rot_max, m.rate_hz) == (1500.0, 100.0, 1000.0)
    assert not TARGETS["icube"].diagonal_only and TARGETS["icube"].k_max_n_per_m is None
    assert TARGETS["generic"].k_max_n_per_m is None
    assert all(t.sources for t in TARGETS.values())
    table = markdown_table()
    assert table.count("\n") == len(TARGETS) + 1 and "setCartesianImpedance" in table


def test_clamp_leaves_rounding_at_a_bound_alone():
    from wiggle.export.clamp import clamp_eigenvalues

    k = np.array([np.diag([1000.0 + 1e-10, 500.0, 100.0 - 1e-11]), np.diag([1200.0, 500.0, 50.0])])
    out, changed = clamp_eigenvalues(k, 100.0, 1000.0)
    assert changed.tolist() == [False, True]
    np.testing.assert_array_equal(out[0], k[0])
    np.testing.assert_allclose(np.sort(np.linalg.eigvalsh(out[1])), [100.0, 500.0, 1000.0])
