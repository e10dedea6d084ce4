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
    world/force              Arrows3D       the force felt on the device, base frame, drawn
                                            at the marker (where the hand feels it), scaled so
                                            the device's largest force spans the reach
    world/axes               Arrows3D       the base axes x, y, z, labelled, in a corner
                                            of every view
    world/robot/links        Capsules3D     the arm's links at the end-effector's pose (with a
                                            robot model: ``--robot``)
    world/robot/hand         Boxes3D        its hand
    status                   TextDocument   trial, live size / orientation accuracy
    events                   TextLog        trial starts and ends
    plots/principal/k1..k3   Scalars        principal stiffnesses, N/m
    plots/diagonal/kxx..kzz  Scalars        diagonal of K, N/m
    plots/force              Scalars        |f|, N
    plots/accuracy/size, plots/accuracy/orientation   Scalars   %

The marker colour follows the paper (III-B): green at the end-effector (through yellow) to red at the distance
that commands the whole stiffness range, ``sqrt(2) sigma_max`` (a sinusoid's amplitude for a
standard deviation of sigma_max).

Every view looks from the operator's side (:class:`ViewGeometry`): the device's right, up and
toward-the-user axes (OpenHaptics: x right, y up, z toward the user) mapped into the base
frame by the parameters' device-to-base rotation, so that the stylus moved left moves the
marker left in every pane. The views are fitted to the workspace (the trajectory and as far
as the marker can go), and each names the base axes along its right and up.

Colours are chosen so that nothing hides another cue: the commanded ellipsoid is a blue
wireframe (no fill: a translucent surface hid the marker inside it, or tinted it), the path
ahead is yellow, the reference orange, the force magenta, a trial's press ellipsoid white.
"""

from __future__ import annotations

from dataclasses import dataclass, field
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

AXES = "world/axes"
PRESS_COMMANDED = "world/press/commanded"
PRESS_REFERENCE = "world/press/reference"

#: Arrow length per newton of force when nothing else is known, m/N.
FORCE_SCALE = 0.2
GREEN = np.array([0, 210, 0])
YELLOW = np.array([230, 210, 0])
RED = np.array([230, 0, 0])
COMMANDED_RGBA = (70, 130, 230, 255)
REFERENCE_RGBA = (255, 150, 0, 255)
PRESS_RGBA = (240, 240, 240, 255)
AHEAD_RGB = (255, 220, 0)
FORCE_RGB = (230, 0, 230)
#: The operator's device axes in the device frame (OpenHaptics: x right, y up, z toward the
#: user).
DEVICE_RIGHT, DEVICE_UP, DEVICE_TOWARD_USER = np.eye(3)
#: Half the diagonal of a Touch's usable workspace (160 x 120 x 70 mm), m: how far the stylus
#: can move from its centre when the device does not say.
DEVICE_REACH_M = 0.106


@dataclass(frozen=True)
class ViewGeometry:
    """Where the views look and from where.

    Attributes
    ----------
    center : (3,) m, base frame, what every view looks at.
    half_extent_m : how far from the centre each view shows at least, m.
    device_to_base : (3, 3) the parameters' device-to-base rotation (row-major).
    """

    center: np.ndarray
    half_extent_m: float
    device_to_base: np.ndarray = field(default_factory=lambda: np.eye(3))

    @property
    def right(self) -> np.ndarray:
        """The operator's right in the base frame, (3,)."""
        return np.asarray(self.device_to_base) @ DEVICE_RIGHT

    @property
    def up(self) -> np.ndarray:
        """The operator's up in the base frame, (3,)."""
        return np.asarray(self.device_to_base) @ DEVICE_UP

    @property
    def toward_operator(self) -> np.ndarray:
        """From the scene toward the operator, base frame, (3,)."""
        return np.asarray(self.device_to_base) @ DEVICE_TOWARD_USER


