"""Compose several demonstrations along one trajectory into one profile (``wiggle compose``).

The paper recommends "multiple demonstrations in order to modulate the stiffness in 3 DoF
independently" (Discussion). Composition works in compliance space: the wiggles of
independent demonstrations add as random variables do, so their window covariances add,

    Sigma(t) = Sigma_A(t) + Sigma_B(t) + ...        (eq. 2 of each demonstration)

and eq. 5 (eqs. 3-5, :mod:`wiggle.method.stiffness`) maps the sum to K. A demonstration wiggled
along x and one along z give a profile compliant in x and z and stiff in y.

Alignment puts every demonstration's rows onto the first one's:

- ``time`` (default): at equal times (the trajectory was replayed with the same timing);
- ``path``: at equal arc length along the trajectory's positions (demonstrations run at
  different speeds). Where a trajectory stands still, the first row of the stop is taken.

Between two rows of a demonstration its covariance is interpolated linearly (a convex
combination of covariances is one). Only the rows of the first demonstration that every
other one covers are kept; a row is valid only where every demonstration has a window. The
trajectories must agree: a distance above the tolerance anywhere is refused, naming it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from wiggle.compute import profile_of_session
from wiggle.errors import InputError
from wiggle.files import provenance
from wiggle.files.h5format import input_file, sniff_format
from wiggle.files.output import check_output
from wiggle.files.profile import FORMAT as PROFILE_FORMAT
from wiggle.files.profile import Profile, ProfileInfo, read_profile, write_profile
from wiggle.files.profile_columns import columns_from_covariance
from wiggle.files.session import FORMAT as SESSION_FORMAT
from wiggle.files.session import Trial
from wiggle.params import Params
from wiggle.refine import PATH_TOLERANCE_M
from wiggle.study.references import ReferenceSet

Alignment = Literal["time", "path"]
#: Method parameters that must agree for one eq. 5 to map the summed covariance.
_METHOD_KEYS = ("window_s", "sigma_min_m", "sigma_max_m", "k_min_n_per_m", "k_max_n_per_m")
#: Default largest distance between the demonstrations' trajectories, m.
DEFAULT_TOLERANCE_M = PATH_TOLERANCE_M


@dataclass(frozen=True)
class Demonstration:
    """One demonstration ready to compose: its profile (with a covariance) and provenance."""

    path: Path
    profile: Profile
    #: The history source entry naming the input file (and, for a profile, its history).
    source: dict[str, Any]
    warnings: tuple[str, ...] = ()


@dataclass(frozen=True)
class ComposeResult:
    """What :func:`compose_files` wrote."""

    output: Path
    rows: int
    t_start: float
    t_end: float
    max_distance_m: float
    warnings: tuple[str, ...]


def load_demonstration(path: str | Path) -> Demonstration:
    """A session (computed with its stored parameters) or a profile, with its covariance.

    A profile older than format version 3 has no covariance: it is recomputed from its
    source session when that is found unchanged (same SHA-256) and gives the same ``K``.

    Raises
    ------
    InputError
        for anything that is no session or profile, or an old profile whose session is not
        found unchanged.
    """
    path = input_file(path, "a profile or session file")
    fmt = sniff_format(path)
    if fmt == SESSION_FORMAT:
        profile, warnings = profile_of_session(path)
        return Demonstration(path, profile, provenance.source(path), warnings)
    if fmt != PROFILE_FORMAT:
        raise InputError(path, f"is {fmt or 'not a wiggle file'}; expected a session or profile")
    profile = read_profile(path)
    source = provenance.source(path, history=profile.info.history)
    if profile.covariance is not None:
        return Demonstration(path, profile, source)
    session = provenance.source_session(profile.info.source_file, profile.info.source_sha256, path)
    if session is None:
        raise InputError(
            path,
            f"profile of format version {profile.info.format_version} has no covariance, and "
            f"its source session {profile.info.source_file or '(none stored)'} is not found "
            "unchanged (same SHA-256); compose the session instead, or recompute the profile",
            "dataset /covariance",
        )
    params = Params.from_dict(profile.info.params, f"{path} (stored)", path)
    again, warnings = profile_of_session(session, params)
    if len(again) != len(profile) or not np.allclose(
        again.stiffness, profile.stiffness, rtol=1e-9, atol=1e-9
    ):
        raise InputError(
            path,
            f"has no covariance, and its source session {session} gives another profile "
            "(computed with other options, such as a trajectory); compose the session instead",
        )
    recomputed = dataclasses.replace(profile, covariance=again.covariance)
    note = f"{path}: no covariance stored (format version {profile.info.format_version}); taken from its source session {session}"
    # The covariance came from the session: the history names it beside the profile.
    source = {**source, "covariance_from": provenance.source(session)}
    return Demonstration(path, recomputed, source, (*warnings, note))


def arc_length(position: np.ndarray) -> np.ndarray:
    """(N,) cumulative path length in m along (N, 3) positions, 0 at the first."""
    steps = np.linalg.norm(np.diff(position, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _fractional_rows(
    query: np.ndarray, along: np.ndarray, name: str, path: Path
) -> tuple[np.ndarray, np.ndarray]:
    """Fractional row indices of ``query`` values on the non-decreasing ``along`` (N,),
    and which queries lie inside its span."""
    # Strictly increasing knots: the first row of any stop (a plateau in arc length).
    keep = np.concatenate([[True], np.diff(along) > 0])
    knots, rows = along[keep], np.flatnonzero(keep).astype(np.float64)
    if len(knots) < 2:
        raise InputError(path, f"its {name} does not advance: nothing to align by")
    inside = (query >= knots[0]) & (query <= knots[-1])
    return np.interp(query, knots, rows), inside


def at_rows(values: np.ndarray, frac: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N, ...) ``values`` at fractional rows."""
    lo = np.floor(frac).astype(np.int64)
    hi = np.minimum(lo + 1, len(values) - 1)
    w = (frac - lo).reshape(-1, *([1] * (values.ndim - 1)))
    return (1.0 - w) * values[lo] + w * values[hi]


