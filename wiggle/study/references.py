"""Reference ellipsoid sets: what a study presents and what scoring compares against.

A reference set is a TOML file of ``[[reference]]`` entries::

    name = "icar2021"                 # optional
    [[reference]]
    id = "1dof-h-cigar-large-045-r1"  # unique, non-empty
    axes = [0.46, 0.08, 0.08]         # compliance semi-axes, m, > 0
    plane = "horizontal"              # with angle_deg: "horizontal" (x-y) or "vertical" (y-z)
    angle_deg = 45.0                  # in-plane angle of the first axis, from the plane's
                                      # first axis toward its second (default 0)
    # or: rotation = [qx, qy, qz, qw] # the frame whose columns are the axes' directions
    dof = 1                           # any other keys are condition fields scoring groups by
    size = "large"
    shape = "cigar"

Orientation, one of:

- ``rotation``: a unit quaternion (x, y, z, w); the columns of its matrix are the directions
  of ``axes`` in the order listed. Axes may then be given in any order.
- ``plane`` (+ ``angle_deg``): the first axis lies in the plane at ``angle_deg``, the second
  in the plane 90 degrees further, the third along the plane's normal. The axes must then be
  listed long axis first, so that the stored (sorted) entry means the same ellipsoid.

``plane`` and ``angle_deg`` stay condition fields either way. An entry with ``rotation`` *and*
``plane`` + ``angle_deg`` is accepted only when both describe the same ellipsoid (that is what
:meth:`ReferenceSet.to_dict` stores, so stored sets read back); otherwise it is an error.

Axes are stored long axis first with the frame's columns permuted to match (det +1 kept).
Quaternions are (x, y, z, w), lengths metres.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.files.presets import resolve
from wiggle.files.toml_file import read_toml
from wiggle.params import MethodParams, unit_quaternion

#: Each plane's (first axis, second axis, normal) as the columns of a rotation, base frame:
#: horizontal = x-y, vertical (frontal) = y-z (DESIGN section 3).
PLANES = {
    "horizontal": np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]).T,
    "vertical": np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]).T,
}

#: Relative tolerance on the ellipsoid matrix within which ``rotation`` and
#: ``plane`` + ``angle_deg`` given together count as the same orientation (about 1e-5 rad for
#: the study's cigars: loose enough for a hand-typed quaternion, tight enough to catch a
#: different angle).
_AGREE_RTOL = 1e-5


def plane_frame(plane: str, angle_deg: float) -> np.ndarray:
    """The frame of an ellipsoid lying in a plane.

    Parameters
    ----------
    plane : ``"horizontal"`` (x-y) or ``"vertical"`` (y-z).
    angle_deg : in-plane angle of the first column in degrees, from the plane's first axis
        toward its second.

    Returns
    -------
    (3, 3) rotation (det +1): first column in ``plane`` at ``angle_deg``, second column in the
    plane 90 degrees further, third the plane's normal.
    """
    a = math.radians(angle_deg)
    in_plane = np.array(
        [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
    )
    return PLANES[plane] @ in_plane


@dataclass(frozen=True)
class Reference:
    """One reference ellipsoid.

    Attributes
    ----------
    id : unique name.
    axes : (3,) compliance semi-axes in m, descending.
    frame : (3, 3) rotation, columns the directions of ``axes`` in order (det +1); read-only.
    conditions : condition fields (``dof``, ``plane``, ``size``, ``angle_deg``, ``shape``, ...);
        values are strings, numbers or booleans.
    """

    id: str
    axes: tuple[float, float, float]
    frame: np.ndarray = field(compare=False)
    conditions: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # A private read-only copy: a frozen dataclass should not share a mutable array with
        # its caller, and scoring must never see a frame changed behind its back.
        frame = np.array(self.frame, dtype=float)
        if frame.shape != (3, 3):
            raise ValueError(f"reference {self.id!r}: frame must be (3, 3), got {frame.shape}")
        frame.setflags(write=False)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "axes", tuple(float(v) for v in self.axes))

    @property
    def rotation(self) -> np.ndarray:
        """(4,) the frame as a unit quaternion (x, y, z, w), w >= 0."""
        from scipy.spatial.transform import Rotation

        q = Rotation.from_matrix(self.frame).as_quat()
        return q if q[3] >= 0 else -q

    def to_dict(self) -> dict[str, Any]:
        """Plain data: id, axes (m), rotation (x, y, z, w) and the condition fields.

        :func:`reference_from_dict` reads it back to the same reference.
        """
        return {
            "id": self.id,
            "axes": list(self.axes),
            "rotation": [float(v) for v in self.rotation],
            **self.conditions,
        }


@dataclass(frozen=True)
class ReferenceSet:
    """An ordered set of references (the order a study presents them in)."""

    references: tuple[Reference, ...]
    name: str = ""

    def __len__(self) -> int:
        return len(self.references)

    def __iter__(self) -> Iterator[Reference]:
        return iter(self.references)

    def by_id(self) -> dict[str, Reference]:
        """References keyed by id."""
        return {r.id: r for r in self.references}

    def to_dict(self) -> dict[str, Any]:
        """Plain data (stored as JSON in session and profile files)."""
        return {"name": self.name, "reference": [r.to_dict() for r in self.references]}


def _is_real(value: Any) -> bool:
    # TOML and JSON booleans are Python bools, which are ints: never accept them as numbers.
    return isinstance(value, int | float) and not isinstance(value, bool)


def _ellipsoid(axes: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """The matrix F diag(a^2) F^T: the same for every frame that describes the same ellipsoid."""
    return (frame * axes**2) @ frame.T


def reference_from_dict(entry: dict[str, Any], path: Path | None, where: str) -> Reference:
    """Validate one entry (a TOML table or a stored dict) into a :class:`Reference`.

    Parameters
    ----------
    entry : the entry's keys (see the module docstring).
    path : the file it came from, for messages (None for stored data).
    where : its place, for messages, e.g. ``"reference 3"``.

    Raises
    ------
    InputError
        one line naming ``path``, ``where`` and the reference's id.
    """
    from scipy.spatial.transform import Rotation

    entry = dict(entry)
    ref_id = entry.pop("id", None)
    if not isinstance(ref_id, str) or not ref_id.strip():
        raise InputError(path, f"needs a non-empty string id, got {ref_id!r}", where)
    where = f"{where} (id {ref_id!r})"

    axes = entry.pop("axes", None)
    if (
        not isinstance(axes, list | tuple)
        or len(axes) != 3
        or not all(_is_real(v) and math.isfinite(v) for v in axes)
    ):
        raise InputError(path, f"axes must be three numbers (m), got {axes!r}", where)
    a = np.array(axes, dtype=float)
    if np.any(a <= 0):
        raise InputError(path, f"axes must be positive, got {axes!r}", where)

    plane = entry.get("plane")
    if "plane" in entry and (not isinstance(plane, str) or plane not in PLANES):
        raise InputError(path, f"unknown plane {plane!r} (expected horizontal or vertical)", where)
    angle = entry.get("angle_deg", 0.0)
    if not _is_real(angle) or not math.isfinite(angle):
        raise InputError(path, f"angle_deg must be a number, got {angle!r}", where)

    rotation = entry.pop("rotation", None)
    rot_frame = None
    if rotation is not None:
        q = unit_quaternion(rotation, path, f"{where}, key rotation")
        rot_frame = Rotation.from_quat(q).as_matrix()
    # plane without angle_deg next to a rotation is a label only; with angle_deg (or without
    # a rotation) it defines the orientation.
    by_plane = plane is not None and (rotation is None or "angle_deg" in entry)
    if by_plane:
        if not (a[0] >= a[1] >= a[2]):
            raise InputError(
                path,
                f"with plane + angle_deg list the axes long axis first, got {axes!r} "
                "(the first lies in the plane at angle_deg, the second in the plane, the "
                "third along its normal); give rotation for other orientations",
                where,
            )
        frame = plane_frame(plane, float(angle))
        if rot_frame is not None:
            s_plane, s_rot = _ellipsoid(a, frame), _ellipsoid(a, rot_frame)
            if np.max(np.abs(s_plane - s_rot)) > _AGREE_RTOL * a[0] ** 2:
                raise InputError(
                    path,
                    "rotation and plane + angle_deg describe different orientations; give one",
                    where,
                )
    elif rot_frame is not None:
        frame = rot_frame
    else:
        raise InputError(
            path, "needs an orientation: rotation = [qx, qy, qz, qw], or plane + angle_deg", where
        )

    for key, value in entry.items():
        if not (isinstance(value, str | bool) or (_is_real(value) and math.isfinite(value))):
            raise InputError(
                path,
                f"condition field {key!r} must be a string, a finite number or a boolean, "
                f"got {value!r}",
                where,
            )

    order = np.argsort(-a, kind="stable")
    frame = frame[:, order]
    if np.linalg.det(frame) < 0:  # an odd permutation of the columns: keep a rotation
        frame[:, 2] *= -1.0
    return Reference(
        ref_id, (float(a[order[0]]), float(a[order[1]]), float(a[order[2]])), frame, entry
    )


def reference_set_from_dict(data: dict[str, Any], path: Path | None = None) -> ReferenceSet:
    """Validate plain data (a parsed TOML file or stored JSON) into a :class:`ReferenceSet`.

    Raises
    ------
    InputError
        one line naming ``path`` and the first bad reference (by position and id).
    """
    unknown = sorted(k for k in data if k not in ("name", "reference"))
    if unknown:
        raise InputError(
            path, f"unknown top-level key {unknown[0]!r} (expected name and [[reference]])"
        )
    name = data.get("name", "")
    if not isinstance(name, str):
        raise InputError(path, f"name must be a string, got {name!r}", "key name")
    entries = data.get("reference")
    if not isinstance(entries, list) or not entries:
        raise InputError(path, "no [[reference]] entries")
    refs = []
    seen: dict[str, int] = {}
    for k, entry in enumerate(entries):
        where = f"reference {k + 1}"
        if not isinstance(entry, dict):
            raise InputError(path, "must be a table", where)
        ref = reference_from_dict(entry, path, where)
        if ref.id in seen:
            raise InputError(
                path,
                f"duplicate id (also used by reference {seen[ref.id]})",
                f"{where} (id {ref.id!r})",
            )
        seen[ref.id] = k + 1
        refs.append(ref)
    return ReferenceSet(tuple(refs), name)


def load_reference_set(path: str | Path) -> ReferenceSet:
    """Read and validate a reference-set TOML file, or a shipped one by name (``"icar2021"``).

    An existing file wins over a preset of the same name.

    Raises
    ------
    InputError
        when the file cannot be read, is not TOML, or has a bad entry; or when a bare name is
        no reference-set preset.
    """
    path = resolve(path, "references")
    data = read_toml(path, "reference set")
    return reference_set_from_dict(data, path)


# --- writing -------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_TOML_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:  # TOML forbids raw control characters
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _toml_string(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        # repr is the shortest string that reads back to the same double, and always has a
        # "." or an exponent, so TOML reads it back as a float (never an int).
        if not math.isfinite(value):
            raise ValueError(f"cannot write the non-finite number {value!r}")
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ValueError(f"cannot write {value!r} as a TOML value")


def _implied_frame(ref: Reference) -> np.ndarray | None:
    """The frame the reference's own ``plane`` / ``angle_deg`` fields give, if any."""
    plane = ref.conditions.get("plane")
    angle = ref.conditions.get("angle_deg", 0.0)
    if not isinstance(plane, str) or plane not in PLANES or not _is_real(angle):
        return None
    return plane_frame(plane, float(angle))


