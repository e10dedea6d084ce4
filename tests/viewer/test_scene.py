"""The camera rule of the operator's screen, by hand: z up in every 3D view, the front view
along x at the y-z plane, the top view down -z at the x-y plane, the operator's side from
the device mapping, and the hand and the screen agreeing with a Touch's own axes.

No renderer: a camera's screen axes follow from its position, target and up (right = the
line of sight x up), which is how Rerun's orbital eye draws it (the screenshot tests check
the pixels)."""

from __future__ import annotations

import numpy as np
import pytest

from wiggle.params import TOUCH_FRAME
from wiggle.viewer import scene


def screen_axes(cam: scene.Camera) -> tuple[np.ndarray, np.ndarray]:
    """(right, up) on screen as base-frame unit vectors."""
    forward = np.asarray(cam.look_target) - np.asarray(cam.position)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, cam.eye_up)
    right /= np.linalg.norm(right)
    return right, np.cross(right, forward)


def views(device_to_base: np.ndarray) -> dict[str, scene.Camera]:
    g = scene.fit_geometry(np.array([[0.45, 0.0, 0.4], [0.45, 0.1, 0.35]]), device_to_base, 0.4)
    view3d, front, top = scene.cameras(g)
    return {"3d": view3d, "front": front, "top": top}


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize(
    "mapping", [np.eye(3), TOUCH_FRAME, rot_z(np.pi) @ TOUCH_FRAME, rot_z(0.3) @ TOUCH_FRAME]
)
def test_z_is_up_and_each_view_shows_its_plane(mapping):
    v = views(mapping)
    for name in ("3d", "front"):
        _, up = screen_axes(v[name])
        assert up[2] > 0.75, name  # +z up on screen (exactly up in the front view)
    right, up = screen_axes(v["front"])
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-12)
    assert abs(right[1]) == pytest.approx(1.0)  # the y-z plane faces the camera
    assert v["front"].name.startswith("front: vertical plane (y–z)")
    right, up = screen_axes(v["top"])
    forward = np.asarray(v["top"].look_target) - v["top"].position
    np.testing.assert_allclose(forward / np.linalg.norm(forward), [0, 0, -1], atol=1e-12)
    assert abs(right[2]) < 1e-12 and abs(up[2]) < 1e-12  # the x-y plane faces the camera
    assert v["top"].name.startswith("top: horizontal plane (x–y)")


def test_the_operator_side():
    # identity: the device's toward-the-user axis maps to +z, not horizontal: the paper's
    # side, facing the workspace from behind the base (-x), as the touch mapping says
    np.testing.assert_allclose(scene.operator_side(np.eye(3)), [-1, 0, 0])
    np.testing.assert_allclose(scene.operator_side(TOUCH_FRAME), [-1, 0, 0])
    np.testing.assert_allclose(
        scene.operator_side(rot_z(np.pi) @ TOUCH_FRAME), [1, 0, 0], atol=1e-12
    )
    side = scene.operator_side(rot_z(0.3) @ TOUCH_FRAME)
    np.testing.assert_allclose(side, [-np.cos(0.3), -np.sin(0.3), 0], atol=1e-12)
    # the front view looks from the operator's side of x; the top view has it at the bottom
    v = views(rot_z(np.pi) @ TOUCH_FRAME)
    assert v["front"].position[0] > 0.45
    _, up = screen_axes(v["top"])
    np.testing.assert_allclose(up, [-1, 0, 0], atol=1e-12)


def test_the_hand_and_the_screen_agree_with_a_touch():
    """The Touch's own axes (x right, y up, z toward the user) through the touch mapping:
    the stylus moved up moves the marker up on the front and 3D views, right moves it right
    on the front and top views, toward the user moves it down the top view (toward the
    operator's side at the bottom)."""
    for mapping in (TOUCH_FRAME, rot_z(np.pi) @ TOUCH_FRAME):
        v = views(mapping)
        device_right, device_up, toward = mapping.T  # the columns: the device axes in base
        for name in ("front", "top"):
            right, _ = screen_axes(v[name])
            assert device_right @ right == pytest.approx(1.0), name
        for name, least in (("front", 1.0), ("3d", 0.75)):
            _, up = screen_axes(v[name])
            assert device_up @ up >= least - 1e-12, name
        _, up = screen_axes(v["top"])
        assert toward @ up == pytest.approx(-1.0)
    # and not with identity, which the shipped presets no longer give a Touch
    v = views(np.eye(3))
    _, up = screen_axes(v["front"])
    assert abs(np.eye(3)[1] @ up) < 1e-12  # the device's up would move the marker sideways


def test_the_work_fits_and_the_cues_scale_with_it():
    """Every point of the work, with its room, lies inside each camera's 55 degree field of
    view (aspect 1); the cues are fixed shares of the views' half extent."""
    pts = np.array([[0.45, 0.0, 0.4], [0.45, 0.1, 0.35], [0.3, -0.2, 0.5]])
    arm = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.9], [0.3, 0.0, 0.8]])
    g = scene.fit_geometry(pts, TOUCH_FRAME, 0.42, arm)
    tan = np.tan(np.radians(27.5))
    for cam in scene.cameras(g):
        right, up = screen_axes(cam)
        forward = np.cross(up, right)
        for p, r in zip(g.points, g.radii, strict=True):
            rel = p - cam.position
            depth = rel @ forward
            assert depth > 0
            assert abs(rel @ right) + r <= tan * depth + 1e-9, cam.name
            assert abs(rel @ up) + r <= tan * depth + 1e-9, cam.name
    big = scene.fit_geometry(pts * 2, TOUCH_FRAME, 0.84)
    small = scene.fit_geometry(pts, TOUCH_FRAME, 0.42)
    for cue in scene.CUE_UNITS:
        assert big.cue_m(cue) / small.cue_m(cue) == pytest.approx(
            big.half_extent_m / small.half_extent_m
        )
    assert small.force_scale(0.8) * 0.8 == pytest.approx(0.5 * small.half_extent_m)


def test_the_palette_keeps_each_plots_series_apart():
    """Each plot's three series differ clearly (at least 120 in summed RGB distance), and no
    3D cue passes for another (the z axis's blue is not the commanded ellipsoid's)."""
    groups = [("k1", "k2", "k3"), ("kxx", "kyy", "kzz"), ("size", "orientation")]
    groups.append(("commanded", "reference", "press", "ahead", "force", "axis_z", "realised"))
    for group in groups:
        for i, a in enumerate(group):
            for b in group[i + 1 :]:
                d = np.abs(np.subtract(scene.PALETTE[a], scene.PALETTE[b])).sum()
                assert d >= 120 or ({a, b} == {"axis_z", "commanded"} and d >= 70), (a, b, d)
    names = [path for path, _, _ in scene.SERIES]
    assert set(scene.PRINCIPAL) | set(scene.DIAGONAL) | set(scene.ACCURACY) <= set(names)