def _validat_rows(valid: np.ndarray, frac: np.ndarray) -> np.ndarray:
    lo = np.floor(frac).astype(np.int64)
    hi = np.minimum(lo + 1, len(valid) - 1)
    return valid[lo] & (valid[hi] | (frac == lo))


def compose(
    demos: Sequence[Demonstration],
    align: Alignment = "time",
    tolerance_m: float = DEFAULT_TOLERANCE_M,
) -> tuple[dict[str, np.ndarray], np.ndarray, float, Params]:
    """The composed rows of ``demos`` on the first one's rows.

    Returns
    -------
    (columns, rows, max_distance_m, params): ``columns`` as
    :func:`~wiggle.files.profile_columns.columns_from_covariance` plus ``t``, ``position`` (and
    ``orientation`` when the first has one) for the kept rows; ``rows`` (M,) the indices
    of the first demonstration's rows kept; the largest distance between trajectories.

    Raises
    ------
    InputError
        for fewer than two demonstrations, different method parameters, trajectories
        farther apart than ``tolerance_m``, or no common span.
    """
    if len(demos) < 2:
        raise InputError(None, "compose needs at least two demonstrations")
    first = demos[0]
    ref = first.profile
    params = Params.from_dict(ref.info.params, f"{first.path} (stored)", first.path)
    for d in demos[1:]:
        other = d.profile.info.params.get("method", {})
        for key in _METHOD_KEYS:
            a, b = ref.info.params.get("method", {}).get(key), other.get(key)
            if a != b:
                raise InputError(
                    d.path,
                    f"computed with method.{key} = {b}, {first.path} with {a}; one eq. 5 "
                    "must map the summed covariance (recompute them with the same parameters)",
                )
    if align == "path":
        s_ref = arc_length(ref.position)
    keep = np.ones(len(ref), dtype=bool)
    aligned = []
    for d in demos[1:]:
        p = d.profile
        if align == "time":
            frac, inside = _fractional_rows(ref.t, p.t, "time", d.path)
        else:
            frac, inside = _fractional_rows(s_ref, arc_length(p.position), "path", d.path)
        keep &= inside
        aligned.append((d, frac))
    if keep.sum() < 2:
        # One common sample is no profile: nothing could use it (export needs two).
        what = "in time" if align == "time" else "along the path"
        raise InputError(
            demos[1].path,
            f"does not overlap {first.path} {what}"
            if not keep.any()
            else f"overlaps {first.path} {what} in a single sample; at least 2 are needed",
        )
    rows = np.flatnonzero(keep)
    sigma = ref.covariance[rows].copy()
    valid = ref.valid[rows].copy()
    worst = 0.0
    for d, frac in aligned:
        f = frac[rows]
        p = d.profile
        distance = np.linalg.norm(at_rows(p.position, f) - ref.position[rows], axis=1)
        k = int(np.argmax(distance))
        if distance[k] > tolerance_m:
            raise InputError(
                d.path,
                f"its trajectory is {distance[k]:.4g} m from that of {first.path} at "
                f"t = {ref.t[rows][k]:.3f} s (tolerance {tolerance_m:g} m; see --tolerance)",
            )
        worst = max(worst, float(distance[k]))
        sigma += at_rows(p.covariance, f)
        valid &= _validat_rows(p.valid, f)
    columns = columns_from_covariance(sigma, valid, params)
    columns["t"] = ref.t[rows]
    columns["position"] = ref.position[rows]
    if ref.orientation is not None:
        columns["orientation"] = ref.orientation[rows]
    return columns, rows, worst, params


