"""A 7-joint arm in MuJoCo: its joints, limits, tool site, kinematics and inertia.

The model is an MJCF file: the shipped Franka Panda (``panda``, ``profiles/robots/panda.xml``)
or the user's own, which needs a site named ``end_effector`` (the tool point) whose chain
from the world holds exactly seven hinge joints. Whatever the file says, the simulation
applies the controller's joint torques itself (actuators off), the engine does not
compensate gravity (``gravcomp`` off: the controller does it, as on a real Franka) and
nothing collides (the probes measure the controller, not contacts).

Conventions: SI units (m, rad, kg, N, N m); the base frame is MuJoCo's world frame; rotation
matrices (3, 3) map tool-frame vectors to base-frame ones; Jacobians (6, 7) stack the linear
rows over the angular ones, both in the base frame, at the tool point.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wiggle.errors import InputError
from wiggle.files.presets import resolve
from wiggle.robot.engine import require_mujoco

#: The tool point's site name a model must have.
SITE = "end_effector"
#: Joints of the arm.
JOINTS = 7
#: The Panda's documented torque limits, N m (used where a user's model states none).
PANDA_TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
#: The Panda's documented joint velocity limits, rad/s.
PANDA_VELOCITY_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)


@dataclass(frozen=True)
class ArmLimits:
    """Joint limits, each (7,): positions (rad), velocities (rad/s), torques (N m)."""

    q_min: np.ndarray
    q_max: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray


class Arm:
    """A loaded arm: the MuJoCo model and one data (state) to evaluate kinematics on.

    Parameters
    ----------
    path : the MJCF file.
    friction : keep the model's joint friction (``frictionloss``, ``damping``); else zero.
    tool_offset_m : where the tool point sits along the last body's z axis, m from that
        body's origin (the Panda: the Franka Hand's 0.1034 m past the hand frame); None
        keeps the file's.
    """

    def __init__(self, path: Path, friction: bool = False, tool_offset_m: float | None = None):
        mujoco = require_mujoco()
        self.path = path
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:  # MuJoCo's parse and compile errors
            raise InputError(path, f"not a usable MJCF model: {_first_line(exc)}") from None
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, SITE)
        if site < 0:
            raise InputError(
                path, f"has no site named {SITE!r} (the tool point wiggle drives); add one"
            )
        joints = _chain_joints(model, site)
        if len(joints) != JOINTS or any(
            model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in joints
        ):
            raise InputError(
                path,
                f"the chain to site {SITE!r} has {len(joints)} joints"
                f" ({', '.join(_joint_kinds(model, joints)) or 'none'}); wiggle needs 7 hinges",
            )
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        model.body_gravcomp[:] = 0.0
        self.dofs = np.array([model.jnt_dofadr[j] for j in joints])
        self.qpos = np.array([model.jnt_qposadr[j] for j in joints])
        if not friction:
            model.dof_frictionloss[self.dofs] = 0.0
            model.dof_damping[self.dofs] = 0.0
        self.friction = friction
        if tool_offset_m is not None:
            model.site_pos[site] = (0.0, 0.0, float(tool_offset_m))
        self.model, self.site = model, site
        self.data = mujoco.MjData(model)
        self.limits = _limits(model, joints)
        self.ready = _ready_pose(model, self.qpos, self.limits)
        self._mujoco = mujoco
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._mass = np.zeros((model.nv, model.nv))

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    def set_configuration(self, q: np.ndarray) -> None:
        """Joint positions ``q`` (7,) rad, everything else at rest; kinematics updated."""
        self.data.qpos[self.qpos] = q
        self.data.qvel[:] = 0.0
        self._mujoco.mj_kinematics(self.model, self.data)
        self._mujoco.mj_comPos(self.model, self.data)

    def tool_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics: the tool point (3,) m and its rotation (3, 3) at ``q``."""
        self.set_configuration(q)
        return (
            self.data.site_xpos[self.site].copy(),
            self.data.site_xmat[self.site].reshape(3, 3).copy(),
        )

    def jacobian(self, q: np.ndarray | None = None) -> np.ndarray:
        """(6, 7): tool-point twist per joint rate, linear rows over angular, base frame."""
        if q is not None:
            self.set_configuration(q)
        self._mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)
        return np.vstack([self._jacp[:, self.dofs], self._jacr[:, self.dofs]])

    def mass_matrix(self, q: np.ndarray | None = None) -> np.ndarray:
        """(7, 7) joint-space inertia M(q), kg m^2, the armature included."""
        if q is not None:
            self.set_configuration(q)
            self._mujoco.mj_crb(self.model, self.data)
        self._mujoco.mj_fullM(self.model, self.data, self._mass)
        return self._mass[np.ix_(self.dofs, self.dofs)].copy()

    def operational_space_inertia(self, q: np.ndarray) -> np.ndarray:
        """(6, 6) kg, kg m, kg m^2: ``Λ₆ = (J M⁻¹ Jᵀ)⁻¹`` (Khatib), the tool's inertia with
        its translation and rotation both as the task; linear rows first."""
        j = self.jacobian(q)
        self._mujoco.mj_crb(self.model, self.data)
        lam = np.linalg.inv(j @ np.linalg.solve(self.mass_matrix(), j.T))
        return 0.5 * (lam + lam.T)

    def translational_inertia(self, q: np.ndarray) -> np.ndarray:
        """(3, 3) kg: the translational operational-space inertia at the tool point,
        ``Λ = (J_v M⁻¹ J_vᵀ)⁻¹`` (Khatib; J_v the Jacobian's linear rows), what a force on the
        tool meets when the orientation is free to turn.

        Why not the translational block of :meth:`operational_space_inertia` (the inertia
        with the orientation locked: 12.3 / 4.95 / 6.14 kg on the diagonal for the Panda at
        x = 0.5, z = 0.4 m, flange down, against 3.7 / 2.55 / 5.78 kg here): the controllers
        hold the orientation with a soft spring (10 N m/rad by default), so a push turns the
        tool, and damping designed with the locked block over-damped by 1.1-1.6x in
        ``wiggle simulate`` where this one gave 0.87-1.01 of the requested ratio.
        """
        j = self.jacobian(q)
        self._mujoco.mj_crb(self.model, self.data)
        jv = j[:3]
        lam = np.linalg.inv(jv @ np.linalg.solve(self.mass_matrix(), jv.T))
        return 0.5 * (lam + lam.T)


