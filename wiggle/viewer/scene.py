"""The scene the operator sees: entity paths, what each shows, colours and the layout.

Entities (base frame, REP-103, z up, metres; quaternions x, y, z, w)::

    world/trajectory         LineStrips3D   the end-effector's whole path (grey)
    world/trajectory/ahead   LineStrips3D   the part still ahead (blue), from now on
    world/ee                 Points3D       the end-effector (equilibrium point)
    world/marker             Points3D       the virtual marker, green -> red with distance
    world/perturbation       LineStrips3D   end-effector to marker
    world/commanded          Ellipsoids3D   commanded compliance ellipsoid at the end-effector:
                                            half sizes = compliance axes, rotation = the
                                            principal frame (columns in the order of the axes)
    world/reference          Ellipsoids3D   the trial's reference (wireframe, orange)
    world/force              Arrows3D       the force felt on the device, base frame,
                                            drawn at the end-effector, FORCE_SCALE m per N
    world/robot/links        Capsules3D     the arm's links at the end-effector's pose (with a
                                            robot model: ``--robot``)
    world/robot/hand         Boxes3D        its hand
    status                   TextDocument   trial, live size / orientation accuracy
    events                   TextLog        trial starts and ends
    plots/principal/k1..k3   Scalars        principal stiffnesses, N/m
    plots/diagonal/kxx..kzz  Scalars        diagonal of K, N/m
    plots/force              Scalars        |f|, N
    plots/accuracy/size, plots/accuracy/orientation   Scalars   %

The marker colour follows the paper (III-B): green at the end-effector, red at the distance
that commands the whole stiffness range, ``sqrt(2) sigma_max`` (a sinusoid's amplitude for a
standard deviation of sigma_max).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from wiggle.method.rotations import quaternion_from_matrix

TIMELINE = "t"
TRAJECTORY = "world/trajectory"
AHEAD = "world/trajectory/ahead"
EE = "world/ee"
MARKER = "world/marker"
PERTURBATION = "world/perturbation"
COMMANDED = "world/commanded"
REFERENCE = "world/reference"
FORCE = "world/force"
STATUS = "status"
EVENTS = "events"
PRINCIPAL = ("plots/principal/k1", "plots/principal/k2", "plots/principal/k3")
DIAGONAL = ("plots/diagonal/kxx", "plots/diagonal/kyy", "plots/diagonal/kzz")
FORCE_NORM = "plots/force"
ACCURACY = ("plots/accuracy/size", "plots/accuracy/orientation")

#: Arrow length per newton of force, m/N (a Touch's 0.88 N is 0.18 m long).
FORCE_SCALE = 0.2
GREEN = np.array([0, 200, 0])
RED = np.array([220, 0, 0])
COMMANDED_RGBA = (70, 130, 230, 110)
REFERENCE_RGBA = (255, 150, 0, 255)


def marker_color(distance_m: float, max_distance_m: float) -> tuple[int, int, int]:
    """Green at distance 0, red at ``max_distance_m`` and beyond, linear between (RGB)."""
    u = min(max(distance_m / max_distance_m, 0.0), 1.0) if max_distance_m > 0 else 1.0
    rgb = np.rint((1.0 - u) * GREEN + u * RED).astype(int)
    return (int(rgb[0]), int(rgb[1]), int(rgb[2]))


def frame_quaternion(frame: np.ndarray) -> np.ndarray:
    """(4,) quaternion (x, y, z, w) of a (3, 3) principal frame."""
    return quaternion_from_matrix(np.asarray(frame, dtype=float)[None])[0]


def log_static(rr: ModuleType, rec: Any, trajectory: np.ndarray | None) -> None:
    """Conventions and the whole trajectory, once."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if trajectory is not None and len(trajectory) > 1:
        rec.log(
            TRAJECTORY,
            rr.LineStrips3D([trajectory], colors=[(150, 150, 150)], radii=0.002),
            static=True,
        )


def entity(root: str, path: str) -> str:
    """``path`` under ``root`` (a file's name when several share a recording):
    ``world/<root>/...`` for 3D entities, ``<head>/<root>/...`` for the others."""
    if not root:
        return path
    if path.startswith("world/"):
        return f"world/{root}/{path[6:]}"
    head, _, tail = path.partition("/")
    return f"{head}/{root}/{tail}" if tail else f"{path}/{root}"


def ellipsoids(
    rr: ModuleType,
    axes: np.ndarray,
    quaternions: np.ndarray,
    centers: np.ndarray,
    reference: bool = False,
) -> Any:
    """(K, 3) half sizes, (K, 4) quaternions (x, y, z, w), (K, 3) centres: commanded ones
    solid and blue, references as an orange wireframe."""
    return rr.Ellipsoids3D(
        half_sizes=axes,
        quaternions=quaternions,
        centers=centers,
        colors=[REFERENCE_RGBA if reference else COMMANDED_RGBA],
        fill_mode="MajorWireframe" if reference else "Solid",
    )