def compose_files(
    inputs: Sequence[str | Path],
    output: str | Path,
    align: Alignment = "time",
    tolerance_m: float = DEFAULT_TOLERANCE_M,
    references: ReferenceSet | None = None,
    reference_id: str | None = None,
    force: bool = False,
) -> ComposeResult:
    """Compose the demonstrations in ``inputs`` and write the profile to ``output``.

    With ``references`` and ``reference_id``, the profile gets one trial over its whole span
    with that reference (what ``wiggle score`` scores at the trial's end), and the set.

    Raises
    ------
    InputError
        see :func:`load_demonstration` and :func:`compose`; also for an unknown reference.
    """
    output = Path(output)
    paths = [Path(p) for p in inputs]
    check_output(output, force, inputs=paths)
    if not np.isfinite(tolerance_m) or tolerance_m < 0:
        raise InputError(None, f"--tolerance must be a distance >= 0 m, got {tolerance_m}")
    demos = [load_demonstration(p) for p in paths]
    columns, _rows, worst, params = compose(demos, align, tolerance_m)
    first = demos[0].profile
    t = columns["t"]
    trials: tuple[Trial, ...] = ()
    refs_dict = None
    if reference_id is not None:
        if references is None:
            raise InputError(None, "--reference needs --references (the set it is taken from)")
        if reference_id not in references.by_id():
            raise InputError(
                None, f"reference set {references.name!r} has no reference {reference_id!r}"
            )
        trials = (Trial(0, float(t[0]), float(t[-1]), reference_id),)
        refs_dict = references.to_dict()
    arguments: dict[str, Any] = {"align": align, "tolerance_m": tolerance_m}
    if reference_id is not None:
        arguments["reference"] = reference_id
    info = ProfileInfo(
        source_file=str(paths[0]),
        source_sha256=demos[0].source["sha256"],
        rate_hz=first.info.rate_hz,
        window_samples=first.info.window_samples,
        params=params.to_dict(),
        history=(provenance.operation("compose", arguments, [d.source for d in demos]),),
    )
    profile = Profile(
        t=t,
        position=columns["position"],
        stiffness=columns["stiffness"],
        axes=columns["axes"],
        rotation=columns["rotation"],
        valid=columns["valid"],
        haptic_stiffness=columns["haptic_stiffness"],
        info=info,
        trials=trials,
        references=refs_dict,
        orientation=columns.get("orientation"),
        covariance=columns["covariance"],
    )
    write_profile(output, profile, force, inputs=tuple(paths))
    warnings = tuple(w for d in demos for w in d.warnings)
    return ComposeResult(output, len(t), float(t[0]), float(t[-1]), worst, warnings)
