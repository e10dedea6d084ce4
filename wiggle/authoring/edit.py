"""Edit a profile (``wiggle edit``): trim, time-scale, smooth, splice; applied in order.

Every operation keeps the profile a profile: time strictly increasing, every ``K``
symmetric positive definite with eigenvalues inside ``[K_min, K_max]`` (log-Euclidean
operations, :mod:`wiggle.method.blend`), the derived columns (axes, principal frame, haptic
stiffness) made from ``K`` by the one rule of :mod:`wiggle.files.profile_columns`. The
measured window covariance travels as what it is, through the same log-Euclidean
operations as ``K`` (floored where nothing was wiggled: :func:`loggable_covariance`), so
that composing edited profiles adds what was measured; it is not re-derived from ``K``.

- ``Trim(t0, t1)``: the rows with ``t0 <= t <= t1``; trials whose end (the press) falls
  outside are dropped, the others start no earlier than ``t0``.
- ``TimeScale(factor)``: times stretched about the first row, ``t' = t_0 + f (t - t_0)``
  (``f > 1`` slower); trials alike; the sample rate divided by ``f``. ``K`` is unchanged.
- ``Smooth(seconds)``: a centred log-Euclidean moving average over ``seconds``.
- ``Splice(other, t0, t1)``: inside ``[t0, t1]`` the other profile's ``K`` (at this
  profile's times), blended log-Euclidean over one window at each border, so ``K`` has no
  step; the trajectory (positions) stays this profile's, and the other's must lie within
  the compose tolerance of it over the span.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.authoring.compose import DEFAULT_TOLERANCE_M, at_rows, load_demonstration
from wiggle.errors import InputError
from wiggle.files import provenance
from wiggle.files.output import check_output
from wiggle.files.profile import Profile, read_profile, write_profile
from wiggle.files.profile_columns import (
    columns_at,
    columns_from_stiffness,
    loggable_covariance,
)
from wiggle.limits import MAX_RATE_HZ, MAX_TIME_S
from wiggle.method.blend import blend, low_pass, span_weight
from wiggle.params import Params

#: Largest time scale factor (and smallest, its inverse): beyond it a profile is no motion.
MAX_TIME_SCALE = 1.0e6
_DERIVED = ("stiffness", "axes", "rotation", "valid", "haptic_stiffness", "covariance")


@dataclass(frozen=True)
class Trim:
    """Keep ``t0 <= t <= t1`` (s)."""

    t0: float
    t1: float


@dataclass(frozen=True)
class TimeScale:
    """Stretch time by ``factor`` about the first row."""

    factor: float


@dataclass(frozen=True)
class Smooth:
    """Log-Euclidean moving average over ``seconds``."""

    seconds: float


@dataclass(frozen=True)
class Splice:
    """Take ``other``'s K over ``[t0, t1]`` (s), blended at the borders."""

    other: Path
    t0: float
    t1: float


Operation = Trim | TimeScale | Smooth | Splice


def parse_span(text: str, what: str) -> tuple[float, float]:
    """``"T0:T1"`` in s (either end may be empty: open) -> (t0, t1), t0 < t1.

    Raises
    ------
    ValueError
        with a one-line message naming ``what``.
    """
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"{what}: expected T0:T1 in seconds, got {text!r}")
    try:
        t0 = float(parts[0]) if parts[0].strip() else -math.inf
        t1 = float(parts[1]) if parts[1].strip() else math.inf
    except ValueError:
        raise ValueError(f"{what}: expected T0:T1 in seconds, got {text!r}") from None
    if math.isnan(t0) or math.isnan(t1) or not t0 < t1:
        raise ValueError(f"{what}: T0 must be below T1, got {text!r}")
    return t0, t1


def describe_operation(op: Operation) -> dict[str, Any]:
    """The operation as plain data, for the history."""
    if isinstance(op, Trim):
        return {"trim": [_json_time(op.t0), _json_time(op.t1)]}
    if isinstance(op, TimeScale):
        return {"time_scale": op.factor}
    if isinstance(op, Smooth):
        return {"smooth_s": op.seconds}
    return {"splice": {"profile": str(op.other), "t0": op.t0, "t1": op.t1}}


def _json_time(t: float) -> float | None:
    return None if math.isinf(t) else t  # open end


def _params(profile: Profile) -> Params:
    return Params.from_dict(profile.info.params, "stored", profile.path)