_HEADER = """\
# wiggle reference set{name}: {n} references.
# Units: SI. axes = the compliance ellipsoid's semi-axes in metres, long axis first.
# Orientation: plane + angle_deg (horizontal = the base frame's x-y plane, vertical = its y-z
# plane, REP-103; angle_deg in degrees from the plane's first axis toward its second; the first
# axis lies at angle_deg, the second in the plane, the third along the plane's normal), or
# rotation = [qx, qy, qz, qw], a unit quaternion in (x, y, z, w) order whose rotation matrix
# has the axes' directions as its columns, in order.
# Every other key is a condition field that scoring groups by.
"""


def dump_reference_set(refs: ReferenceSet, comment: str = "") -> str:
    """Write a reference set as TOML that :func:`load_reference_set` reads back exactly.

    Parameters
    ----------
    refs : the set.
    comment : optional extra text for the header comment (one or more lines).

    Returns
    -------
    The TOML text. Deterministic: the same set gives the same text. Floats are written with
    the shortest digits that read back to the same double. A reference whose frame its own
    ``plane`` (+ ``angle_deg``) fields give exactly is written with those alone; any other
    with ``rotation`` (x, y, z, w).

    Raises
    ------
    ValueError
        for a condition value TOML cannot carry, or a reference whose ``plane`` +
        ``angle_deg`` fields contradict its frame (it could not be read back).
    """
    lines = [_HEADER.format(name=f" {_toml_string(refs.name)}" if refs.name else "", n=len(refs))]
    for line in comment.splitlines():
        lines.append(f"# {line}".rstrip() + "\n")
    if refs.name:
        lines.append(f"\nname = {_toml_string(refs.name)}\n")
    for ref in refs.references:
        lines.append("\n[[reference]]\n")
        lines.append(f"id = {_toml_string(ref.id)}\n")
        lines.append(f"axes = {_toml_value(list(ref.axes))}\n")
        implied = _implied_frame(ref)
        if implied is None or not np.array_equal(implied, ref.frame):
            if implied is not None and "angle_deg" in ref.conditions:
                a = np.asarray(ref.axes)
                if np.max(np.abs(_ellipsoid(a, implied) - _ellipsoid(a, ref.frame))) > (
                    _AGREE_RTOL * a[0] ** 2
                ):
                    raise ValueError(
                        f"reference {ref.id!r}: its plane and angle_deg fields contradict its frame"
                    )
            lines.append(f"rotation = {_toml_value([float(v) for v in ref.rotation])}\n")
        for key, value in ref.conditions.items():
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}\n")
    return "".join(lines)


