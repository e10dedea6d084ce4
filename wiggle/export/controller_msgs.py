"""Message definitions of the controllers' own packages, registered with ``rosbags``.

ICube-Robotics ``cartesian_control_msgs`` (repository ICube-Robotics/cartesian_controllers_ros2,
commit 7d0f2cdeff0e643e810af77a75ca578d9e388c59, identical on its ``humble`` branch),
copied verbatim from:

* ``cartesian_control_msgs/msg/CompliantFrameTrajectory.msg``
* ``cartesian_control_msgs/msg/CartesianTrajectoryPoint.msg``
* ``cartesian_control_msgs/msg/CartesianCompliance.msg``

Every other type they use is a standard ROS 2 one (``std_msgs``, ``geometry_msgs``,
``builtin_interfaces``), which the stores of ``rosbags`` already hold.
"""

from __future__ import annotations

from typing import Any

COMPLIANT_FRAME_TRAJECTORY = "cartesian_control_msgs/msg/CompliantFrameTrajectory"
CARTESIAN_TRAJECTORY_POINT = "cartesian_control_msgs/msg/CartesianTrajectoryPoint"
CARTESIAN_COMPLIANCE = "cartesian_control_msgs/msg/CartesianCompliance"

ICUBE_MSGS: dict[str, str] = {
    COMPLIANT_FRAME_TRAJECTORY: """\
# The header is used to specify the coordinate frame and the reference time for
# the trajectory durations

std_msgs/Header header

# Array of trajectory points, which describe the positions, velocities,
# accelerations and/or efforts of the Cartesian frame at each time point.

cartesian_control_msgs/CartesianTrajectoryPoint[] cartesian_trajectory_points
cartesian_control_msgs/CartesianCompliance[] compliance_at_points
""",
    CARTESIAN_TRAJECTORY_POINT: """\
std_msgs/Header  header

geometry_msgs/Pose pose
geometry_msgs/Twist velocity
geometry_msgs/Accel acceleration # optional
geometry_msgs/Wrench wrench

# Desired time from the trajectory start to arrive at this trajectory point.
builtin_interfaces/Duration time_from_start
""",
    CARTESIAN_COMPLIANCE: """\
# The header is used to specify the reference frame for the compliance reference
std_msgs/Header  header

# Compliance reference
std_msgs/Float64MultiArray inertia
std_msgs/Float64MultiArray damping
std_msgs/Float64MultiArray stiffness
""",
}


def register_icube(store: Any) -> None:
    """Add the ICube message types to a ``rosbags`` typestore (idempotent)."""
    from rosbags.typesys import get_types_from_msg

    types: dict[str, Any] = {}
    for name, text in ICUBE_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