def _with_columns(profile: Profile, rows: np.ndarray | slice, **changes: Any) -> Profile:
    """The profile's rows ``rows`` (every per-row array), with ``changes`` applied."""
    fields = {
        name: getattr(profile, name)[rows]
        for name in ("t", "position", *_DERIVED, "orientation")
        if getattr(profile, name) is not None
    }
    fields.update(changes)
    return dataclasses.replace(profile, **fields)


def trim(profile: Profile, op: Trim) -> Profile:
    """See :class:`Trim`."""
    keep = (profile.t >= op.t0) & (profile.t <= op.t1)
    if keep.sum() < 2:
        raise InputError(
            profile.path,
            f"--trim {op.t0:g}:{op.t1:g} keeps {int(keep.sum())} rows of the profile's "
            f"{profile.t[0]:.3f} - {profile.t[-1]:.3f} s; at least 2 needed",
        )
    t = profile.t[keep]
    trials = tuple(
        dataclasses.replace(tr, t_start=max(tr.t_start, float(t[0])))
        for tr in profile.trials
        if t[0] <= tr.t_end <= t[-1]
    )
    return dataclasses.replace(_with_columns(profile, keep), trials=trials)


def time_scale(profile: Profile, op: TimeScale) -> Profile:
    """See :class:`TimeScale`."""
    f = op.factor
    if not (math.isfinite(f) and 1.0 / MAX_TIME_SCALE <= f <= MAX_TIME_SCALE):
        raise InputError(
            profile.path,
            f"--time-scale must lie in [{1 / MAX_TIME_SCALE:g}, {MAX_TIME_SCALE:g}], got {f}",
        )
    t0 = float(profile.t[0])
    t = t0 + f * (profile.t - t0)
    if not np.all(np.diff(t) > 0):
        raise InputError(profile.path, f"--time-scale {f:g} makes two rows' times equal")
    # The limits of every file a command reads hold for what it writes too.
    rate = profile.info.rate_hz / f
    if rate > MAX_RATE_HZ:
        raise InputError(
            profile.path,
            f"--time-scale {f:g} makes its rate {rate:g} Hz, above the limit {MAX_RATE_HZ:g} Hz",
        )
    if len(t) and not (abs(t[0]) <= MAX_TIME_S and abs(t[-1]) <= MAX_TIME_S):
        raise InputError(
            profile.path,
            f"--time-scale {f:g} puts its times past the limit of {MAX_TIME_S:g} s",
        )
    trials = tuple(
        dataclasses.replace(tr, t_start=t0 + f * (tr.t_start - t0), t_end=t0 + f * (tr.t_end - t0))
        for tr in profile.trials
    )
    info = dataclasses.replace(profile.info, rate_hz=profile.info.rate_hz / f)
    return dataclasses.replace(profile, t=t, trials=trials, info=info)


def smooth(profile: Profile, op: Smooth) -> Profile:
    """See :class:`Smooth`."""
    s = op.seconds
    if not (math.isfinite(s) and s > 0):
        raise InputError(profile.path, f"--smooth must be a duration > 0 s, got {s}")
    params = _params(profile)
    k = low_pass(profile.t, profile.stiffness, s)
    columns = columns_from_stiffness(k, profile.valid, params)
    # The covariance goes through the same log-Euclidean average (what was measured, not
    # the one eq. 5 would map back from the smoothed K).
    columns["covariance"] = low_pass(
        profile.t, loggable_covariance(profile.covariance, params.method), s
    )
    return _with_columns(profile, slice(None), **columns)


def splice(profile: Profile, op: Splice) -> tuple[Profile, dict[str, Any]]:
    """See :class:`Splice`. Returns the profile and the other's history source entry."""
    demo = load_demonstration(op.other)
    other = demo.profile
    t = profile.t
    t0, t1 = splice_span(op, (float(t[0]), float(t[-1])), (float(other.t[0]), float(other.t[-1])))
    params = _params(profile)
    ramp = profile.info.window_samples / profile.info.rate_hz if profile.info.rate_hz else 0.0
    w = span_weight(t, t0, t1, ramp)
    rows = np.flatnonzero(w > 0)
    tr = t[rows]
    frac = np.interp(tr, other.t, np.arange(len(other), dtype=np.float64))
    position = at_rows(other.position, frac)
    distance = np.linalg.norm(position - profile.position[rows], axis=1)
    if len(distance) and distance.max() > DEFAULT_TOLERANCE_M:
        k = int(np.argmax(distance))
        raise InputError(
            op.other,
            f"its trajectory is {distance[k]:.4g} m from the edited profile's at t = "
            f"{tr[k]:.3f} s (tolerance {DEFAULT_TOLERANCE_M:g} m)",
        )
    theirs = columns_at(other, tr, params)
    theirs["valid"] = theirs["valid"] & profile.valid[rows]
    mid = w[rows] < 1.0
    if mid.any():
        k_mid = blend(profile.stiffness[rows][mid], theirs["stiffness"][mid], w[rows][mid])
        blended = columns_from_stiffness(k_mid, theirs["valid"][mid], params)
        # the two measured covariances, blended with the same weights as K
        blended["covariance"] = blend(
            loggable_covariance(profile.covariance[rows][mid], params.method),
            loggable_covariance(theirs["covariance"][mid], params.method),
            w[rows][mid],
        )
        for name in _DERIVED:
            theirs[name][mid] = blended[name]
    changes = {}
    for name in _DERIVED:
        column = np.array(getattr(profile, name), copy=True)
        column[rows] = theirs[name]
        changes[name] = column
    source = provenance.source(op.other, history=other.info.history)
    return _with_columns(profile, slice(None), **changes), source


