"""A bag ``wiggle export`` wrote, read back as what the controller receives, sample by sample.

``wiggle simulate BAG`` executes exactly the messages a controller would get from
``rosbag play`` / ``ros2 bag play``: this module turns a layout's topics
(:mod:`wiggle.export.layouts`) back into poses, K and D per message, with ``rosbags`` and
the same type stores and ICube definitions the writer used:

* ``wiggle``: the pose, and K, D the translational blocks of the 6x6 matrices (k_rot, d_rot
  their rotational diagonal);
* ``mayr``: the pose, ``K = diag(force)`` of ``set_cartesian_stiffness`` (k_rot its
  torque), ``D_ii = f_i 2 sqrt(K_ii)`` from the ``set_damping_factors`` f (its rule);
* ``icube``: point 0 of each ``CompliantFrameTrajectory``, full 6x6 K and D;
* ``franka``: the pose only: the stiffness does not travel in the bag (refused, with the
  hint to simulate the profile with ``--target franka``).

The layout and namespace come from the bag's sidecar (``wiggle.meta.json`` inside a ROS 2
bag, ``BAG.meta.json`` beside a ROS 1 one). Times are the bag's message times, from the
first, in seconds. Conventions: SI units, quaternions (x, y, z, w), matrices row-major.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.export.layouts import LAYOUTS


@dataclass(frozen=True)
class BagCommands:
    """The command stream in a bag.

    Attributes
    ----------
    t : (N,) s from the first message.
    position : (N, 3) m.
    orientation : (N, 4) (x, y, z, w).
    stiffness, damping : (N, 3, 3) N/m and N s/m.
    rotational_stiffness, rotational_damping : N m/rad and N m s/rad (of the first message).
    layout : from the sidecar.
    meta : the sidecar (its ``target`` names the controller the bag was made for).
    damping6 : (N, 6, 6) the full damping matrices, base frame, when they are not
        ``diag(D, d_rot I)`` (``export --robot`` in the ``wiggle`` layout); else None.
    """

    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    rotational_stiffness: float
    rotational_damping: float
    layout: str
    meta: dict[str, Any]
    damping6: np.ndarray | None = None


def is_bag(path: Path) -> bool:
    """A ROS 2 bag directory (with its ``metadata.yaml``) or a ROS 1 ``.bag`` file."""
    return (path.is_dir() and (path / "metadata.yaml").is_file()) or path.suffix == ".bag"


def read_bag_commands(path: Path) -> BagCommands:
    """The commands in the bag at ``path``.

    Raises
    ------
    InputError
        for an unreadable bag, a missing sidecar, a layout that carries no stiffness, or
        topics whose message counts differ.
    """
    ros2 = path.is_dir()
    sidecar = path / "wiggle.meta.json" if ros2 else path.with_name(path.name + ".meta.json")
    try:
        meta = json.loads(sidecar.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        raise InputError(
            sidecar, "the bag's sidecar is missing or not JSON (it names the layout)"
        ) from None
    bag_meta = meta.get("bag") if isinstance(meta.get("bag"), dict) else meta
    layout_name = str(bag_meta.get("layout", "wiggle"))
    if layout_name not in LAYOUTS:
        raise InputError(sidecar, f"names layout {layout_name!r}, not one wiggle writes")
    layout = LAYOUTS[layout_name]
    if not layout.streams_stiffness:
        raise InputError(
            path,
            f"the {layout_name} layout carries the pose only (the stiffness is set on the "
            "controller, not streamed): simulate the profile with --target franka instead",
        )
    topics = [t.name for t in layout.topics(bag_meta.get("namespace"))]
    messages = _messages(path, ros2, topics)
    return _decode(path, layout_name, topics, messages, meta)


def _messages(path: Path, ros2: bool, topics: list[str]) -> dict[str, list[tuple[int, Any]]]:
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag2 import Reader as Reader2
    from rosbags.typesys import Stores, get_typestore

    from wiggle.export.controller_msgs import register_icube

    store = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    if ros2:
        register_icube(store)
    found: dict[str, list[tuple[int, Any]]] = {t: [] for t in topics}
    try:
        with (Reader2 if ros2 else Reader1)(path) as bag:
            connections = [c for c in bag.connections if c.topic in found]
            for conn, stamp, raw in bag.messages(connections=connections):
                if ros2:
                    msg = store.deserialize_cdr(raw, conn.msgtype)
                else:
                    msg = store.deserialize_ros1(raw, conn.msgtype)
                found[conn.topic].append((stamp, msg))
    except Exception as exc:  # rosbags' errors share no base class across versions
        raise InputError(path, f"not a readable ROS {'2' if ros2 else '1'} bag ({exc})") from None
    counts = {t: len(m) for t, m in found.items()}
    if not counts or min(counts.values()) < 2 or len(set(counts.values())) != 1:
        raise InputError(path, f"expected the same number (>= 2) of messages on {counts}")
    return found


def _matrix6(msg: Any) -> np.ndarray:
    return np.asarray(msg.data, dtype=float).reshape(6, 6)


def _pose(p: Any) -> tuple[list[float], list[float]]:
    return (
        [p.position.x, p.position.y, p.position.z],
        [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w],
    )


def _decode(
    path: Path,
    layout: str,
    topics: list[str],
    messages: dict[str, list[tuple[int, Any]]],
    meta: dict[str, Any],
) -> BagCommands:
    frame = (
        (meta.get("bag") or {}).get("stiffness_frame", "base")
        if isinstance(meta.get("bag"), dict)
        else "base"
    )
    first = messages[topics[0]]
    stamps = np.array([s for s, _ in first], dtype=np.int64)
    n = len(first)
    position, orientation = np.empty((n, 3)), np.empty((n, 4))
    k, d = np.empty((n, 3, 3)), np.empty((n, 3, 3))
    d6s = np.empty((n, 6, 6))
    k_rot = d_rot = 0.0
    for i in range(n):
        if layout == "icube":
            traj = first[i][1]
            pose = traj.cartesian_trajectory_points[0].pose
            comp = traj.compliance_at_points[0]
            k6, d6 = _matrix6(comp.stiffness), _matrix6(comp.damping)
            position[i], orientation[i] = _pose(pose)
        else:
            position[i], orientation[i] = _pose(first[i][1].pose)
            if layout == "wiggle":
                k6 = _matrix6(messages[topics[1]][i][1])
                d6 = _matrix6(messages[topics[2]][i][1])
            else:  # mayr
                s, f = messages[topics[1]][i][1].wrench, messages[topics[2]][i][1]
                kd = np.array([s.force.x, s.force.y, s.force.z])
                kr = np.array([s.torque.x, s.torque.y, s.torque.z])
                fd = np.array([f.force.x, f.force.y, f.force.z])
                fr = np.array([f.torque.x, f.torque.y, f.torque.z])
                k6 = np.diag(np.concatenate([kd, kr]))
                d6 = np.diag(np.concatenate([fd * 2.0 * np.sqrt(kd), fr * 2.0 * np.sqrt(kr)]))
        k[i], d[i] = k6[:3, :3], d6[:3, :3]
        d6s[i] = d6
        if i == 0:
            k_rot, d_rot = float(k6[3, 3]), float(d6[3, 3])
    block = np.zeros((n, 6, 6))
    block[:, :3, :3] = d
    block[:, 3:, 3:] = d_rot * np.eye(3)
    damping6 = None if np.array_equal(d6s, block) else d6s
    if frame == "ee":  # written in the end-effector frame: back to the base, R A Rᵀ
        from scipy.spatial.transform import Rotation

        from wiggle.export.pipeline import from_frame

        r = Rotation.from_quat(orientation).as_matrix()
        k, d = from_frame(k, r), from_frame(d, r)
        if damping6 is not None:
            damping6 = from_frame(damping6, r)
    if np.any(np.diff(stamps) <= 0):
        raise InputError(path, "message times are not strictly increasing", f"topic {topics[0]}")
    return BagCommands(
        (stamps - stamps[0]) / 1e9,
        position,
        orientation,
        k,
        d,
        k_rot,
        d_rot,
        layout,
        meta,
        damping6,
    )
