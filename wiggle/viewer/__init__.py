"""The operator's view in Rerun (optional extra ``viewer``): live while recording, and
replayed from any session or profile (paper III-B, Fig. 2).

* :mod:`~wiggle.viewer.scene` — the entities, their colours, and the default layout;
* :mod:`~wiggle.viewer.live` — a viewer fed from its own thread, never stalling the loop;
* :mod:`~wiggle.viewer.replay` — whole sessions and profiles on the timeline.

Everything is in the base frame (REP-103: x forward, y left, z up), metres; quaternions
(x, y, z, w). ``rerun-sdk`` is imported only when a viewer is used:
:func:`require_rerun` says how to install it when it is missing.
"""

from __future__ import annotations

from types import ModuleType

from wiggle.errors import WiggleError

INSTALL_HINT = 'pip install "wiggle[viewer]"'


class ViewerUnavailable(WiggleError):
    """``rerun-sdk`` is not installed (or the viewer cannot start)."""


def require_rerun() -> ModuleType:
    """The ``rerun`` module, or :class:`ViewerUnavailable` naming the install command."""
    try:
        import rerun
    except ImportError:
        raise ViewerUnavailable(
            f"the viewer needs the optional rerun-sdk package: {INSTALL_HINT}"
        ) from None
    return rerun
