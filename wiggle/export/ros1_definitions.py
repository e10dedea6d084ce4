"""ROS 1 message definitions as genmsg writes them, for the ``message_definition`` of a bag's
connections.

``rosbag check`` (ros_comm noetic-devel 845f746, ``tools/rosbag/src/rosbag/migration.py``
l.956-959) rebuilds each connection's class from its stored definition and compares its
``_full_text`` with the installed message's: a definition that lacks the ``.msg`` files'
comments has the right md5 but "needs migration". So the texts below are the ``.msg`` files
byte for byte (ros/common_msgs noetic-devel 20a833b, tag 1.13.1, ``geometry_msgs/msg``;
ros/std_msgs kinetic-devel f3554d4, the Noetic release, ``msg``; equal to Debian's
``python3-geometry-msgs`` and ``python3-std-msgs``), trailing spaces and missing final
newlines included, and :func:`full_text` is genmsg's ``compute_full_text``
(ros/genmsg noetic-devel 4e70df6, ``src/genmsg/gentools.py`` l.123-155): the type's own text,
then for each embedded type, depth first in field order, first occurrence kept, a line of 80
``=``, ``MSG: pkg/Type`` and its text; the last newline dropped.

Names here are ROS 1's ``pkg/Type``; :func:`full_text` also takes rosbags' ``pkg/msg/Type``.
"""

from __future__ import annotations

#: Each ``.msg`` file's text, exactly (one literal per line, so trailing spaces stay visible).
MSG_TEXTS: dict[str, str] = {
    "std_msgs/Header": (
        "# Standard metadata for higher-level stamped data types."
        "\n"
        "# This is generally used to communicate timestamped data "
        "\n"
        "# in a particular coordinate frame."
        "\n"
        "# "
        "\n"
        "# sequence ID: consecutively increasing ID "
        "\n"
        "uint32 seq"
        "\n"
        "#Two-integer timestamp that is expressed as:"
        "\n"
        "# * stamp.sec: seconds (stamp_secs) since epoch (in Python the variable is called 'secs')"
        "\n"
        "# * stamp.nsec: nanoseconds since stamp_secs (in Python the variable is called 'nsecs')"
        "\n"
        "# time-handling sugar is provided by the client library"
        "\n"
        "time stamp"
        "\n"
        "#Frame this data is associated with"
        "\n"
        "string frame_id"
        "\n"
        ""
    ),
    "geometry_msgs/Point": (
        "# This contains the position of a point in free space\nfloat64 x\nfloat64 y\nfloat64 z\n"
    ),
    "geometry_msgs/Quaternion": (
        "# This represents an orientation in free space in quaternion form."
        "\n"
        ""
        "\n"
        "float64 x"
        "\n"
        "float64 y"
        "\n"
        "float64 z"
        "\n"
        "float64 w"
        "\n"
        ""
    ),
    "geometry_msgs/Pose": (
        "# A representation of pose in free space, composed of position and orientation. "
        "\n"
        "Point position"
        "\n"
        "Quaternion orientation"
        "\n"
        ""
    ),
    "geometry_msgs/PoseStamped": (
        "# A Pose with reference coordinate frame and timestamp\nHeader header\nPose pose\n"
    ),
    "geometry_msgs/Vector3": (
        "# This represents a vector in free space. "
        "\n"
        "# It is only meant to represent a direction. Therefore, it does not"
        "\n"
        "# make sense to apply a translation to it (e.g., when applying a "
        "\n"
        "# generic rigid transformation to a Vector3, tf2 will only apply the"
        "\n"
        "# rotation). If you want your data to be translatable too, use the"
        "\n"
        "# geometry_msgs/Point message instead."
        "\n"
        ""
        "\n"
        "float64 x"
        "\n"
        "float64 y"
        "\n"
        "float64 z"
    ),
    "geometry_msgs/Wrench": (
        "# This represents force in free space, separated into"
        "\n"
        "# its linear and angular parts."
        "\n"
        "Vector3  force"
        "\n"
        "Vector3  torque"
        "\n"
        ""
    ),
    "geometry_msgs/WrenchStamped": (
        "# A wrench with reference coordinate frame and timestamp\nHeader header\nWrench wrench\n"
    ),
    "std_msgs/MultiArrayDimension": (
        "string label   # label of given dimension"
        "\n"
        "uint32 size    # size of given dimension (in type units)"
        "\n"
        "uint32 stride  # stride of given dimension"
    ),
    "std_msgs/MultiArrayLayout": (
        "# The multiarray declares a generic multi-dimensional array of a"
        "\n"
        "# particular data type.  Dimensions are ordered from outer most"
        "\n"
        "# to inner most."
        "\n"
        ""
        "\n"
        "MultiArrayDimension[] dim # Array of dimension properties"
        "\n"
        "uint32 data_offset        # padding elements at front of data"
        "\n"
        ""
        "\n"
        "# Accessors should ALWAYS be written in terms of dimension stride"
        "\n"
        "# and specified outer-most dimension first."
        "\n"
        "# "
        "\n"
        "# multiarray(i,j,k) = data[data_offset + dim_stride[1]*i + dim_stride[2]*j + k]"
        "\n"
        "#"
        "\n"
        "# A standard, 3-channel 640x480 image with interleaved color channels"
        "\n"
        "# would be specified as:"
        "\n"
        "#"
        "\n"
        '# dim[0].label  = "height"'
        "\n"
        "# dim[0].size   = 480"
        "\n"
        "# dim[0].stride = 3*640*480 = 921600  (note dim[0] stride is just size of image)"
        "\n"
        '# dim[1].label  = "width"'
        "\n"
        "# dim[1].size   = 640"
        "\n"
        "# dim[1].stride = 3*640 = 1920"
        "\n"
        '# dim[2].label  = "channel"'
        "\n"
        "# dim[2].size   = 3"
        "\n"
        "# dim[2].stride = 3"
        "\n"
        "#"
        "\n"
        "# multiarray(i,j,k) refers to the ith row, jth column, and kth channel."
        "\n"
        ""
    ),
    "std_msgs/Float64MultiArray": (
        "# Please look at the MultiArrayLayout message definition for"
        "\n"
        "# documentation on all multiarrays."
        "\n"
        ""
        "\n"
        "MultiArrayLayout  layout        # specification of data layout"
        "\n"
        "float64[]         data          # array of data"
        "\n"
        ""
        "\n"
        ""
    ),
}

