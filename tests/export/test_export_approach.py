"""``export --from``: the approach from where the arm stands to the profile's first pose.

Checked against hand computations (the minimum-jerk law's peaks), and against an independent
simulation: a point mass m on the spring K and the damper D the export states, dragged along
the exported equilibrium (m ẍ = K (x_d - x) - D ẋ, integrated by scipy), must never be pulled
by more than 20 N nor move faster than 0.25 m/s."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from test_export_layouts import FLANGE_DOWN, read_bag
from test_export_support import invoke

from wiggle.export import approach
from wiggle.files.profile import ProfileInfo, ProfileWriter
from wiggle.params import Params


def test_the_minimum_jerk_law_by_hand():
    u = np.linspace(0, 1, 100_001)
    s = approach.minimum_jerk(u)
    assert s[0] == 0.0 and s[-1] == 1.0
    v = np.gradient(s, u)
    a = np.gradient(v, u)
    assert v.max() == pytest.approx(approach.PEAK_SPEED, rel=1e-6)  # 15/8 at u = 1/2
    assert np.abs(a).max() == pytest.approx(approach.PEAK_ACCELERATION, rel=1e-4)


def test_the_plan_meets_every_limit_and_is_the_shortest():
    start = approach.ApproachStart((0.3, 0.0, 0.5), (1.0, 0.0, 0.0, 0.0), "test")
    k = 200.0 * np.eye(3)
    for d, m in ((28.0, 1.0), (63.0, 5.0), (150.0, 10.0)):
        a = approach.plan(start, np.array([0.45, 0.0, 0.4]), np.array(FLANGE_DOWN), d, m, k)
        assert a.peak_speed_m_per_s <= 0.25 + 1e-12
        assert d * a.peak_speed_m_per_s + m * a.peak_acceleration_m_per_s2 <= 20.0 + 1e-9
        # the shortest: one of the limits is met exactly (or the 0.5 s floor)
        assert (
            a.peak_speed_m_per_s == pytest.approx(0.25)
            or a.force_bound_n == pytest.approx(20.0)
            or a.duration_s == pytest.approx(0.5)
        )
    assert approach.reach_before_force_n(np.diag([100.0, 400.0, 800.0])) == pytest.approx(0.025)


def constant_profile(path, k, position, n=300):
    params = Params()
    info = ProfileInfo("crafted", "0" * 64, 100.0, params.method.window_samples(), params.to_dict())
    w = ProfileWriter(path, info, orientation=True)
    w.append(
        t=np.arange(n) / 100.0,
        position=np.tile(position, (n, 1)),
        stiffness=np.tile(k, (n, 1, 1)),
        axes=np.tile([0.3, 0.2, 0.1], (n, 1)),
        rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        valid=np.ones(n, dtype=bool),
        haptic_stiffness=np.tile(k / 100.0, (n, 1, 1)),
        orientation=np.tile(FLANGE_DOWN, (n, 1)),
    )
    w.finish([], None)
    return path


@pytest.mark.parametrize("mass", [1.0, 6.0])
def test_a_point_mass_dragged_along_the_approach_stays_within_20_n(tmp_path, mass):
    """From 0.25 m away with K 800 N/m (the generic target holds the first K), the damping
    the export designs for the mass: the simulated pull and speed stay within the limits,
    and the approach ends on the first pose."""
    k = 800.0 * np.eye(3)
    first = np.array([0.5, 0.1, 0.4])
    src = constant_profile(tmp_path / "p.h5", k, first)
    start = "pose:0.3,0.25,0.45,1,0,0,0"
    out = tmp_path / "b"
    res = invoke(
        *(src, "-o", out, "--layout", "wiggle", "--rate", "1000", "--from", start),
        *("--mass", str(mass)),
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((out / "wiggle.meta.json").read_text())
    a = meta["approach"]
    assert a["distance_m"] == pytest.approx(np.linalg.norm(first - [0.3, 0.25, 0.45]))
    got, _ = read_bag(out)
    poses = got["/wiggle/equilibrium_pose"]
    t = np.array([stamp for stamp, _ in poses]) * 1e-9
    x_d = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in poses])
    d6 = np.array(got["/wiggle/damping"][0][1].data).reshape(6, 6)
    d = d6[:3, :3]
    np.testing.assert_allclose(x_d[0], [0.3, 0.25, 0.45])  # where the arm stands
    n = a["samples"]
    np.testing.assert_allclose(x_d[n], first)  # then the profile's first pose
    # independent: the mass on the spring and damper, following the held equilibrium
    t = t - t[0]

    def rhs(time, y):
        i = min(int(np.searchsorted(t, time, side="right")) - 1, len(t) - 1)
        x, v = y[:3], y[3:]
        return np.r_[v, (k @ (x_d[i] - x) - d @ v) / mass]

    span = t[n] + 1.0
    sol = solve_ivp(rhs, (0, span), np.r_[x_d[0], 0, 0, 0], max_step=2e-3, rtol=1e-7, atol=1e-9)
    idx = np.clip(np.searchsorted(t, sol.t, side="right") - 1, 0, len(t) - 1)
    pull = np.linalg.norm((x_d[idx] - sol.y[:3].T) @ k.T, axis=1)
    speed = np.linalg.norm(sol.y[3:].T, axis=1)
    assert pull.max() <= 20.0 * 1.02, pull.max()
    assert speed.max() <= 0.25 * 1.02, speed.max()
    assert pull.max() > 5.0  # the bound is not idle: it shapes the approach


def test_without_from_the_export_says_how_far_the_arm_may_stand(tmp_path):
    src = constant_profile(tmp_path / "p.h5", np.diag([100.0, 400.0, 800.0]), [0.5, 0.0, 0.4])
    res = invoke(src, "-o", tmp_path / "b", "--layout", "wiggle")
    assert res.exit_code == 0, res.output
    assert "more than 25 mm from it" in " ".join(res.output.split())  # 20 N / 800 N/m
    for spec, says in (
        ("pose:0,0,0.4,0,0,0,2", "unit norm"),
        ("pose:nan,0,0.4,1,0,0,0", "finite"),
        ("elbow", "expected ready"),
        ("joints:1,2,3", "q1,...,q7"),
    ):
        res = invoke(src, "-o", tmp_path / "c", "--layout", "wiggle", "--from", spec)
        assert res.exit_code == 2 and says in " ".join(res.output.split()), (spec, res.output)
    res = invoke(src, "-o", tmp_path / "c.csv", "--format", "matrix", "--from", "ready")
    assert res.exit_code == 2 and "export a bag" in " ".join(res.output.split())
    assert not (tmp_path / "c").exists() and not (tmp_path / "c.csv").exists()


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="needs the sim extra"
)
def test_from_ready_starts_where_the_panda_stands_and_inspect_shows_it(tmp_path, wiggle):
    """Mayr's bag from Franka's ready pose ([0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4]): the first
    message is the tool's pose there (flange down, 0.307 m ahead and 0.487 m up: the DH
    table's forward kinematics), then the approach, the ramp-in, the profile, the hold."""
    src = constant_profile(tmp_path / "p.h5", 600.0 * np.eye(3), [0.45, 0.0, 0.4])
    bag = tmp_path / "m.bag"
    res = wiggle(
        *("export", src, "-o", bag, "--layout", "mayr", "--ros", "1", "--rate", "500"),
        *("--ramp-in", "1", "--from", "ready", "--robot", "panda"),
    )
    assert res.returncode == 0, res.stderr
    meta = json.loads((tmp_path / "m.bag.meta.json").read_text())
    a = meta["approach"]
    assert a["from"].startswith("ready") and "0.7854" in a["from"]
    ready = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
    got, _ = read_bag(bag, ros=1)
    poses = got["/CartesianImpedance_trajectory_controller/reference_pose"]
    p = poses[0][1].pose.position
    np.testing.assert_allclose([p.x, p.y, p.z], a["from_position_m"], atol=1e-9)
    assert a["from_position_m"] == pytest.approx([0.3069, 0.0, 0.4869], abs=2e-3)
    assert len(ready) == 7 and a["stiffness_n_per_m"] == (200.0 * np.eye(3)).tolist()
    n_profile = round(2.99 * 500) + 1  # 300 samples at 100 Hz, at 500 Hz
    assert len(poses) == a["samples"] + meta["ramp_in"]["samples"] + n_profile + 1000
    assert a["samples"] == int(np.ceil(a["duration_s"] * 500 - 1e-9))
    assert a["peak_speed_m_per_s"] <= 0.25 and a["force_bound_n"] <= 20.0 + 1e-9
    shown = wiggle("inspect", bag)
    assert shown.returncode == 0, shown.stderr
    text = " ".join(shown.stdout.split())
    assert "approach" in text and "from ready" in text and "hold" in text


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="needs the sim extra"
)
def test_mayr_s_executed_damping_ratio_on_the_arm(tmp_path):
    """With --robot the sidecar states the damping ratio Mayr's law gives on the arm: its
    per-axis D = f 2 sqrt(K_ii) from the factors the bag sends, on the arm's translational
    inertia. Independently: the exact poles of Lambda x'' + D x' + K x = 0 (scipy's eig of
    the state matrix), D from the damping-factor messages read back from the bag."""
    from scipy.linalg import eig
    from scipy.spatial.transform import Rotation

    from wiggle.export.damping import translational_inertia
    from wiggle.robot.inertia import InertiaAlongPath
    from wiggle.robot.model import load_arm

    k = np.diag([300.0, 500.0, 800.0])
    pose = np.array([0.45, 0.05, 0.4])
    src = constant_profile(tmp_path / "p.h5", k, pose)
    bag = tmp_path / "m.bag"
    res = invoke(
        *(src, "-o", bag, "--layout", "mayr", "--ros", "1", "--rate", "100"),
        *("--robot", "panda", "--hold", "0", "--filter-time-constant", "0"),
    )
    assert res.exit_code == 0, res.output
    stated = json.loads((tmp_path / "m.bag.meta.json").read_text())["bag"]["executed_damping_ratio"]
    got, _ = read_bag(bag, ros=1)
    (_, factors), *_ = got["/CartesianImpedance_trajectory_controller/set_damping_factors"]
    # ROS 1's controller clamps the factors it receives to [0.001, 2] (ros1 3c6b616
    # cartesian_impedance_controller_ros.h l.306-307, ros.cpp l.348-357): the bag sends
    # them clamped (the design asks 2.3 along z here), and says so
    sent = np.array([factors.force.x, factors.force.y, factors.force.z])
    assert sent.max() == 2.0 and "clamps damping factors" in " ".join(res.output.split())
    meta = json.loads((tmp_path / "m.bag.meta.json").read_text())
    assert meta["bag"]["damping_factors"]["max"] > 2.0
    assert meta["bag"]["damping_factors"]["clamped_samples"] == 300
    f = np.clip(sent, 0.001, 2.0)
    d = np.diag(f * 2.0 * np.sqrt(np.diag(k)))
    # the arm's inertia along the path (as the export's --robot computes it: inverse
    # kinematics sample by sample), then each sample's exact poles
    n = 300
    six = InertiaAlongPath(load_arm("panda"))(
        np.arange(n) / 100.0,
        np.tile(pose, (n, 1)),
        np.tile(Rotation.from_quat(FLANGE_DOWN).as_quat(), (n, 1)),
    )
    zetas = []
    for lam in translational_inertia(six):
        inv = np.linalg.inv(lam)
        a = np.block([[np.zeros((3, 3)), np.eye(3)], [-inv @ k, -inv @ d]])
        poles = eig(a, right=False)
        zetas.append(np.minimum(-poles.real / np.abs(poles), 1.0).min())
    assert stated["least_damped_min"] == pytest.approx(min(zetas), abs=1e-9)
    assert stated["least_damped_max"] == pytest.approx(max(zetas), abs=1e-9)
    assert stated["least_damped_min"] < 0.95  # a coupled design's diagonal: not critical


def test_the_hints_count_from_the_profile_s_first_sample(tmp_path):
    """A ramp-in ends at the profile's first K: the reach the export states is that K's
    (20 N / 800 N/m = 25 mm), not the ramp's start (200 N/m: 100 mm); and an approach (at
    Mayr's initial 200 N/m) before a stiff first K still gets the --ramp-in hint."""
    src = constant_profile(tmp_path / "p.h5", 800.0 * np.eye(3), [0.5, 0.0, 0.4])
    res = invoke(src, "-o", tmp_path / "b", "--layout", "mayr", "--ramp-in", "1", "--rate", "100")
    assert res.exit_code == 0, res.output
    assert "more than 25 mm from it" in " ".join(res.output.split())
    res = invoke(
        *(src, "-o", tmp_path / "c.bag", "--layout", "mayr", "--ros", "1", "--rate", "100"),
        *("--from", "pose:0.4,0,0.45,1,0,0,0"),
    )
    assert res.exit_code == 1
    assert "--ramp-in S ramps to the profile's first K" in " ".join(str(res.exception).split())