# --- checks --------------------------------------------------------------------------------


def check_demonstrable(refs: ReferenceSet, method: MethodParams) -> list[str]:
    """Warnings for reference axes the method cannot command.

    The commanded compliance axes are ``clip(sigma, sigma_min, sigma_max)`` (DESIGN section
    1.7), so an axis below ``sigma_min_m`` or above ``sigma_max_m`` can never be matched.

    Parameters
    ----------
    refs : the reference set.
    method : the method parameters the set is demonstrated with.

    Returns
    -------
    At most two one-line warnings (axes too short, axes too long), each with the count, the
    offending range in m and a few example ids; empty when every axis can be demonstrated.
    """
    lo, hi = method.sigma_min_m, method.sigma_max_m
    # A hair of slack: a generator that writes sigma_min itself must not warn about it.
    slack = 1e-9 * hi
    warnings = []
    for label, bound, bad in (
        ("below sigma_min", lo, lambda v: v < lo - slack),
        ("above sigma_max", hi, lambda v: v > hi + slack),
    ):
        hits = [(r.id, v) for r in refs.references for v in r.axes if bad(v)]
        if not hits:
            continue
        ids = list(dict.fromkeys(i for i, _ in hits))
        values = [v for _, v in hits]
        examples = ", ".join(repr(i) for i in ids[:3]) + (", ..." if len(ids) > 3 else "")
        lo_v, hi_v = min(values), max(values)
        span = f"{lo_v:.4g} m" if lo_v == hi_v else f"{lo_v:.4g} – {hi_v:.4g} m"
        name = f"reference set {refs.name!r}" if refs.name else "reference set"
        warnings.append(
            f"{name}: {len(ids)} of {len(refs)} references have axes of {span}, {label} = "
            f"{bound:.4g} m, which cannot be demonstrated ({examples})"
        )
    return warnings