def splice_span(
    op: Splice, edited: tuple[float, float], other: tuple[float, float]
) -> tuple[float, float]:
    """The span a splice blends over, s: ``op``'s, clipped to both profiles.

    An end left open or given beyond the edited profile's span clips to where both profiles
    reach (no ramp at the edited profile's own start or end: infinite there); an end given
    inside the edited profile must lie within ``other``, which is then refused as not
    covering it.

    Raises
    ------
    InputError
        naming ``op.other``: the span misses the edited profile, or ``other`` does not cover
        an end given.
    """
    (p0, p1), (o0, o1) = edited, other
    open_start, open_end = op.t0 <= p0, op.t1 >= p1
    if (not open_start and op.t0 < o0) or (not open_end and op.t1 > o1):
        raise InputError(
            op.other,
            f"covers {o0:.3f} - {o1:.3f} s, not the whole --splice span "
            f"{max(op.t0, p0):g}:{min(op.t1, p1):g} s",
        )
    lo = max(p0, o0) if open_start else op.t0
    hi = min(p1, o1) if open_end else op.t1
    if not lo < hi:
        raise InputError(
            op.other,
            f"--splice span {op.t0:g}:{op.t1:g} s does not meet both the edited profile's "
            f"{p0:.3f} - {p1:.3f} s and this one's {o0:.3f} - {o1:.3f} s",
        )
    return (-math.inf if lo == p0 else lo), (math.inf if hi == p1 else hi)


def edit_profile(profile: Profile, operations: Sequence[Operation]) -> tuple[Profile, list]:
    """Apply ``operations`` in order. Returns the profile and the splices' source entries.

    Raises
    ------
    InputError
        for a profile of one row (nothing to smooth, scale or splice, and no command can
        use what it would give), or an operation that does not fit the profile.
    """
    if len(profile.t) < 2:
        raise InputError(
            profile.path, f"dataset /t: {len(profile.t)} samples; at least 2 are needed to edit"
        )
    if profile.covariance is None:
        # Rows an edit leaves alone keep no covariance to carry: the derived one for all.
        profile = _with_columns(
            profile,
            slice(None),
            **columns_from_stiffness(profile.stiffness, profile.valid, _params(profile)),
        )
    sources = []
    for op in operations:
        if isinstance(op, Trim):
            profile = trim(profile, op)
        elif isinstance(op, TimeScale):
            profile = time_scale(profile, op)
        elif isinstance(op, Smooth):
            profile = smooth(profile, op)
        else:
            profile, source = splice(profile, op)
            sources.append(source)
    return profile, sources


def edit_file(
    path: str | Path, output: str | Path, operations: Sequence[Operation], force: bool = False
) -> Profile:
    """Edit the profile at ``path`` and write the result to ``output`` with its history.

    Raises
    ------
    InputError
        for an unreadable profile, an operation that does not fit it, or an output that
        exists (without ``force``) or is one of the inputs.
    """
    path, output = Path(path), Path(output)
    inputs = (path, *(op.other for op in operations if isinstance(op, Splice)))
    check_output(output, force, inputs=inputs)
    if not operations:
        raise InputError(None, "nothing to do: give --trim, --time-scale, --smooth or --splice")
    profile = read_profile(path)
    edited, splice_sources = edit_profile(profile, operations)
    entry = provenance.operation(
        "edit",
        {"operations": [describe_operation(op) for op in operations]},
        [provenance.source(path), *splice_sources],
    )
    info = dataclasses.replace(edited.info, history=(*profile.info.history, entry))
    edited = dataclasses.replace(edited, info=info)
    write_profile(output, edited, force, inputs=inputs)
    return edited
