"""ROS bags of a profile, written with ``rosbags`` (no ROS installation needed).

ROS 2: a bag directory, rosbag2 format version 8 (ROS 2 Humble cannot parse version 9's
metadata; Jazzy reads 8), sqlite3 storage, CDR, message definitions from
``get_typestore(Stores.ROS2_HUMBLE)`` plus the controllers' own
(:mod:`wiggle.export.controller_msgs`). ROS 1: one ``.bag`` file (rosbag 2.0 format),
definitions from ``Stores.ROS1_NOETIC``, every ``std_msgs/Header.seq`` counting up per topic.

Which topics and messages go in is the *layout* (:mod:`wiggle.export.layouts`); this module
only writes them: every message is stamped ``header.stamp`` = bag time (``ros2 bag play`` /
``rosbag play`` replay at the recorded pace), and the stamps start at ``start_ns`` (by
default the moment of export: a stamp near 0, i.e. 1970, breaks TF lookups at the stamp).

The output appears only when complete: a bag directory is written into a temporary
directory beside the target and renamed into place; the sidecar ``wiggle.meta.json`` is
written *inside* it (``ros2 bag`` ignores files ``metadata.yaml`` does not list), so the one
rename publishes both. A ROS 1 bag is a file written under a temporary name and renamed;
its sidecar ``OUT.meta.json`` sits beside it.

Conventions: SI units; quaternions (x, y, z, w); 6x6 matrices row-major in
``Float64MultiArray.data`` with ``layout.dim = [rows: 6, stride 36; cols: 6, stride 6]``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sqlite3
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError, OutputExistsError
from wiggle.files.output import atomic_output, held_signals

SIDECAR_NAME = "wiggle.meta.json"
BAG_VERSION = 8


def six_by_six(translational: np.ndarray, rotational: float | np.ndarray) -> np.ndarray:
    """``[[A, 0], [0, R]]`` for each (N, 3, 3) ``A``; ``R`` a (3, 3) matrix or ``r I``: (N, 6, 6)."""
    n = len(translational)
    out = np.zeros((n, 6, 6))
    out[:, :3, :3] = translational
    out[:, 3:, 3:] = rotational * np.eye(3) if np.ndim(rotational) == 0 else rotational
    return out


class MessageFactory:
    """Builds the standard messages a layout needs, for ROS 1 or ROS 2.

    Parameters
    ----------
    ros : 1 or 2.
    """

    def __init__(self, ros: int) -> None:
        from rosbags.typesys import Stores, get_typestore

        from wiggle.export.controller_msgs import register_icube

        self.ros = ros
        self.store = get_typestore(Stores.ROS1_NOETIC if ros == 1 else Stores.ROS2_HUMBLE)
        if ros == 2:
            register_icube(self.store)
        self.types = self.store.types
        t = self.types
        self._layout = t["std_msgs/msg/MultiArrayLayout"](
            dim=[
                t["std_msgs/msg/MultiArrayDimension"](label="rows", size=6, stride=36),
                t["std_msgs/msg/MultiArrayDimension"](label="cols", size=6, stride=6),
            ],
            data_offset=0,
        )

    def time(self, ns: int) -> Any:
        sec, nanosec = divmod(int(ns), 1_000_000_000)
        return self.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)

    def header(self, ns: int, frame_id: str, seq: int = 0) -> Any:
        h = self.types["std_msgs/msg/Header"]
        if self.ros == 1:
            return h(seq=seq, stamp=self.time(ns), frame_id=frame_id)
        return h(stamp=self.time(ns), frame_id=frame_id)

    def vector3(self, v: np.ndarray) -> Any:
        x, y, z = (float(a) for a in v)
        return self.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    def pose(self, position: np.ndarray, quaternion: np.ndarray) -> Any:
        t = self.types
        x, y, z = (float(a) for a in position)
        qx, qy, qz, qw = (float(a) for a in quaternion)
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )

    def pose_stamped(self, header: Any, position: np.ndarray, quaternion: np.ndarray) -> Any:
        return self.types["geometry_msgs/msg/PoseStamped"](
            header=header, pose=self.pose(position, quaternion)
        )

    def wrench(self, force: np.ndarray, torque: np.ndarray) -> Any:
        return self.types["geometry_msgs/msg/Wrench"](
            force=self.vector3(force), torque=self.vector3(torque)
        )

    def wrench_stamped(self, header: Any, force: np.ndarray, torque: np.ndarray) -> Any:
        return self.types["geometry_msgs/msg/WrenchStamped"](
            header=header, wrench=self.wrench(force, torque)
        )

    def matrix6(self, m: np.ndarray) -> Any:
        """A 6x6 matrix as ``Float64MultiArray``, row-major."""
        data = np.ascontiguousarray(m, dtype=np.float64).reshape(36)
        return self.types["std_msgs/msg/Float64MultiArray"](layout=self._layout, data=data)

    def serialize(self, msg: Any, msgtype: str) -> bytes:
        if self.ros == 1:
            return self.store.serialize_ros1(msg, msgtype)
        return self.store.serialize_cdr(msg, msgtype)


@dataclass(frozen=True)
class BagTopic:
    """A topic of a layout: its name and message type (``pkg/msg/Name``)."""

    name: str
    msgtype: str


def bag_sidecar_path(path: Path, ros: int) -> Path:
    """Where a bag's sidecar goes: inside a ROS 2 bag directory, beside a ROS 1 file."""
    return path / SIDECAR_NAME if ros == 2 else path.with_name(path.name + ".meta.json")


