"""The end-effector orientation end to end: trajectory CSV -> session -> profile.

Interpolation is checked against scipy's ``Slerp``; quaternions are compared up to sign
(``q`` and ``-q`` are the same rotation) and for sign continuity where that is promised.
"""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from conftest import FIG3_CSV, write_csv
from scipy.spatial.transform import Rotation, Slerp

from wiggle.compute import compute_profile
from wiggle.devices.sim import SimulatedOperator
from wiggle.errors import InputError
from wiggle.files.csv_import import load_trajectory
from wiggle.files.profile import read_profile
from wiggle.files.session import read_session
from wiggle.method.rotations import continuous_quaternions, slerp
from wiggle.params import Params
from wiggle.recorder import Recorder, RecordOptions

#: A Franka-like "flange down" orientation: 180 degrees about x (the tool points at -z).
FLANGE_DOWN = np.array([1.0, 0.0, 0.0, 0.0])


def same_rotation(a: np.ndarray, b: np.ndarray, tol: float = 1e-12) -> bool:
    return bool(np.all(np.abs(np.abs(np.einsum("ij,ij->i", a, b)) - 1.0) < tol))


def scipy_slerp(t_knots, q_knots, t):
    return Slerp(t_knots, Rotation.from_quat(q_knots))(
        np.clip(t, t_knots[0], t_knots[-1])
    ).as_quat()


def pose_trajectory(path, n=6, duration=10.0, seed=0, scale_norm=True):
    """A trajectory CSV with positions and orientations turning away from flange down."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, duration, n)
    turns = Rotation.from_rotvec(rng.normal(scale=0.4, size=(n, 3)))
    q = (turns * Rotation.from_quat(FLANGE_DOWN)).as_quat()
    q[1::2] *= -1.0  # signs flipped on purpose: the reader makes them continuous
    if scale_norm:
        q *= rng.uniform(0.5, 2.0, size=(n, 1))  # not normalised: the reader normalises
    pos = np.column_stack([0.5 + 0.01 * t, np.zeros(n), 0.4 * np.ones(n)])
    write_csv(path, "t,x,y,z,qx,qy,qz,qw", np.column_stack([t, pos, q]))
    return t, q / np.linalg.norm(q, axis=1, keepdims=True)


def test_slerp_matches_scipy_and_hits_knots():
    rng = np.random.default_rng(1)
    tk = np.sort(rng.uniform(0, 5, 9))
    qk = continuous_quaternions(Rotation.random(9, random_state=2).as_quat())
    t = np.concatenate([np.linspace(-1, 6, 701), tk])
    assert same_rotation(slerp(tk, qk, t), scipy_slerp(tk, qk, t), 1e-12)
    np.testing.assert_array_equal(slerp(tk, qk, tk), qk)


def test_continuous_quaternions_keeps_rotations_and_removes_flips():
    q = Rotation.random(50, random_state=3).as_quat()
    q[::3] *= -1
    c = continuous_quaternions(q)
    assert same_rotation(c, q)
    assert np.all(np.einsum("ij,ij->i", c[1:], c[:-1]) >= 0) and c[0, 3] >= 0


def test_trajectory_csv_with_orientation(tmp_path):
    t, q = pose_trajectory(tmp_path / "traj.csv")
    traj = load_trajectory(tmp_path / "traj.csv")
    assert same_rotation(traj.orientation, q)
    np.testing.assert_allclose(np.linalg.norm(traj.orientation, axis=1), 1.0, atol=1e-15)
    assert np.all(np.einsum("ij,ij->i", traj.orientation[1:], traj.orientation[:-1]) >= 0)
    ts = np.linspace(-1, 11, 97)
    assert same_rotation(traj.orientation_at(ts), scipy_slerp(t, q, ts), 1e-12)


def test_position_only_trajectory_has_unknown_orientation(tmp_path):
    write_csv(tmp_path / "p.csv", "t,x,y,z", np.array([[0, 0.5, 0, 0.4], [1, 0.6, 0, 0.4]]))
    traj = load_trajectory(tmp_path / "p.csv")
    assert traj.orientation is None and traj.orientation_at(np.array([0.5])) is None


def test_zero_quaternion_names_its_line(tmp_path):
    rows = np.array([[0, 0.5, 0, 0.4, 0, 0, 0, 1], [1, 0.5, 0, 0.4, 0, 0, 0, 0]])
    write_csv(tmp_path / "z.csv", "t,x,y,z,qx,qy,qz,qw", rows)
    with pytest.raises(InputError, match=r"line 3: quaternion .* norm 0"):
        load_trajectory(tmp_path / "z.csv")


def test_record_and_compute_carry_the_orientation(tmp_path):
    t_knots, q_knots = pose_trajectory(tmp_path / "traj.csv")
    traj = load_trajectory(tmp_path / "traj.csv")
    session = tmp_path / "s.h5"
    src = SimulatedOperator.from_params(Params(), seed=2)
    Recorder(
        src, Params(), session, None, traj, RecordOptions(realtime=False, duration_s=4.0)
    ).run()
    s = read_session(session)
    expected = scipy_slerp(t_knots, q_knots, s.samples.t)
    assert same_rotation(s.samples.ee_orientation, expected, 1e-12)
    assert np.all(
        np.einsum("ij,ij->i", s.samples.ee_orientation[1:], s.samples.ee_orientation[:-1]) >= 0
    )
    with h5py.File(session) as f:
        assert f.attrs["format_version"] == 2
        assert "quaternion (x, y, z, w)" in f["samples/ee_orientation"].attrs["units"]

    profile = tmp_path / "p.h5"
    compute_profile(session, profile)
    p = read_profile(profile)
    np.testing.assert_array_equal(p.orientation, s.samples.ee_orientation)


def test_compute_trajectory_orientation_on_a_csv_session(tmp_path):
    t_knots, q_knots = pose_trajectory(tmp_path / "traj.csv")
    profile = tmp_path / "p.h5"
    compute_profile(FIG3_CSV, profile, trajectory=load_trajectory(tmp_path / "traj.csv"))
    p = read_profile(profile)
    assert same_rotation(p.orientation, scipy_slerp(t_knots, q_knots, p.t), 1e-12)


def test_without_orientation_the_profile_has_none(tmp_path):
    profile = tmp_path / "p.h5"
    compute_profile(FIG3_CSV, profile)
    assert read_profile(profile).orientation is None
    with h5py.File(profile) as f:
        assert "orientation" not in f


def test_version_1_files_still_read(tmp_path, session_file):
    profile = tmp_path / "p.h5"
    compute_profile(session_file, profile)
    for path in (session_file, profile):
        with h5py.File(path, "r+") as f:
            f.attrs["format_version"] = np.int64(1)
    s = read_session(session_file)
    assert s.info.format_version == 1 and s.samples.ee_orientation is None
    p = read_profile(profile)
    assert p.info.format_version == 1 and p.orientation is None
    compute_profile(session_file, tmp_path / "again.h5")  # a v1 session computes as before


def test_stored_quaternions_must_be_unit(tmp_path):
    pose_trajectory(tmp_path / "traj.csv")
    profile = tmp_path / "p.h5"
    compute_profile(FIG3_CSV, profile, trajectory=load_trajectory(tmp_path / "traj.csv"))
    with h5py.File(profile, "r+") as f:
        f["orientation"][7] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(InputError, match=r"dataset /orientation, row 7: quaternion of norm 2"):
        read_profile(profile)


def _shepperd_by_table(m: np.ndarray) -> np.ndarray:
    """Shepperd's method as a gather from a stacked table (argmax pivot): the formulation
    the kernel's quaternions were first computed with, and saved files hold."""
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    m01, m10, m02, m20, m12, m21 = (
        m[:, 0, 1],
        m[:, 1, 0],
        m[:, 0, 2],
        m[:, 2, 0],
        m[:, 1, 2],
        m[:, 2, 1],
    )
    tr = m00 + m11 + m22
    cand = np.stack([1.0 + 2.0 * m00 - tr, 1.0 + 2.0 * m11 - tr, 1.0 + 2.0 * m22 - tr, 1.0 + tr])
    pivot = np.argmax(cand, axis=0)
    top = np.take_along_axis(cand, pivot[None], axis=0)[0]
    half = 0.5 / np.sqrt(top)
    s01, s02, s12 = m01 + m10, m02 + m20, m12 + m21
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    table = np.stack(
        [
            np.stack([cand[0], s01, s02, d21]),
            np.stack([s01, cand[1], s12, d02]),
            np.stack([s02, s12, cand[2], d10]),
            np.stack([d21, d02, d10, cand[3]]),
        ]
    )
    q = np.take_along_axis(table, pivot[None, None, :], axis=0)[0] * half
    q /= np.sqrt((q * q).sum(axis=0))
    q *= np.where(q[3] < 0.0, -1.0, 1.0)
    return q.T


