"""``wiggle simulate``: the realised stiffness of the simulated Panda against the commanded.

The realised stiffness is measured by the simulation itself (pushes at the tool), and
compared with the K the profile commands, a quantity the test writes: an isotropic, an
anisotropic rotated and a time-varying profile, friction off, within 2 %. Damping from the
arm's inertia against the 1 kg default; the export of a profile simulated equals the
profile; errors are one line; runs are deterministic.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from conftest import assert_one_line_error

from wiggle.errors import InputError
from wiggle.files.profile import ProfileInfo, ProfileWriter
from wiggle.params import Params
from wiggle.simulation import SimulateOptions, simulate

AT = np.array([0.5, 0.0, 0.4])


def rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def write_profile(path, t, stiffness, position=None):
    """A profile file holding exactly these samples (the compliance axes are placeholders)."""
    n = len(t)
    position = np.tile(AT, (n, 1)) if position is None else position
    params = Params()
    info = ProfileInfo(
        source_file="crafted.csv",
        source_sha256="0" * 64,
        rate_hz=1.0 / float(np.median(np.diff(t))),
        window_samples=params.method.window_samples(),
        params=params.to_dict(),
    )
    w = ProfileWriter(path, info)
    w.append(
        t=t,
        position=position,
        stiffness=stiffness,
        axes=np.full((n, 3), 0.1),
        rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        valid=np.ones(n, dtype=bool),
        haptic_stiffness=stiffness / 100.0,
    )
    w.finish([], None)
    return path


def constant(path, k, seconds=2.0):
    t = np.arange(int(seconds * 100)) / 100.0
    return write_profile(path, t, np.tile(k, (len(t), 1, 1)))


def relative(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


FROZEN = dict(friction="off", playing=False, probe_at_s=(1.0,))


def test_isotropic_profile_is_realised(tmp_path):
    k = 500.0 * np.eye(3)
    r = simulate(constant(tmp_path / "p.h5", k), SimulateOptions(**FROZEN))
    (probe,) = r.frictionless.probes
    assert relative(probe.frozen, k) < 0.02
    np.testing.assert_allclose(probe.frozen_ratio, 1.0, atol=0.02)
    assert r.ok and r.worst_deviation < 0.02


def test_anisotropic_rotated_profile_is_realised(tmp_path):
    r30 = rot_z(np.radians(30.0))
    k = r30 @ np.diag([200.0, 600.0, 1000.0]) @ r30.T
    r = simulate(constant(tmp_path / "p.h5", k), SimulateOptions(**FROZEN))
    (probe,) = r.frictionless.probes
    assert relative(probe.frozen, k) < 0.02
    np.testing.assert_allclose(np.linalg.eigvalsh(probe.commanded), [200.0, 600.0, 1000.0])
    np.testing.assert_allclose(probe.frozen_ratio, 1.0, atol=0.02)
    # The off-diagonal part is executed, not dropped: K_xy of the realised matrix.
    assert probe.frozen[0, 1] == pytest.approx(k[0, 1], rel=0.03)


def test_time_varying_profile_is_realised_while_it_plays(tmp_path):
    t = np.arange(800) / 100.0
    g = 300.0 + 500.0 * t / t[-1]  # 300 -> 800 N/m along x over 8 s
    k = np.array([np.diag([gi, 700.0, 900.0]) for gi in g])
    path = write_profile(tmp_path / "p.h5", t, k)
    # Each push is held until the slowest mode it excites has decayed (3.7 s with the 1 kg
    # default damping), and released as long: two probes 7.6 s apart.
    r = simulate(path, SimulateOptions(friction="off", probe_at_s=(0.3, 7.9)))
    for probe in r.frictionless.probes:
        assert np.all(np.isfinite(probe.playing_ratio))
        np.testing.assert_allclose(probe.playing_ratio, 1.0, atol=0.02)
        np.testing.assert_allclose(probe.frozen_ratio, 1.0, atol=0.02)
        # The commanded K while the push settles, against the profile's own at that time.
        assert probe.playing_commanded[0, 0] > probe.commanded[0, 0]
    assert 3.0 < r.hold_s < 4.5
    assert r.frictionless.tracking_max_m < 1e-3


def test_friction_is_the_upper_bound(tmp_path):
    k = np.diag([150.0, 500.0, 900.0])
    r = simulate(
        constant(tmp_path / "p.h5", k),
        SimulateOptions(friction="both", playing=False, probe_at_s=(1.0,)),
    )
    off, on = r.cases
    assert not off.friction and on.friction
    np.testing.assert_allclose(off.probes[0].frozen_ratio, 1.0, atol=0.02)
    # Dry friction resists small motions: the arm looks stiffer, most along the soft axis.
    assert on.probes[0].frozen_ratio[0] > 1.02
    assert r.ok  # judged without friction
    # The closed loop's modes exist without friction only (dry friction is no linear map).
    assert np.all(np.isfinite(off.probes[0].mode_damping_ratio))
    assert np.all(np.isnan(on.probes[0].mode_damping_ratio))


def test_damping_from_the_arm_against_one_kilogram(tmp_path):
    k = np.diag([300.0, 600.0, 1000.0])
    path = constant(tmp_path / "p.h5", k)
    unit = simulate(path, SimulateOptions(**FROZEN)).frictionless.probes[0]
    arm = simulate(path, SimulateOptions(**FROZEN, robot_inertia=True)).frictionless.probes[0]
    # A controller with a fixed rotational block (KUKA's per-axis values) gets the 3x3 D
    # from the translational Λ: the per-axis fit reads near 1, yet the coupled
    # translation-rotation modes stay below critical (what a 3x3 D cannot reach).
    fixed = simulate(path, SimulateOptions(**FROZEN, robot_inertia=True, target="kuka"))
    three = fixed.frictionless.probes[0]
    # 1 kg under-damps a 3-6 kg arm: ζ ≈ sqrt(1 / m) per axis.
    assert unit.damping_ratio.max() < 0.8
    np.testing.assert_allclose(three.damping_ratio, 1.0, atol=0.15)
    assert np.all(np.abs(three.damping_ratio - 1) < np.abs(unit.damping_ratio - 1))
    assert np.all(three.mode_damping_ratio > unit.mode_damping_ratio)
    assert unit.mode_damping_ratio.min() < 0.6 and three.mode_damping_ratio.min() < 0.9
    # The generic target takes the full D₆ from Λ₆: every mode at the requested ζ.
    np.testing.assert_allclose(arm.mode_damping_ratio, 1.0, atol=0.05)
    assert fixed.damping.get("damping_6x6") is None


def test_simulating_an_export_equals_simulating_its_profile(tmp_path, wiggle):
    k = rot_z(0.4) @ np.diag([250.0, 500.0, 800.0]) @ rot_z(0.4).T
    path = constant(tmp_path / "p.h5", k)
    res = wiggle("export", path, "-o", tmp_path / "e.npz", "--rate", "1000")
    assert res.returncode == 0, res.stderr
    options = SimulateOptions(**FROZEN)
    a = simulate(path, options).frictionless
    b = simulate(tmp_path / "e.npz", options).frictionless
    for name in ("frozen", "frozen_ratio", "damping_ratio", "commanded"):
        assert np.array_equal(getattr(a.probes[0], name), getattr(b.probes[0], name)), name
    assert np.array_equal(a.trace["position"], b.trace["position"])


def test_runs_are_deterministic(tmp_path):
    path = constant(tmp_path / "p.h5", np.diag([200.0, 400.0, 800.0]), seconds=1.0)
    options = SimulateOptions(friction="off", probe_at_s=(0.5,))
    a, b = simulate(path, options), simulate(path, options)
    for pa, pb in zip(a.frictionless.probes, b.frictionless.probes, strict=True):
        assert np.array_equal(pa.frozen, pb.frozen) and np.array_equal(pa.playing, pb.playing)
    assert np.array_equal(a.frictionless.trace["tau"], b.frictionless.trace["tau"])


def test_a_profile_at_the_base_is_refused_with_the_hint(tmp_path):
    t = np.arange(200) / 100.0
    path = write_profile(
        tmp_path / "p.h5", t, np.tile(500 * np.eye(3), (200, 1, 1)), np.zeros((200, 3))
    )
    with pytest.raises(InputError, match=r"inside the robot's base at t = 0.000 s.*--at x,y,z"):
        simulate(path, SimulateOptions(**FROZEN))
    r = simulate(path, SimulateOptions(**FROZEN, at_m=(0.5, 0.0, 0.4)))
    assert r.ok
    assert "simulated flange down" in " ".join(r.warnings)


def test_an_unreachable_pose_is_refused_with_its_time(tmp_path):
    t = np.arange(300) / 100.0
    position = np.column_stack([0.4 + 0.4 * t, 0 * t, 0.4 + 0 * t])  # out to 1.6 m
    path = write_profile(tmp_path / "p.h5", t, np.tile(500 * np.eye(3), (300, 1, 1)), position)
    with pytest.raises(InputError, match=r"cannot reach the pose at t = \d\.\d+ s.*mm"):
        simulate(path, SimulateOptions(**FROZEN))


def test_cli_table_result_file_and_verdict(tmp_path, wiggle):
    path = constant(tmp_path / "p.h5", np.diag([200.0, 500.0, 900.0]))
    # The verdict: a tolerance the arm cannot meet exits 1 with one line; the result is kept.
    args = ("-o", tmp_path / "sim.h5", "--friction", "off", "--no-playing", "--probe-at", "1")
    res = wiggle("simulate", path, *args, "--tolerance", "1e-6")
    assert "realised / commanded" in res.stdout and "outside the tolerance" in res.stdout
    assert res.returncode == 1 and "Traceback" not in res.stderr
    errors = [line for line in res.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and "realised stiffness misses the commanded" in errors[0]
    assert res.stderr.splitlines()[-1] == errors[0]  # after the warnings, once
    import h5py

    with h5py.File(tmp_path / "sim.h5") as f:
        assert f.attrs["format"] == "wiggle-simulation" and not f.attrs["ok"]
        g = f["friction_off"]
        for name in g:
            assert "units" in g[name].attrs, name
        np.testing.assert_allclose(g["ratio_frozen"][0], 1.0, atol=0.02)


def test_cli_errors_are_one_line_and_leave_nothing(tmp_path, wiggle):
    t = np.arange(200) / 100.0
    at_base = write_profile(
        tmp_path / "b.h5", t, np.tile(500 * np.eye(3), (200, 1, 1)), np.zeros((200, 3))
    )
    res = wiggle("simulate", at_base, "-o", tmp_path / "out.h5")
    assert res.returncode == 1
    assert_one_line_error(res, "inside the robot's base", "--at")
    assert not (tmp_path / "out.h5").exists()
    bad = tmp_path / "arm.xml"
    bad.write_text("<mujoco/>")
    res = wiggle("simulate", at_base, "--at", "0.5,0,0.4", "--robot", bad)
    assert_one_line_error(res, "has no site named 'end_effector'")
    res = wiggle("simulate", at_base, "--at", "0.5,0")
    assert res.returncode == 2


def test_without_the_extra_one_line_names_it(tmp_path):
    path = constant(tmp_path / "p.h5", 500 * np.eye(3))
    script = (
        "import sys; sys.modules['mujoco'] = None\n"
        "from wiggle_cli.entry import main\n"
        f"sys.argv = ['wiggle', 'simulate', {str(path)!r}]\n"
        "main()\n"
    )
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "wiggle[sim]"' in lines[0], res.stderr


def export(path, output, **options):
    """``wiggle export`` in-process (its command line is tested in tests/export)."""
    from wiggle.export import ExportOptions, export_profile

    name = output.name
    fmt = "rosbag1" if name.endswith(".bag") else "npz" if name.endswith(".npz") else "rosbag2"
    options.setdefault("orientation", (1.0, 0.0, 0.0, 0.0))
    opts = ExportOptions(format=fmt, rate_hz=1000.0, **options)
    export_profile(path, output, opts)
    return output


@pytest.mark.parametrize("layout, ros", [("wiggle", 1), ("mayr", 1), ("icube", 2)])
def test_simulating_a_bag_equals_simulating_its_npz(tmp_path, layout, ros):
    """What ``rosbag play`` sends, read back through the layout's own messages, is what the
    npz export holds (diagonal K for Mayr's per-axis layout: a diagonal profile here)."""
    k = (
        np.diag([250.0, 500.0, 800.0])
        if layout == "mayr"
        else rot_z(0.4) @ np.diag([250.0, 500.0, 800.0]) @ rot_z(0.4).T
    )
    path = constant(tmp_path / "p.h5", k)
    # Mayr's controller starts at 200 N/m: the export ramps from there (its sidecar says so)
    ramp = {"ramp_in_s": 1.0} if layout == "mayr" else {}
    bag = export(path, tmp_path / ("b.bag" if ros == 1 else "b"), layout=layout, **ramp)
    export(path, tmp_path / "e.npz")
    options = SimulateOptions(**FROZEN)
    a = simulate(tmp_path / "e.npz", options).frictionless.probes[0]
    b = simulate(bag, options).frictionless.probes[0]
    np.testing.assert_array_equal(a.commanded, b.commanded)
    np.testing.assert_allclose(b.frozen_ratio, a.frozen_ratio, rtol=1e-9)
    np.testing.assert_allclose(b.frozen_ratio, 1.0, atol=0.02)


def test_a_franka_bag_is_refused_with_the_hint(tmp_path, wiggle):
    path = constant(tmp_path / "p.h5", 300 * np.eye(3))  # within franka's [0, 400] N/m
    bag = export(path, tmp_path / "f.bag", layout="franka")
    res = wiggle("simulate", bag)
    assert_one_line_error(res, "carries the pose only", "--target franka")


def test_robot_inertia_in_simulate_is_the_export_s_rule(tmp_path):
    """``simulate --robot-inertia`` of a profile runs exactly the D ``export --robot`` writes
    (one implementation of the rule), and is refused for an export, which carries its own."""
    path = constant(tmp_path / "p.h5", rot_z(0.3) @ np.diag([300.0, 600.0, 900.0]) @ rot_z(0.3).T)
    options = SimulateOptions(**FROZEN, robot_inertia=True)
    a = simulate(path, options)
    from wiggle.robot.inertia import InertiaAlongPath
    from wiggle.robot.model import load_arm

    npz = tmp_path / "e.npz"
    export(path, npz, robot_inertia=InertiaAlongPath(load_arm("panda")))
    b = simulate(npz, SimulateOptions(**FROZEN))
    pa, pb = a.frictionless.probes[0], b.frictionless.probes[0]
    assert np.array_equal(pa.damping_ratio, pb.damping_ratio)
    assert a.damping["model"].startswith("double diagonalisation with the robot")
    with pytest.raises(InputError, match="an export carries its own damping"):
        simulate(npz, options)


def test_a_mayr_bag_is_simulated_from_the_controller_s_initial_state(tmp_path):
    """The sidecar's model starts Mayr's filter at 200 N/m: the simulation reads the same
    start and the same filter from the bag's sidecar."""
    from wiggle.export.bag_commands import read_bag_commands
    from wiggle.export.targets import get_target
    from wiggle.simulation import _sidecar_filter

    path = constant(tmp_path / "p.h5", np.diag([250.0, 500.0, 800.0]))
    bag = export(path, tmp_path / "m.bag", layout="mayr", ramp_in_s=1.0)
    meta = read_bag_commands(bag).meta
    step, initial = _sidecar_filter(meta, get_target("generic"), 1000.0)
    np.testing.assert_array_equal(initial[:, :3], 200.0 * np.eye(3))
    np.testing.assert_allclose(initial[:, 3:], 2.0 * np.sqrt(200.0) * np.eye(3), rtol=1e-15)
    # tau 0.1 s, as the controller configuration beside the bag sets it: per 1 ms tick
    assert step == pytest.approx(1.0 - np.exp(-1.0 / (0.1 * 1000.0)), rel=1e-9)


def test_the_full_damping_reaches_the_wiggle_bag_and_back(tmp_path):
    """``export --robot`` to our own layout sends D₆ as the damping matrix; read back through
    the messages it is the npz's ``damping_6x6`` and simulates the same."""
    from wiggle.export.bag_commands import read_bag_commands
    from wiggle.robot.inertia import InertiaAlongPath
    from wiggle.robot.model import load_arm

    path = constant(tmp_path / "p.h5", rot_z(0.4) @ np.diag([250.0, 500.0, 800.0]) @ rot_z(0.4).T)
    inertia = InertiaAlongPath(load_arm("panda"))
    bag = export(path, tmp_path / "b", layout="wiggle", robot_inertia=inertia, hold_s=0.0)
    export(path, tmp_path / "e.npz", robot_inertia=inertia)
    with np.load(tmp_path / "e.npz") as z:
        d6, d = z["damping_6x6"], z["damping"]
    back = read_bag_commands(bag)
    np.testing.assert_allclose(back.damping6, d6, rtol=0, atol=1e-12)
    # Beside it the 3x3 for a controller with a fixed rotational block: not D₆'s block.
    assert np.abs(d6[:, :3, :3] - d).max() > 1.0
    assert np.abs(d6[:, :3, 3:]).max() > 1.0  # the translation-rotation coupling
    a = simulate(tmp_path / "e.npz", SimulateOptions(**FROZEN)).frictionless.probes[0]
    b = simulate(bag, SimulateOptions(**FROZEN)).frictionless.probes[0]
    np.testing.assert_allclose(b.mode_damping_ratio, a.mode_damping_ratio, rtol=1e-6)
    np.testing.assert_allclose(a.mode_damping_ratio, 1.0, atol=0.05)


def test_an_export_in_the_end_effector_frame_simulates_as_in_the_base_frame(tmp_path):
    """``--stiffness-frame ee`` writes K, D and D₆ in each sample's tool frame and says so
    in the sidecar; simulate turns them back (a rotated tool: the frames differ)."""
    import json

    from scipy.spatial.transform import Rotation

    from wiggle.robot.inertia import InertiaAlongPath
    from wiggle.robot.model import load_arm

    path = constant(tmp_path / "p.h5", rot_z(0.4) @ np.diag([250.0, 500.0, 800.0]) @ rot_z(0.4).T)
    inertia = InertiaAlongPath(load_arm("panda"))
    tilted = (0.9238795, 0.3826834, 0.0, 0.0)  # flange down, turned 45° about z
    base = export(path, tmp_path / "b.npz", robot_inertia=inertia, orientation=tilted)
    ee = export(
        path, tmp_path / "e.npz", robot_inertia=inertia, orientation=tilted, stiffness_frame="ee"
    )
    with np.load(base) as zb, np.load(ee) as ze:
        meta = json.loads(str(ze["meta"]))
        r = Rotation.from_quat(ze["orientation"][0]).as_matrix()
        np.testing.assert_allclose(ze["stiffness"][0], r.T @ zb["stiffness"][0] @ r, atol=1e-9)
        r6 = np.zeros((6, 6))
        r6[:3, :3] = r6[3:, 3:] = r
        np.testing.assert_allclose(
            ze["damping_6x6"][0], r6.T @ zb["damping_6x6"][0] @ r6, atol=1e-9
        )
        assert np.abs(ze["stiffness"][0] - zb["stiffness"][0]).max() > 1.0
    assert meta["stiffness_frame"] == "ee" and "end-effector" in meta["stiffness_frame_note"]
    a = simulate(base, SimulateOptions(**FROZEN)).frictionless.probes[0]
    b = simulate(ee, SimulateOptions(**FROZEN)).frictionless.probes[0]
    np.testing.assert_allclose(b.commanded, a.commanded, atol=1e-9)
    np.testing.assert_allclose(b.mode_damping_ratio, a.mode_damping_ratio, atol=1e-6)
    np.testing.assert_allclose(b.frozen_ratio, 1.0, atol=0.02)


@pytest.mark.parametrize("zeta", [0.4, 0.7])
def test_the_full_damping_puts_every_mode_at_the_requested_ratio(tmp_path, zeta):
    """Below critical, a mode's ζ is read from its complex poles (a real pole reads 1 however
    over-damped): every mode a push excites sits at the requested ζ; a D₆ designed with
    k_rot instead of the law's k_rot/2 would not."""
    from wiggle.export.damping import DampingModel

    k = rot_z(0.4) @ np.diag([150.0, 500.0, 900.0]) @ rot_z(0.4).T
    path = constant(tmp_path / "p.h5", k)
    options = SimulateOptions(**FROZEN, robot_inertia=True, damping=DampingModel(zeta))
    probe = simulate(path, options).frictionless.probes[0]
    np.testing.assert_allclose(probe.mode_damping_ratio, zeta, atol=0.01)
