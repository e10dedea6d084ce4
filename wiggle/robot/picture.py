"""A still image of the arm at one moment of a profile, as in the paper's Fig. 2.

MuJoCo's offscreen renderer (headless with ``MUJOCO_GL=egl``, Mesa's software EGL where no
GPU is): the arm at the joint positions of that moment, the trajectory ahead as small
spheres, and two compliance ellipsoids at the tool, the commanded one (blue) and the one
the arm realised (orange), each the displacement a push of :data:`PUSH_N` newtons would
cause: semi-axes ``PUSH_N / k_i`` along K's principal axes (at most :data:`AXIS_MAX_M`).

Conventions: SI units, base frame; the image is RGB, written as PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wiggle.errors import InputError
from wiggle.files.output import atomic_output
from wiggle.robot.engine import require_mujoco
from wiggle.robot.model import Arm

#: The push whose displacement the ellipsoids draw, N, and the largest semi-axis drawn, m.
PUSH_N, AXIS_MAX_M = 60.0, 0.3
COMMANDED_RGBA = (0.15, 0.45, 0.95, 0.45)
REALISED_RGBA = (1.0, 0.55, 0.1, 0.35)
PATH_RGBA = (0.1, 0.6, 0.3, 0.9)


def compliance_ellipsoid(stiffness: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(semi-axes (3,) m, rotation (3, 3) whose columns are the axes) of ``PUSH_N / k``."""
    k, v = np.linalg.eigh(0.5 * (stiffness + stiffness.T))
    if np.linalg.det(v) < 0:
        v[:, 0] = -v[:, 0]
    return np.minimum(PUSH_N / np.maximum(k, 1e-9), AXIS_MAX_M), v


def render_arm(
    arm: Arm,
    q: np.ndarray,
    output: Path,
    commanded: np.ndarray,
    realised: np.ndarray | None = None,
    path_ahead: np.ndarray | None = None,
    size: tuple[int, int] = (960, 720),
    force: bool = False,
) -> Path:
    """Render the arm at ``q`` (7,) rad with the ellipsoids of ``commanded`` (and
    ``realised``) K (3, 3) N/m at the tool and ``path_ahead`` (M, 3) m; write the PNG
    ``output`` atomically (rendered first: a failure leaves nothing and names ``output``)."""
    mujoco = require_mujoco()

    width, height = size
    model, data = arm.model, arm.data
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    data.qpos[arm.qpos] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no OpenGL context on this machine (no EGL, no display)
        raise InputError(output, f"cannot render: {str(exc).splitlines()[0]}") from None
    try:
        camera = mujoco.MjvCamera()
        tool = data.site_xpos[arm.site].copy()
        camera.lookat[:] = 0.5 * tool + 0.5 * np.array([0.0, 0.0, 0.35])
        camera.distance, camera.azimuth, camera.elevation = 1.9, -150.0, -20.0
        renderer.update_scene(data, camera)
        scene = renderer.scene

        def add(kind: int, size: np.ndarray, pos: np.ndarray, mat: np.ndarray, rgba) -> None:  # type: ignore[no-untyped-def]
            if scene.ngeom >= scene.maxgeom:
                return
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                kind,
                np.asarray(size, dtype=float),
                np.asarray(pos, dtype=float),
                np.asarray(mat, dtype=float).reshape(9),
                np.asarray(rgba, dtype=np.float32),
            )
            scene.ngeom += 1

        ellipsoid = int(mujoco.mjtGeom.mjGEOM_ELLIPSOID)
        for k, rgba in ((commanded, COMMANDED_RGBA), (realised, REALISED_RGBA)):
            if k is not None:
                axes, rot = compliance_ellipsoid(k)
                add(ellipsoid, axes, tool, rot, rgba)
        if path_ahead is not None:
            sphere = int(mujoco.mjtGeom.mjGEOM_SPHERE)
            for p in path_ahead:
                add(sphere, np.array([0.006, 0, 0]), p, np.eye(3), PATH_RGBA)
        pixels = renderer.render()
    finally:
        renderer.close()
    with atomic_output(output, force) as tmp:
        _write_png(tmp, pixels)
    return output


def _write_png(path: Path, pixels: np.ndarray) -> None:
    """An RGB (H, W, 3) uint8 image as PNG, with the standard library only."""
    import struct
    import zlib

    h, w, _ = pixels.shape
    raw = b"".join(b"\x00" + pixels[row].tobytes() for row in range(h))

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    png = b"\x89PNG\r\n\x1a\n"
    png += chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6))
    png += chunk(b"IEND", b"")
    path.write_bytes(png)