def test_quaternions_are_the_table_formulation_bit_for_bit():
    """In place with three comparisons for the pivot, the same bits as the gather from a
    stacked table, on random rotations and on those where candidates tie or vanish
    (identity, half turns about the axes and diagonals, quarter turns)."""
    from scipy.spatial.transform import Rotation

    from wiggle.method.rotations import (
        SHEPPERD_WORK_ROWS,
        quaternion_from_matrix,
        shepperd_components,
    )

    rots = [Rotation.random(20_000, random_state=4).as_matrix()]
    axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1], [1, 1, 1]])
    for angle in (0.0, np.pi / 2, np.pi, -np.pi / 2, 3 * np.pi / 4):
        rots.append(
            Rotation.from_rotvec(angle * axes / np.linalg.norm(axes, axis=1)[:, None]).as_matrix()
        )
    rots.append(np.round(Rotation.random(500, random_state=5).as_matrix(), 1))  # ties likely
    m = np.concatenate(rots)
    want = _shepperd_by_table(m)
    got = quaternion_from_matrix(m)
    assert got.tobytes() == want.tobytes()
    # The kernel's call: rows of a work buffer, the result into a given array.
    # A buffer wider than the rows, as the kernel's last piece of a chunk has it.
    work = np.full((SHEPPERD_WORK_ROWS, len(m) + 3), np.nan)
    out = np.empty((4, len(m)))
    comps = [m[:, 0, 0], m[:, 1, 1], m[:, 2, 2], m[:, 0, 1], m[:, 1, 0], m[:, 0, 2], m[:, 2, 0]]
    comps += [m[:, 1, 2], m[:, 2, 1]]
    assert shepperd_components(*comps, out=out, work=work) is out
    assert out.T.tobytes() == want.tobytes()