def log_pose(
    rr: ModuleType,
    rec: Any,
    ee: np.ndarray,
    marker: np.ndarray | None,
    axes: np.ndarray,
    frame: np.ndarray,
    max_distance_m: float,
    force_base: np.ndarray | None = None,
    ahead: np.ndarray | None = None,
    root: str = "",
) -> None:
    """The 3D state at the current time: ellipsoid, end-effector, marker, force, path ahead."""
    at = lambda path: entity(root, path)  # noqa: E731
    rec.log(at(COMMANDED), ellipsoids(rr, [axes], [frame_quaternion(frame)], [ee]))
    rec.log(at(EE), rr.Points3D([ee], radii=0.01, colors=[(40, 40, 40)]))
    if marker is not None:
        distance = float(np.linalg.norm(marker - ee))
        rec.log(
            at(MARKER),
            rr.Points3D([marker], radii=0.02, colors=[marker_color(distance, max_distance_m)]),
        )
        rec.log(
            at(PERTURBATION),
            rr.LineStrips3D([[ee, marker]], colors=[(120, 120, 120)], radii=0.002),
        )
    if force_base is not None:
        rec.log(
            at(FORCE),
            rr.Arrows3D(vectors=[force_base * FORCE_SCALE], origins=[ee], colors=[(200, 0, 200)]),
        )
    if ahead is not None and len(ahead) > 1:
        rec.log(at(AHEAD), rr.LineStrips3D([ahead], colors=[(40, 110, 255)], radii=0.004))


ROBOT_LINKS = "world/robot/links"
ROBOT_HAND = "world/robot/hand"
ROBOT_RGBA = (225, 225, 232, 255)
HAND_RGBA = (70, 70, 78, 255)


def log_arm(rr: ModuleType, rec: Any, shapes: Any, root: str = "") -> None:
    """The arm's capsules and boxes (:class:`wiggle.robot.shapes.ArmShapes`) at this time."""
    rec.log(
        entity(root, ROBOT_LINKS),
        rr.Capsules3D(
            lengths=shapes.capsule_length,
            radii=shapes.capsule_radius,
            translations=shapes.capsule_start,
            quaternions=shapes.capsule_quat,
            colors=[ROBOT_RGBA],
        ),
    )
    rec.log(
        entity(root, ROBOT_HAND),
        rr.Boxes3D(
            centers=shapes.box_center,
            half_sizes=shapes.box_half_size,
            quaternions=shapes.box_quat,
            colors=[HAND_RGBA],
            fill_mode="solid",
        ),
    )


def log_reference(
    rr: ModuleType,
    rec: Any,
    center: np.ndarray,
    axes: np.ndarray,
    frame: np.ndarray,
    path: str = REFERENCE,
) -> None:
    """The reference ellipsoid, as a wireframe in its own colour."""
    rec.log(path, ellipsoids(rr, [axes], [frame_quaternion(frame)], [center], reference=True))


def status_text(trial: int, trials: int, size_acc: float | None, orient_acc: float | None) -> str:
    """The status panel's markdown."""
    lines = [f"**trial {trial + 1} of {trials}**" if trials else "**free demonstration**"]
    if size_acc is not None and orient_acc is not None:
        lines.append(f"size accuracy {size_acc:.1f} %, orientation accuracy {orient_acc:.1f} %")
    return "\n\n".join(lines)


def send_series(rr: ModuleType, rec: Any, t: np.ndarray, columns: dict[str, np.ndarray]) -> None:
    """Time series in one batch per entity (far cheaper than one log call per sample)."""
    if len(t) == 0:
        return
    times = rr.TimeColumn(TIMELINE, duration=np.asarray(t, dtype=float))
    for path, values in columns.items():
        rec.send_columns(
            path,
            indexes=[times],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )


def blueprint(rr: ModuleType, center: np.ndarray, reach_m: float) -> Any:
    """The paper's screen: a 3D view, a top-down view of the horizontal (x-y) plane and a
    front view of the vertical (y-z) plane, with the time series below."""
    import rerun.blueprint as rrb

    c = np.asarray(center, dtype=float)
    d = max(reach_m, 0.1) * 3.0
    top = rrb.EyeControls3D(
        position=c + np.array([0.0, 0.0, d]), look_target=c, eye_up=[1.0, 0.0, 0.0]
    )
    front = rrb.EyeControls3D(
        position=c + np.array([d, 0.0, 0.0]), look_target=c, eye_up=[0.0, 0.0, 1.0]
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="3D"),
                rrb.Spatial3DView(
                    origin="world", name="top (horizontal plane x-y)", eye_controls=top
                ),
                rrb.Spatial3DView(
                    origin="world", name="front (vertical plane y-z)", eye_controls=front
                ),
                rrb.TextDocumentView(origin=STATUS, name="status"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="plots/principal", name="principal stiffness (N/m)"),
                rrb.TimeSeriesView(origin="plots/diagonal", name="diagonal of K (N/m)"),
                rrb.TimeSeriesView(origin="plots/accuracy", name="accuracy (%)"),
                rrb.TimeSeriesView(origin=FORCE_NORM, name="force (N)"),
                rrb.TextLogView(origin=EVENTS, name="trials"),
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )
