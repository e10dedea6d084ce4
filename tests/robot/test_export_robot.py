"""``wiggle export --robot``: D from the arm's own inertia along the trajectory.

Checked against an independent computation: Λ = (J_v M⁻¹ J_vᵀ)⁻¹ from MuJoCo's Jacobian and
mass matrix at the inverse kinematics' joints, and D = L (L⁻¹ K L⁻ᵀ)^½ Lᵀ 2ζ (Λ = L Lᵀ) by
scipy's ``sqrtm``; and by simulating the export: the realised damping ratio near 1 where the
1 kg default is far below.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from scipy.linalg import eigh, sqrtm  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402
from test_simulate import constant, rot_z, write_profile  # noqa: E402

from wiggle.robot.ik import follow  # noqa: E402
from wiggle.robot.model import load_arm  # noqa: E402
from wiggle.simulation import SimulateOptions, simulate  # noqa: E402


def reference_damping(k: np.ndarray, lam: np.ndarray, zeta: float = 1.0) -> np.ndarray:
    chol = np.linalg.cholesky(lam)
    w = np.linalg.inv(chol)
    return 2.0 * zeta * (chol @ np.real(sqrtm(w @ k @ w.T)) @ chol.T)


def mujoco_lambda(arm, q: np.ndarray) -> np.ndarray:
    m, d = arm.model, arm.data
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    jp = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, None, arm.site)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return np.linalg.inv(jp @ np.linalg.inv(full) @ jp.T)


def mujoco_lambda6(arm, q: np.ndarray) -> np.ndarray:
    m, d = arm.model, arm.data
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, arm.site)
    j = np.vstack([jp, jr])
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    return np.linalg.inv(j @ np.linalg.inv(full) @ j.T)


def test_damping_follows_the_arm_along_the_path(tmp_path, wiggle):
    t = np.arange(300) / 100.0
    position = np.column_stack([0.45 + 0.05 * t, 0.1 * np.sin(t), 0.4 + 0.0 * t])
    k = np.array([rot_z(0.3 * ti) @ np.diag([200.0, 500.0, 900.0]) @ rot_z(0.3 * ti).T for ti in t])
    path = write_profile(tmp_path / "p.h5", t, k, position)
    res = wiggle("export", path, "-o", tmp_path / "e.npz", "--robot", "panda")
    assert res.returncode == 0, res.stderr
    with np.load(tmp_path / "e.npz") as z:
        d, kk, pos, d6 = z["damping"], z["stiffness"], z["position"], z["damping_6x6"]
        meta = json.loads(str(z["meta"]))
    assert meta["damping"]["model"].startswith("double diagonalisation with the robot")
    assert "panda.xml" in meta["damping"]["inertia_source"]
    arm = load_arm("panda")
    flange_down = np.tile(Rotation.from_quat([1.0, 0, 0, 0]).as_matrix(), (len(t), 1, 1))
    # The arm is redundant: Λ depends on the joints, not the pose alone, so the joints are
    # the library's path (continuous, every sample of this 100 Hz profile solved), checked
    # to put the tool on the pose; Λ and D are then computed here from MuJoCo and scipy.
    joints = follow(arm, t, pos, flange_down).q
    for i in (0, 77, 150, 299):
        x, r = arm.tool_pose(joints[i])
        np.testing.assert_allclose(x, pos[i], atol=1e-4)
        np.testing.assert_allclose(r, flange_down[i], atol=1e-3)
        expected = reference_damping(kk[i], mujoco_lambda(arm, joints[i]))
        np.testing.assert_allclose(d[i], expected, rtol=1e-9, atol=1e-9)
        # The full D₆ diagonalises with K₆ = diag(K, k_rot/2 I) in the modes of
        # scipy's generalised eigenproblem K₆ φ = λ Λ₆ φ (φᵀ Λ₆ φ = 1): φᵀ D₆ φ = 2 sqrt(λ).
        lam6 = mujoco_lambda6(arm, joints[i])
        k6 = np.zeros((6, 6))
        k6[:3, :3], k6[3:, 3:] = kk[i], 5.0 * np.eye(3)
        w, phi = eigh(k6, lam6)
        np.testing.assert_allclose(
            phi.T @ d6[i] @ phi, np.diag(2.0 * np.sqrt(w)), atol=1e-7 * np.abs(d6[i]).max()
        )
    six = meta["damping"]["damping_6x6"]
    assert six["rotational_stiffness_nm_per_rad"] == 10.0 and "k_rot/2" in six["formula"]
    assert meta["units"]["damping_6x6"].startswith("6x6, translation first")
    # Against 1 kg: several times more damping (the arm weighs several kilograms there).
    unit = 2.0 * np.real(sqrtm(kk[0]))
    assert np.trace(d[0]) > 1.5 * np.trace(unit)


def test_robot_with_mass_is_a_usage_error(tmp_path, wiggle):
    path = constant(tmp_path / "p.h5", 500 * np.eye(3))
    res = wiggle("export", path, "-o", tmp_path / "e.npz", "--robot", "panda", "--mass", "3")
    assert res.returncode == 2
    assert not (tmp_path / "e.npz").exists()


def test_export_at_the_base_names_the_time_and_at(tmp_path, wiggle):
    t = np.arange(100) / 100.0
    path = write_profile(
        tmp_path / "p.h5", t, np.tile(500 * np.eye(3), (100, 1, 1)), np.zeros((100, 3))
    )
    res = wiggle("export", path, "-o", tmp_path / "e.npz", "--robot", "panda")
    assert res.returncode == 1 and "Traceback" not in res.stderr
    assert "cannot reach the pose at t = 0.000 s" in res.stderr and "--at" in res.stderr
    assert not (tmp_path / "e.npz").exists()
    res = wiggle("export", path, "-o", tmp_path / "e.npz", "--robot", "panda", "--at", "0.5,0,0.4")
    assert res.returncode == 0, res.stderr
    with np.load(tmp_path / "e.npz") as z:
        np.testing.assert_allclose(z["position"], np.tile([0.5, 0.0, 0.4], (100, 1)))


def test_the_export_with_the_arm_s_inertia_damps_as_asked(tmp_path, wiggle):
    path = constant(tmp_path / "p.h5", np.diag([250.0, 500.0, 900.0]))
    res = wiggle("export", path, "-o", tmp_path / "robot.npz", "--rate", "1000", "--robot", "panda")
    assert res.returncode == 0, res.stderr
    res = wiggle("export", path, "-o", tmp_path / "unit.npz", "--rate", "1000")
    assert res.returncode == 0, res.stderr
    options = SimulateOptions(friction="off", playing=False, probe_at_s=(1.0,))
    robot = simulate(tmp_path / "robot.npz", options).frictionless.probes[0]
    unit = simulate(tmp_path / "unit.npz", options).frictionless.probes[0]
    # The goal: every mode a push along a principal axis excites damped as asked (the
    # export's full D₆ is executed), where 1 kg leaves them at 0.3-0.6.
    np.testing.assert_allclose(robot.mode_damping_ratio, 1.0, atol=0.1)
    assert unit.mode_damping_ratio.max() < 0.7
    assert unit.damping_ratio.max() < 0.8
    # The soft axis settles sooner (2.0 s with 1 kg, 1.7 s here: critical damping of the
    # slowest mode its push excites, the tool's turn on the rotational spring, k_rot = 10 N
    # m/rad); the stiffer ones in half a second.
    assert robot.settling_s[0] < 0.9 * unit.settling_s[0]
    assert robot.settling_s.max() < 1.8 and robot.settling_s[1:].max() < 0.8
