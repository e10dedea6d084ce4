"""What a person sees: the default layout rendered by Rerun's headless viewer (Mesa's software
Vulkan), one screenshot per view, checked against the data.

Skipped where the headless viewer cannot render (no ``mesa-vulkan-drivers``). Each view is
captured on its own (``Viewer.save_screenshot(view_id=...)``), so no pixel box is guessed.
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
#: The commanded ellipsoid's blue (wiggle.viewer.scene.COMMANDED_RGBA), written out again.
BLUE = np.array([70, 130, 230])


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


def views(viewer, rrd: Path, out: Path) -> dict[str, np.ndarray]:
    """{view name: RGB image} of every view of the recording's default layout."""
    for _ in range(60):
        try:
            viewer.open(str(rrd))
            break
        except Exception:
            time.sleep(0.5)
    else:
        pytest.skip("the headless viewer does not take recordings here")
    time.sleep(6)  # loading and the first frames (software rendering)
    names = {}
    for key, value in viewer.get_blueprint().blueprint.items():
        view = value.get("ViewBlueprint") if isinstance(value, dict) else None
        if key.startswith("/view/") and key.count("/") == 2 and view:
            names[view["display_name"]] = key.split("/")[2]
    images = {}
    for name, view_id in names.items():
        png = out / f"{view_id}.png"
        viewer.save_screenshot(str(png), view_id=view_id)
        images[name] = np.asarray(Image.open(png).convert("RGB")).astype(int)
    return images


def near(image: np.ndarray, rgb: np.ndarray, tol: int = 30) -> np.ndarray:
    return np.abs(image - rgb).sum(axis=2) < tol


def colourful(image: np.ndarray) -> int:
    """Pixels with a clear hue (plot lines, cues), not the greys of the background and grid."""
    return int(((image.max(axis=2) - image.min(axis=2)) > 80).sum())


def bright(image: np.ndarray) -> int:
    """Light pixels (text on the dark theme)."""
    return int((image.min(axis=2) > 150).sum())


def test_the_ellipsoid_is_where_the_data_say(headless, tmp_path):
    """A constant ellipsoid at the origin, half sizes 0.3, 0.2, 0.1 m along x, y, z, with the
    parameters' identity device frame: the operator's view has +x to the right and +y up,
    the view from above +x to the right and -z up. Its wireframe is centred in both, and its
    width over its height is 0.3 / 0.2 in the one and 0.3 / 0.1 in the other."""
    from test_viewer import write_profile_file

    prof = tmp_path / "p.h5"
    write_profile_file(prof, np.arange(100) / 100.0, np.zeros((100, 3)))
    rrd = tmp_path / "p.rrd"
    subprocess.run([WIGGLE, "view", prof, "-o", rrd], check=True, timeout=120)
    images = views(headless, rrd, tmp_path)
    front = next(v for k, v in images.items() if k.startswith("operator's view"))
    above = next(v for k, v in images.items() if k.startswith("from above"))
    assert "right +x, up +y" in next(k for k in images if k.startswith("operator's view"))
    for image, ratio in ((front, 0.3 / 0.2), (above, 0.3 / 0.1)):
        ys, xs = np.nonzero(near(image, BLUE))
        assert len(xs) > 200, "no ellipsoid drawn"
        h, w = image.shape[:2]
        # centred (the view looks at the centre of the workspace: the origin here)
        assert abs(0.5 * (xs.min() + xs.max()) - w / 2) < 0.05 * w
        assert abs(0.5 * (ys.min() + ys.max()) - h / 2) < 0.08 * h
        width, height = xs.max() - xs.min(), ys.max() - ys.min()
        assert width / height == pytest.approx(ratio, rel=0.15)
        # and inside the view, with room around it
        assert width < 0.9 * w and height < 0.9 * h


def test_no_panel_of_a_study_replay_is_empty(headless, tmp_path):
    from conftest import write_csv

    traj = tmp_path / "traj.csv"
    write_csv(traj, "t,x,y,z", np.array([[0.0, 0.4, 0.0, 0.3], [12.0, 0.6, 0.1, 0.3]]))
    session = tmp_path / "s.h5"
    subprocess.run(
        [
            *(WIGGLE, "record", "-o", session, "--fast", "--references", "icar2021"),
            *("--params", "study-icar2021", "--duration", "12", "--trajectory", traj),
        ],
        check=True,
        timeout=300,
        capture_output=True,
    )
    rrd = tmp_path / "s.rrd"
    subprocess.run([WIGGLE, "view", session, "-o", rrd], check=True, timeout=300)
    images = views(headless, rrd, tmp_path)
    assert len(images) == 9, sorted(images)
    for name, image in images.items():
        if name in ("status", "trials"):
            assert bright(image) > 100, f"{name} is empty"
        else:
            assert colourful(image) > 300, f"{name} is empty"
