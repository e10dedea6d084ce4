"""Bags in real controllers' layouts, read back with ``rosbags`` and the controllers' own
message definitions, field by field against the profile.

The ICube types are registered here from the ``.msg`` text of
ICube-Robotics/cartesian_controllers_ros2 (7d0f2cd), written out again in this file, not
taken from wiggle: a bag that does not deserialise with the controller's definitions fails.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import write_csv
from scipy.linalg import sqrtm
from scipy.spatial.transform import Rotation
from test_export_support import invoke, run_cli

from wiggle.compute import compute_profile
from wiggle.files.csv_import import load_trajectory
from wiggle.files.profile import read_profile
from wiggle.params import Params

#: Franka's flange points down: 180 degrees about x.
FLANGE_DOWN = np.array([1.0, 0.0, 0.0, 0.0])

ICUBE_MSG = {
    "cartesian_control_msgs/msg/CompliantFrameTrajectory": (
        "std_msgs/Header header\n"
        "cartesian_control_msgs/CartesianTrajectoryPoint[] cartesian_trajectory_points\n"
        "cartesian_control_msgs/CartesianCompliance[] compliance_at_points\n"
    ),
    "cartesian_control_msgs/msg/CartesianTrajectoryPoint": (
        "std_msgs/Header  header\n"
        "geometry_msgs/Pose pose\n"
        "geometry_msgs/Twist velocity\n"
        "geometry_msgs/Accel acceleration # optional\n"
        "geometry_msgs/Wrench wrench\n"
        "builtin_interfaces/Duration time_from_start\n"
    ),
    "cartesian_control_msgs/msg/CartesianCompliance": (
        "std_msgs/Header  header\n"
        "std_msgs/Float64MultiArray inertia\n"
        "std_msgs/Float64MultiArray damping\n"
        "std_msgs/Float64MultiArray stiffness\n"
    ),
}


def read_bag(path, ros=2):
    """{topic: [(bag time ns, message)]} and {topic: type}, with ROS's definitions."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if ros == 2:
        from rosbags.rosbag2 import Reader

        store = get_typestore(Stores.ROS2_HUMBLE)
        types = {}
        for name, text in ICUBE_MSG.items():
            types.update(get_types_from_msg(text, name))
        store.register(types)
        deserialize = store.deserialize_cdr
    else:
        from rosbags.rosbag1 import Reader

        store = get_typestore(Stores.ROS1_NOETIC)
        deserialize = store.deserialize_ros1
    got: dict[str, list] = {}
    with Reader(path) as reader:
        msgtypes = {c.topic: c.msgtype for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append((stamp, deserialize(raw, conn.msgtype)))
    return got, msgtypes


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def quat(o) -> np.ndarray:
    return np.array([o.x, o.y, o.z, o.w])


@pytest.fixture(scope="module")
def posed(tmp_path_factory):
    """A profile whose trajectory carries orientations near flange down, with a rotated,
    non-diagonal stiffness (the wiggle is along a tilted direction)."""
    d = tmp_path_factory.mktemp("posed")
    n, rate = 400, 100.0
    t = np.arange(n) / rate
    rng = np.random.default_rng(4)
    direction = np.array([1.0, 1.0, 0.3]) / np.linalg.norm([1.0, 1.0, 0.3])
    amp = np.where(t > 1.0, 0.25, 0.005)
    wiggle = amp[:, None] * np.sin(2 * np.pi * 1.5 * t)[:, None] * direction
    wiggle += rng.normal(scale=0.002, size=(n, 3))
    ee = np.column_stack([0.5 + 0.02 * t, 0.1 * np.ones(n), 0.4 * np.ones(n)])
    write_csv(
        d / "s.csv",
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, ee + wiggle, ee]),
    )
    tk = np.linspace(0, t[-1], 5)
    turns = Rotation.from_rotvec(
        np.column_stack([np.zeros(5), np.zeros(5), np.linspace(0, 0.6, 5)])
    )
    q = (turns * Rotation.from_quat(FLANGE_DOWN)).as_quat()
    pos = np.column_stack([0.5 + 0.02 * tk, 0.1 * np.ones(5), 0.4 * np.ones(5)])
    write_csv(d / "traj.csv", "t,x,y,z,qx,qy,qz,qw", np.column_stack([tk, pos, q]))
    prof = d / "p.h5"
    compute_profile(d / "s.csv", prof, Params(), load_trajectory(d / "traj.csv"))
    return prof


