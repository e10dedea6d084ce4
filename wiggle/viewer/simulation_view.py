"""``wiggle simulate --viewer``: the simulated run on the Rerun timeline.

The arm (its capsules and hand) as the unprobed run moved it, at 30 Hz of simulated time;
the tool's path and the commanded path; at each probe time, the commanded (blue) and the
realised (orange) compliance ellipsoids at the tool, each the displacement a push of
:data:`wiggle.robot.picture.PUSH_N` newtons would cause (semi-axes ``F / k_i``), and the
pushes along x, y, z as arrows (0.02 m per N). Entities::

    world/robot/links, world/robot/hand   the arm (scene.log_arm)
    world/tool_path                       LineStrips3D, the tool's path (grey)
    world/commanded_path                  LineStrips3D, the equilibrium (blue)
    world/probe/commanded                 Ellipsoids3D at each probe time
    world/probe/realised                  Ellipsoids3D at each probe time
    world/probe/pushes                    Arrows3D at each probe time

Conventions: SI units, base frame; quaternions (x, y, z, w).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.viewer import require_rerun, scene
from wiggle.viewer.sink import recording

RATE_3D_HZ = 30.0
ARROW_M_PER_N = 0.02
REALISED_RGBA = (255, 140, 30, 110)


def view_simulation(
    sink: str | Path,
    arm: Any,
    t: np.ndarray,
    tool: np.ndarray,
    commanded: np.ndarray,
    q: np.ndarray,
    probe_times: np.ndarray,
    k_commanded: np.ndarray,
    k_realised: np.ndarray,
    force_n: float,
    force: bool = False,
    on_url: Callable[[str], None] | None = None,
    keep_serving: Callable[[], None] | None = None,
) -> None:
    """Log a run into ``sink``: a ``.rrd``, ``"spawn"`` (the native viewer) or ``"web"`` (a
    web viewer on 127.0.0.1, its URL to ``on_url``, served until ``keep_serving`` returns).

    Parameters
    ----------
    t : (T,) s; tool, commanded : (T, 3) m; q : (T, 7) rad, the unprobed run.
    probe_times : (P,) s; k_commanded, k_realised : (P, 3, 3) N/m.
    force_n : the push, N.
    """
    from scipy.spatial.transform import Rotation

    from wiggle.robot.picture import compliance_ellipsoid
    from wiggle.robot.shapes import arm_shapes

    rr = require_rerun()
    rec = rr.RecordingStream("wiggle-simulate", make_default=False)
    with recording(rec, sink, force, on_url=on_url, keep_serving=keep_serving):
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "world/tool_path",
            rr.LineStrips3D([tool], colors=[(150, 150, 150)], radii=0.002),
            static=True,
        )
        rec.log(
            "world/commanded_path",
            rr.LineStrips3D([commanded], colors=[(70, 130, 230)], radii=0.0015),
            static=True,
        )
        step = max(1, round(1.0 / (RATE_3D_HZ * float(np.median(np.diff(t)))))) if len(t) > 1 else 1
        for i in np.unique(np.r_[np.arange(0, len(t), step), len(t) - 1]):
            rec.set_time(scene.TIMELINE, duration=float(t[i]))
            scene.log_arm(rr, rec, arm_shapes(arm, q[i]))
            rec.log(scene.EE, rr.Points3D([tool[i]], radii=0.01, colors=[(40, 40, 40)]))
        for p, when in enumerate(probe_times):
            rec.set_time(scene.TIMELINE, duration=float(when))
            i = int(np.clip(np.searchsorted(t, when), 0, len(t) - 1))
            for name, k, rgba in (
                ("world/probe/commanded", k_commanded[p], scene.COMMANDED_RGBA),
                ("world/probe/realised", k_realised[p], REALISED_RGBA),
            ):
                axes, rot = compliance_ellipsoid(k)
                rec.log(
                    name,
                    rr.Ellipsoids3D(
                        half_sizes=[axes],
                        quaternions=[Rotation.from_matrix(rot).as_quat()],
                        centers=[tool[i]],
                        colors=[rgba],
                        fill_mode="MajorWireframe",
                    ),
                )
            rec.log(
                "world/probe/pushes",
                rr.Arrows3D(
                    origins=np.tile(tool[i], (3, 1)),
                    vectors=np.eye(3) * force_n * ARROW_M_PER_N,
                    colors=[(200, 40, 40)],
                ),
            )
