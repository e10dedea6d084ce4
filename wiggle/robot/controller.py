"""The Cartesian impedance law real Franka controllers run, one control tick at a time.

The law of franka_ros ``franka_example_controllers/src/cartesian_impedance_example_controller.cpp``
(``update()``) and of matthias-mayr/Cartesian-Impedance-Controller
(``cartesian_impedance_controller.cpp``, ``calculateCommandedTorques``)::

    e   = [x - x_d ; -R (q⁻¹ q_d).xyz]          position and orientation error (6,)
    τ   = Jᵀ (-K₆ e - D₆ J q̇)                   the task: a spring and a damper at the tool
        + (I - Jᵀ J^{T+}) (k_ns (q_ns - q) - 2 sqrt(k_ns) q̇)   the null space, toward q_ns
        + c(q, q̇) + g(q)                          Coriolis and gravity, compensated

with ``K₆ = diag(K(t), k_rot I)`` and ``D₆ = diag(D(t), d_rot I)`` as both controllers hold
them, or a full 6x6 ``D₆(t)`` (its translation-rotation blocks: damping designed on the arm's
6-D operational-space inertia, :func:`wiggle.export.damping.damping_6x6`), the reference twist
zero (as
both controllers have it), the torque rate saturated (1 N m per 1 ms tick, their
``delta_tau_max``) and the torque clipped to the joint limits. On a real Franka the robot adds
g(q) itself; in the engine the controller adds it, so the engine compensates nothing.

Every array is allocated once: a tick does no allocation beyond numpy's small temporaries.
Conventions: quaternions in MuJoCo's (w, x, y, z) order inside this module only; SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wiggle.robot.model import Arm

try:  # the clip ufunc itself: np.clip's Python wrapper costs four times its work here
    from numpy._core.umath import clip as _clip
except ImportError:  # numpy < 2
    from numpy.core.umath import clip as _clip

#: franka_example_controllers' torque rate limit: 1 N m per 1 kHz tick.
DELTA_TAU_MAX_N_M_PER_S = 1000.0


@dataclass(frozen=True)
class Gains:
    """The parts of the law the profile does not set.

    Attributes
    ----------
    rotational_stiffness_n_m_per_rad : k_rot (the export's default, libfranka's example: 10).
    rotational_damping_n_m_s_per_rad : d_rot (default 2 sqrt(k_rot), unit rotational inertia,
        as the export writes it).
    nullspace_stiffness_n_m_per_rad : k_ns (franka_example_controllers' default 0.5).
    """

    rotational_stiffness_n_m_per_rad: float = 10.0
    rotational_damping_n_m_s_per_rad: float | None = None
    nullspace_stiffness_n_m_per_rad: float = 0.5

    @property
    def rotational_damping(self) -> float:
        if self.rotational_damping_n_m_s_per_rad is not None:
            return self.rotational_damping_n_m_s_per_rad
        return 2.0 * math.sqrt(self.rotational_stiffness_n_m_per_rad)


class CartesianImpedance:
    """The law above on one arm; :meth:`torque` per tick, from the engine's current state.

    Call it between ``mj_step1`` (kinematics, Jacobian and bias forces of the current state)
    and ``mj_step2``.
    """

    def __init__(self, arm: Arm, gains: Gains, q_nullspace: np.ndarray) -> None:
        import mujoco

        self._mj = mujoco
        self.arm, self.gains = arm, gains
        self.q_nullspace = np.array(q_nullspace, dtype=float)
        nv = arm.model.nv
        # The arm's joints are the model's only dofs in the usual case: MuJoCo's Jacobian
        # rows are then the arm's, with no gather.
        self._direct = nv == 7 and bool(np.array_equal(arm.dofs, np.arange(7)))
        self._jac_full = np.zeros((6, nv))
        self.jacobian = self._jac_full if self._direct else np.zeros((6, 7))
        self._jjt = np.zeros((6, 6))
        self._quat = np.zeros(4)
        self._quat_inv = np.zeros(4)
        self._quat_err = np.zeros(4)
        #: [position error (3); tool twist (6)]: the operand's translational rows act on it.
        self._ev = np.zeros(9)
        self._wrench = np.zeros(6)
        self._r3 = np.zeros(3)
        self._v7, self._u6, self._y6 = np.zeros(7), np.zeros(6), np.zeros(6)
        self._lo7, self._hi7 = np.zeros(7), np.zeros(7)
        self.tau = np.zeros(7)
        self._tau_last = np.zeros(7)
        self._first = True
        self._k_ns = gains.nullspace_stiffness_n_m_per_rad
        self._d_ns = 2.0 * math.sqrt(self._k_ns)
        self._k_rot = gains.rotational_stiffness_n_m_per_rad
        self._dtau = DELTA_TAU_MAX_N_M_PER_S * arm.timestep_s
        self._limit = arm.limits.torque
        self._neg_limit = -arm.limits.torque
        # Views made once: MuJoCo's state arrays stay where they are for the data's life,
        # and a view or an attribute lookup per tick costs a tenth of a microsecond each.
        d = arm.data
        self._xpos, self._xmat = d.site_xpos[arm.site], d.site_xmat[arm.site]
        self._jp, self._jr = self._jac_full[:3], self._jac_full[3:]
        ev, w = self._ev, self._wrench
        self._e, self._tw = ev[:3], ev[3:]
        self._w_lin, self._w_rot = w[:3], w[3:]
        self._err_xyz = self._quat_err[1:]
        if self._direct:
            self._state = (d.qpos, d.qvel, d.qfrc_bias)

    def reset(self) -> None:
        """Forget the last torque (the rate limit starts afresh)."""
        self._first = True

    def torque(self, position_d: np.ndarray, quat_d: np.ndarray, kd: np.ndarray) -> np.ndarray:
        """The joint torques (7,) N m for the commanded pose and impedance.

        Parameters
        ----------
        position_d : (3,) m, the equilibrium position.
        quat_d : (4,) the equilibrium orientation, (w, x, y, z).
        kd : (3, 15) the impedance (:func:`stacked`): ``[K | D_tt | D_tr]`` (the translational
            rows of K₆ and D₆) beside ``[D_rt | D_rr]`` (D₆'s rotational rows); N/m, N s/m,
            N s/rad, N m s/m, N m s/rad; base frame; k_rot comes from the gains.
        """
        # Every line is one call on a preallocated buffer: on arrays this small a numpy or
        # MuJoCo call costs about a microsecond, far more than its arithmetic.
        mj, arm = self._mj, self.arm
        mj.mj_jacSite(arm.model, arm.data, self._jp, self._jr, arm.site)
        if self._direct:
            j = self._jac_full
            q, dq, bias = self._state
        else:
            d = arm.data
            j = self.jacobian
            j[:] = self._jac_full[:, arm.dofs]
            q, dq, bias = d.qpos[arm.qpos], d.qvel[arm.dofs], d.qfrc_bias[arm.dofs]
        w, rot = self._wrench, self._xmat
        np.subtract(self._xpos, position_d, out=self._e)
        np.matmul(j, dq, out=self._tw)
        qc, qd = self._quat, quat_d
        mj.mju_mat2Quat(qc, rot)
        if np.dot(qc, qd) < 0.0:
            np.negative(qc, out=qc)  # the same hemisphere as the target
        mj.mju_negQuat(self._quat_inv, qc)
        mj.mju_mulQuat(self._quat_err, self._quat_inv, qd)
        # w = K₆ e + D₆ J q̇ (the task wrench, sign flipped); e_rot = -R (q⁻¹ q_d).xyz.
        np.matmul(kd[:, :9], self._ev, out=self._w_lin)
        mj.mju_mulMatVec3(self._r3, rot, self._err_xyz)
        np.matmul(kd[:, 9:], self._tw, out=self._w_rot)
        mj.mju_addToScl(self._w_rot, self._r3, -self._k_rot)
        # The null-space torque v - Jᵀ (J Jᵀ)⁻¹ J v, v = k_ns (q_ns - q) - d_ns q̇, without
        # forming the projector; MuJoCo's Cholesky on J Jᵀ.
        v, u, y, jjt = self._v7, self._u6, self._y6, self._jjt
        np.subtract(self.q_nullspace, q, out=v)
        np.multiply(v, self._k_ns, out=v)
        mj.mju_addToScl(v, dq, -self._d_ns)
        mj.mju_mulMatMatT(jjt, j, j)
        mj.mju_cholFactor(jjt, 1e-12)
        np.matmul(j, v, out=u)
        mj.mju_cholSolve(y, jjt, u)
        np.add(w, y, out=w)
        tau = self.tau
        np.matmul(w, j, out=tau)  # Jᵀ w
        np.subtract(v, tau, out=tau)
        np.add(tau, bias, out=tau)
        last, lo, hi = self._tau_last, self._lo7, self._hi7
        if not self._first:
            np.subtract(last, self._dtau, out=lo)
            np.add(last, self._dtau, out=hi)
            _clip(tau, lo, hi, out=tau)
        self._first = False
        _clip(tau, self._neg_limit, self._limit, out=tau)
        np.copyto(last, tau)
        return tau


def stacked(stiffness: np.ndarray, damping: np.ndarray, d_rot: float) -> np.ndarray:
    """The controller's operand (…, 3, 15), C-contiguous: ``[K | D_tt | D_tr | D_rt | D_rr]``.

    Parameters
    ----------
    stiffness : (…, 3, 3) K, N/m.
    damping : (…, 3, 3) D (then ``D₆ = diag(D, d_rot I)``), or (…, 6, 6) the full D₆
        (row-major, translation first).
    d_rot : N m s/rad, the rotational damping beside a 3x3 D.
    """
    stiffness = np.asarray(stiffness, dtype=float)
    damping = np.asarray(damping, dtype=float)
    if damping.shape[-1] == 6:
        d6 = damping
    else:
        d6 = np.zeros((*damping.shape[:-2], 6, 6))
        d6[..., :3, :3] = damping
        d6[..., 3:, 3:] = d_rot * np.eye(3)
    parts = [stiffness, d6[..., :3, :3], d6[..., :3, 3:], d6[..., 3:, :3], d6[..., 3:, 3:]]
    return np.ascontiguousarray(np.concatenate(parts, axis=-1), dtype=float)