# --- study protocols -----------------------------------------------------------------------

#: The ICAR 2021 study's long axes (paper section III-B), m.
ICAR2021_LONG_AXIS_M = {"large": 0.46, "small": 0.25}
#: Its in-plane angles, degrees.
ICAR2021_ANGLES_DEG = (0, 45, 90, 135)
#: Its conditions, in the order the study ran them: (dof, plane).
ICAR2021_CONDITIONS = ((1, "horizontal"), (1, "vertical"), (2, "horizontal"), (2, "vertical"))


def icar2021_references(
    repetitions: int = 4, seed: int = 0, sigma_min_m: float = 0.08
) -> ReferenceSet:
    """The reference ellipsoids of the ICAR 2021 user study (paper III-B, DESIGN section 5).

    Conditions in order 1-DoF horizontal, 1-DoF vertical, 2-DoF horizontal, 2-DoF vertical.
    1-DoF: "cigar" ``[L, sigma_min, sigma_min]``; 2-DoF: "oval" ``[L, L/2, sigma_min]``; long
    axis ``L`` = 0.46 m (large) or 0.25 m (small), in the condition's plane at 0, 45, 90 or
    135 degrees, ``repetitions`` of each size x angle. 2-DoF adds a small and a large "circle"
    ``[L, L, sigma_min]`` (angle 0), ``repetitions`` each. The order within each condition is
    shuffled by ``numpy.random.default_rng(seed)`` (one generator, conditions in order).

    Parameters
    ----------
    repetitions : repetitions of each size x angle (and of each circle), >= 1.
    seed : seed of the within-condition shuffle, >= 0.
    sigma_min_m : the short axes in m, in (0, 0.125) so that every oval stays an oval; the
        default 0.08 is ``profiles/study-icar2021.toml``'s sigma_min.

    Returns
    -------
    ReferenceSet named ``"icar2021"``: 8 * repetitions references per 1-DoF condition and
    10 * repetitions per 2-DoF condition (144 for 4 repetitions). Condition fields: ``dof``
    (1, 2), ``plane``, ``size``, ``angle_deg``, ``shape`` ("cigar", "oval", "circle"),
    ``condition`` (e.g. ``"1dof-horizontal"``), ``repetition`` (1-based). Ids such as
    ``"2dof-v-oval-large-045-r3"``.

    Raises
    ------
    ValueError
        for repetitions < 1, a negative seed or sigma_min_m out of range.
    """
    if isinstance(repetitions, bool) or not isinstance(repetitions, int) or repetitions < 1:
        raise ValueError(f"repetitions must be a positive integer, got {repetitions!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    smallest_second = ICAR2021_LONG_AXIS_M["small"] / 2.0
    if not (0.0 < sigma_min_m < smallest_second):
        raise ValueError(
            f"sigma_min_m must be in (0, {smallest_second}) m so every oval stays an oval, "
            f"got {sigma_min_m!r}"
        )
    rng = np.random.default_rng(seed)
    entries: list[dict[str, Any]] = []
    for dof, plane in ICAR2021_CONDITIONS:
        block = []
        shapes = [("cigar" if dof == 1 else "oval", a) for a in ICAR2021_ANGLES_DEG]
        if dof == 2:
            shapes.append(("circle", 0))
        for shape, angle in shapes:
            for size, long_axis in ICAR2021_LONG_AXIS_M.items():
                second = {"cigar": sigma_min_m, "oval": long_axis / 2.0, "circle": long_axis}
                for rep in range(1, repetitions + 1):
                    block.append(
                        {
                            "id": f"{dof}dof-{plane[0]}-{shape}-{size}-{angle:03d}-r{rep}",
                            "axes": [long_axis, second[shape], sigma_min_m],
                            "dof": dof,
                            "plane": plane,
                            "size": size,
                            "angle_deg": float(angle),
                            "shape": shape,
                            "condition": f"{dof}dof-{plane}",
                            "repetition": rep,
                        }
                    )
        entries.extend(block[i] for i in rng.permutation(len(block)))
    # Through the loader, so the generated set is exactly what reading its file gives.
    return reference_set_from_dict({"name": "icar2021", "reference": entries})


#: Study protocols by name: the generator of each (used by ``wiggle references``).
PROTOCOLS = {"icar2021": icar2021_references}


def shuffled(refs: ReferenceSet, seed: int) -> ReferenceSet:
    """The references in an order shuffled by ``numpy.random.default_rng(seed)``."""
    order = np.random.default_rng(seed).permutation(len(refs.references))
    return ReferenceSet(tuple(refs.references[i] for i in order), refs.name)


def first_repetitions(refs: ReferenceSet) -> ReferenceSet:
    """Each distinct reference once: the entries whose ``repetition`` field is 1 (all entries
    of a set without that field), in the set's order. The short study of ``wiggle demo``."""
    kept = tuple(r for r in refs.references if r.conditions.get("repetition", 1) == 1)
    return ReferenceSet(kept, refs.name)


def across_conditions(refs: ReferenceSet, count: int) -> ReferenceSet:
    """At most ``count`` references, taken in turn from each condition (its ``condition``
    field; a set without one is one condition), each condition's in the set's order.

    So a short study still visits every condition: ``count = 4`` of the icar2021 set gives
    one reference of each DoF x plane condition.
    """
    if count < 1:
        raise ValueError(f"count must be at least 1, got {count}")
    groups: dict[Any, list[Reference]] = {}
    for ref in refs.references:
        groups.setdefault(ref.conditions.get("condition"), []).append(ref)
    picked: list[Reference] = []
    for turn in range(max(len(g) for g in groups.values()) if groups else 0):
        picked.extend(g[turn] for g in groups.values() if turn < len(g))
    chosen = set(map(id, picked[:count]))
    return ReferenceSet(tuple(r for r in refs.references if id(r) in chosen), refs.name)