def controller_config_path(path: Path, ros: int) -> Path:
    """Where a bag's controller configuration goes: ``NAME.controller.yaml`` inside a ROS 2
    bag directory, beside a ROS 1 file."""
    name = f"{path.name}.controller.yaml"
    return path / name if ros == 2 else path.with_name(name)


def bag_outputs(path: Path, ros: int) -> tuple[Path, ...]:
    """Every file a bag export writes: the bag, its sidecar and its controller configuration."""
    return (path, bag_sidecar_path(path, ros), controller_config_path(path, ros))


def check_bag_output(path: Path, force: bool, ros: int = 2) -> None:
    """Fail before any work if the bag (or a ROS 1 bag's sidecar or controller
    configuration) exists without ``force``, or its folder does not exist."""
    for p in (path,) if ros == 2 else bag_outputs(path, 1):
        if p.exists() and not force:
            raise OutputExistsError(p)
    if not path.parent.exists():
        raise InputError(path, f"output directory {path.parent} does not exist")


@contextlib.contextmanager
def atomic_directory(path: Path, force: bool) -> Iterator[Path]:
    """Yield a path (not yet existing) inside a temporary directory beside ``path``; on
    success rename it to ``path`` (replacing an existing one only with ``force``)."""
    check_bag_output(path, force)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent))
    try:
        new = tmpdir / path.name
        yield new
        if path.exists() or path.is_symlink():
            if not force:  # appeared while we worked
                raise OutputExistsError(path)
            # keep the old one until the new one is in place
            old = tmpdir / ".old"
            os.rename(path, old)
            try:
                os.rename(new, path)
            except BaseException:
                os.rename(old, path)
                raise
        else:
            os.rename(new, path)
    finally:
        with held_signals():  # an interrupt must not leave the half-written bag behind
            shutil.rmtree(tmpdir, ignore_errors=True)


def write_bag(
    path: Path,
    factory: MessageFactory,
    topics: tuple[BagTopic, ...],
    messages: Iterable[tuple[int, int, Any]],
    meta: dict[str, Any],
    force: bool = False,
    controller_yaml: str | None = None,
) -> None:
    """Write the bag ``path``, its sidecar ``meta`` and its controller configuration.

    Parameters
    ----------
    path : a directory (ROS 2) or a ``.bag`` file (ROS 1) to create.
    factory : the message factory of the bag's ROS version (its typestore serialises).
    topics : the topics, in the order ``messages`` refers to them.
    messages : ``(topic index, bag time ns, message)`` in time order; times must be >= 0.
    meta : the sidecar content.
    controller_yaml : the controller configuration (:func:`controller_config_path`), or None.
    """
    if factory.ros == 2:
        with atomic_directory(path, force) as tmp:
            try:
                _write(tmp, factory, topics, messages)
            except sqlite3.Error as exc:
                # SQLite says only "disk I/O error" where the system said ENOSPC or EFBIG.
                raise OSError(
                    None,
                    f"writing the bag failed (SQLite: {exc}; is the disk full, or a file-size "
                    "limit reached?)",
                    str(path),
                ) from None
            (tmp / SIDECAR_NAME).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
            if controller_yaml is not None:
                config = controller_config_path(tmp, 2).with_name(f"{path.name}.controller.yaml")
                config.write_text(controller_yaml, encoding="utf-8")
        return
    side = bag_sidecar_path(path, 1)
    config = controller_config_path(path, 1)
    with contextlib.ExitStack() as stack:
        tmp_bag = stack.enter_context(atomic_output(path, force))
        tmp_side = stack.enter_context(atomic_output(side, force))
        tmp_config = stack.enter_context(atomic_output(config, force)) if controller_yaml else None
        tmp_bag.unlink()  # the ROS 1 writer creates its file itself
        try:
            _write(tmp_bag, factory, topics, messages)
        except OSError as exc:
            exc.filename = str(path)  # the bag's name, not its temporary's (or none)
            raise
        tmp_side.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
        if tmp_config is not None and controller_yaml is not None:
            tmp_config.write_text(controller_yaml, encoding="utf-8")


def _write(
    path: Path,
    factory: MessageFactory,
    topics: tuple[BagTopic, ...],
    messages: Iterable[tuple[int, int, Any]],
) -> None:
    if factory.ros == 2:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(path, version=BAG_VERSION, storage_plugin=StoragePlugin.SQLITE3)
    else:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    with writer as w:
        conns = [_connection(w, t, factory) for t in topics]
        for k, ns, msg in messages:
            if ns < 0:
                raise InputError(path, f"bag time stamps must be >= 0, got {ns} ns")
            w.write(conns[k], ns, factory.serialize(msg, topics[k].msgtype))


def _connection(writer: Any, topic: BagTopic, factory: MessageFactory) -> Any:
    """A bag connection; ROS 1's with the definition genmsg writes (what ``rosbag check``
    compares), its md5 from the type store."""
    if factory.ros == 2:
        return writer.add_connection(topic.name, topic.msgtype, typestore=factory.store)
    from wiggle.export.ros1_definitions import full_text

    _, md5 = factory.store.generate_msgdef(topic.msgtype)
    return writer.add_connection(
        topic.name, topic.msgtype, msgdef=full_text(topic.msgtype), md5sum=md5
    )
