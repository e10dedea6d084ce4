"""The closed loop's modes: the engine's linearised tick against the law linearised by hand,
and the per-axis choice of mode on systems whose modes are known."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

pytest.importorskip("mujoco")

from wiggle.export.damping import damping_double_diagonalisation
from wiggle.robot.controller import Gains, stacked
from wiggle.robot.ik import solve_pose
from wiggle.robot.model import load_arm
from wiggle.robot.modes import ClosedLoop, linearise
from wiggle.robot.run import wxyz


def _hand_linearised(arm, q, k, d, gains: Gains, dt: float) -> np.ndarray:
    """The law at rest, linearised on paper: M q̈ = -Jᵀ K₆ J δq - Jᵀ D₆ J q̇ - N (k_ns δq +
    d_ns q̇), K₆ = diag(K, k_rot/2 I) (the quaternion error's xyz is half the angle),
    D₆ = diag(D, d_rot I), N = I - Jᵀ (J Jᵀ)⁻¹ J; gravity and Coriolis cancel exactly. Then
    the engine's semi-implicit Euler tick: v⁺ = v + dt q̈, q⁺ = q + dt v⁺."""
    j, m = arm.jacobian(q), arm.mass_matrix(q)
    k6 = sl.block_diag(k, 0.5 * gains.rotational_stiffness_n_m_per_rad * np.eye(3))
    d6 = d if d.shape == (6, 6) else sl.block_diag(d, gains.rotational_damping * np.eye(3))
    k_ns = gains.nullspace_stiffness_n_m_per_rad
    n = np.eye(7) - j.T @ np.linalg.solve(j @ j.T, j)
    mk = np.linalg.solve(m, j.T @ k6 @ j + k_ns * n)
    mc = np.linalg.solve(m, j.T @ d6 @ j + 2.0 * np.sqrt(k_ns) * n)
    v_row = np.hstack([-dt * mk, np.eye(7) - dt * mc])
    q_row = np.hstack([np.eye(7), np.zeros((7, 7))]) + dt * v_row
    return np.vstack([q_row, v_row])


@pytest.mark.parametrize("rotated", [False, True])
@pytest.mark.parametrize("full", [False, True])
def test_the_engine_s_tick_is_the_law_linearised_by_hand(rotated, full):
    arm = load_arm("panda")
    position = np.array([0.45, 0.1, 0.35])
    q, _, _ = solve_pose(arm, position, np.diag([1.0, -1.0, -1.0]), arm.ready, 200)
    r = sl.expm(np.cross(np.eye(3), [0.3, -0.5, 0.2])) if rotated else np.eye(3)
    k = r @ np.diag([120.0, 450.0, 900.0]) @ r.T
    d = damping_double_diagonalisation(k, arm.translational_inertia(q), 1.0)
    if full:  # a full D₆, deliberately not symmetric: every block lands where the law says
        rng = np.random.default_rng(7)
        d6 = np.zeros((6, 6))
        d6[:3, :3], d6[3:, 3:] = d, Gains().rotational_damping * np.eye(3)
        d = d6 + rng.uniform(-3.0, 3.0, (6, 6))
    # The equilibrium exactly: the pose the arm is at.
    from scipy.spatial.transform import Rotation

    x_eq, r_eq = arm.tool_pose(q)
    quat = wxyz(Rotation.from_matrix(r_eq).as_quat())
    loop = linearise(arm, Gains(), q, x_eq, quat, stacked(k, d, Gains().rotational_damping))
    expected = _hand_linearised(arm, q, k, d, Gains(), arm.timestep_s)
    np.testing.assert_allclose(loop.a, expected, atol=1e-5 * np.abs(expected).max())
    # The force input: one tick of M⁻¹ J_vᵀ f.
    b_v = arm.timestep_s * np.linalg.solve(arm.mass_matrix(q), arm.jacobian(q)[:3].T)
    np.testing.assert_allclose(loop.b[7:], b_v, rtol=1e-4, atol=1e-9)
    z_hand = np.linalg.eigvals(expected)
    for z in np.linalg.eigvals(loop.a):
        assert np.min(np.abs(z_hand - z)) < 1e-6


def _decoupled(zetas, omegas, dt=1e-3) -> ClosedLoop:
    """Three decoupled unit-mass oscillators along x, y, z, exactly discretised."""
    n = len(zetas)
    a_c = np.zeros((2 * n, 2 * n))
    a_c[:n, n:] = np.eye(n)
    a_c[n:, :n] = -np.diag(np.square(omegas))
    a_c[n:, n:] = -np.diag(2.0 * np.asarray(zetas) * omegas)
    b_c = np.vstack([np.zeros((n, n)), np.eye(n)])
    big = sl.expm(np.block([[a_c, b_c], [np.zeros((n, 3 * n))]]) * dt)
    a, b = big[: 2 * n, : 2 * n], big[: 2 * n, 2 * n :]
    c = np.hstack([np.eye(n), np.zeros((n, n))])
    return ClosedLoop(a, b, c, dt)


def test_a_push_reads_the_mode_it_excites():
    loop = _decoupled([0.3, 0.7, 1.6], [2 * np.pi * 1.5, 2 * np.pi * 0.8, 20.0])
    x, y, z = (loop.along(np.eye(3)[i]) for i in range(3))
    assert x.damping_ratio == pytest.approx(0.3, abs=1e-6)
    assert x.frequency_hz == pytest.approx(1.5, rel=1e-6)
    assert y.damping_ratio == pytest.approx(0.7, abs=1e-6)
    assert y.frequency_hz == pytest.approx(0.8, rel=1e-6)
    # Over-damped: two real poles, ζ 1 each (as MATLAB's damp reports a real pole).
    assert z.damping_ratio == pytest.approx(1.0, abs=1e-9)
    # A diagonal push excites x and y: the less damped one rings.
    assert loop.along(np.array([1.0, 1.0, 0.0])).damping_ratio == pytest.approx(0.3, abs=1e-6)


def test_a_mode_below_the_participation_share_is_not_counted():
    # Along (1, 0.1, 0): the y mode's share of the displacement along it is about 1 %.
    loop = _decoupled([0.9, 0.2, 1.0], [10.0, 10.0, 10.0])
    mode = loop.along(np.array([1.0, 0.1, 0.0]))
    assert mode.damping_ratio == pytest.approx(0.9, abs=1e-6) and mode.share > 0.5


def test_friction_has_no_linearisation():
    arm = load_arm("panda", friction=True)
    with pytest.raises(ValueError, match="friction"):
        linearise(arm, Gains(), arm.ready, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros((3, 15)))


def _critical_step(omega: float, t: np.ndarray) -> np.ndarray:
    """A critically damped unit-mass oscillator's step response per newton."""
    return (1.0 - (1.0 + omega * t) * np.exp(-omega * t)) / omega**2


def test_repeated_poles_of_critical_damping_read_as_one_mode():
    # Exactly critical: each oscillator's two poles coincide (a defective eigenvalue).
    omegas = np.array([4.0, 9.0, 15.0])
    loop = _decoupled([1.0, 1.0, 1.0], omegas)
    for i in range(3):
        mode = loop.along(np.eye(3)[i])
        assert mode.damping_ratio == pytest.approx(1.0, abs=1e-3)
        assert mode.frequency_hz == pytest.approx(omegas[i] / (2 * np.pi), rel=1e-3)
        assert 0.5 < mode.share < 2.0  # not the separate terms' 1e15
    np.testing.assert_allclose(np.diag(loop.steady(np.eye(3))), 1.0 / omegas**2, rtol=1e-9)


def test_the_time_to_the_final_displacement_is_the_step_response_s():
    omegas = np.array([4.0, 9.0, 15.0])
    loop = _decoupled([1.0, 1.0, 1.0], omegas)
    t = np.arange(1, 8001) * 1e-3
    for i in range(3):
        y = _critical_step(omegas[i], t)
        far = np.abs(y - 1.0 / omegas[i] ** 2) > 1e-3 / omegas[i] ** 2
        expected = t[np.flatnonzero(far)[-1]]
        assert loop.steady_after_s(np.eye(3)[i], 8.0) == pytest.approx(expected, abs=2e-3)
    # The slowest of several directions; the horizon when it takes longer.
    assert loop.steady_after_s(np.eye(3), 8.0) == pytest.approx(
        loop.steady_after_s(np.eye(3)[0], 8.0)
    )
    assert loop.steady_after_s(np.eye(3), 0.5) == 0.5


def test_an_unstable_loop_never_settles():
    loop = _decoupled([-0.05, 0.5, 0.5], [5.0, 5.0, 5.0])
    assert not loop.stable
    assert loop.steady_after_s(np.eye(3), 8.0) == 8.0
    assert loop.along(np.eye(3)[0]).damping_ratio == pytest.approx(-0.05, abs=1e-6)
