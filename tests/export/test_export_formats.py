"""Every encoding of ``wiggle export``, read back with independent readers (csv, json,
numpy.load, rosbags' Reader + typestore) and compared with the profile it came from."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_export_math import crossing_rotating_profile
from test_export_support import invoke, rot_z, smooth_profile, write_profile

from wiggle.files.profile import read_profile

MATRIX_HEADER = (
    "t,x,y,z,k_xx,k_xy,k_xz,k_yx,k_yy,k_yz,k_zx,k_zy,k_zz,"
    "d_xx,d_xy,d_xz,d_yx,d_yy,d_yz,d_zx,d_zy,d_zz"
)


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=float)


def sqrtm(k):
    w, v = np.linalg.eigh(k)
    return v @ np.diag(np.sqrt(w)) @ v.T


@pytest.fixture(scope="module")
def smooth(tmp_path_factory):
    return smooth_profile(tmp_path_factory.mktemp("smooth") / "smooth.h5")


@pytest.fixture(scope="module")
def distinct(tmp_path_factory):
    """K with three different off-diagonal entries (so a wrong flattening shows)."""
    n = 20
    t = np.arange(n) / 100.0
    base = np.array([[500.0, 30.0, -20.0], [30.0, 400.0, 10.0], [-20.0, 10.0, 300.0]])
    k = np.stack([base + i * np.diag([1.0, 2.0, 3.0]) for i in range(n)])
    return write_profile(tmp_path_factory.mktemp("distinct") / "d.h5", t, k)


def test_matrix_csv_row_major(distinct, tmp_path):
    out = tmp_path / "k.csv"
    res = invoke(distinct, "-o", out, "--format", "matrix", "--damping-ratio", "0.5", "--mass", "2")
    assert res.exit_code == 0, res.output
    header, rows = read_csv(out)
    assert ",".join(header) == MATRIX_HEADER
    prof = read_profile(distinct)
    np.testing.assert_array_equal(rows[:, 0], prof.t)
    np.testing.assert_array_equal(rows[:, 1:4], prof.position)
    for n, (i, j) in enumerate((a, b) for a in range(3) for b in range(3)):
        np.testing.assert_array_equal(rows[:, 4 + n], prof.stiffness[:, i, j])
    d = rows[:, 13:22].reshape(-1, 3, 3)
    expected = np.stack([2 * 0.5 * np.sqrt(2.0) * sqrtm(k) for k in prof.stiffness])
    np.testing.assert_allclose(d, expected, rtol=1e-10)
    meta = json.loads((tmp_path / "k.csv.meta.json").read_text())
    assert meta["columns"] == header
    assert meta["matrix_order"] == "row-major" and meta["quaternion_order"] == "x, y, z, w"
    assert meta["frame_id"] == "base"
    assert meta["damping"]["mass_kg"] == 2.0 and meta["damping"]["damping_ratio"] == 0.5
    assert meta["source"]["profile"] == str(distinct)
    assert len(meta["source"]["profile_sha256"]) == 64
    assert meta["checks"]["verdict"] == "pass" and meta["checks"]["margin"] < 0
    assert meta["time"]["source_rate_hz"] == pytest.approx(100.0)
    assert meta["time"]["output_rate_hz"] == pytest.approx(100.0)
    assert meta["units"]["stiffness"] == "N/m" and meta["software_version"]


def test_principal_csv_rebuilds_k(smooth, tmp_path):
    out = tmp_path / "p.csv"
    res = invoke(smooth, "-o", out, "--format", "principal", "--frame-id", "world")
    assert res.exit_code == 0, res.output
    header, rows = read_csv(out)
    assert header == "t,x,y,z,qx,qy,qz,qw,k1,k2,k3,d1,d2,d3".split(",")
    prof = read_profile(smooth)
    r = Rotation.from_quat(rows[:, 4:8]).as_matrix()  # scipy reads (x, y, z, w)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    rebuilt = np.einsum("nij,nj,nkj->nik", r, rows[:, 8:11], r)
    np.testing.assert_allclose(rebuilt, prof.stiffness, atol=1e-6)
    np.testing.assert_allclose(rows[:, 11:14], 2 * np.sqrt(rows[:, 8:11]), rtol=1e-9)
    q = rows[:, 4:8]
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0.99)  # hemisphere kept
    meta = json.loads((tmp_path / "p.csv.meta.json").read_text())
    assert meta["frame_id"] == "world"
    # the warm-up (isotropic K_max I) is flagged as near-equal axes, the rest is not
    spans = meta["principal"]["near_equal"]["spans_s"]
    assert spans == [[0.0, pytest.approx(prof.t[~prof.valid][-1])]]
    assert meta["principal"]["near_equal_rtol"] == 0.01


def test_principal_csv_is_continuous_across_a_frame_flip(tmp_path):
    """Eigenvalue order swaps (k1 crosses 500 N/m) while the frame turns past 180°: the CSV
    frame follows the axes, with no 90° reorder jump and no sign flip."""
    theta, k1, k = crossing_rotating_profile()
    t = np.arange(len(k)) / 100.0
    src = write_profile(tmp_path / "flip.h5", t, k)
    out = tmp_path / "flip.csv"
    res = invoke(src, "-o", out, "--format", "principal")
    assert res.exit_code == 0, res.output
    _, rows = read_csv(out)
    q = rows[:, 4:8]
    rel = Rotation.from_quat(q[1:]) * Rotation.from_quat(q[:-1]).inv()
    assert np.degrees(rel.magnitude()).max() < 1.01
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0.999)
    np.testing.assert_allclose(rows[:, 8], k1, atol=1e-6)  # k1 keeps its axis through 500
    angle = Rotation.from_quat(q).as_rotvec()[:, 2]
    np.testing.assert_allclose(np.unwrap(angle), theta, atol=0.01)
    r = Rotation.from_quat(q).as_matrix()
    np.testing.assert_allclose(np.einsum("nij,nj,nkj->nik", r, rows[:, 8:11], r), k, atol=1e-6)


def test_diagonal_csv_and_lost_share(tmp_path):
    n = 10
    t = np.arange(n) / 100.0
    r = rot_z(0.4)
    k = np.stack([r @ np.diag([200.0, 500.0, 800.0]) @ r.T] * n)
    src = write_profile(tmp_path / "rot.h5", t, k)
    out = tmp_path / "diag.csv"
    args = ("-o", out, "--format", "diagonal", "--mass", "3", "--damping-ratio", "0.8")
    res = invoke(src, *args)
    # 0.4 rad off the axes loses more than 5 % of K: refused until accepted, naming the loss
    assert res.exit_code == 1 and not out.exists()
    assert "--diagonal-only" in str(res.exception) and "deg off the axes" in str(res.exception)
    res = invoke(src, *args, "--diagonal-only")
    assert res.exit_code == 0, res.output
    header, rows = read_csv(out)
    assert header == "t,x,y,z,kx,ky,kz,dx,dy,dz".split(",")
    np.testing.assert_array_equal(rows[:, 4:7], np.diagonal(k, axis1=1, axis2=2))
    # diagonal K -> D = 2 ζ sqrt(m k_i), by hand
    np.testing.assert_allclose(rows[:, 7:10], 2 * 0.8 * np.sqrt(3.0 * rows[:, 4:7]), rtol=1e-12)
    share = np.linalg.norm(k[0] - np.diag(np.diag(k[0]))) / np.linalg.norm(k[0])
    meta = json.loads((tmp_path / "diag.csv.meta.json").read_text())
    assert meta["diagonal"]["lost_offdiagonal_share_max"] == pytest.approx(share)
    assert meta["diagonal"]["lost_offdiagonal_share_mean"] == pytest.approx(share)
    # the principal axes of R_z(0.4) diag(...) R_z(0.4)ᵀ: x and y turned by 0.4 rad, z not
    assert meta["diagonal"]["principal_axis_offset_deg_max"] == pytest.approx(np.degrees(0.4))
    assert meta["diagonal"]["accepted_with_diagonal_only"] is True
    assert f"{share * 100:.2f} %" in res.output  # printed


def test_json_holds_the_whole_profile(smooth, tmp_path):
    out = tmp_path / "p.json"
    res = invoke(smooth, "-o", out, "--format", "json")
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    prof = read_profile(smooth)
    np.testing.assert_array_equal(np.array(doc["t"]), prof.t)
    np.testing.assert_array_equal(np.array(doc["position"]), prof.position)
    k = np.array(doc["stiffness"])
    np.testing.assert_allclose(k, prof.stiffness, rtol=1e-14, atol=1e-12)
    np.testing.assert_array_equal(np.array(doc["valid"]), prof.valid)
    d = np.array(doc["damping"])
    np.testing.assert_allclose(d, np.stack([2 * sqrtm(x) for x in k]), rtol=1e-10)
    r = Rotation.from_quat(np.array(doc["rotation"])).as_matrix()
    ps = np.array(doc["principal_stiffness"])
    np.testing.assert_allclose(np.einsum("nij,nj,nkj->nik", r, ps, r), k, atol=1e-6)
    assert doc["meta"]["encoding"] == "json"
    assert (tmp_path / "p.json.meta.json").exists()


def test_npz_holds_the_whole_profile(smooth, tmp_path):
    out = tmp_path / "p.npz"
    res = invoke(smooth, "-o", out, "--format", "npz", "--rate", "250")
    assert res.exit_code == 0, res.output
    with np.load(out, allow_pickle=False) as z:
        data = {name: z[name] for name in z.files}
    prof = read_profile(smooth)
    assert set(data) >= {"t", "position", "stiffness", "damping", "rotation", "valid", "meta"}
    meta = json.loads(str(data["meta"]))
    assert meta["time"]["output_rate_hz"] == 250.0
    # 100 Hz -> 250 Hz: every other source sample lies on the 4 ms grid and is copied exactly
    hit = np.isin(data["t"], prof.t)
    assert hit.sum() == (len(prof.t) + 1) // 2
    np.testing.assert_array_equal(
        data["stiffness"][hit], prof.stiffness[np.isin(prof.t, data["t"])]
    )
    assert np.linalg.eigvalsh(data["stiffness"]).min() > 0
    np.testing.assert_allclose(np.diff(data["t"]), 0.004, atol=1e-12)


def test_rosbag2_read_back(smooth, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "bag"
    res = invoke(
        "--hold",
        "0",  # one message per sample: the hold is tested on its own
        smooth,
        "-o",
        bag,
        "--format",
        "rosbag2",
        "--rotational-stiffness",
        "25",
        "--damping-ratio",
        "0.7",
        "--orientation",
        "1,0,0,0",
        "--start-time",
        "0",
    )
    assert res.exit_code == 0, res.output
    prof = read_profile(smooth)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    got: dict[str, list] = {}
    with Reader(bag) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, stamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append((stamp, ts.deserialize_cdr(raw, conn.msgtype)))
    assert types == {
        "/wiggle/equilibrium_pose": "geometry_msgs/msg/PoseStamped",
        "/wiggle/stiffness": "std_msgs/msg/Float64MultiArray",
        "/wiggle/damping": "std_msgs/msg/Float64MultiArray",
    }
    n = len(prof.t)
    assert all(len(v) == n for v in got.values())
    stamps = np.array([s for s, _ in got["/wiggle/equilibrium_pose"]])
    np.testing.assert_array_equal(stamps, np.rint(prof.t * 1e9).astype(np.int64))
    for stamp, msg in got["/wiggle/equilibrium_pose"]:
        assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp
        assert msg.header.frame_id == "base"
        o = msg.pose.orientation
        assert (o.x, o.y, o.z, o.w) == (1.0, 0.0, 0.0, 0.0)  # --orientation, as given
    pos = np.array(
        [
            [m.pose.position.x, m.pose.position.y, m.pose.position.z]
            for _, m in got["/wiggle/equilibrium_pose"]
        ]
    )
    np.testing.assert_array_equal(pos, prof.position)
    for topic in ("/wiggle/stiffness", "/wiggle/damping"):
        msg = got[topic][0][1]
        dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
        assert dims == [("rows", 6, 36), ("cols", 6, 6)] and msg.layout.data_offset == 0
        assert msg.data.dtype == np.float64 and msg.data.shape == (36,)
    k6 = np.stack([m.data.reshape(6, 6) for _, m in got["/wiggle/stiffness"]])
    d6 = np.stack([m.data.reshape(6, 6) for _, m in got["/wiggle/damping"]])
    np.testing.assert_allclose(k6[:, :3, :3], prof.stiffness, rtol=1e-14, atol=1e-12)
    np.testing.assert_array_equal(k6[:, 3:, 3:], np.broadcast_to(25.0 * np.eye(3), (n, 3, 3)))
    np.testing.assert_array_equal(k6[:, :3, 3:], 0.0)
    np.testing.assert_allclose(
        d6[:, :3, :3], np.stack([1.4 * sqrtm(k) for k in prof.stiffness]), rtol=1e-10
    )
    np.testing.assert_allclose(d6[:, 3:, 3:], np.broadcast_to(1.4 * 5.0 * np.eye(3), (n, 3, 3)))
    meta = json.loads((bag / "wiggle.meta.json").read_text())
    assert meta["bag"]["format"] == "rosbag2 version 8, sqlite3" and meta["bag"]["ros"] == 2
    assert meta["bag"]["rotational_damping_nms_per_rad"] == pytest.approx(7.0)
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]  # no temporary left beside
