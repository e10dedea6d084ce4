"""Bag layouts: the topics and messages real controllers subscribe to.

A layout turns the checked output samples into the messages one controller family takes,
so that ``ros2 bag play`` / ``rosbag play`` drives it with no code of the user's (at most a
namespace, ``--namespace``, equal to the controller's name). ``NS`` below is that namespace.

``wiggle`` (ours; ROS 1 and 2)
    ``NS/equilibrium_pose`` ``geometry_msgs/PoseStamped``, ``NS/stiffness`` and
    ``NS/damping`` ``std_msgs/Float64MultiArray`` 6x6 row-major ``[[K, 0], [0, k_rot I]]``
    and ``[[D, 0], [0, d_rot I]]`` (with ``export --robot``: the full D₆ designed on the
    arm's operational-space inertia, :func:`wiggle.export.damping.damping_6x6`). Default NS
    ``/wiggle``. No controller subscribes to these; they are for a controller of the user's.

``mayr`` — matthias-mayr/Cartesian-Impedance-Controller (ROS 1 branch ``ros1``, commit
3c6b616; ROS 2 ``master``, b2a6137; ``src/cartesian_impedance_controller_ros.cpp``)
    ``NS/set_cartesian_stiffness`` ``geometry_msgs/WrenchStamped``: ``force`` = the
    diagonal of K in the controller's root frame (N/m), ``torque`` = the rotational
    stiffness (N·m/rad) — the controller reads no ``frame_id`` and applies them along the
    root frame's axes, so the off-diagonal share of K is lost (refused above
    ``DIAGONAL_LOSS_TOLERANCE`` unless accepted, and recorded); ``NS/reference_pose``
    ``geometry_msgs/PoseStamped`` with ``frame_id`` = ``--frame-id``, the root link of its
    robot description (ROS 1, ros.cpp l.323-327: a pose in another frame is dropped, an
    empty ``frame_id`` is taken as the root; ROS 2, master ros.cpp l.779-806: others are
    transformed with TF); ``NS/set_damping_factors`` ``geometry_msgs/Wrench`` (not stamped):
    the factors ``f_i = D_ii / (2 sqrt(K_ii))`` of its rule ``D = f 2 sqrt(K)``, so it executes
    our damping. Default NS ``/CartesianImpedance_trajectory_controller``, the name in its
    example configuration (ros1 ``res/config/example_controller.yaml`` l.5, spawned by
    ``res/launch/examples.launch`` l.21-25; master the same file l.12-15). Default
    ``frame_id``: empty in ROS 1 (the root, whatever its name), ``world`` in ROS 2 (the root
    of its example robot, ``res/urdf/robot.urdf.xacro`` l.13).

``icube`` — ICube-Robotics ``cartesian_vic_controller`` (cartesian_controllers_ros2, commit
7d0f2cd, ``cartesian_vic_controller/src/cartesian_vic_controller.cpp`` l.326-329; ROS 2 only)
    ``NS/reference_compliant_frame_trajectory``
    ``cartesian_control_msgs/msg/CompliantFrameTrajectory``, one message per sample with one
    point (the controller uses point 0 only and latches the last message;
    ``time_from_start`` is not read): the pose, zero twist, acceleration and wrench, and
    the full 6x6 stiffness, damping and inertia, row-major, expressed in the controller's
    ``vic.frame.id`` (``--stiffness-frame``: the base, or the end-effector). Of the 6x6
    matrices it uses the translational and rotational 3x3 blocks; our coupling blocks are
    zero. Default NS ``/cartesian_impedance_controller``, the name both its example
    configurations give it (``cartesian_vic_controller/config/example_*_config.yaml`` l.1);
    default ``frame_id`` ``iiwa_base``, their base link (``dynamics.base``, l.30), which the
    controller configuration written beside the bag names as ``vic.frame.id`` (the frame
    of the matrices; the examples use the tool frame). The reference twist and acceleration
    are the trajectory's own (:func:`reference_motion`): the law damps the velocity error
    ``ẋ_ref - ẋ`` and feeds ``ẍ_ref`` forward (``vanilla_cartesian_impedance_rule.cpp``
    l.107-121, 220-249), so zeros would make the damping drag on the motion.

``franka`` — franka_ros ``franka_example_controllers`` ``cartesian_impedance_example_controller``
(``src/cartesian_impedance_example_controller.cpp`` l.22-24, develop c11f000), and franka_ros2
(jazzy, v3.4.0) ``~/equilibrium_pose``
    ``NS/equilibrium_pose`` ``geometry_msgs/PoseStamped`` (the controller ignores
    ``frame_id``; the pose is the end-effector's in ``<arm_id>_link0``). The stiffness cannot
    be streamed to it: one isotropic translational and rotational value through
    dynamic_reconfigure (``cfg/compliance_param.cfg``), or per-axis through franka_ros2's
    ``~/set_cartesian_stiffness`` service; the values it could take go into the sidecar.
    Default NS ``/cartesian_impedance_example_controller`` (the example launch file's remap,
    ``launch/cartesian_impedance_example_controller.launch`` l.11). ROS 1 only: franka_ros2's
    controller of that name (jazzy v3.4.0, ``fr3/cartesian_impedance_example_controller.cpp``
    l.197-198, 254-264) overwrites its target position every tick with a built-in periodic
    motion, so a bag would move only the orientation.

Conventions: SI units; quaternions (x, y, z, w); matrices row-major.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wiggle.export.controller_msgs import COMPLIANT_FRAME_TRAJECTORY
from wiggle.export.rosbag import BagTopic, MessageFactory, six_by_six

POSE = "geometry_msgs/msg/PoseStamped"
ARRAY = "std_msgs/msg/Float64MultiArray"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
WRENCH = "geometry_msgs/msg/Wrench"


@dataclass(frozen=True)
class Layout:
    """A controller family's bag interface.

    Attributes
    ----------
    name : the ``--layout`` value.
    description : the controller.
    namespace : the default topic namespace (the controller's usual name).
    ros : the ROS versions the controller exists for.
    diagonal : the controller takes per-axis stiffness only (the rest of K is lost).
    streams_stiffness : whether the stiffness reaches the controller through the bag.
    sources : where the interface comes from.
    target : the ``--target`` whose bounds this controller has (None: any).
    frame_ids : per ROS version, the default ``header.frame_id`` (what its example
        configuration accepts).
    ros_refusal : per ROS version the controller is not driven on, why (one line).
    """

    name: str
    description: str
    namespace: str
    ros: tuple[int, ...]
    diagonal: bool
    streams_stiffness: bool
    sources: tuple[str, ...]
    target: str | None = None
    ros_refusal: dict[int, str] = field(default_factory=dict)
    frame_ids: dict[int, str] = field(default_factory=lambda: {1: "base", 2: "base"})

    def topics(self, namespace: str | None = None) -> tuple[BagTopic, ...]:
        """The topics in the bag, in the order :func:`layout_messages` refers to them."""
        ns = (namespace or self.namespace).rstrip("/")
        names = _TOPICS[self.name]
        return tuple(BagTopic(f"{ns}/{leaf}", msgtype) for leaf, msgtype in names)


_TOPICS: dict[str, tuple[tuple[str, str], ...]] = {
    "wiggle": (("equilibrium_pose", POSE), ("stiffness", ARRAY), ("damping", ARRAY)),
    "mayr": (
        ("reference_pose", POSE),
        ("set_cartesian_stiffness", WRENCH_STAMPED),
        ("set_damping_factors", WRENCH),
    ),
    "icube": (("reference_compliant_frame_trajectory", COMPLIANT_FRAME_TRAJECTORY),),
    "franka": (("equilibrium_pose", POSE),),
}

LAYOUTS: dict[str, Layout] = {
    "wiggle": Layout(
        "wiggle",
        "wiggle's own topics: pose and full 6x6 stiffness and damping, for a controller of yours",
        "/wiggle",
        (1, 2),
        diagonal=False,
        streams_stiffness=True,
        sources=("this module",),
    ),
    "mayr": Layout(
        "mayr",
        "matthias-mayr/Cartesian-Impedance-Controller (ROS 1 and ROS 2)",
        "/CartesianImpedance_trajectory_controller",
        (1, 2),
        diagonal=True,
        streams_stiffness=True,
        sources=(
            "matthias-mayr/Cartesian-Impedance-Controller ros1 3c6b616 "
            "src/cartesian_impedance_controller_ros.cpp l.77-88 (topics), l.318-368 (callbacks)",
            "master b2a6137 src/cartesian_impedance_controller_ros.cpp l.160-178 (ROS 2 topics)",
        ),
        target="mayr",
        frame_ids={1: "", 2: "world"},
    ),
    "icube": Layout(
        "icube",
        "ICube-Robotics cartesian_vic_controller (ROS 2): full 6x6 stiffness, damping, inertia",
        "/cartesian_impedance_controller",
        (2,),
        diagonal=False,
        streams_stiffness=True,
        sources=(
            "ICube-Robotics/cartesian_controllers_ros2 7d0f2cd "
            "cartesian_vic_controller/src/cartesian_vic_controller.cpp l.326-329 (subscription)",
            "cartesian_control_msgs/msg/CompliantFrameTrajectory.msg, CartesianTrajectoryPoint.msg, "
            "CartesianCompliance.msg; src/utils.cpp l.46-67 (36 values, row-major)",
        ),
        target="icube",
        frame_ids={2: "iiwa_base"},
    ),
    "franka": Layout(
        "franka",
        "franka_ros / franka_ros2 cartesian_impedance_example_controller: equilibrium pose only",
        "/cartesian_impedance_example_controller",
        (1,),
        diagonal=True,
        streams_stiffness=False,
        sources=(
            "frankaemika/franka_ros develop c11f000 franka_example_controllers/src/"
            "cartesian_impedance_example_controller.cpp l.22-24 (equilibrium_pose)",
            "franka_example_controllers/cfg/compliance_param.cfg: translational_stiffness "
            "[0, 400] N/m, rotational_stiffness [0, 30] N m/rad, isotropic",
            "frankarobotics/franka_ros2 jazzy v3.4.0 franka_example_controllers/src/fr3/"
            "cartesian_impedance_example_controller.cpp l.112-121 (~/equilibrium_pose, "
            "~/set_cartesian_stiffness)",
        ),
        target="franka",
        frame_ids={1: "panda_link0"},
        ros_refusal={
            2: "franka_ros2's cartesian_impedance_example_controller overwrites its target "
            "position every tick with its own periodic motion (update()), so a bag would move "
            "only the orientation, unsafely: use --ros 1 (franka_ros) or --layout mayr",
        },
    ),
}


@dataclass(frozen=True)
class BagSamples:
    """What a layout publishes, per output sample (all expressed as the controller wants).

    Attributes
    ----------
    stamps_ns : (N,) bag times, ns.
    position : (N, 3) m, base frame.
    orientation : (N, 4) quaternion (x, y, z, w), base frame.
    stiffness, damping : (N, 3, 3) translational K (N/m) and D (N·s/m), in the stiffness
        frame (base, or the end-effector's with ``--stiffness-frame ee``).
    inertia : (3, 3) kg, the mass model (scalar mass: m I).
    k_rot : N·m/rad; d_rot : N·m·s/rad; j_rot : kg·m², the rotational block's values.
    frame_id : ``header.frame_id`` of poses and compliances.
    twist : (N, 6) the reference's velocity, linear (m/s) then angular (rad/s), base frame;
        None: zero.
    accel : (N, 6) its acceleration, m/s² then rad/s², base frame; None: zero.
    damping6 : (N, 6, 6) the full D₆ (the ``wiggle`` layout sends it as its damping
        matrix); None: ``diag(damping, d_rot I)``.
    factor_bounds : the damping factors the controller accepts (Mayr ROS 1: it clamps them),
        sent clamped; None: as they are.
    """

    stamps_ns: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    inertia: np.ndarray
    k_rot: float
    d_rot: float
    j_rot: float
    frame_id: str
    twist: np.ndarray | None = None
    accel: np.ndarray | None = None
    damping6: np.ndarray | None = None
    factor_bounds: tuple[float, float] | None = None


def _central_difference(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``dx/dt`` per sample (N, …): ``(x[i+1] - x[i-1]) / (t[i+1] - t[i-1])`` inside, one-sided
    at the ends; zeros for a single sample."""
    out = np.zeros_like(x, dtype=float)
    if len(t) < 2:
        return out
    out[1:-1] = (x[2:] - x[:-2]) / (t[2:] - t[:-2]).reshape(-1, *([1] * (x.ndim - 1)))
    out[0] = (x[1] - x[0]) / (t[1] - t[0])
    out[-1] = (x[-1] - x[-2]) / (t[-1] - t[-2])
    return out


def reference_motion(
    t: np.ndarray, position: np.ndarray, orientation: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The reference's twist and acceleration, (N, 6) each, from its poses by central
    differences (one-sided at the ends), base frame: linear m/s, m/s²; angular rad/s, rad/s².

    The angular velocity at sample i is the rotation vector of ``R[i+1] R[i-1]ᵀ`` over
    ``t[i+1] - t[i-1]`` (the spatial angular velocity, which ICube's rule compares with the
    robot's twist in the base frame); the accelerations are the same differences of the
    velocities. Conventions: t (N,) s, position (N, 3) m, orientation (N, 4) (x, y, z, w).
    """
    from scipy.spatial.transform import Rotation

    t = np.asarray(t, dtype=float)
    n = len(t)
    linear = _central_difference(t, np.asarray(position, dtype=float))
    angular = np.zeros((n, 3))
    if n >= 2:
        r = Rotation.from_quat(orientation)
        lo = np.r_[0, np.arange(n - 2), n - 2]
        hi = np.r_[1, np.arange(2, n), n - 1]
        angular = (r[hi] * r[lo].inv()).as_rotvec() / (t[hi] - t[lo])[:, None]
    twist = np.hstack([linear, angular])
    return twist, _central_difference(t, twist)


#: The damping factors Mayr's ROS 1 controller accepts: it clamps what it receives
#: (ros1 3c6b616 include/cartesian_impedance_controller/cartesian_impedance_controller_ros.h
#: l.306-307, applied on set_damping_factors, src/cartesian_impedance_controller_ros.cpp
#: l.348-357).
MAYR_ROS1_FACTOR_BOUNDS = (0.001, 2.0)


def damping_factors(stiffness: np.ndarray, damping: np.ndarray) -> np.ndarray:
    """``f_i = D_ii / (2 sqrt(K_ii))``, (N, 3): Mayr's rule ``D = f 2 sqrt(K)`` gives our D."""
    kd = np.diagonal(stiffness, axis1=1, axis2=2)
    dd = np.diagonal(damping, axis1=1, axis2=2)
    return dd / (2.0 * np.sqrt(kd))


def layout_messages(
    layout: Layout, factory: MessageFactory, s: BagSamples
) -> Iterator[tuple[int, int, Any]]:
    """``(topic index, bag time ns, message)`` for every sample, in time order."""
    m = factory
    zero = np.zeros(3)
    rot = np.full(3, s.k_rot)
    factors = damping_factors(s.stiffness, s.damping) if layout.name == "mayr" else None
    if factors is not None and s.factor_bounds is not None:
        factors = np.clip(factors, *s.factor_bounds)  # what the controller executes
    rot_factor = s.d_rot / (2.0 * np.sqrt(s.k_rot)) if s.k_rot > 0 else 1.0
    inertia6 = six_by_six(s.inertia[None], s.j_rot)[0]
    for i, ns in enumerate(s.stamps_ns.tolist()):
        seq = i
        pose = m.pose_stamped(m.header(ns, s.frame_id, seq), s.position[i], s.orientation[i])
        if layout.name in ("wiggle", "franka", "mayr"):
            yield 0, ns, pose
        if layout.name == "wiggle":
            yield 1, ns, m.matrix6(six_by_six(s.stiffness[i : i + 1], s.k_rot)[0])
            d6 = (
                six_by_six(s.damping[i : i + 1], s.d_rot)[0]
                if s.damping6 is None
                else s.damping6[i]
            )
            yield 2, ns, m.matrix6(d6)
        elif layout.name == "mayr":
            k = np.diagonal(s.stiffness[i])
            header = m.header(ns, s.frame_id, seq)
            yield 1, ns, m.wrench_stamped(header, k, rot)
            assert factors is not None
            yield 2, ns, m.wrench(factors[i], np.full(3, rot_factor))
        elif layout.name == "icube":
            yield 0, ns, _compliant_frame(m, s, i, ns, inertia6, zero)


def _compliant_frame(
    m: MessageFactory, s: BagSamples, i: int, ns: int, inertia6: np.ndarray, zero: np.ndarray
) -> Any:
    t = m.types
    header = m.header(ns, s.frame_id)
    point = t["cartesian_control_msgs/msg/CartesianTrajectoryPoint"](
        header=header,
        pose=m.pose(s.position[i], s.orientation[i]),
        velocity=t["geometry_msgs/msg/Twist"](
            linear=m.vector3(zero if s.twist is None else s.twist[i, :3]),
            angular=m.vector3(zero if s.twist is None else s.twist[i, 3:]),
        ),
        acceleration=t["geometry_msgs/msg/Accel"](
            linear=m.vector3(zero if s.accel is None else s.accel[i, :3]),
            angular=m.vector3(zero if s.accel is None else s.accel[i, 3:]),
        ),
        wrench=m.wrench(zero, zero),
        time_from_start=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
    )
    compliance = t["cartesian_control_msgs/msg/CartesianCompliance"](
        header=header,
        inertia=m.matrix6(inertia6),
        damping=m.matrix6(six_by_six(s.damping[i : i + 1], s.d_rot)[0]),
        stiffness=m.matrix6(six_by_six(s.stiffness[i : i + 1], s.k_rot)[0]),
    )
    return t[COMPLIANT_FRAME_TRAJECTORY](
        header=header, cartesian_trajectory_points=[point], compliance_at_points=[compliance]
    )
