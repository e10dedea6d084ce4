"""The shipped Panda against Franka's published facts, and user models' errors.

Forward kinematics is checked against the DH table (Craig's convention) written out here
from Franka's documentation, independently of the MJCF; the inertia against the engine's
forward dynamics (a force on the tool, the acceleration it causes); masses against the
identification's published values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from wiggle.errors import InputError  # noqa: E402
from wiggle.robot.model import load_arm  # noqa: E402

#: Franka's documented DH table: (a_{i-1}, d_i, alpha_{i-1}), m and rad; flange d = 0.107 m.
DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
]
FLANGE_M = 0.107
#: Gaz et al. (RA-L 2019) link masses 1-7 as franka_ros publishes them, the hand, link 0.
MASSES_KG = [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522, 0.73, 0.629769]
#: Franka's "Limits for Panda".
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
TORQUE = [87, 87, 87, 87, 12, 12, 12]


def craig(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    ca, sa, ct, st = math.cos(alpha), math.sin(alpha), math.cos(theta), math.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -d * sa],
            [st * sa, ct * sa, ca, d * ca],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def flange_dh(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        t = t @ craig(a, d, alpha, theta)
    return t @ craig(0.0, FLANGE_M, 0.0, 0.0)


@pytest.fixture(scope="module")
def panda():
    return load_arm("panda")


def test_forward_kinematics_is_franka_dh_table(panda):
    rng = np.random.default_rng(3)
    flange = mujoco.mj_name2id(panda.model, mujoco.mjtObj.mjOBJ_SITE, "flange")
    for q in [panda.ready, np.array([0, 0, 0, -1.5, 0, 1.5, 0])] + [
        rng.uniform(Q_MIN, Q_MAX) for _ in range(6)
    ]:
        x, _r = panda.tool_pose(q)
        expected = flange_dh(q)
        np.testing.assert_allclose(panda.data.site_xpos[flange], expected[:3, 3], atol=1e-12)
        np.testing.assert_allclose(
            panda.data.site_xmat[flange].reshape(3, 3), expected[:3, :3], atol=1e-12
        )
        # The tool point: the Franka Hand's 0.1034 m past the flange, along its z axis.
        np.testing.assert_allclose(x, expected[:3, 3] + 0.1034 * expected[:3, 2], atol=1e-12)


def test_ready_pose_is_franka_ready_pose(panda):
    np.testing.assert_allclose(
        panda.ready, [0, -math.pi / 4, 0, -3 * math.pi / 4, 0, math.pi / 2, math.pi / 4]
    )
    _x, r = panda.tool_pose(panda.ready)
    # Flange down in front of the base (libfranka's O_T_EE at the ready pose: x ahead, z down).
    np.testing.assert_allclose(flange_dh(panda.ready)[:3, 3], [0.30689, 0.0, 0.59028], atol=1e-5)
    np.testing.assert_allclose(r, np.diag([1.0, -1.0, -1.0]), atol=1e-9)


def test_limits_and_masses_are_the_published_ones(panda):
    np.testing.assert_allclose(panda.limits.q_max, Q_MAX)
    np.testing.assert_allclose(panda.limits.q_min, Q_MIN)
    np.testing.assert_allclose(panda.limits.torque, TORQUE)
    assert panda.model.body_mass.sum() == pytest.approx(sum(MASSES_KG), abs=1e-9)


def test_translational_inertia_against_forward_dynamics(panda):
    """Λ⁻¹ F is the tool's acceleration under a force F at rest (gravity compensated):
    the engine's forward dynamics, not the code under test, gives the acceleration."""
    rng = np.random.default_rng(5)
    m, d = panda.model, panda.data
    body = int(m.site_bodyid[panda.site])
    for _ in range(4):
        q = rng.uniform(np.array(Q_MIN) + 0.3, np.array(Q_MAX) - 0.3)
        lam = panda.translational_inertia(q)
        assert np.allclose(lam, lam.T)
        assert np.linalg.eigvalsh(lam).min() > 0
        for axis in range(3):
            f = np.eye(3)[axis] * 2.0
            mujoco.mj_resetData(m, d)
            d.qpos[panda.qpos] = q
            mujoco.mj_forward(m, d)
            qfrc = np.zeros(m.nv)
            mujoco.mj_applyFT(m, d, f, np.zeros(3), d.site_xpos[panda.site], body, qfrc)
            d.qfrc_applied[:] = qfrc + d.qfrc_bias  # gravity and Coriolis cancelled
            mujoco.mj_forward(m, d)
            jp = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jp, None, panda.site)
            np.testing.assert_allclose(jp @ d.qacc, np.linalg.solve(lam, f), rtol=1e-8, atol=1e-10)


def test_friction_is_off_unless_asked():
    off, on = load_arm("panda"), load_arm("panda", friction=True)
    assert not off.model.dof_frictionloss.any()
    assert (on.model.dof_frictionloss > 0).all()


def test_tool_offset(panda):
    longer = load_arm("panda", tool_offset_m=0.2)
    x0, r = panda.tool_pose(panda.ready)
    x1, _ = longer.tool_pose(panda.ready)
    np.testing.assert_allclose(x1 - x0, (0.2 - 0.1034) * r[:, 2], atol=1e-12)


SIX_JOINTS = """<mujoco><worldbody><body name="b0">
{bodies}
</body></worldbody></mujoco>"""


def chain(joints: int, site: bool = True) -> str:
    inner = '<site name="end_effector"/>' if site else ""
    for i in reversed(range(joints)):
        inner = (
            f'<body name="l{i}" pos="0 0 0.1"><joint name="j{i}" axis="0 1 0"/>'
            f'<geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.02"/>{inner}</body>'
        )
    return SIX_JOINTS.format(bodies=inner)


@pytest.mark.parametrize(
    "text, message",
    [
        (chain(7, site=False), "has no site named 'end_effector'"),
        (
            chain(6),
            "has 6 joints (hinge, hinge, hinge, hinge, hinge, hinge); wiggle needs 7 hinges",
        ),
        ("<mujoco><worldbody><body", "not a usable MJCF model"),
        ("not xml at all", "not a usable MJCF model"),
    ],
)
def test_user_model_errors_are_one_line(tmp_path, text, message):
    path = tmp_path / "arm.xml"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        load_arm(path)
    assert message in str(exc.value) and str(path) in str(exc.value)
    assert "\n" not in str(exc.value)


def test_a_user_model_with_seven_joints_loads(tmp_path):
    path = tmp_path / "arm.xml"
    path.write_text(chain(7))
    arm = load_arm(path)
    assert len(arm.dofs) == 7
    np.testing.assert_allclose(arm.ready, 0.0)  # no keyframe, unlimited joints: mid-range


def test_missing_model_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_arm(tmp_path / "nope.xml")
    with pytest.raises(InputError, match="no robot-model preset named 'kuka'"):
        load_arm("kuka")