def load_arm(
    spec: str | Path = "panda", friction: bool = False, tool_offset_m: float | None = None
) -> Arm:
    """The arm in ``spec``: an MJCF file, or the name of a shipped robot (``panda``)."""
    path = resolve(spec, "robot")
    if path.is_dir():
        raise InputError(path, "is a directory, not an MJCF robot model")
    if not path.is_file():
        raise InputError(path, "no such file (an MJCF robot model, or a shipped one: panda)")
    return Arm(path, friction, tool_offset_m)


def _first_line(exc: Exception) -> str:
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def _chain_joints(model, site: int) -> list[int]:  # type: ignore[no-untyped-def]
    """The joints on the way from the world to the site's body, base first."""
    joints: list[int] = []
    body = int(model.site_bodyid[site])
    while body > 0:
        start, count = int(model.body_jntadr[body]), int(model.body_jntnum[body])
        joints[:0] = list(range(start, start + count))
        body = int(model.body_parentid[body])
    return joints


def _joint_kinds(model, joints: list[int]) -> list[str]:  # type: ignore[no-untyped-def]
    names = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
    return [names.get(int(model.jnt_type[j]), "?") for j in joints]


def _limits(model, joints: list[int]) -> ArmLimits:  # type: ignore[no-untyped-def]
    q_min = np.array([model.jnt_range[j, 0] if model.jnt_limited[j] else -np.pi for j in joints])
    q_max = np.array([model.jnt_range[j, 1] if model.jnt_limited[j] else np.pi for j in joints])
    torque = np.array(PANDA_TORQUE_LIMITS)
    # A motor on a joint (gear 1, no bias) states its torque range as its control range.
    for a in range(model.nu):
        j = int(model.actuator_trnid[a, 0])
        if j in joints and model.actuator_ctrllimited[a] and not np.any(model.actuator_biasprm[a]):
            gear = abs(float(model.actuator_gear[a, 0])) or 1.0
            torque[joints.index(j)] = gear * float(np.max(np.abs(model.actuator_ctrlrange[a])))
        elif j in joints and model.actuator_forcelimited[a]:
            torque[joints.index(j)] = float(np.max(np.abs(model.actuator_forcerange[a])))
    return ArmLimits(q_min, q_max, np.array(PANDA_VELOCITY_LIMITS), torque)


def _ready_pose(model, qpos: np.ndarray, limits: ArmLimits) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The nullspace target: the keyframe named ``ready`` (or ``home``), else mid-range."""
    for name in ("ready", "home"):
        for k in range(model.nkey):
            if model.key(k).name == name:
                return np.array(model.key_qpos[k][qpos], dtype=float)
    return 0.5 * (limits.q_min + limits.q_max)
