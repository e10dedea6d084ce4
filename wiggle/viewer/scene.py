"""The scene the operator sees: entity paths, the one palette, the views and the layout.

Entities (base frame, REP-103: x forward, y left, z up; metres; quaternions x, y, z, w)::

    world/trajectory         LineStrips3D   the end-effector's whole path (grey)
    world/trajectory/ahead   LineStrips3D   the part still ahead (yellow), from now on
    world/ee                 Points3D       the end-effector (equilibrium point)
    world/marker             Points3D       the virtual marker, green -> yellow -> red with
                                            its distance
    world/perturbation       LineStrips3D   end-effector to marker
    world/commanded          Ellipsoids3D   commanded compliance ellipsoid at the end-effector:
                                            half sizes = compliance axes, rotation = the
                                            principal frame (columns in the order of the axes)
    world/reference          Ellipsoids3D   the trial's reference (wireframe, orange)
    world/press/commanded    Ellipsoids3D   the ellipsoid at a trial's press (white) ...
    world/press/reference    Ellipsoids3D   ... over its reference, for PRESS_HOLD_S
    world/force              Arrows3D       the force felt on the device, base frame, drawn
                                            at the marker (where the hand feels it)
    world/axes               Arrows3D       the base axes x, y, z, labelled, in a corner
    world/robot/links        Capsules3D     the arm's links (with a robot model: ``--robot``)
    world/robot/hand         Boxes3D        its hand
    status                   TextDocument   trial, reference, live accuracies, the last press
    key                      TextDocument   what each colour means, the force's scale
    notes/force, notes/accuracy  TextDocument  why a plot has nothing to show, in its place
    events                   TextLog        trial starts and ends
    plots/principal/k1..k3   Scalars        principal stiffnesses, N/m (k1 the softest)
    plots/diagonal/kxx..kzz  Scalars        diagonal of K, N/m
    plots/force              Scalars        |f|, N
    plots/accuracy/size, plots/accuracy/orientation   Scalars   %

One world (paper II-A: the operator moves the device "in the robot base frame, which is
aligned with the world frame"; DESIGN 7a): every view is drawn in the base frame with +z up
on screen; the device-to-base mapping moves the marker, never a camera. The views
(:func:`blueprint`):

* **3D**, oblique, from the operator's side, z up;
* **front**, looking along x at the vertical (y-z) plane, z up: the "natural eye view" in
  which the study's vertical references lie (paper III-A, Table I);
* **top**, looking down -z at the horizontal (x-y) plane, the operator's side at the bottom:
  the "top-down view" the horizontal references need.

The operator's side (:func:`operator_side`) is the device's toward-the-user axis mapped into
the base frame, where that is horizontal (the ``touch`` mapping: -x); otherwise the paper's,
an operator facing the robot's workspace from behind its base (-x), which is also where the
``touch`` mapping puts them. Each view is fitted to the work (the trajectory, the largest
marker's reach around it, the arm where drawn) and every cue is sized from that extent by
one rule (:meth:`ViewGeometry.cue_m`).

The palette (:data:`PALETTE`) is set explicitly, every series named, and shown in the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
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
AXES = "world/axes"
PRESS = "world/press"
PRESS_COMMANDED = "world/press/commanded"
PRESS_REFERENCE = "world/press/reference"
ROBOT_LINKS = "world/robot/links"
ROBOT_HAND = "world/robot/hand"
STATUS = "status"
KEY = "key"
EVENTS = "events"
FORCE_NOTE = "notes/force"
ACCURACY_NOTE = "notes/accuracy"
PRINCIPAL = ("plots/principal/k1", "plots/principal/k2", "plots/principal/k3")
DIAGONAL = ("plots/diagonal/kxx", "plots/diagonal/kyy", "plots/diagonal/kzz")
FORCE_NORM = "plots/force"
ACCURACY = ("plots/accuracy/size", "plots/accuracy/orientation")

#: How long a trial's press ellipsoid and scores stay on screen after the press, s (the
#: next trial may start at once: they stay regardless, beside its reference).
PRESS_HOLD_S = 2.0

#: The one palette, RGB. 3D cues first, then the series (each plot's own three apart in hue,
#: all bright on Rerun's dark background). The diagonal of K takes the axes' colours.
PALETTE: dict[str, tuple[int, int, int]] = {
    "commanded": (70, 130, 230),  # blue wireframe
    "reference": (255, 150, 0),  # orange wireframe
    "press": (240, 240, 240),  # white wireframe
    "ahead": (255, 240, 120),  # pale yellow line
    "force": (230, 0, 230),  # magenta arrow
    "trajectory": (150, 150, 150),
    "perturbation": (150, 150, 150),
    "ee": (200, 200, 200),
    "robot": (225, 225, 232),  # drawn see-through (ROBOT_ALPHA): the ellipsoid stays in sight
    "hand": (150, 150, 162),
    "realised": (0, 200, 200),  # simulate: the stiffness the arm realised (cyan)
    "axis_x": (235, 75, 75),
    "axis_y": (80, 200, 80),
    "axis_z": (60, 90, 255),  # bluer than the commanded ellipsoid, which it must not pass for
    "k1": (255, 170, 0),
    "k2": (0, 210, 190),
    "k3": (200, 110, 255),
    "kxx": (235, 75, 75),
    "kyy": (80, 200, 80),
    "kzz": (60, 90, 255),
    "size": (255, 210, 60),
    "orientation": (0, 170, 255),
    "force_norm": (230, 0, 230),
}
#: The marker colour's stops (paper III-B: green at the end-effector, red far away).
GREEN = np.array([0, 210, 0])
YELLOW = np.array([230, 210, 0])
RED = np.array([230, 0, 0])
#: The series of each plot: (entity, its colour's name in the palette, its legend name).
SERIES = (
    *((path, f"k{i + 1}", f"k{i + 1}") for i, path in enumerate(PRINCIPAL)),
    *((path, name, name) for path, name in zip(DIAGONAL, ("kxx", "kyy", "kzz"), strict=True)),
    (FORCE_NORM, "force_norm", "|f|"),
    (ACCURACY[0], "size", "size"),
    (ACCURACY[1], "orientation", "orientation"),
)

#: Rerun's 3D views render with a vertical field of view of 55 degrees (measured on its
#: headless renderer: 472 px per m at 2 m in a 980 px high view).
FIELD_OF_VIEW_Y_RAD = math.radians(55.0)
#: Sizes of the cues in units of :meth:`ViewGeometry.cue_m` (1 % of the views' half extent).
CUE_UNITS = {
    "marker": 3.5,
    "ee": 1.2,
    "perturbation": 0.3,
    "force": 1.4,
    "ahead": 0.5,
    "trajectory": 0.25,
    "ellipsoid": 0.3,
    "axes": 0.4,
}
#: The arm's links and hand are drawn this opaque (of 255): the ellipsoid at the tool, and
#: behind the arm in the front and top views, stays in sight through them.
ROBOT_ALPHA = 90
HAND_ALPHA = 150
#: The device's largest force is drawn this share of the views' half extent long.
FORCE_SHARE = 0.5
#: Force arrow length per newton when nothing else is known, m/N.
FORCE_SCALE = 0.2


def rgba(name: str, alpha: int = 255) -> tuple[int, int, int, int]:
    """A palette colour with alpha."""
    return (*PALETTE[name], alpha)


@dataclass(frozen=True)
class ViewGeometry:
    """What the views show and from which side.

    Attributes
    ----------
    center : (3,) m, base frame, what every view looks at.
    half_extents_m : (3,) m, the half size along the base x, y and z of the region shown.
    toward_operator : (3,) unit, horizontal (z = 0), base frame: from the scene toward the
        operator (:func:`operator_side`).
    points : (P, 3) m, base frame, the work every view must show whole (each with room
        ``radii`` (P,) m around it), or None: the box of ``half_extents_m``.
    """

    center: np.ndarray
    half_extents_m: np.ndarray
    toward_operator: np.ndarray
    points: np.ndarray | None = None
    radii: np.ndarray | None = None

    @property
    def half_extent_m(self) -> float:
        """The largest half extent, m: what the cues are sized from."""
        return float(np.max(self.half_extents_m))

    def cue_m(self, what: str) -> float:
        """The size of a cue (``CUE_UNITS``), m: a share of the views' half extent, so
        every cue keeps its size on screen whatever the workspace."""
        return CUE_UNITS[what] * 0.01 * self.half_extent_m

    @property
    def front_sign(self) -> float:
        """+1 or -1: the side of x the operator is on (the front view looks from there)."""
        x = float(self.toward_operator[0])
        return 1.0 if x > 1e-9 else -1.0

    @property
    def right(self) -> np.ndarray:
        """The base direction to the right on the front and top views, (3,): -y for an
        operator on the -x side."""
        return np.array([0.0, self.front_sign, 0.0])

    def force_scale(self, max_force_n: float) -> float:
        """m per N: the device's largest force drawn :data:`FORCE_SHARE` of the half
        extent long."""
        return FORCE_SHARE * self.half_extent_m / max_force_n if max_force_n > 0 else FORCE_SCALE

    def distance_m(self, toward_camera: np.ndarray, up: np.ndarray, aspect: float = 1.0) -> float:
        """How far from the centre a camera on ``toward_camera`` (3,) unit, with ``up``
        (3,) unit on screen, must stand for the work to fit Rerun's field of view, m, with
        ``aspect`` (width over height) at least: each point at lateral offset ``l`` and
        ``d`` nearer the camera needs ``(|l| + r) / tan(fov / 2) + d``."""
        tan = math.tan(0.5 * FIELD_OF_VIEW_Y_RAD)
        back = np.asarray(toward_camera, dtype=float)
        up = np.asarray(up, dtype=float)
        side = np.cross(back, up)
        if self.points is None:
            corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
            pts, r = corners * self.half_extents_m, np.zeros(8)
        else:
            pts, r = np.asarray(self.points) - self.center, np.asarray(self.radii)
        lateral = np.maximum(np.abs(pts @ up), np.abs(pts @ side) / aspect) + r
        return float(np.max(lateral / tan + pts @ back))


def operator_side(device_to_base: np.ndarray) -> np.ndarray:
    """From the scene toward the operator, (3,) horizontal unit vector, base frame.

    The device's toward-the-user axis (OpenHaptics: +z) mapped by ``device_to_base`` (3, 3)
    where it is within 45 degrees of horizontal; otherwise -x, the paper's operator facing
    the robot's workspace (the ``touch`` mapping's side)."""
    t = np.asarray(device_to_base, dtype=float) @ np.array([0.0, 0.0, 1.0])
    h = np.array([t[0], t[1], 0.0])
    if np.linalg.norm(h) >= math.sqrt(0.5):
        return h / np.linalg.norm(h)
    return np.array([-1.0, 0.0, 0.0])


def fit_geometry(
    points: np.ndarray,
    device_to_base: np.ndarray,
    margin_m: float,
    extra_points: np.ndarray | None = None,
    extra_radius_m: float = 0.09,
    padding: float = 1.08,
) -> ViewGeometry:
    """The views fitted to the work.

    Parameters
    ----------
    points : (M, 3) m, the end-effector's positions (the trajectory).
    device_to_base : (3, 3) the parameters' device-to-base rotation (row-major).
    margin_m : how far around every point the views reach, m: the marker's meaningful
        reach (``sqrt(2) sigma_max``, where it turns red), so the marker, the force at it
        and every ellipsoid (at most ``sigma_max``) fit; not the device's whole reach
        (``scale`` times its workspace), which would leave the ellipsoid a speck.
    extra_points : (P, 3) m, more to show (the arm's links), each with ``extra_radius_m``
        around it (a link's radius), or None.
    padding : the share of room around it all.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[:: max(1, len(pts) // 400)]
    radii = np.full(len(pts), padding * margin_m)
    if extra_points is not None and len(extra_points):
        extra = np.asarray(extra_points, dtype=float).reshape(-1, 3)
        pts = np.vstack([pts, extra])
        radii = np.r_[radii, np.full(len(extra), padding * extra_radius_m)]
    lo = (pts - radii[:, None]).min(axis=0)
    hi = (pts + radii[:, None]).max(axis=0)
    center = 0.5 * (lo + hi)
    # The padding also on the spread of the points themselves.
    pts = center + padding * (pts - center)
    half = np.maximum(0.5 * (hi - lo), 0.05)
    g = ViewGeometry(center, half, operator_side(device_to_base), pts, radii)
    # The base axes drawn in a corner are work too: every view shows them whole.
    corner = axes_corner(g)
    triad = corner + np.vstack([np.zeros(3), axes_length_m(g) * np.eye(3)])
    return ViewGeometry(
        center, half, g.toward_operator, np.vstack([pts, triad]), np.r_[radii, np.zeros(4)]
    )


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


def nice_length(m: float) -> float:
    """The largest of 1, 2, 5 times a power of ten not above ``m`` (> 0), m."""
    p = 10.0 ** math.floor(math.log10(m))
    return max(s * p for s in (1.0, 2.0, 5.0) if s * p <= m * (1 + 1e-9))


def axes_length_m(geometry: ViewGeometry) -> float:
    """The length of the drawn base axes, m: a round number (they are the views' scale)."""
    return nice_length(0.25 * geometry.half_extent_m)


def axes_corner(geometry: ViewGeometry) -> np.ndarray:
    """Where the base axes start, (3,) m: low, at the left of the front and top views, and
    on the operator's side of the work (the lower left of the top view)."""
    g = geometry
    s = g.front_sign
    h = np.asarray(g.half_extents_m)
    # left on screen is -right = -s y; nearer the operator is s x; low is -z.
    return g.center + 0.75 * np.array([s * h[0], -s * h[1], -h[2]])


def log_axes(rr: ModuleType, rec: Any, geometry: ViewGeometry) -> None:
    """The base axes, labelled, a round length long, in the corner that is lower left in the
    front and top views and nearest the operator (static)."""
    g = geometry
    corner = axes_corner(g)
    length = axes_length_m(g)
    rec.log(
        AXES,
        rr.Arrows3D(
            origins=[corner] * 3,
            vectors=length * np.eye(3),
            colors=[PALETTE["axis_x"], PALETTE["axis_y"], PALETTE["axis_z"]],
            labels=["x", "y", "z"],
            show_labels=True,
            radii=g.cue_m("axes"),
        ),
        static=True,
    )


def log_series_styles(rr: ModuleType, rec: Any, root: str = "") -> None:
    """Each series' colour and name, from the palette (static): no colour left to the viewer,
    which picks them by entity name (k2 and k3 came out the same purple)."""
    for path, colour, name in SERIES:
        label = f"{root}: {name}" if root else name
        rec.log(
            entity(root, path),
            rr.SeriesLines(colors=[PALETTE[colour]], names=[label], widths=[2.0]),
            static=True,
        )


def key_text(
    geometry: ViewGeometry,
    force_m_per_n: float | None,
    realised: bool = False,
    marker: bool = True,
) -> str:
    """The key's markdown: what each 3D colour means, the axes' length, the force's scale
    (``realised``: the simulated run's key; ``marker``: a marker is drawn)."""
    lines = ["**key**"]
    if marker and not realised:
        lines.append("- marker: green at the end-effector, yellow, red at the full wiggle")
    lines.append("- blue: commanded compliance ellipsoid")
    if realised:
        lines.append("- cyan: realised compliance (simulated push)")
    else:
        lines += [
            "- orange: the trial's reference",
            f"- white: the ellipsoid at a press, {PRESS_HOLD_S:g} s",
            "- yellow: the path ahead; grey: the whole path",
        ]
    if force_m_per_n is not None:
        cm_per_n = 100.0 * force_m_per_n
        lines.append(f"- magenta arrow: the force felt, 1 N = {cm_per_n:.3g} cm")
    lines.append(f"- axes x red, y green, z blue: {axes_length_m(geometry):g} m long")
    return "\n".join(lines)


def log_static(
    rr: ModuleType,
    rec: Any,
    geometry: ViewGeometry,
    key: str,
    notes: dict[str, str] | None = None,
) -> None:
    """Conventions, the axes, the key and any notes, once (each file's trajectory and
    series styles are its drawer's: :class:`wiggle.viewer.screen.ScreenWriter`)."""
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    log_axes(rr, rec, geometry)
    rec.log(KEY, rr.TextDocument(key, media_type="text/markdown"), static=True)
    for path, text in (notes or {}).items():
        rec.log(path, rr.TextDocument(text, media_type="text/markdown"), static=True)


def log_trajectory(
    rr: ModuleType, rec: Any, trajectory: np.ndarray, geometry: ViewGeometry, root: str = ""
) -> None:
    """The whole path, grey (static)."""
    rec.log(
        entity(root, TRAJECTORY),
        rr.LineStrips3D(
            [trajectory], colors=[PALETTE["trajectory"]], radii=geometry.cue_m("trajectory")
        ),
        static=True,
    )


def entity(root: str, path: str) -> str:
    """``path`` under ``root`` (a file's name when several share a recording), where the
    view showing ``path`` still finds it: ``world/<root>/...`` in 3D,
    ``plots/<panel>/<root>/<series>`` in the panel's plot, ``events/<root>`` in the log;
    the status and the key are shared."""
    if not root or path in (STATUS, KEY):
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
    colour: str = "commanded",
    line_m: float = 0.002,
    alpha: int = 255,
) -> Any:
    """(K, 3) half sizes, (K, 4) quaternions (x, y, z, w), (K, 3) centres, as a wireframe
    in a palette colour, lines ``line_m`` m thick (no fill: a translucent surface hid the
    marker inside it, or tinted it)."""
    return rr.Ellipsoids3D(
        half_sizes=axes,
        quaternions=quaternions,
        centers=centers,
        colors=[rgba(colour, alpha)],
        fill_mode="MajorWireframe",
        line_radii=line_m,
    )


def log_pose(
    rr: ModuleType,
    rec: Any,
    geometry: ViewGeometry,
    ee: np.ndarray,
    marker: np.ndarray | None,
    axes: np.ndarray,
    frame: np.ndarray,
    max_distance_m: float,
    force_base: np.ndarray | None = None,
    ahead: np.ndarray | None = None,
    root: str = "",
    force_scale_m_per_n: float = FORCE_SCALE,
) -> None:
    """The 3D state at the current time: ellipsoid, end-effector, marker, force, path ahead,
    each cue sized by :meth:`ViewGeometry.cue_m`; the force arrow starts at the marker,
    ``force_scale_m_per_n`` m per N, thicker than the marker's line it may lie along."""
    g = geometry
    at = lambda path: entity(root, path)  # noqa: E731
    q = [frame_quaternion(frame)]
    rec.log(at(COMMANDED), ellipsoids(rr, [axes], q, [ee], line_m=g.cue_m("ellipsoid")))
    rec.log(at(EE), rr.Points3D([ee], radii=g.cue_m("ee"), colors=[PALETTE["ee"]]))
    if marker is not None:
        distance = float(np.linalg.norm(marker - ee))
        rec.log(
            at(MARKER),
            rr.Points3D(
                [marker],
                radii=g.cue_m("marker"),
                colors=[marker_color(distance, max_distance_m)],
            ),
        )
        rec.log(
            at(PERTURBATION),
            rr.LineStrips3D(
                [[ee, marker]], colors=[PALETTE["perturbation"]], radii=g.cue_m("perturbation")
            ),
        )
    if force_base is not None:
        origin = marker if marker is not None else ee
        rec.log(
            at(FORCE),
            rr.Arrows3D(
                vectors=[force_base * force_scale_m_per_n],
                origins=[origin],
                colors=[PALETTE["force"]],
                radii=g.cue_m("force"),
            ),
        )
    if ahead is not None and len(ahead) > 1:
        rec.log(
            at(AHEAD), rr.LineStrips3D([ahead], colors=[PALETTE["ahead"]], radii=g.cue_m("ahead"))
        )


def log_arm(rr: ModuleType, rec: Any, shapes: Any, root: str = "") -> None:
    """The arm's capsules and boxes (:class:`wiggle.robot.shapes.ArmShapes`) at this time."""
    rec.log(
        entity(root, ROBOT_LINKS),
        rr.Capsules3D(
            lengths=shapes.capsule_length,
            radii=shapes.capsule_radius,
            translations=shapes.capsule_start,
            quaternions=shapes.capsule_quat,
            colors=[rgba("robot", ROBOT_ALPHA)],
        ),
    )
    rec.log(
        entity(root, ROBOT_HAND),
        rr.Boxes3D(
            centers=shapes.box_center,
            half_sizes=shapes.box_half_size,
            quaternions=shapes.box_quat,
            colors=[rgba("hand", HAND_ALPHA)],
            fill_mode="solid",
        ),
    )


def clear(rr: ModuleType, rec: Any, path: str) -> None:
    """Take ``path`` and what is under it off the screen from the current time on."""
    rec.log(path, rr.Clear(recursive=True))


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


@dataclass(frozen=True)
class Camera:
    """One view's camera: where it stands, what it looks at, which way is up on screen."""

    name: str
    position: np.ndarray
    look_target: np.ndarray
    eye_up: np.ndarray


def cameras(geometry: ViewGeometry, aspect: float = 1.0) -> tuple[Camera, Camera, Camera]:
    """The 3D, front and top views' cameras (z up on the 3D and front views; the top view
    with the operator's side at the bottom), each just far enough for the work to fit
    (:meth:`ViewGeometry.distance_m`)."""
    g = geometry
    c = np.asarray(g.center, dtype=float)
    s = g.front_sign
    z = np.array([0.0, 0.0, 1.0])
    x = np.array([1.0, 0.0, 0.0])
    right = g.right
    front = Camera(
        f"front: vertical plane (y–z), right {axis_name(right)}, up +z",
        c + g.distance_m(s * x, z, aspect) * s * x,
        c,
        z,
    )
    top = Camera(
        f"top: horizontal plane (x–y), right {axis_name(right)}, up {axis_name(-s * x)}",
        c + g.distance_m(z, -s * x, aspect) * z,
        c,
        -s * x,
    )
    toward = np.asarray(g.toward_operator, dtype=float)
    side = np.cross(z, toward)  # the operator's right, as they face the work
    oblique = toward + 0.6 * z + 0.35 * side
    oblique /= np.linalg.norm(oblique)
    # z up on screen: the screen's up is z made square to the line of sight.
    up = z - (z @ oblique) * oblique
    view3d = Camera(
        f"3D: from the operator's side ({axis_name(toward)}), z up",
        c + g.distance_m(oblique, up / np.linalg.norm(up), aspect) * oblique,
        c,
        z,
    )
    return view3d, front, top


def blueprint(
    rr: ModuleType,
    geometry: ViewGeometry,
    plots: bool = True,
    force: bool = True,
    accuracy: bool = True,
) -> Any:
    """The paper's screen (Fig. 2's simulated environment): the 3D, front and top views
    above; below, the principal and diagonal stiffness, the accuracy and the force plots
    (``plots``), the status, the key and the trials log. A plot with nothing to show
    (``force``, ``accuracy`` false) is replaced by the note saying why."""
    import rerun.blueprint as rrb

    spatial = [
        rrb.Spatial3DView(
            origin="world",
            name=cam.name,
            eye_controls=rrb.EyeControls3D(
                position=cam.position, look_target=cam.look_target, eye_up=cam.eye_up
            ),
        )
        for cam in cameras(geometry)
    ]
    key = rrb.TextDocumentView(origin=KEY, name="key")
    if not plots:
        return rrb.Blueprint(
            rrb.Vertical(rrb.Horizontal(*spatial), key, row_shares=[5, 1]), collapse_panels=True
        )
    log_columns = rrb.TextLogColumns(
        text_log_columns=[
            rrb.components.TextLogColumn("EntityPath", visible=False),
            rrb.components.TextLogColumn("LogLevel", visible=False),
            rrb.components.TextLogColumn("Body"),
        ]
    )
    accuracy_view = (
        rrb.TimeSeriesView(origin="plots/accuracy", name="accuracy (%)")
        if accuracy
        else rrb.TextDocumentView(origin=ACCURACY_NOTE, name="accuracy (%)")
    )
    force_view = (
        rrb.TimeSeriesView(origin=FORCE_NORM, name="force felt (N)")
        if force
        else rrb.TextDocumentView(origin=FORCE_NOTE, name="force felt (N)")
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*spatial),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="plots/principal", name="principal stiffness (N/m)"),
                rrb.TimeSeriesView(origin="plots/diagonal", name="diagonal of K (N/m)"),
                accuracy_view,
                force_view,
                rrb.Vertical(
                    rrb.TextDocumentView(origin=STATUS, name="status"),
                    rrb.TextLogView(origin=EVENTS, name="trials", columns=log_columns),
                    row_shares=[1, 2],
                ),
                key,
                column_shares=[1, 1, 1, 1, 1.3, 1.1],
            ),
            row_shares=[3, 2],
        ),
        collapse_panels=True,
    )
