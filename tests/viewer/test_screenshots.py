"""What a person sees: the default layout rendered by Rerun's headless viewer (Mesa's software
Vulkan), one screenshot per view, checked against the data and the camera rule.

Skipped where the headless viewer cannot render (no ``mesa-vulkan-drivers``). Each view is
captured on its own (``Viewer.save_screenshot(view_id=...)``), so no pixel box is guessed;
the cameras are read back from the viewer's own blueprint.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

rerun = pytest.importorskip("rerun")
Image = pytest.importorskip("PIL.Image")  # Pillow comes with matplotlib (the plot extra)

WIGGLE = str(Path(sys.executable).parent / "wiggle")
#: The palette (wiggle.viewer.scene.PALETTE), written out again: the commanded ellipsoid's
#: blue and each plot's three series.
BLUE = np.array([70, 130, 230])
PRINCIPAL = {"k1": (255, 170, 0), "k2": (0, 210, 190), "k3": (200, 110, 255)}
DIAGONAL = {"kxx": (235, 75, 75), "kyy": (80, 200, 80), "kzz": (60, 90, 255)}

pytestmark = pytest.mark.xdist_group("screenshots")  # one headless viewer at a time


@pytest.fixture
def headless(tmp_path, monkeypatch):
    """A headless Rerun viewer with no stored layout of its own (a fresh home)."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "home" / "share"))
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "home" / "config"))
    from wiggle.viewer.process import free_port, rerun_binary

    # Nothing leaves loopback: no usage analytics (in this fresh home), no welcome screen
    # (it fetches the examples).
    subprocess.run([rerun_binary(), "analytics", "disable"], capture_output=True, timeout=60)
    try:
        viewer = rerun.Viewer.spawn(
            headless=True,
            port=free_port(),
            executable_path=rerun_binary(),
            hide_welcome_screen=True,
        )
    except Exception as exc:  # no renderer here
        pytest.skip(f"the headless Rerun viewer does not start here ({exc})")
    yield viewer
    try:
        viewer.quit()
    except Exception:
        pass


def open_recording(viewer, rrd: Path) -> dict[str, dict]:
    """Open ``rrd``; {view name: {"id": view id, "eye": EyeControls3D or None}}."""
    for _ in range(60):
        try:
            viewer.open(str(rrd))
            break
        except Exception:
            time.sleep(0.5)
    else:
        pytest.skip("the headless viewer does not take recordings here")
    time.sleep(5)  # loading and the first frames (software rendering)
    blueprint = viewer.get_blueprint().blueprint
    found: dict[str, dict] = {}
    for key, value in blueprint.items():
        view = value.get("ViewBlueprint") if isinstance(value, dict) else None
        if key.startswith("/view/") and key.count("/") == 2 and view:
            view_id = key.split("/")[2]
            eye = blueprint.get(f"/view/{view_id}/EyeControls3D", {}).get("EyeControls3D")
            found[view["display_name"]] = {"id": view_id, "eye": eye}
    return found


def shots(viewer, found: dict[str, dict], out: Path, at_s: float | None = None):
    """{view name: RGB image} at the time ``at_s`` (default: the recording's end)."""
    if at_s is not None:
        viewer.set_time("t", duration=at_s, play_state="paused")
        time.sleep(3)
    images = {}
    for name, view in found.items():
        png = out / f"{view['id']}-{at_s}.png"
        viewer.save_screenshot(str(png), view_id=view["id"])
        images[name] = np.asarray(Image.open(png).convert("RGB")).astype(int)
    return images


def near(image: np.ndarray, rgb, tol: int = 30) -> np.ndarray:
    return np.abs(image - np.asarray(rgb)).sum(axis=2) < tol


def colourful(image: np.ndarray) -> int:
    """Pixels with a clear hue (plot lines, cues), not the greys of the background and grid."""
    return int(((image.max(axis=2) - image.min(axis=2)) > 80).sum())


def bright(image: np.ndarray) -> int:
    """Light pixels (text on the dark theme)."""
    return int((image.min(axis=2) > 150).sum())


def named(found: dict, prefix: str) -> str:
    (name,) = [k for k in found if k.startswith(prefix)]
    return name


