"""``wiggle simulate --viewer``: the simulated run on the Rerun timeline.

The arm (its capsules and hand) as the unprobed run moved it, at 30 Hz of simulated time;
the tool's path and the commanded path; at each probe time, the commanded (blue) and the
realised (cyan) compliance ellipsoids at the tool, each the displacement a push of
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
    from wiggle.robot.shapes import arm_shapes, shape_points

    rr = require_rerun()
    rec = rr.RecordingStream("wiggle-simulate", make_default=False)
    # The views fitted to the tool's path, the arm and the largest push ellipsoid, in the
    # one camera rule of the operator's screen (z up; front and top views).
    step = max(1, round(1.0 / (RATE_3D_HZ * float(np.median(np.diff(t)))))) if len(t) > 1 else 1
    rows = np.unique(np.r_[np.arange(0, len(t), step), len(t) - 1])
    arm_points = np.vstack(
        [shape_points(arm_shapes(arm, q[i])) for i in rows[:: max(1, len(rows) // 8)]]
    )
    sizes = [compliance_ellipsoid(k)[0].max() for k in (*k_commanded, *k_realised)]
    geometry = scene.fit_geometry(tool, np.eye(3), max(sizes, default=0.05), arm_points)
    key = scene.key_text(geometry, None, realised=True) + (
        f"\n- red arrows: the pushes, {force_n:g} N along x, y, z"
    )
    bp = scene.blueprint(rr, geometry, plots=False)
    with recording(rec, sink, force, blueprint=bp, on_url=on_url, keep_serving=keep_serving):
        scene.log_static(rr, rec, geometry, key)
        rec.log(
            "world/tool_path",
            rr.LineStrips3D(
                [tool], colors=[scene.PALETTE["trajectory"]], radii=geometry.cue_m("trajectory")
            ),
            static=True,
        )
        rec.log(
            "world/commanded_path",
            rr.LineStrips3D(
                [commanded],
                colors=[scene.PALETTE["commanded"]],
                radii=geometry.cue_m("trajectory"),
            ),
            static=True,
        )
        for i in rows:
            rec.set_time(scene.TIMELINE, duration=float(t[i]))
            scene.log_arm(rr, rec, arm_shapes(arm, q[i]))
            rec.log(
                scene.EE,
                rr.Points3D([tool[i]], radii=geometry.cue_m("ee"), colors=[scene.PALETTE["ee"]]),
            )
        for p, when in enumerate(probe_times):
            rec.set_time(scene.TIMELINE, duration=float(when))
            i = int(np.clip(np.searchsorted(t, when), 0, len(t) - 1))
            for name, k, colour in (
                ("world/probe/commanded", k_commanded[p], "commanded"),
                ("world/probe/realised", k_realised[p], "realised"),
            ):
                axes, rot = compliance_ellipsoid(k)
                rec.log(
                    name,
                    scene.ellipsoids(
                        rr,
                        [axes],
                        [Rotation.from_matrix(rot).as_quat()],
                        [tool[i]],
                        colour,
                        geometry.cue_m("ellipsoid"),
                    ),
                )
            rec.log(
                "world/probe/pushes",
                rr.Arrows3D(
                    origins=np.tile(tool[i], (3, 1)),
                    vectors=np.eye(3) * force_n * ARROW_M_PER_N,
                    colors=[(200, 40, 40)],
                    radii=geometry.cue_m("force"),
                ),
            )
