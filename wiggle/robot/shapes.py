"""The arm's visual geometry at a configuration, as plain arrays any viewer can draw.

The model's capsules and boxes (geom group 1: the arm and the hand; the floor and sites are
left out), posed by MuJoCo's forward kinematics at ``q``. A capsule is given as the end it
starts from, its length along its own +z and its radius (how Rerun's ``Capsules3D`` takes
it); a box by its centre and half sizes. Orientations are quaternions (x, y, z, w), base
frame; lengths in m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from wiggle.robot.model import Arm

#: The geom group the arm's visual geometry is in (MJCF ``group="1"``).
ARM_GROUP = 1


@dataclass(frozen=True)
class ArmShapes:
    """Capsules (C) and boxes (B) of the arm at one configuration.

    Attributes
    ----------
    capsule_start : (C, 3) m, the end each capsule starts from.
    capsule_length : (C,) m, along its +z.
    capsule_radius : (C,) m.
    capsule_quat : (C, 4) (x, y, z, w).
    box_center : (B, 3) m.
    box_half_size : (B, 3) m.
    box_quat : (B, 4) (x, y, z, w).
    """

    capsule_start: np.ndarray
    capsule_length: np.ndarray
    capsule_radius: np.ndarray
    capsule_quat: np.ndarray
    box_center: np.ndarray
    box_half_size: np.ndarray
    box_quat: np.ndarray


def arm_shapes(arm: Arm, q: np.ndarray) -> ArmShapes:
    """The arm's capsules and boxes at joint positions ``q`` (7,) rad."""
    import mujoco

    m, d = arm.model, arm.data
    arm.set_configuration(q)
    mujoco.mj_kinematics(m, d)  # geom poses (set_configuration ran it; explicit for clarity)
    shown = np.flatnonzero(m.geom_group == ARM_GROUP)
    capsules = [g for g in shown if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    boxes = [g for g in shown if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    c_mat = d.geom_xmat[capsules].reshape(-1, 3, 3)
    half = m.geom_size[capsules, 1]
    start = d.geom_xpos[capsules] - half[:, None] * c_mat[:, :, 2]
    b_mat = d.geom_xmat[boxes].reshape(-1, 3, 3)
    return ArmShapes(
        capsule_start=start,
        capsule_length=2.0 * half,
        capsule_radius=m.geom_size[capsules, 0].copy(),
        capsule_quat=Rotation.from_matrix(c_mat).as_quat() if len(capsules) else np.empty((0, 4)),
        box_center=d.geom_xpos[boxes].copy(),
        box_half_size=m.geom_size[boxes].copy(),
        box_quat=Rotation.from_matrix(b_mat).as_quat() if len(boxes) else np.empty((0, 4)),
    )


def shape_points(shapes: ArmShapes) -> np.ndarray:
    """(P, 3) m: both ends of every capsule and every box's centre, what a view fitted to
    the arm must show."""
    axis = (
        Rotation.from_quat(shapes.capsule_quat).as_matrix()[:, :, 2]
        if len(shapes.capsule_quat)
        else np.empty((0, 3))
    )
    ends = shapes.capsule_start + shapes.capsule_length[:, None] * axis
    return np.vstack([shapes.capsule_start, ends, shapes.box_center, np.zeros((1, 3))])
