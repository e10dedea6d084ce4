"""MuJoCo, imported when a simulation or a robot model is first needed (the ``sim`` extra).

Without it every entry point of :mod:`wiggle.robot` raises :class:`SimDependencyError`, one
line with the install hint, instead of an ``ImportError`` at import time.
"""

from __future__ import annotations

import os
from types import ModuleType

from wiggle.errors import WiggleError

INSTALL_HINT = 'pip install "wiggle[sim]" (in a checkout: .venv/bin/pip install -e ".[sim]")'


class SimDependencyError(WiggleError):
    """MuJoCo is not installed."""

    def __init__(self) -> None:
        super().__init__(
            f"the robot simulation needs mujoco, which is not installed: {INSTALL_HINT}"
        )


def require_mujoco() -> ModuleType:
    """The ``mujoco`` module, or :class:`SimDependencyError`.

    Without a display, MuJoCo's offscreen rendering (the README's picture, ``--picture``)
    needs EGL (a GPU's, or Mesa's software one), and the choice is made when ``mujoco`` is
    first imported: so it is made here, unless the user set ``MUJOCO_GL``.
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError:
        raise SimDependencyError() from None
    return mujoco
