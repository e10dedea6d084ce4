"""MuJoCo, imported when a simulation or a robot model is first needed (the ``sim`` extra).

Without it every entry point of :mod:`wiggle.robot` raises :class:`SimDependencyError`, one
line with the install hint, instead of an ``ImportError`` at import time.
"""

from __future__ import annotations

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
    """The ``mujoco`` module, or :class:`SimDependencyError`."""
    try:
        import mujoco
    except ImportError:
        raise SimDependencyError() from None
    return mujoco
