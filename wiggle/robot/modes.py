"""The closed loop's modes at a held command: the damping ratio as a property of modes.

A push's response along one axis of a 7-joint arm is not a second-order system: the tool's
translation couples to its rotation (the operational-space inertia's off-diagonal block) and
to the null space, so a second-order fit along an axis (:mod:`wiggle.robot.probes`) reads a
blend of several modes. The damping ratio proper belongs to a mode. Here the engine's own
control tick (the law of :mod:`wiggle.robot.controller`, then ``mj_step``) is linearised at
the held equilibrium by central differences, state ``x = (q, q̇)`` (14,) of the arm's
joints::

    x_{k+1} ≈ A x_k + B f        A (14, 14), B (14, 3): f a force (N) at the tool point
    y_k     = C x_k              C = [J_v 0] (3, 14): the tool point's displacement, m

and each eigenvalue ``z`` of A gives a pole ``s = ln(z) / dt`` with natural frequency
``|s|`` and damping ratio ``ζ = -Re(s) / |s|`` (1 for a real pole, as MATLAB's ``damp``
reports it). A push along ``u`` excites mode i with the share ``|γ_i α_i / (1 - z_i)| /
|y_ss|`` of the steady displacement (``γ = uᵀ C V``, ``α = V⁻¹ B u``): the step response's
term in ``z_i^k`` (poles within :data:`CLUSTER` of each other summed as one mode: critical
damping repeats poles). Along each axis the figure is the least-damped mode carrying at
least :data:`PARTICIPATION` of the response: what rings when that axis is pushed.

Friction (MuJoCo's ``frictionloss``, a constraint) has no linearisation: frictionless only.
Conventions: SI units; quaternions (w, x, y, z) as MuJoCo takes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wiggle.robot.controller import CartesianImpedance, Gains
from wiggle.robot.model import Arm

#: A mode counts along an axis when its term carries this share of the steady displacement.
PARTICIPATION = 0.1
#: :meth:`ClosedLoop.steady_after_s`: a push has reached its final displacement when it is
#: within this share of it (a twentieth of the 2 % settling band).
RESIDUE = 0.001
#: Poles closer than this (relative) are one mode (:meth:`ClosedLoop.shares`).
CLUSTER = 1e-3
#: Points on the circle of each mode's spectral projector (:meth:`ClosedLoop.shares`).
CONTOUR_POINTS = 64
#: Central-difference steps: joint positions (rad), velocities (rad/s), the force (N).
STEP_Q, STEP_DQ, STEP_F = 1e-7, 1e-6, 1e-3


@dataclass(frozen=True)
class AxisMode:
    """The least-damped mode a push along one axis excites.

    Attributes
    ----------
    damping_ratio : ζ of that mode (1 for a real pole).
    frequency_hz : its natural frequency ``|s| / 2π``, Hz.
    share : its term's amplitude over the steady displacement.
    """

    damping_ratio: float
    frequency_hz: float
    share: float


@dataclass(frozen=True)
class ClosedLoop:
    """The linearised tick and its poles.

    Attributes
    ----------
    a : (14, 14) state transition per tick; state (q, q̇) of the arm's joints (rad, rad/s).
    b : (14, 3) the state's response per tick to a force at the tool point, per N.
    c : (3, 14) the tool point's displacement per state, m.
    dt : the tick, s.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    dt: float

    @property
    def stable(self) -> bool:
        """Whether every pole decays (``|z| < 1``)."""
        return bool(np.max(np.abs(np.linalg.eigvals(self.a))) < 1.0)

    def steady(self, directions: np.ndarray) -> np.ndarray:
        """The final displacement (3, m) m per newton of pushes along ``directions`` (m, 3):
        ``C (I - A)⁻¹ B u``, solved directly (not summed over modes)."""
        u = _unit_columns(directions)
        return self.c @ np.linalg.solve(np.eye(len(self.a)) - self.a, self.b @ u)

    def shares(self, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The modes' poles (M,) 1/s and each one's share of a push along ``direction`` (M,).

        A mode is a cluster of eigenvalues ``z`` closer than :data:`CLUSTER` (relative, in
        s): critical damping repeats poles, and a repeated pole has no eigenvector basis (the
        response holds ``t e^(s t)``). So each mode's part of the step response comes from
        its spectral projector ``P = (1/2πi) ∮ (zI - A)⁻¹ dz`` (a circle around it alone,
        trapezoidal rule): ``x_k - x_ss = -A^k x_ss`` has the part ``-A^k P x_ss``, whose
        size at the step, ``|uᵀ C P x_ss|``, over ``|uᵀ C x_ss|`` is the share."""
        u = _unit_columns(direction)[:, 0]
        z = np.linalg.eigvals(self.a).astype(complex)
        poles = np.log(z) / self.dt
        groups: list[list[int]] = []
        for i in np.argsort(np.abs(poles)):
            for g in groups:
                if abs(poles[i] - poles[g[0]]) <= CLUSTER * max(abs(poles[g[0]]), 1e-9):
                    g.append(int(i))
                    break
            else:
                groups.append([int(i)])
        x_ss = np.linalg.solve(np.eye(len(self.a)) - self.a, self.b @ u)
        y_ss = float(u @ self.c @ x_ss)
        n = len(self.a)
        theta = 2.0 * np.pi * (np.arange(CONTOUR_POINTS) + 0.5) / CONTOUR_POINTS
        share = np.empty(len(groups))
        for j, g in enumerate(groups):
            centre = z[g].mean()
            others = np.delete(z, g)
            gap = np.min(np.abs(others - centre)) if len(others) else 1.0
            radius = max(0.5 * gap, 2.0 * float(np.max(np.abs(z[g] - centre))))
            part = np.zeros(n, dtype=complex)
            for w in radius * np.exp(1j * theta):
                part += w * np.linalg.solve((centre + w) * np.eye(n) - self.a, x_ss)
            share[j] = abs(u @ self.c @ (part / CONTOUR_POINTS)) / abs(y_ss)
        return np.array([poles[g].mean() for g in groups]), share

    def steady_after_s(self, directions: np.ndarray, horizon_s: float) -> float:
        """When pushes along ``directions`` (m, 3) have reached their final displacement, s:
        the last time any of them is farther than :data:`RESIDUE` of it (its norm), from the
        linearised tick stepped on (the step responses themselves, so no modal sum can
        mislead it). ``horizon_s`` when it takes longer, or the loop is unstable."""
        if not self.stable:
            return horizon_s
        u = _unit_columns(directions)
        final = self.steady(directions)
        tol = RESIDUE * np.linalg.norm(final, axis=0)
        b = self.b @ u
        x = np.zeros_like(b)
        last = 0
        for k in range(1, round(horizon_s / self.dt) + 1):
            x = self.a @ x + b
            if np.any(np.linalg.norm(self.c @ x - final, axis=0) > tol):
                last = k
        return last * self.dt

    def along(self, direction: np.ndarray) -> AxisMode:
        """The least-damped mode carrying :data:`PARTICIPATION` of a push along ``direction``."""
        poles, share = self.shares(direction)
        zeta = -poles.real / np.maximum(np.abs(poles), 1e-300)
        counted = np.flatnonzero(share >= PARTICIPATION)
        if len(counted) == 0:  # no single mode dominates: the largest one
            counted = np.array([int(np.argmax(share))])
        i = counted[np.argmin(zeta[counted])]
        return AxisMode(float(zeta[i]), float(np.abs(poles[i]) / (2 * np.pi)), float(share[i]))


def _unit_columns(directions: np.ndarray) -> np.ndarray:
    """(3, m) unit columns from (m, 3) or (3,) directions."""
    u = np.atleast_2d(np.asarray(directions, dtype=float)).T
    return u / np.linalg.norm(u, axis=0)


def linearise(
    arm: Arm,
    gains: Gains,
    q_eq: np.ndarray,
    position_d: np.ndarray,
    quat_d: np.ndarray,
    kd: np.ndarray,
) -> ClosedLoop:
    """The controller and engine's tick linearised at rest at ``q_eq`` (7,) rad.

    Parameters
    ----------
    position_d : (3,) m and ``quat_d`` (4,) (w, x, y, z): the held command's pose.
    kd : (3, 15) the impedance held (:func:`~wiggle.robot.controller.stacked`).

    The arm's state is left as :func:`wiggle.robot.run.execute` starts it (reset, then
    ``q_eq``). Raises ValueError for a model with joint friction.
    """
    import mujoco

    if arm.friction:
        raise ValueError("joint friction has no linearisation; load the arm without it")
    m, d = arm.model, arm.data
    controller = CartesianImpedance(arm, gains, q_eq)
    site, body = arm.site, int(m.site_bodyid[arm.site])
    x0 = np.concatenate([np.asarray(q_eq, dtype=float), np.zeros(7)])
    frc = np.zeros(m.nv)

    def tick(x: np.ndarray, force: np.ndarray | None) -> np.ndarray:
        mujoco.mj_resetData(m, d)
        d.qpos[arm.qpos], d.qvel[arm.dofs] = x[:7], x[7:]
        controller.reset()  # the law itself: the torque-rate limit is a large-signal effect
        mujoco.mj_step1(m, d)
        d.qfrc_applied[arm.dofs] = controller.torque(position_d, quat_d, kd)
        if force is not None:
            frc[:] = 0.0
            mujoco.mj_applyFT(m, d, force, np.zeros(3), d.site_xpos[site], body, frc)
            d.qfrc_applied += frc
        mujoco.mj_step2(m, d)
        return np.concatenate([d.qpos[arm.qpos], d.qvel[arm.dofs]])

    a = np.empty((14, 14))
    for j in range(14):
        h = STEP_Q if j < 7 else STEP_DQ
        e = np.zeros(14)
        e[j] = h
        a[:, j] = (tick(x0 + e, None) - tick(x0 - e, None)) / (2.0 * h)
    b = np.empty((14, 3))
    for j in range(3):
        f = np.zeros(3)
        f[j] = STEP_F
        b[:, j] = (tick(x0, f) - tick(x0, -f)) / (2.0 * STEP_F)
    c = np.concatenate([arm.jacobian(q_eq)[:3], np.zeros((3, 7))], axis=1)
    mujoco.mj_resetData(m, d)
    d.qpos[arm.qpos] = q_eq
    mujoco.mj_forward(m, d)
    return ClosedLoop(a, b, c, arm.timestep_s)