def workspace_geometry(
    points: np.ndarray,
    device_to_base: np.ndarray,
    scale: float,
    device_reach_m: float = DEVICE_REACH_M,
    margin: float = 1.1,
) -> ViewGeometry:
    """The geometry that shows ``points`` (M, 3) m (the trajectory, or every marker and
    end-effector position of a recording) and the marker as far as the device can take it
    from them (``scale`` marker metres per device metre)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    half = float(np.linalg.norm(pts - center, axis=1).max()) + scale * device_reach_m
    return ViewGeometry(center, max(margin * half, 0.1), np.asarray(device_to_base, dtype=float))


def axis_name(v: np.ndarray) -> str:
    """The base axis nearest a unit vector, signed: ``"+x"``, ``"-y"``."""
    k = int(np.argmax(np.abs(v)))
    return ("+" if v[k] > 0 else "-") + "xyz"[k]


def marker_color(distance_m: float, max_distance_m: float) -> tuple[int, int, int]:
    """Green at distance 0, red at ``max_distance_m`` and beyond, through yellow halfway
    (RGB): linear from green to yellow, then from yellow to red, so that the colour stays
    bright all the way (a straight green-red blend is a dark olive halfway, lost on the
    viewer's dark background)."""
    u = min(max(distance_m / max_distance_m, 0.0), 1.0) if max_distance_m > 0 else 1.0
    if u <= 0.5:
        rgb = GREEN + 2.0 * u * (YELLOW - GREEN)
    else:
        rgb = YELLOW + (2.0 * u - 1.0) * (RED - YELLOW)
    out = np.rint(rgb).astype(int)
    return (int(out[0]), int(out[1]), int(out[2]))


def frame_quaternion(frame: np.ndarray) -> np.ndarray:
    """(4,) quaternion (x, y, z, w) of a (3, 3) principal frame."""
    return quaternion_from_matrix(np.asarray(frame, dtype=float)[None])[0]


def log_axes(rr: ModuleType, rec: Any, geometry: ViewGeometry) -> None:
    """The base axes, labelled, in the lower left corner of every view (static)."""
    g = geometry
    h = g.half_extent_m
    origin = g.center + 0.75 * h * (-g.right - g.up - (-g.toward_operator))
    rec.log(
        AXES,
        rr.Arrows3D(
            origins=[origin] * 3,
            vectors=0.2 * h * np.eye(3),
            colors=[(230, 60, 60), (60, 200, 60), (60, 90, 255)],
            labels=["x", "y", "z"],
            show_labels=True,
            radii=0.004 * h,
        ),
        static=True,
    )


def log_static(
    rr: ModuleType, rec: Any, trajectory: np.ndarray | None, geometry: ViewGeometry | None = None
) -> None:
    """Conventions, the axes and the whole trajectory, once."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if geometry is not None:
        log_axes(rr, rec, geometry)
    if trajectory is not None and len(trajectory) > 1:
        rec.log(
            TRAJECTORY,
            rr.LineStrips3D([trajectory], colors=[(150, 150, 150)], radii=0.002),
            static=True,
        )


def entity(root: str, path: str) -> str:
    """``path`` under ``root`` (a file's name when several share a recording), where the
    view showing ``path`` still finds it: ``world/<root>/...`` in 3D,
    ``plots/<panel>/<root>/<series>`` in the panel's plot, ``events/<root>`` in the log;
    the status is shared."""
    if not root or path == STATUS:
        return path
    if path.startswith("world/"):
        return f"world/{root}/{path[6:]}"
    parts = path.split("/")
    if parts[0] == "plots" and len(parts) >= 3:
        return "/".join([*parts[:2], root, *parts[2:]])
    return f"{path}/{root}"


def ellipsoids(
    rr: ModuleType,
    axes: np.ndarray,
    quaternions: np.ndarray,
    centers: np.ndarray,
    reference: bool = False,
    rgba: tuple[int, int, int, int] | None = None,
    solid: bool = False,
    line_m: float | None = None,
) -> Any:
    """(K, 3) half sizes, (K, 4) quaternions (x, y, z, w), (K, 3) centres, as a wireframe:
    commanded blue, references orange (``rgba`` overrides), lines ``line_m`` m thick (default:
    from the ellipsoid's size); ``solid`` for the faint fill."""
    color = rgba or (REFERENCE_RGBA if reference else COMMANDED_RGBA)
    if line_m is None:
        line_m = max(0.0015, 0.008 * (float(np.max(axes)) if np.size(axes) else 0.1))
    return rr.Ellipsoids3D(
        half_sizes=axes,
        quaternions=quaternions,
        centers=centers,
        colors=[color],
        fill_mode="Solid" if solid else "MajorWireframe",
        line_radii=None if solid else line_m,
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
    force_scale_m_per_n: float = FORCE_SCALE,
    view_m: float | None = None,
) -> None:
    """The 3D state at the current time: ellipsoid, end-effector, marker, force, path ahead.

    Sizes follow ``view_m``, the views' half extent (default: the reach), so that every cue
    keeps its size on screen whatever the workspace; the force arrow starts at the marker,
    ``force_scale_m_per_n`` m per N."""
    at = lambda path: entity(root, path)  # noqa: E731
    view = max(view_m if view_m is not None else max_distance_m, 0.05)
    q = [frame_quaternion(frame)]
    rec.log(at(COMMANDED), ellipsoids(rr, [axes], q, [ee], line_m=0.004 * view))
    r = 0.4 * view  # the sizes below are shares of this
    rec.log(at(EE), rr.Points3D([ee], radii=0.03 * r, colors=[(40, 40, 40)]))
    if marker is not None:
        distance = float(np.linalg.norm(marker - ee))
        rec.log(
            at(MARKER),
            rr.Points3D([marker], radii=0.09 * r, colors=[marker_color(distance, max_distance_m)]),
        )
        rec.log(
            at(PERTURBATION),
            rr.LineStrips3D([[ee, marker]], colors=[(150, 150, 150)], radii=0.006 * r),
        )
    if force_base is not None:
        origin = marker if marker is not None else ee
        rec.log(
            at(FORCE),
            rr.Arrows3D(
                vectors=[force_base * force_scale_m_per_n],
                origins=[origin],
                colors=[FORCE_RGB],
                radii=0.012 * r,
            ),
        )
    if ahead is not None and len(ahead) > 1:
        rec.log(at(AHEAD), rr.LineStrips3D([ahead], colors=[AHEAD_RGB], radii=0.012 * r))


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
    line_m: float | None = None,
) -> None:
    """The reference ellipsoid, as a wireframe in its own colour."""
    rec.log(
        path,
        ellipsoids(rr, [axes], [frame_quaternion(frame)], [center], reference=True, line_m=line_m),
    )


def clear(rr: ModuleType, rec: Any, path: str) -> None:
    """Take ``path`` and what is under it off the screen from the current time on."""
    rec.log(path, rr.Clear(recursive=True))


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


def force_scale(max_force_n: float, view_m: float) -> float:
    """m per N: the device's largest force drawn a third of the views' half extent long."""
    return view_m / (3.0 * max_force_n) if max_force_n > 0 else FORCE_SCALE


def blueprint(rr: ModuleType, geometry: ViewGeometry) -> Any:
    """The paper's screen, every view from the operator's side: a 3D view, the operator's
    view (front) and the view from above, with the time series, the status and the trials
    log below."""
    import rerun.blueprint as rrb

    g = geometry
    c = np.asarray(g.center, dtype=float)
    # A camera this far shows the half extent with room to spare in Rerun's default field
    # of view (measured on its headless renderer).
    d = 2.6 * g.half_extent_m
    toward, up, right = g.toward_operator, g.up, g.right
    oblique = toward + 0.6 * up - 0.35 * right
    eye3d = rrb.EyeControls3D(
        position=c + 1.15 * d * oblique / np.linalg.norm(oblique), look_target=c, eye_up=up
    )
    front = rrb.EyeControls3D(position=c + d * toward, look_target=c, eye_up=up)
    above = rrb.EyeControls3D(position=c + d * up, look_target=c, eye_up=-toward)
    r, u_front, u_above = axis_name(right), axis_name(up), axis_name(-toward)
    log_columns = rrb.TextLogColumns(
        text_log_columns=[
            rrb.components.TextLogColumn("EntityPath", visible=False),
            rrb.components.TextLogColumn("LogLevel", visible=False),
            rrb.components.TextLogColumn("Body"),
        ]
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="3D (operator's side)", eye_controls=eye3d),
                rrb.Spatial3DView(
                    origin="world",
                    name=f"operator's view (right {r}, up {u_front})",
                    eye_controls=front,
                ),
                rrb.Spatial3DView(
                    origin="world", name=f"from above (right {r}, up {u_above})", eye_controls=above
                ),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="plots/principal", name="principal stiffness (N/m)"),
                rrb.TimeSeriesView(origin="plots/diagonal", name="diagonal of K (N/m)"),
                rrb.TimeSeriesView(origin="plots/accuracy", name="accuracy (%)"),
                rrb.TimeSeriesView(origin=FORCE_NORM, name="force (N)"),
                rrb.Vertical(
                    rrb.TextDocumentView(origin=STATUS, name="status"),
                    rrb.TextLogView(origin=EVENTS, name="trials", columns=log_columns),
                    row_shares=[1, 3],
                ),
                column_shares=[1, 1, 1, 1, 1.6],
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )
