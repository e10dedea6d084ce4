"""The arm's inertia along a trajectory, for the damping of an export.

For each sample, the joint positions that put the tool on its pose (inverse kinematics,
continuous along the path: :func:`wiggle.robot.ik.follow`) and the operational-space inertia
there, ``Λ₆ = (J M⁻¹ Jᵀ)⁻¹`` (:meth:`wiggle.robot.model.Arm.operational_space_inertia`). The
inverse kinematics runs on at most :data:`RATE_HZ` samples per second; between them Λ₆ is
interpolated linearly (a convex combination of SPD matrices is SPD), as the inertia changes
with the arm's configuration, far more slowly than a 1 kHz command. The translational inertia
``Λ = (J_v M⁻¹ J_vᵀ)⁻¹`` follows from it: ``J_v M⁻¹ J_vᵀ`` is the translational block of
``Λ₆⁻¹`` (:func:`wiggle.export.damping.translational_inertia`).

Shapes: t (N,) s, position (N, 3) m, orientation (N, 4) (x, y, z, w) or None (flange down),
Λ₆ (N, 6, 6) (kg, kg m, kg m²; translation first, row-major), Λ (N, 3, 3) kg.
"""

from __future__ import annotations

import numpy as np

from wiggle.robot.ik import follow_trajectory
from wiggle.robot.model import Arm

#: The inverse kinematics' sample rate along the trajectory, Hz.
RATE_HZ = 100.0


class InertiaAlongPath:
    """``Λ₆(q(t))`` of ``arm`` at each sample (callable), for ``ExportOptions.robot_inertia``.

    Parameters
    ----------
    arm : the robot.
    source : what the sidecar names as the inertia's source (default: the model file).
    """

    def __init__(self, arm: Arm, source: str | None = None) -> None:
        self.arm = arm
        self.source = source or f"robot model {arm.path} (translational operational-space inertia)"

    def __call__(
        self, t: np.ndarray, position: np.ndarray, orientation: np.ndarray | None
    ) -> np.ndarray:
        n = len(t)
        # Every sample at most 1 / RATE_HZ apart, the last one always.
        keep = [0]
        for i in range(1, n):
            if t[i] - t[keep[-1]] >= 1.0 / RATE_HZ - 1e-12:
                keep.append(i)
        if keep[-1] != n - 1:
            keep.append(n - 1)
        index = np.array(keep)
        quats = None if orientation is None else orientation[index]
        path = follow_trajectory(self.arm, t[index], position[index], quats)
        lam = np.array([self.arm.operational_space_inertia(q) for q in path.q])
        if len(index) == n:
            return lam
        flat = lam.reshape(len(index), 36)
        out = np.empty((n, 36))
        for c in range(36):
            out[:, c] = np.interp(t, t[index], flat[:, c])
        out = out.reshape(n, 6, 6)
        return 0.5 * (out + np.swapaxes(out, 1, 2))