def test_mayr_ros2(posed, tmp_path):
    bag = tmp_path / "mayr"
    res = invoke(
        "--hold",
        "0",  # one message per sample: the hold is tested on its own
        posed,
        "-o",
        bag,
        "--layout",
        "mayr",
        "--target",
        "mayr",
        "--frame-id",
        "world",
        "--rotational-stiffness",
        "20",
        "--damping-ratio",
        "0.8",
        "--clamp",
        "--namespace",
        "/my_controller",
        "--diagonal-only",
        "--filter-time-constant",
        "0",
    )
    assert res.exit_code == 0, res.output
    prof = read_profile(posed)
    got, types = read_bag(bag)
    assert types == {
        "/my_controller/reference_pose": "geometry_msgs/msg/PoseStamped",
        "/my_controller/set_cartesian_stiffness": "geometry_msgs/msg/WrenchStamped",
        "/my_controller/set_damping_factors": "geometry_msgs/msg/Wrench",
    }
    n = len(prof.t)
    poses = got["/my_controller/reference_pose"]
    assert len(poses) == n
    for (stamp, m), p, q in zip(poses, prof.position, prof.orientation, strict=True):
        assert stamp_ns(m.header) == stamp and m.header.frame_id == "world"
        assert [m.pose.position.x, m.pose.position.y, m.pose.position.z] == p.tolist()
        assert quat(m.pose.orientation).tolist() == q.tolist()  # flange down survives
    k = np.array(
        [
            [w.wrench.force.x, w.wrench.force.y, w.wrench.force.z]
            for _, w in got["/my_controller/set_cartesian_stiffness"]
        ]
    )
    # the diagonal of the profile's K (clamped to mayr's [0, 1500]: the profile stays in [100, 1000])
    np.testing.assert_allclose(k, np.diagonal(prof.stiffness, axis1=1, axis2=2), rtol=1e-12)
    torque = np.array(
        [
            [w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z]
            for _, w in got["/my_controller/set_cartesian_stiffness"]
        ]
    )
    assert np.all(torque == 20.0)
    factors = np.array(
        [
            [f.force.x, f.force.y, f.force.z, f.torque.x]
            for _, f in got["/my_controller/set_damping_factors"]
        ]
    )
    # scalar mass 1 kg: D_ii = 2 zeta sqrt(K_ii) for the diagonal K, so the factor is zeta
    np.testing.assert_allclose(factors, 0.8, rtol=1e-12)
    meta = json.loads((bag / "wiggle.meta.json").read_text())
    share = np.linalg.norm(
        prof.stiffness
        - np.einsum("ni,ij->nij", np.diagonal(prof.stiffness, axis1=1, axis2=2), np.eye(3)),
        axis=(1, 2),
    ) / np.linalg.norm(prof.stiffness, axis=(1, 2))
    assert meta["bag"]["lost_offdiagonal_share_max"] == pytest.approx(share.max(), rel=1e-9)
    assert share.max() > 0.1  # the tilted wiggle: the per-axis controller loses a real share
    assert "filtering/stiffness" in meta["bag"]["controller_settings"]


def test_mayr_ros1_bag_file(posed, tmp_path):
    bag = tmp_path / "mayr.bag"
    res = invoke(
        "--hold",
        "0",  # one message per sample: the hold is tested on its own
        posed,
        "-o",
        bag,
        "--layout",
        "mayr",
        "--ros",
        "1",
        "--frame-id",
        "world",
        "--diagonal-only",
        "--filter-time-constant",
        "0",
    )
    assert res.exit_code == 0, res.output
    got, types = read_bag(bag, ros=1)
    assert (
        types["/CartesianImpedance_trajectory_controller/reference_pose"]
        == "geometry_msgs/msg/PoseStamped"
    )
    poses = got["/CartesianImpedance_trajectory_controller/reference_pose"]
    assert [m.header.seq for _, m in poses] == list(range(len(poses)))
    prof = read_profile(posed)
    np.testing.assert_array_equal(
        np.array([quat(m.pose.orientation) for _, m in poses]), prof.orientation
    )
    assert (tmp_path / "mayr.bag.meta.json").is_file()
    assert json.loads((tmp_path / "mayr.bag.meta.json").read_text())["bag"]["ros"] == 1


