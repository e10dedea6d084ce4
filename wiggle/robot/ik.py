"""Inverse kinematics along a trajectory: joint positions that put the tool on each pose.

Damped least squares on the 6D pose error, warm-started from the previous sample so the
joint path is continuous along the trajectory, with the redundancy (7 joints, 6 constraints)
pulled toward the arm's ready pose in the Jacobian's null space and the joints kept inside
their limits. A pose the arm cannot reach is refused with its time and how far off the
nearest reach was.

Shapes: positions (N, 3) m; rotations (N, 3, 3) tool to base; joint paths (N, 7) rad.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wiggle.errors import InputError
from wiggle.robot.model import Arm

#: A pose counts as reached within this position error (m) ...
POSITION_TOLERANCE_M = 1e-4
#: ... and this orientation error (rad).
ORIENTATION_TOLERANCE_RAD = 1e-3
#: Damping of the least-squares step (m, rad).
DAMPING = 1e-3
#: Iterations for the first pose (from the ready pose) and for each next one (warm start).
FIRST_ITERATIONS, NEXT_ITERATIONS = 400, 60
#: Gain of the pull toward the ready pose in the null space, per iteration.
NULLSPACE_GAIN = 0.05
#: Keep this far (rad) inside each joint limit.
LIMIT_MARGIN_RAD = 0.02
#: Flange down: the tool's z along the base's -z, x along x. As a quaternion (x, y, z, w)
#: and as the rotation matrix (tool to base).
FLANGE_DOWN = (1.0, 0.0, 0.0, 0.0)
FLANGE_DOWN_MATRIX = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class JointPath:
    """The joint positions (N, 7) rad along the trajectory, and the worst residual errors."""

    q: np.ndarray
    position_error_m: float
    orientation_error_rad: float


def rotation_error(r_target: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) rad, base frame, that turns ``r`` into ``r_target``."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r_target @ r.T).as_rotvec()


def solve_pose(
    arm: Arm, position: np.ndarray, rotation: np.ndarray, q0: np.ndarray, iterations: int
) -> tuple[np.ndarray, float, float]:
    """Joint positions (7,) for one pose, from ``q0``; with the final errors (m, rad)."""
    lo = arm.limits.q_min + LIMIT_MARGIN_RAD
    hi = arm.limits.q_max - LIMIT_MARGIN_RAD
    q = np.clip(np.array(q0, dtype=float), lo, hi)
    eye6, eye7 = np.eye(6), np.eye(7)
    for _ in range(iterations):
        x, r = arm.tool_pose(q)
        e = np.concatenate([position - x, rotation_error(rotation, r)])
        if np.linalg.norm(e[:3]) < 0.1 * POSITION_TOLERANCE_M and (
            np.linalg.norm(e[3:]) < 0.1 * ORIENTATION_TOLERANCE_RAD
        ):
            break
        j = arm.jacobian()
        jjt = j @ j.T
        pinv = j.T @ np.linalg.solve(jjt + DAMPING**2 * eye6, eye6)
        step = pinv @ e + (eye7 - pinv @ j) @ (NULLSPACE_GAIN * (arm.ready - q))
        q = np.clip(q + step, lo, hi)
    x, r = arm.tool_pose(q)
    return (
        q,
        float(np.linalg.norm(position - x)),
        float(np.linalg.norm(rotation_error(rotation, r))),
    )


def follow_trajectory(
    arm: Arm,
    t: np.ndarray,
    position: np.ndarray,
    orientation: np.ndarray | None,
    source: str | None = None,
) -> JointPath:
    """:func:`follow` for orientations as (N, 4) quaternions (x, y, z, w); None: flange
    down (what a profile recorded without an orientation is simulated and drawn with)."""
    if orientation is None:
        rotations = np.tile(FLANGE_DOWN_MATRIX, (len(t), 1, 1))
    else:
        from scipy.spatial.transform import Rotation

        rotations = Rotation.from_quat(np.asarray(orientation, dtype=float)).as_matrix()
    return follow(arm, t, position, rotations, source=source)


def follow(
    arm: Arm,
    t: np.ndarray,
    positions: np.ndarray,
    rotations: np.ndarray,
    q_start: np.ndarray | None = None,
    source: str | None = None,
) -> JointPath:
    """Joint positions along a trajectory, continuous from sample to sample.

    Parameters
    ----------
    t : (N,) s, for the error message.
    positions : (N, 3) m, base frame.
    rotations : (N, 3, 3), tool to base.
    q_start : where the first solve starts (default: the ready pose).
    source : the file the trajectory came from, for the error message.

    Raises
    ------
    InputError
        at the first pose the arm cannot reach (its time and the distance left).
    """
    n = len(t)
    path = np.empty((n, 7))
    q = arm.ready if q_start is None else q_start
    worst_p = worst_r = 0.0
    for i in range(n):
        q, err_p, err_r = solve_pose(
            arm, positions[i], rotations[i], q, FIRST_ITERATIONS if i == 0 else NEXT_ITERATIONS
        )
        if err_p > POSITION_TOLERANCE_M or err_r > ORIENTATION_TOLERANCE_RAD:
            # A retry from the ready pose: a warm start can lead into a joint limit.
            q_retry, p2, r2 = solve_pose(
                arm, positions[i], rotations[i], arm.ready, FIRST_ITERATIONS
            )
            if p2 <= POSITION_TOLERANCE_M and r2 <= ORIENTATION_TOLERANCE_RAD and i == 0:
                q, err_p, err_r = q_retry, p2, r2
            else:
                raise InputError(
                    source,
                    f"the arm ({arm.path.name}) cannot reach the pose at t = {t[i]:.3f} s, "
                    f"position ({positions[i][0]:.3f}, {positions[i][1]:.3f}, {positions[i][2]:.3f}) m: "
                    f"the nearest reach is {min(err_p, p2) * 1000:.1f} mm and "
                    f"{np.degrees(min(err_r, r2)):.2f} deg off (place the trajectory with --at)",
                )
        path[i] = q
        worst_p, worst_r = max(worst_p, err_p), max(worst_r, err_r)
    return JointPath(path, worst_p, worst_r)