#: Field types that are not embedded messages (ROS 1 builtins).
_BUILTINS = frozenset(
    "bool byte char int8 uint8 int16 uint16 int32 uint32 int64 uint64 float32 float64 "
    "string time duration".split()
)
_SEPARATOR = "=" * 80 + "\n"


def ros1_name(msgtype: str) -> str:
    """``pkg/Type`` from ``pkg/Type`` or rosbags' ``pkg/msg/Type``."""
    parts = msgtype.split("/")
    return f"{parts[0]}/{parts[-1]}" if len(parts) == 3 and parts[1] == "msg" else msgtype


def _direct_depends(name: str) -> list[str]:
    """The embedded message types of ``name``'s fields, in field order (genmsg's
    ``load_msg_depends``: ``Header`` is ``std_msgs/Header``, a bare name is the same
    package's)."""
    package = name.split("/")[0]
    out = []
    for line in MSG_TEXTS[name].splitlines():
        declaration = line.split("#", 1)[0].split()
        if len(declaration) < 2 or "=" in line.split("#", 1)[0]:
            continue  # blank, comment or constant
        base = declaration[0].split("[", 1)[0]
        if base in _BUILTINS:
            continue
        if base == "Header":
            out.append("std_msgs/Header")
        else:
            out.append(base if "/" in base else f"{package}/{base}")
    return out


def _all_depends(name: str) -> list[str]:
    deps: list[str] = []
    for d in _direct_depends(name):
        deps.append(d)
        deps.extend(_all_depends(d))
    return deps


def full_text(msgtype: str) -> str:
    """The full definition genmsg writes for ``msgtype`` (its ``_full_text``).

    Raises
    ------
    KeyError
        for a type whose ``.msg`` text is not held here.
    """
    name = ros1_name(msgtype)
    parts = [MSG_TEXTS[name], "\n"]
    seen: list[str] = []
    for d in _all_depends(name):
        if d in seen:
            continue
        seen.append(d)
        parts += [_SEPARATOR, f"MSG: {d}\n", MSG_TEXTS[d], "\n"]
    return "".join(parts)[:-1]