def test_icube_full_matrices(posed, tmp_path):
    bag = tmp_path / "icube"
    res = invoke(
        "--hold",
        "0",  # one message per sample: the hold is tested on its own
        posed,
        "-o",
        bag,
        "--layout",
        "icube",
        "--target",
        "icube",
        "--mass",
        "2",
        "--rotational-stiffness",
        "30",
        "--frame-id",
        "base_link",
    )
    assert res.exit_code == 0, res.output
    prof = read_profile(posed)
    got, types = read_bag(bag)
    topic = "/cartesian_impedance_controller/reference_compliant_frame_trajectory"
    assert types == {topic: "cartesian_control_msgs/msg/CompliantFrameTrajectory"}
    msgs = got[topic]
    assert len(msgs) == len(prof.t)
    for i, (stamp, m) in enumerate(msgs):
        assert stamp_ns(m.header) == stamp and m.header.frame_id == "base_link"
        (point,) = m.cartesian_trajectory_points
        (comp,) = m.compliance_at_points
        assert [
            point.pose.position.x,
            point.pose.position.y,
            point.pose.position.z,
        ] == prof.position[i].tolist()
        assert quat(point.pose.orientation).tolist() == prof.orientation[i].tolist()
        # the reference moves 0.02 m/s along x and turns 0.6 rad about z in 3.99 s: its twist,
        # which the controller's damping compares with the robot's; the last message, which
        # the controller latches, stands still
        v, w = point.velocity.linear, point.velocity.angular
        last = i == len(msgs) - 1
        np.testing.assert_allclose([v.x, v.y, v.z], [0.0 if last else 0.02, 0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(
            [w.x, w.y, w.z], [0.0, 0.0, 0.0 if last else 0.6 / 3.99], atol=1e-6
        )
        a = point.acceleration
        assert max(abs(a.linear.x), abs(a.angular.z)) < 1e-6 and point.wrench.force.z == 0.0
        k6 = comp.stiffness.data.reshape(6, 6)
        d6 = comp.damping.data.reshape(6, 6)
        m6 = comp.inertia.data.reshape(6, 6)
        np.testing.assert_allclose(k6[:3, :3], prof.stiffness[i], rtol=1e-13)  # full K, base frame
        np.testing.assert_array_equal(k6[3:, 3:], 30.0 * np.eye(3))
        assert not k6[:3, 3:].any() and not k6[3:, :3].any()
        # D = 2 zeta sqrt(m) K^(1/2), zeta 1, m 2 kg (scipy's matrix square root)
        np.testing.assert_allclose(
            d6[:3, :3], 2 * np.sqrt(2.0) * sqrtm(prof.stiffness[i]).real, rtol=1e-9
        )
        np.testing.assert_array_equal(m6, np.diag([2.0, 2.0, 2.0, 1.0, 1.0, 1.0]))


def test_icube_in_the_end_effector_frame(posed, tmp_path):
    bag = tmp_path / "icube_ee"
    res = invoke(
        "--hold",
        "0",  # one message per sample: the hold is tested on its own
        posed,
        "-o",
        bag,
        "--layout",
        "icube",
        "--stiffness-frame",
        "ee",
    )
    assert res.exit_code == 0, res.output
    prof = read_profile(posed)
    got, _ = read_bag(bag)
    (msgs,) = got.values()
    r = Rotation.from_quat(prof.orientation).as_matrix()
    for i in (0, 150, len(msgs) - 1):
        k6 = msgs[i][1].compliance_at_points[0].stiffness.data.reshape(6, 6)
        # the controller rotates vic.frame.id's matrices into the base: R K_ee R^T = K
        np.testing.assert_allclose(
            r[i] @ k6[:3, :3] @ r[i].T, prof.stiffness[i], rtol=1e-12, atol=1e-9
        )


def test_franka_equilibrium_pose_and_what_cannot_be_streamed(posed, tmp_path):
    bag = tmp_path / "franka.bag"
    args = ("--layout", "franka", "--clamp", "--rate", "1000", "--diagonal-only")
    res = invoke(posed, "-o", tmp_path / "franka2", *args)
    # franka_ros2's example controller moves its target itself: no ROS 2 bag for it
    assert res.exit_code == 2 and "periodic motion" in res.output
    res = invoke(posed, "-o", bag, *args)
    assert res.exit_code == 0, res.output
    got, types = read_bag(bag, ros=1)
    topic = "/cartesian_impedance_example_controller/equilibrium_pose"
    assert types == {topic: "geometry_msgs/msg/PoseStamped"}
    q = np.array([quat(m.pose.orientation) for _, m in got[topic]])
    # flange down at the start, turning 0.6 rad about z: never the identity
    np.testing.assert_allclose(np.abs(q[0]), FLANGE_DOWN, atol=1e-12)
    assert np.abs(q[:, 3]).max() < 1e-9  # every pose keeps the tool pointing down
    meta = json.loads((tmp_path / "franka.bag.meta.json").read_text())
    assert meta["target"]["name"] == "franka"  # implied by the layout
    stated = meta["bag"]["stiffness_not_streamed"]
    assert "cannot reach" in stated["statement"]
    assert meta["executed"]["command_filter"]["step_per_tick"] == 0.005
    assert meta["executed"]["margin_commanded"] is not None
    assert meta["executed"]["margin_executed"] == meta["checks"]["margin"]


def test_start_time_stamps(posed, tmp_path):
    prof = read_profile(posed)
    iso = "2026-12-01T10:00:00+01:00"
    res = invoke(
        "--hold",
        "0",  # one message per sample: the hold is tested on its own
        posed,
        "-o",
        tmp_path / "b",
        "--start-time",
        iso,
        "--orientation",
        "0,0,0,1",
    )
    assert res.exit_code == 0, res.output
    got, _ = read_bag(tmp_path / "b")
    stamps = np.array([s for s, _ in got["/wiggle/equilibrium_pose"]])
    start = int(dt.datetime.fromisoformat(iso).timestamp()) * 10**9
    np.testing.assert_array_equal(
        stamps, start + np.rint((prof.t - prof.t[0]) * 1e9).astype(np.int64)
    )

    before = dt.datetime.now(dt.UTC).timestamp()
    assert invoke(posed, "-o", tmp_path / "now").exit_code == 0  # the profile's own orientation
    after = dt.datetime.now(dt.UTC).timestamp()
    got, _ = read_bag(tmp_path / "now")
    first = got["/wiggle/equilibrium_pose"][0][0] / 1e9
    assert before - 1 <= first <= after + 1  # default "now": never 1970
    meta = json.loads((tmp_path / "now" / "wiggle.meta.json").read_text())
    assert dt.datetime.fromisoformat(meta["bag"]["start_time"]).timestamp() == pytest.approx(
        first, abs=1e-6
    )


def test_a_pose_without_orientation_is_refused(tmp_path):
    from test_export_support import smooth_profile

    src = smooth_profile(tmp_path / "s.h5", n=40)
    for args in (("-o", tmp_path / "b"), ("-o", tmp_path / "b.bag", "--layout", "mayr")):
        proc = run_cli(src, *args)
        assert proc.returncode == 1, proc.stderr
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert (
            len(lines) == 1 and "identity orientation" in lines[0] and "--orientation" in lines[0]
        )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]
    # a table without a pose is fine, and has no orientation columns
    assert invoke(src, "-o", tmp_path / "k.csv", "--format", "matrix").exit_code == 0
    assert "ee_qx" not in (tmp_path / "k.csv").read_text().splitlines()[0]


def test_tables_carry_the_orientation(posed, tmp_path):
    prof = read_profile(posed)
    assert invoke(posed, "-o", tmp_path / "k.csv", "--format", "matrix").exit_code == 0
    lines = (tmp_path / "k.csv").read_text().splitlines()
    assert lines[0].startswith("t,x,y,z,ee_qx,ee_qy,ee_qz,ee_qw,k_xx")
    rows = np.array([ln.split(",") for ln in lines[1:]], dtype=float)
    np.testing.assert_array_equal(rows[:, 4:8], prof.orientation)
    assert invoke(posed, "-o", tmp_path / "k.npz").exit_code == 0
    with np.load(tmp_path / "k.npz") as z:
        np.testing.assert_array_equal(z["orientation"], prof.orientation)


def test_layout_option_errors(posed, tmp_path):
    def usage(*args):
        proc = run_cli(posed, *args)
        assert proc.returncode == 2, proc.stderr
        return proc.stderr

    assert "ROS 2 only" in usage("-o", tmp_path / "i.bag", "--layout", "icube")
    assert "bag layout" in usage("-o", tmp_path / "k.csv", "--format", "matrix", "--layout", "mayr")
    assert "--start-time" in usage("-o", tmp_path / "b", "--start-time", "yesterday")
    assert "--orientation" in usage("-o", tmp_path / "b", "--orientation", "1,0,0")
    assert "unit quaternion" in usage("-o", tmp_path / "b", "--orientation", "1,1,0,0")
    assert "root frame" in usage(
        "-o", tmp_path / "m", "--layout", "mayr", "--stiffness-frame", "ee"
    )
    assert not any(tmp_path.iterdir())


def simulate_ticks(t, command, step, tick_hz):
    """The controller's filter run tick by tick (``x += a (c - x)``), sampled at ``t``."""
    out = np.empty_like(command)
    x = command[0].copy()
    ticks_per_sample = np.rint(np.diff(t) * tick_hz).astype(int)
    out[0] = x
    for i, m in enumerate(ticks_per_sample):
        for _ in range(m):
            x = x + step * (command[i] - x)
        out[i + 1] = x
    return out


def test_the_check_runs_on_what_the_controller_executes(tmp_path):
    from test_export_support import step_profile

    from wiggle.export.damping import damping_scalar_mass
    from wiggle.export.stability import kronander_billard

    src = step_profile(tmp_path / "step.h5", n=200, t_step=1.0)
    # The step 200 -> 1000 N/m fails as commanded ...
    proc = run_cli(
        src, "-o", tmp_path / "k.csv", "--format", "diagonal", "--filter-time-constant", "0"
    )
    assert proc.returncode == 1 and "stability" in proc.stderr
    # ... and the mayr controller's filter, here at a 0.2 s time constant, smooths it.
    res = invoke(
        src,
        "-o",
        tmp_path / "m.csv",
        "--format",
        "diagonal",
        "--target",
        "mayr",
        "--filter-time-constant",
        "0.2",
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "m.csv.meta.json").read_text())
    ex = meta["executed"]
    assert ex["commanded_stable"] is False and ex["margin_commanded"] > 0
    # Independently: the filter tick by tick at the 1 kHz a Franka updates the controller,
    # then the condition on its output.
    prof = read_profile(src)
    step = -np.expm1(-1.0 / (0.2 * 1000.0))
    k_run = simulate_ticks(prof.t, prof.stiffness, step, 1000.0)
    d_run = simulate_ticks(prof.t, damping_scalar_mass(prof.stiffness, 1.0, 1.0), step, 1000.0)
    ref = kronander_billard(prof.t, k_run, d_run)
    assert ref.stable and meta["checks"]["margin"] == pytest.approx(ref.margin, rel=1e-6)
    # D filtered apart from K: the executed damping ratio dips below 1 after the rise.
    zeta = np.array(
        [
            (np.linalg.eigh(k)[1].T @ d @ np.linalg.eigh(k)[1]).diagonal().min()
            / (2 * np.sqrt(np.linalg.eigvalsh(k).max()))
            for k, d in zip(k_run, d_run, strict=True)
        ]
    )
    assert ex["damping_ratio_executed_min"] == pytest.approx(zeta.min(), rel=1e-6)
    assert zeta.min() < 0.95 and ex["damping_ratio_low"]["count"] >= 1
    assert "executed damping ratio falls" in res.output