def test_the_world_is_upright_and_the_ellipsoid_where_the_data_say(headless, tmp_path):
    """A constant ellipsoid, half sizes 0.3, 0.2, 0.1 m along z, y, x (long axis vertical),
    with the parameters' identity device frame. Every 3D view has +z up (the blueprint's
    cameras); the front view looks along x at the y-z plane, the top view down -z at the
    x-y plane, each named for its plane. The wireframe is centred in both, its width over
    its height is 0.2 / 0.3 in the front view and 0.2 / 0.1 in the top view (y across both,
    z up the front, x up the top), and it takes a clear share of the view."""
    from scipy.spatial.transform import Rotation
    from test_viewer import write_profile_file

    prof = tmp_path / "p.h5"
    # columns of the principal frame in the order of the axes (0.3, 0.2, 0.1): z, y, -x
    frame = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    centre = np.array([0.5, 0.1, 0.4])
    write_profile_file(
        prof,
        np.arange(100) / 100.0,
        np.tile(centre, (100, 1)),
        quaternion=Rotation.from_matrix(frame).as_quat(),
    )
    rrd = tmp_path / "p.rrd"
    subprocess.run([WIGGLE, "view", prof, "-o", rrd], check=True, timeout=120)
    found = open_recording(headless, rrd)
    front_name = named(found, "front: vertical plane (y–z)")
    top_name = named(found, "top: horizontal plane (x–y)")
    oblique_name = named(found, "3D")
    for name in (front_name, oblique_name):
        np.testing.assert_allclose(found[name]["eye"]["eye_up"], [0, 0, 1], atol=1e-6)
    front, top = found[front_name]["eye"], found[top_name]["eye"]
    look = np.subtract(front["look_target"], front["position"])
    assert abs(look[0]) / np.linalg.norm(look) > 0.999  # along x
    look = np.subtract(top["look_target"], top["position"])
    assert look[2] / np.linalg.norm(look) < -0.999  # down -z
    assert abs(top["eye_up"][2]) < 1e-6  # the top view's up lies in the x-y plane
    images = shots(headless, found, tmp_path)
    for name, ratio in ((front_name, 0.2 / 0.3), (top_name, 0.2 / 0.1)):
        image = images[name]
        ys, xs = np.nonzero(near(image, BLUE))
        assert len(xs) > 200, f"no ellipsoid drawn in {name}"
        h, w = image.shape[:2]
        assert abs(0.5 * (xs.min() + xs.max()) - w / 2) < 0.05 * w
        assert abs(0.5 * (ys.min() + ys.max()) - h / 2) < 0.08 * h
        width, height = xs.max() - xs.min(), ys.max() - ys.min()
        assert width / height == pytest.approx(ratio, rel=0.15), name
        # a clear share of the view (it filled 10-15 % before), and inside it
        assert max(width / w, height / h) > 0.25, (name, width / w, height / h)
        assert width < 0.95 * w and height < 0.95 * h
    # the 3D view: the long (z) axis runs up the screen
    ys, xs = np.nonzero(near(images[oblique_name], BLUE))
    assert ys.max() - ys.min() > 1.2 * (xs.max() - xs.min())


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="needs the sim extra"
)
def test_a_study_replay_reads_at_a_glance(headless, tmp_path):
    """The demo's session replayed, and its profile with the Panda: no view is empty (a
    profile's force view says why it has none), the force arrow is seen where the force is
    largest, each plot's three series are drawn in their own palette colour, and the arm
    stands upright (its base below the end-effector in the front view)."""
    subprocess.run(
        [WIGGLE, "demo", tmp_path / "d", "--trials", "4", "--seed", "3"],
        check=True,
        timeout=600,
        capture_output=True,
    )
    session, profile = tmp_path / "d" / "session.h5", tmp_path / "d" / "profile.h5"
    rrd = tmp_path / "s.rrd"
    subprocess.run([WIGGLE, "view", session, "-o", rrd], check=True, timeout=300)
    found = open_recording(headless, rrd)
    assert len(found) == 10, sorted(found)
    images = shots(headless, found, tmp_path)
    for name, image in images.items():
        if name in ("status", "trials", "key"):
            assert bright(image) > 100, f"{name} is empty"
        else:
            assert colourful(image) > 300, f"{name} is empty"
    for title, series in (("principal", PRINCIPAL), ("diagonal", DIAGONAL)):
        image = images[named(found, title)]
        for label, rgb in series.items():
            assert near(image, rgb, 40).sum() > 150, f"{label} not drawn in its colour"
    from wiggle.files.session import read_session

    s = read_session(session)
    loudest = float(s.samples.t[int(np.argmax(np.linalg.norm(s.samples.force, axis=1)))])
    images = shots(headless, found, tmp_path, at_s=loudest)
    for prefix in ("3D", "front", "top"):
        image = images[named(found, prefix)]
        # magenta, lit or shaded: red and blue high, green low (nothing else on screen is)
        r, g, b = image[..., 0], image[..., 1], image[..., 2]
        arrow = int(((r > 140) & (b > 140) & (g < 0.5 * np.minimum(r, b))).sum())
        assert arrow > 150, f"the force arrow in {prefix} is {arrow} pixels"

    with_arm = tmp_path / "p.rrd"
    subprocess.run(
        [WIGGLE, "view", profile, "--robot", "panda", "-o", with_arm], check=True, timeout=300
    )
    found = open_recording(headless, with_arm)
    images = shots(headless, found, tmp_path)
    force_view = images[named(found, "force")]
    assert bright(force_view) > 100, "the profile's force view says nothing"
    front = images[named(found, "front")]
    grey = (front.min(axis=2) > 60) & (front.max(axis=2) - front.min(axis=2) < 25)
    ys, _ = np.nonzero(grey)
    by, _ = np.nonzero(near(front, (240, 240, 240), 30) | near(front, BLUE))
    assert len(ys) > 2000 and len(by) > 50
    # the base (lowest grey) is below the end-effector's ellipsoid, which is below the top
    assert ys.max() > by.mean() > ys.min()