def test_fzi_diagonal_in_the_compliance_ref_link(posed, tmp_path):
    prof = read_profile(posed)
    res = invoke(
        posed,
        "-o",
        tmp_path / "f.csv",
        "--format",
        "diagonal",
        "--target",
        "fzi",
        "--stiffness-frame",
        "ee",
        "--clamp",
        "--diagonal-only",
    )
    assert res.exit_code == 0, res.output
    lines = (tmp_path / "f.csv").read_text().splitlines()
    assert lines[0] == "t,x,y,z,ee_qx,ee_qy,ee_qz,ee_qw,kx,ky,kz,dx,dy,dz"
    rows = np.array([ln.split(",") for ln in lines[1:]], dtype=float)
    r = Rotation.from_quat(prof.orientation).as_matrix()
    expected = np.einsum("nji,njk,nki->ni", r, prof.stiffness, r)  # diag(R^T K R)
    np.testing.assert_allclose(rows[:, 8:11], np.clip(expected, 100.0, 5000.0), rtol=1e-9)
    # in the base frame instead, the same profile gives other values
    assert (
        invoke(
            posed,
            *("-o", tmp_path / "b.csv", "--format", "diagonal", "--target", "fzi", "--clamp"),
            "--diagonal-only",
        ).exit_code
        == 0
    )
    base = np.array(
        [ln.split(",") for ln in (tmp_path / "b.csv").read_text().splitlines()[1:]], dtype=float
    )
    assert np.abs(base[:, 8:11] - rows[:, 8:11]).max() > 10.0
    meta = json.loads((tmp_path / "f.csv.meta.json").read_text())
    assert "compliance_ref_link" in meta["target"]["stiffness_frame"]


def test_a_layout_implies_its_target_and_refuses_another(posed, tmp_path):
    # Mayr's limits apply without --target; a contradicting one is a usage error.
    res = invoke(posed, "--check-only", "--layout", "mayr", "--ros", "2", "--diagonal-only")
    assert "bounds mayr" in res.output, res.output
    res = invoke(posed, "--check-only", "--layout", "mayr", "--ros", "2", "--target", "generic")
    assert res.exit_code == 2 and "contradicts" in " ".join(res.output.split()), res.output
    assert not list(tmp_path.iterdir())


def test_a_per_axis_layout_refuses_what_the_diagonal_loses(posed, tmp_path):
    bag = tmp_path / "mayr"
    res = invoke(posed, "-o", bag, "--layout", "mayr", "--clamp")
    assert res.exit_code == 1 and not bag.exists()
    message = str(res.exception)
    assert "the diagonal drops up to" in message and "--layout icube" in message
    res = invoke(
        posed, "-o", bag, "--layout", "mayr", "--clamp", "--diagonal-only", "--ramp-in", "1"
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((bag / "wiggle.meta.json").read_text())
    # The soft axis is the wiggle's own direction (1, 1, 0.3): its nearest base axis, x or y,
    # lies arccos(1 / sqrt(2.09)) = 46.2 deg from it.
    expected = np.degrees(np.arccos(1.0 / np.sqrt(2.09)))
    assert abs(meta["bag"]["principal_axis_offset_deg_max"] - expected) < 3.0
    assert meta["bag"]["accepted_with_diagonal_only"] is True


NS_MAYR = "CartesianImpedance_trajectory_controller"

#: Real ROS 1 (Debian's ros-core, python3-rosbag, python3-rostopic), where installed.
ROS1 = bool(
    shutil.which("rosbag") and shutil.which("roscore") and Path("/usr/bin/python3").exists()
)

#: A rospy subscriber (system Python): every message on the given topics as a JSON line.
SUBSCRIBER = r"""
import json, sys, rospy
from geometry_msgs.msg import PoseStamped, WrenchStamped, Wrench
out, n = open(sys.argv[1], "w"), int(sys.argv[2])
got = [0]
def keep(topic):
    def cb(m):
        if isinstance(m, PoseStamped):
            p, o = m.pose.position, m.pose.orientation
            row = [m.header.stamp.to_nsec(), p.x, p.y, p.z, o.x, o.y, o.z, o.w]
        else:
            w = m.wrench if isinstance(m, WrenchStamped) else m
            row = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
        out.write(json.dumps([topic, row]) + "\n"); out.flush()
        got[0] += 1
        if got[0] >= n:
            rospy.signal_shutdown("all arrived")
    return cb
rospy.init_node("wiggle_test_subscriber")
ns = "/CartesianImpedance_trajectory_controller/"
for leaf, kind in (("reference_pose", PoseStamped), ("set_cartesian_stiffness", WrenchStamped),
                   ("set_damping_factors", Wrench)):
    rospy.Subscriber(ns + leaf, kind, keep(ns + leaf), queue_size=100000)
print("ready", flush=True)
rospy.spin()
"""


@pytest.mark.skipif(
    not ROS1, reason="ROS 1 is not installed (apt-get install ros-core python3-rosbag)"
)
def test_real_ros1_finds_nothing_to_migrate_and_plays_every_message(posed, tmp_path):
    import socket
    import subprocess
    import time

    bags = {
        "mayr": (
            *("--layout", "mayr", "--diagonal-only", "--frame-id", "world"),
            *("--filter-time-constant", "0"),  # the bag's samples are the profile's
        ),
        "wiggle": ("--layout", "wiggle", "--rate", "50"),
        "franka": ("--layout", "franka", "--clamp", "--diagonal-only", "--rate", "50"),
    }
    for name, args in bags.items():
        res = invoke(
            *(posed, "-o", tmp_path / f"{name}.bag", *args, "--start-time", "2026-12-21T12:00:00"),
            *("--hold", "0"),  # one message per sample: compared with the profile below
        )
        assert res.exit_code == 0, res.output
        check = subprocess.run(
            ["rosbag", "check", str(tmp_path / f"{name}.bag")],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert "does not need any migrations" in check.stdout, (name, check.stdout, check.stderr)

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {
        **os.environ,
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_HOSTNAME": "127.0.0.1",
        "ROS_HOME": str(tmp_path / "ros"),
    }
    expected, _ = read_bag(tmp_path / "mayr.bag", ros=1)
    n = sum(len(v) for v in expected.values())
    core = subprocess.Popen(
        ["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    sub = None
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline, "roscore did not start"
                time.sleep(0.2)
        # The controller configuration loads as ROS 1 parameters, under the controller's name
        yaml_file = tmp_path / "mayr.bag.controller.yaml"
        subprocess.run(["rosparam", "load", str(yaml_file)], env=env, check=True, timeout=60)
        got = subprocess.run(
            ["rosparam", "get", f"/{NS_MAYR}/filtering/stiffness"],
            env=env,
            check=True,
            timeout=60,
            capture_output=True,
            text=True,
        )
        assert float(got.stdout) == 1.0  # the bag was exported with no filter
        (tmp_path / "sub.py").write_text(SUBSCRIBER)
        sub = subprocess.Popen(
            ["/usr/bin/python3", str(tmp_path / "sub.py"), str(tmp_path / "got.jsonl"), str(n)],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert sub.stdout.readline().strip() == "ready"
        subprocess.run(
            ["rosbag", "play", "--quiet", "-d", "2", str(tmp_path / "mayr.bag")],
            env=env,
            check=True,
            timeout=120,
            capture_output=True,
        )
        sub.wait(timeout=30)
    finally:
        for p in (sub, core):
            if p is not None and p.poll() is None:
                p.send_signal(2)
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()
    rows: dict[str, list] = {}
    for line in (tmp_path / "got.jsonl").read_text().splitlines():
        topic, row = json.loads(line)
        rows.setdefault(topic, []).append(row)
    assert {t: len(r) for t, r in rows.items()} == {t: len(v) for t, v in expected.items()}
    ns = "/CartesianImpedance_trajectory_controller/"
    poses = np.array(rows[ns + "reference_pose"])
    sent = expected[ns + "reference_pose"]
    np.testing.assert_array_equal(
        poses[:, 0], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in sent]
    )
    np.testing.assert_array_equal(
        poses[:, 1:4], [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in sent]
    )
    stiff = np.array(rows[ns + "set_cartesian_stiffness"])
    np.testing.assert_array_equal(
        stiff[:, :3],
        [
            [m.wrench.force.x, m.wrench.force.y, m.wrench.force.z]
            for _, m in expected[ns + "set_cartesian_stiffness"]
        ],
    )
    # and the stiffness that arrived is the profile's diagonal (no resampling at the source rate)
    prof = read_profile(posed)
    np.testing.assert_allclose(
        stiff[:, :3], np.diagonal(prof.stiffness, axis1=1, axis2=2), rtol=1e-12
    )


def test_each_layout_defaults_to_what_its_example_configuration_accepts(posed, tmp_path):
    cases = {
        # Mayr ROS 1 takes an empty frame as its root; ROS 2 transforms others with TF, and
        # its example robot's root is world; ICube's examples have the base iiwa_base.
        ("mayr", "1"): ("/CartesianImpedance_trajectory_controller/reference_pose", ""),
        ("mayr", "2"): ("/CartesianImpedance_trajectory_controller/reference_pose", "world"),
        ("icube", "2"): (
            "/cartesian_impedance_controller/reference_compliant_frame_trajectory",
            "iiwa_base",
        ),
        ("franka", "1"): (
            "/cartesian_impedance_example_controller/equilibrium_pose",
            "panda_link0",
        ),
    }
    for (layout, ros), (topic, frame) in cases.items():
        bag = tmp_path / (f"{layout}{ros}" + (".bag" if ros == "1" else ""))
        ramp = ("--ramp-in", "1") if layout == "mayr" else ()
        res = invoke(
            posed, "-o", bag, "--layout", layout, "--ros", ros, "--clamp", "--diagonal-only", *ramp
        )
        assert res.exit_code == 0, (layout, ros, res.output)
        got, _ = read_bag(bag, ros=int(ros))
        assert topic in got, (layout, ros, sorted(got))
        assert {m.header.frame_id for _, m in got[topic]} == {frame}


def mayr_step(p: float, f: float) -> float:
    """Mayr's filterStep (cartesian_impedance_controller.cpp l.37-53, ros1 3c6b616), as written
    there: the per-tick step of its filtering parameter p at update_frequency f."""
    kappa = -1 / np.log(1 - min(p, 0.999999))
    return 1.0 / (kappa * f + 1.0)


def test_every_bag_has_the_controller_configuration_its_sidecar_assumes(posed, tmp_path):
    import yaml

    bags = {
        "mayr2": ("--layout", "mayr", "--diagonal-only", "--ramp-in", "1"),
        "mayr1.bag": ("--layout", "mayr", "--diagonal-only", "--ramp-in", "1", "--ros", "1"),
        "mayr500.bag": (
            *("--layout", "mayr", "--diagonal-only", "--ros", "1", "--control-rate", "500"),
            *("--ramp-in", "1"),
        ),
        "icube": ("--layout", "icube"),
        "icube_robot": ("--layout", "icube", "--robot", "panda", "--at", "0.5,0.1,0.4"),
        "franka.bag": ("--layout", "franka", "--clamp", "--diagonal-only", "--isotropic"),
        "own": ("--layout", "wiggle", "--namespace", "/my/ctrl"),
    }
    for name, args in bags.items():
        res = invoke(posed, "-o", tmp_path / name, *args)
        assert res.exit_code == 0, (name, res.output)
    # ROS 2: inside the bag directory; ROS 1: beside the .bag, as the sidecar
    assert not (tmp_path / "mayr2.controller.yaml").exists()
    load = {
        name: yaml.safe_load(
            (tmp_path / name / f"{name}.controller.yaml").read_text()
            if not name.endswith(".bag")
            else (tmp_path / f"{name}.controller.yaml").read_text()
        )
        for name in bags
    }
    meta2 = json.loads((tmp_path / "mayr2" / "wiggle.meta.json").read_text())
    step = meta2["executed"]["command_filter"]["step_per_tick"]
    # Mayr: its filter, computed with its own formula from what the YAML sets, is the one
    # the sidecar's model ran; the controller's name is the bag's namespace
    ros2 = load["mayr2"]["CartesianImpedance_trajectory_controller"]["ros__parameters"]
    assert ros2["filtering"]["stiffness"] == ros2["filtering"]["pose"]
    assert mayr_step(ros2["filtering"]["stiffness"], ros2["update_frequency"]) == pytest.approx(
        step, rel=1e-9
    )
    assert meta2["executed"]["command_filter"]["time_constant_s"] == pytest.approx(0.1)
    assert (
        load["mayr2"]["controller_manager"]["ros__parameters"][
            "CartesianImpedance_trajectory_controller"
        ]["type"]
        == "cartesian_impedance_controller/CartesianImpedanceController"
    )
    # the robot's 1 kHz control loop, not the bag's 500 Hz: the filters are per update
    ros1 = load["mayr1.bag"]["CartesianImpedance_trajectory_controller"]
    assert ros1["filtering"] == ros2["filtering"] and ros1["update_frequency"] == 1000.0
    assert ros2["update_frequency"] == 1000.0
    # another loop (--control-rate): the same 0.1 s filter, its share computed for 500 Hz
    slow = load["mayr500.bag"]["CartesianImpedance_trajectory_controller"]
    meta500 = json.loads((tmp_path / "mayr500.bag.meta.json").read_text())
    assert slow["update_frequency"] == 500.0
    assert mayr_step(slow["filtering"]["stiffness"], 500.0) == pytest.approx(
        meta500["executed"]["command_filter"]["step_per_tick"], rel=1e-9
    )
    assert meta500["executed"]["command_filter"]["time_constant_s"] == pytest.approx(0.1)
    # ICube: the matrices' frame is the poses' frame; the natural inertia always (its example
    # setup has no F/T sensor), and no null-space control (not implemented there)
    for name in ("icube", "icube_robot"):
        got, _ = read_bag(tmp_path / name)
        (msgs,) = got.values()
        vic = load[name]["cartesian_impedance_controller"]["ros__parameters"]["vic"]
        assert vic["frame"]["id"] == msgs[0][1].header.frame_id == "iiwa_base"
        assert vic["use_natural_robot_inertia"] is True
        assert vic["activate_nullspace_control"] is False
    # franka_ros: one isotropic stiffness, the median of the mean principal K, within its range
    k = read_profile(posed).stiffness
    expected = min(400.0, float(np.median(np.linalg.eigvalsh(k).mean(axis=1))))
    assert load["franka.bag"] == {
        "translational_stiffness": pytest.approx(expected),
        "rotational_stiffness": 10.0,
        "nullspace_stiffness": 0.5,
    }
    meta = json.loads((tmp_path / "franka.bag.meta.json").read_text())
    assert (
        "dynparam load /cartesian_impedance_example_controller/"
        in (meta["bag"]["controller_config"]["how"])
    )
    own = load["own"]["wiggle"]
    assert own["topics"]["stiffness"] == "/my/ctrl/stiffness"


def test_franka_s_one_isotropic_stiffness_is_refused_or_accepted_with_its_loss(posed, tmp_path):
    """franka_ros's example controller holds one k I: a profile it cannot execute is refused
    with the share of K lost and the option that accepts it; --isotropic records the loss.
    The share by hand: k = the median of the mean principal K (within [0, 400] N/m),
    ||K - k I||_F / ||K||_F, after the clamp to franka's [0, 400] per axis."""
    from wiggle.files.profile import ProfileInfo, ProfileWriter

    # K within franka's [0, 400] and far from isotropic: diag(100, 250, 380) N/m
    n = 200
    params = Params()
    k = np.tile(np.diag([100.0, 250.0, 380.0]), (n, 1, 1))
    src = tmp_path / "aniso.h5"
    info = ProfileInfo("crafted", "0" * 64, 100.0, params.method.window_samples(), params.to_dict())
    w = ProfileWriter(src, info, orientation=True)
    w.append(
        t=np.arange(n) / 100.0,
        position=np.tile([0.5, 0.0, 0.4], (n, 1)),
        stiffness=k,
        axes=np.tile([0.3, 0.2, 0.1], (n, 1)),
        rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        valid=np.ones(n, dtype=bool),
        haptic_stiffness=k / 100.0,
        orientation=np.tile(FLANGE_DOWN, (n, 1)),
    )
    w.finish([], None)
    common = ("--layout", "franka", "--ros", "1", "--clamp", "--diagonal-only")
    res = invoke(src, "-o", tmp_path / "f.bag", *common)
    assert res.exit_code == 1
    line = " ".join(str(res.exception).split())
    assert "one isotropic stiffness" in line and "--isotropic" in line
    assert not (tmp_path / "f.bag").exists()
    res = invoke(src, "-o", tmp_path / "f.bag", *common, "--isotropic")
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "f.bag.meta.json").read_text())
    iso = meta["bag"]["isotropic"]
    assert iso["accepted_with_isotropic"] is True
    # by hand: k = (100 + 250 + 380) / 3, the loss ||diag(100, 250, 380) - k I|| / ||K||
    k_iso = (100.0 + 250.0 + 380.0) / 3.0
    loss = np.linalg.norm(np.array([100.0, 250.0, 380.0]) - k_iso) / np.linalg.norm(
        [100.0, 250.0, 380.0]
    )
    assert iso["stiffness_n_per_m"] == pytest.approx(k_iso, rel=1e-12)
    assert iso["lost_share_max"] == pytest.approx(loss, rel=1e-9)
    assert f"{loss:.1%}" in line
    yaml_text = (tmp_path / "f.bag.controller.yaml").read_text()
    assert f"translational_stiffness: {k_iso!r}" in yaml_text
    # only where one isotropic stiffness is what the controller holds
    res = invoke(posed, "-o", tmp_path / "m", "--layout", "mayr", "--isotropic")
    assert res.exit_code == 2 and "--layout franka" in " ".join(res.output.split())


def test_a_bag_ends_standing_still_on_its_last_pose(posed, tmp_path):
    """A controller latches the last message: by default a bag holds the profile's last
    pose and K for 2 s after it, the reference's twist zero from the last profile sample
    on (ICube's law damps the twist error), at the bag's rate; --hold 0 ends at once, still
    with a zero twist; files hold nothing unless asked."""
    res = invoke(posed, "-o", tmp_path / "held", "--layout", "icube", "--rate", "100")
    assert res.exit_code == 0, res.output
    prof = read_profile(posed)
    got, _ = read_bag(tmp_path / "held")
    (msgs,) = got.values()
    n = len(prof.t)
    assert len(msgs) == n + 200  # 2 s at 100 Hz
    meta = json.loads((tmp_path / "held" / "wiggle.meta.json").read_text())
    assert meta["hold"] == {**meta["hold"], "duration_s": 2.0, "samples": 200}
    stamps = np.array([stamp for stamp, _ in msgs])
    np.testing.assert_allclose(np.diff(stamps[n - 1 :]), 1e7)  # 10 ms apart, after the last
    for _, m in msgs[n:]:
        (point,) = m.cartesian_trajectory_points
        (comp,) = m.compliance_at_points
        p = point.pose.position
        assert [p.x, p.y, p.z] == prof.position[-1].tolist()
        assert quat(point.pose.orientation).tolist() == prof.orientation[-1].tolist()
        v, w = point.velocity.linear, point.velocity.angular
        assert [v.x, v.y, v.z, w.x, w.y, w.z] == [0.0] * 6
        np.testing.assert_allclose(comp.stiffness.data.reshape(6, 6)[:3, :3], prof.stiffness[-1])
    res = invoke(posed, "-o", tmp_path / "now", "--layout", "icube", "--hold", "0")
    assert res.exit_code == 0, res.output
    got, _ = read_bag(tmp_path / "now")
    (msgs,) = got.values()
    assert len(msgs) == n
    (point,) = msgs[-1][1].cartesian_trajectory_points
    assert point.velocity.linear.x == 0.0 and point.velocity.angular.z == 0.0
    res = invoke(posed, "-o", tmp_path / "m.csv", "--format", "matrix")
    assert res.exit_code == 0 and len((tmp_path / "m.csv").read_text().splitlines()) == n + 1
    res = invoke(posed, "-o", tmp_path / "x", "--hold", "-1")
    assert res.exit_code == 2 and "--hold" in res.output


def test_a_bag_export_refuses_to_overwrite_its_controller_configuration(posed, tmp_path):
    yaml_file = tmp_path / "m.bag.controller.yaml"
    yaml_file.write_text("mine\n")
    res = invoke(posed, "-o", tmp_path / "m.bag", "--layout", "mayr", "--diagonal-only")
    assert res.exit_code == 1 and "m.bag.controller.yaml" in str(res.exception)
    assert yaml_file.read_text() == "mine\n" and not (tmp_path / "m.bag").exists()


@pytest.mark.parametrize(
    "name", ["/my ctrl", "/a\nb", "/contrôleur", "//a", "/a%b", "/1abc", "/a/", "/a__b", "/a/2b"]
)
def test_a_namespace_ros_would_refuse_is_a_usage_error(posed, tmp_path, name):
    res = invoke(posed, "-o", tmp_path / "b", "--namespace", name)
    assert res.exit_code == 2 and "not a ROS name" in " ".join(res.output.split())
    assert not (tmp_path / "b").exists()


def test_a_ros_namespace_is_taken(posed, tmp_path):
    res = invoke(posed, "-o", tmp_path / "b", "--namespace", "/robot_1/impedance", "--clamp")
    assert res.exit_code == 0, res.output


def test_ramp_in_edges_are_refused_before_work(posed, tmp_path):
    # the ramp takes times before the first sample: not with the profile's own times
    res = invoke(
        posed, "-o", tmp_path / "m", "--layout", "mayr", "--ramp-in", "1", "--start-time", "0"
    )
    assert res.exit_code == 2 and "--start-time 0" in " ".join(res.output.split())
    # Mayr's filter cannot go below its clamped step: 0.0725 s at 1 kHz is refused, and
    # 0.073 s at 500 Hz
    res = invoke(
        posed, "-o", tmp_path / "m", "--layout", "mayr", "--filter-time-constant", "0.0725"
    )
    assert res.exit_code == 2 and "at least 0.0729 s at 1000 Hz" in " ".join(res.output.split())
    res = invoke(
        posed,
        *("-o", tmp_path / "m", "--layout", "mayr", "--filter-time-constant", "0.073"),
        *("--control-rate", "500"),
    )
    assert res.exit_code == 2 and "at least 0.0734 s at 500 Hz" in " ".join(res.output.split())
    # ROS 2's controller takes update_frequency in [200, 1000] Hz; franka's loop is fixed
    res = invoke(posed, "-o", tmp_path / "m", "--layout", "mayr", "--control-rate", "2000")
    assert res.exit_code == 2 and "[200, 1000] Hz" in " ".join(res.output.split())
    res = invoke(posed, "-o", tmp_path / "m.bag", "--layout", "franka", "--control-rate", "500")
    assert res.exit_code == 2 and "runs at 1000 Hz" in " ".join(res.output.split())
    assert not list(tmp_path.iterdir())


def test_mayr_s_shortest_time_constant_is_its_clamped_step():
    """filterStep with p clamped at 0.999999, written out: its time constant at the 1 kHz
    a Franka updates it at, and at its shipped 500 Hz."""
    from wiggle.export.targets import MAYR_MIN_TIME_CONSTANT_S, mayr_min_time_constant_s

    kappa = -1 / np.log(1 - 0.999999)
    for rate, shortest in ((1000.0, MAYR_MIN_TIME_CONSTANT_S), (500.0, None)):
        step = 1 / (kappa * rate + 1)
        got = shortest if shortest is not None else mayr_min_time_constant_s(rate)
        assert got == pytest.approx(-1 / (rate * np.log(1 - step)), rel=1e-12)
    assert 0.0733 < mayr_min_time_constant_s(500.0) < 0.0735
    assert 0.0726 < MAYR_MIN_TIME_CONSTANT_S < 0.0730
