"""Scoring demonstrations against their reference ellipsoids (paper III-C, DESIGN section 5).

For each trial of a profile (or of a session, computed on the fly):

- the demonstrated ellipsoid is the commanded ``K`` at the trial's end, the button press:
  the profile row of the last sample with ``t <= t_end`` (the press sample itself, since
  trial ends are sample times); its semi-axes are the profile's ``axes`` and its frame the
  ``rotation`` quaternion (x, y, z, w) of that row;
- the reference is the trial's reference ellipsoid, looked up by id in the file's stored
  reference set, or in the set given by the caller;
- the metrics (:data:`METRICS`): trial time ``t_end - t_start`` (s); size error, eq. 10 (m);
  size accuracy, eq. 11 (%, floored at 0); orientation error, eqs. 12-13 (degrees;
  ``symmetric`` or ``paper``, see :func:`wiggle.study.metrics.orientation_error`); orientation
  accuracy, eq. 14 (%, floored at 0).

Each input file is one participant, named by the session's ``participant`` attribute. A
profile carries no participant of its own: it is read from the profile's source session
(its ``source_file`` attribute, as given or beside the profile) when that file exists, is a
session and has the SHA-256 the profile recorded, and its ``participant`` is not empty.
Otherwise, and for a session with an empty ``participant``, the participant is the file's
name without ``.h5``/``.hdf5`` and a ``.profile``/``.session`` suffix (``P3.profile.h5`` ->
``P3``). :attr:`ScoredInput.participant_from` says which was used.

The summary and the tests (:mod:`wiggle.study.statistics`) are grouped by condition fields of the
references (``--by``; the study's ``dof``, ``plane`` and ``size`` by default).

Every function raises :class:`~wiggle.errors.InputError` (one line naming the file and the
trial, reference or field) for input that cannot be scored; nothing here prints.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from wiggle.compute import profile_of_session
from wiggle.errors import InputError
from wiggle.files.h5format import attr_str, input_file, open_hdf5, sniff_format
from wiggle.files.profile import FORMAT as PROFILE_FORMAT
from wiggle.files.profile import Profile, read_profile
from wiggle.files.provenance import file_sha256, source_session
from wiggle.files.session import FORMAT as SESSION_FORMAT
from wiggle.files.session import SessionReader, trials_from_events
from wiggle.params import Params
from wiggle.study.metrics import orientation_accuracy, orientation_error, size_accuracy, size_error
from wiggle.study.references import (
    ReferenceSet,
    check_demonstrable,
    load_reference_set,
    reference_set_from_dict,
)
from wiggle.study.statistics import GroupSummary, Observation, TestResult, compare, summarize

OrientationMode = Literal["symmetric", "paper"]

#: The study's factors (paper Table I): what ``score`` groups by unless told otherwise.
DEFAULT_BY = ("dof", "plane", "size")

#: Largest deviation of a profile's rotation quaternion from unit norm that is accepted
#: (the profile writer stores unit quaternions to double precision).
_QUAT_NORM_TOL = 1e-6


@dataclass(frozen=True)
class MetricInfo:
    """A per-trial metric: attribute name of :class:`TrialScore`, label, unit."""

    name: str
    label: str
    unit: str


#: The metrics, in the order of Table I (plus orientation accuracy, eq. 14).
METRICS = (
    MetricInfo("trial_time_s", "trial time", "s"),
    MetricInfo("size_error_m", "size error", "m"),
    MetricInfo("size_accuracy_pct", "size accuracy", "%"),
    MetricInfo("orientation_error_deg", "orientation error", "deg"),
    MetricInfo("orientation_accuracy_pct", "orientation accuracy", "%"),
)
METRIC_NAMES = tuple(m.name for m in METRICS)


@dataclass(frozen=True)
class TrialScore:
    """One scored trial.

    Attributes
    ----------
    file : the input file (profile or session).
    participant : see the module docstring.
    trial : trial number as stored in the file (0-based).
    reference : the reference's id.
    conditions : the reference's condition fields (read-only mapping).
    t_start_s, t_end_s : the trial's start and end (the press), s.
    trial_time_s : ``t_end - t_start``, s.
    size_error_m : eq. 10, m.
    size_accuracy_pct : eq. 11, %, in [0, 100].
    orientation_error_deg : eqs. 12-13, degrees (mode in :attr:`ScoreReport.orientation`).
    orientation_accuracy_pct : eq. 14, %, in [0, 100].
    reference_axes_m : the reference's semi-axes, m, descending.
    commanded_axes_m : the demonstrated semi-axes at the press, m, descending.
    valid : whether the window was full at the press (False: pressed during warm-up, the
        demonstrated ellipsoid is the warm-up's ``K_max I``).
    """

    file: Path
    participant: str
    trial: int
    reference: str
    conditions: Mapping[str, Any] = field(hash=False)
    t_start_s: float
    t_end_s: float
    trial_time_s: float
    size_error_m: float
    size_accuracy_pct: float
    orientation_error_deg: float
    orientation_accuracy_pct: float
    reference_axes_m: tuple[float, float, float]
    commanded_axes_m: tuple[float, float, float]
    valid: bool = True

    def metric(self, name: str) -> float:
        """The value of the metric ``name`` (one of :data:`METRIC_NAMES`)."""
        if name not in METRIC_NAMES:
            raise KeyError(name)
        return float(getattr(self, name))


@dataclass(frozen=True)
class ScoredInput:
    """What was scored from one input file.

    Attributes
    ----------
    path : the file.
    kind : ``"profile"`` or ``"session"`` (computed on the fly with its own parameters).
    participant : the participant.
    participant_from : ``"session attribute"``, ``"source session <path>"`` or ``"file stem"``.
    references_from : the file the references came from (this file, or the given set's).
    trials : number of trials scored.
    """

    path: Path
    kind: str
    participant: str
    participant_from: str
    references_from: Path | None
    trials: int


@dataclass(frozen=True)
class ScoreReport:
    """Everything ``wiggle score`` reports.

    Attributes
    ----------
    trials : every scored trial, file by file, in trial order.
    summary : n and quartiles per metric, overall and per level of each factor.
    tests : one per factor with two levels and metric.
    inputs : one per input file.
    by : the factors grouped by.
    orientation : the orientation-error mode.
    warnings : one line each.
    """

    trials: tuple[TrialScore, ...]
    summary: tuple[GroupSummary, ...]
    tests: tuple[TestResult, ...]
    inputs: tuple[ScoredInput, ...]
    by: tuple[str, ...]
    orientation: OrientationMode
    warnings: tuple[str, ...] = ()


# --- one profile ---------------------------------------------------------------------------


def stored_references(profile: Profile, path: Path | None = None) -> ReferenceSet | None:
    """The reference set stored in a profile (validated), or None if it has none.

    Raises
    ------
    InputError
        naming the file, ``group /references`` and the first bad reference.
    """
    path = path or profile.path
    data = profile.references
    if data is None:
        return None
    if not isinstance(data, dict):
        raise InputError(path, "stored reference set is not a JSON object", "group /references")
    try:
        return reference_set_from_dict(data, path)
    except InputError as exc:
        where = "group /references" + (f", {exc.where}" if exc.where else "")
        raise InputError(path, exc.detail, where) from None


def score_profile(
    profile: Profile,
    references: ReferenceSet,
    participant: str,
    orientation: OrientationMode = "symmetric",
    path: Path | None = None,
    references_from: Path | None = None,
) -> tuple[list[TrialScore], list[str]]:
    """Score every trial of a profile in memory.

    Parameters
    ----------
    profile : the profile (its ``t``, ``axes``, ``rotation``, ``valid`` and ``trials``).
    references : the reference set the trials' reference ids are looked up in.
    participant : stored in every :class:`TrialScore`.
    orientation : ``"symmetric"`` or ``"paper"`` (:func:`wiggle.study.metrics.orientation_error`).
    path : the file named in errors (default ``profile.path``).
    references_from : the reference set's file, named when a reference is missing.

    Returns
    -------
    (scores, warnings): one score per trial, in the profile's trial order; warnings for
    trials pressed during the warm-up.

    Raises
    ------
    InputError
        for a profile without trials or rows, a trial without a reference or whose reference
        is not in ``references``, a trial ending before it starts or outside the profile's
        time span, a non-unit rotation quaternion at a press.
    """
    from scipy.spatial.transform import Rotation

    if orientation not in ("symmetric", "paper"):
        raise ValueError(f"orientation must be 'symmetric' or 'paper', got {orientation!r}")
    path = path or profile.path
    file = Path(path) if path is not None else Path("")
    if not profile.trials:
        raise InputError(
            path, "has no trials (no trial ended with a press of button 1)", "group /trials"
        )
    t = np.asarray(profile.t, dtype=float)
    if len(t) == 0:
        raise InputError(path, "has no samples", "dataset /t")
    rate = profile.info.rate_hz
    # A press may be stamped up to a sample after the last row (a recording cut at the
    # press); anything later has no commanded K to score.
    slack = 1.5 / rate if rate > 0 else 0.0
    by_id = references.by_id()
    source = f" ({references_from})" if references_from is not None else ""
    scores, warnings = [], []
    for tr in profile.trials:
        where = f"trial {tr.trial}"
        if not tr.reference:
            raise InputError(path, "has no reference (a free demonstration?)", where)
        ref = by_id.get(tr.reference)
        where = f"trial {tr.trial} (reference {tr.reference!r})"
        if ref is None:
            raise InputError(path, f"reference is not in the reference set{source}", where)
        if not tr.t_end >= tr.t_start:
            raise InputError(
                path, f"ends at {tr.t_end:g} s, before its start at {tr.t_start:g} s", where
            )
        row = int(np.searchsorted(t, tr.t_end, side="right")) - 1
        if row < 0:
            raise InputError(
                path, f"ends at {tr.t_end:g} s, before the first sample at {t[0]:g} s", where
            )
        if tr.t_end > t[-1] + slack:
            raise InputError(
                path, f"ends at {tr.t_end:g} s, after the last sample at {t[-1]:g} s", where
            )
        q = np.asarray(profile.rotation[row], dtype=float)
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > _QUAT_NORM_TOL:
            raise InputError(
                path,
                f"quaternion must have unit norm, got norm {norm:.6g}",
                f"dataset /rotation, row {row}",
            )
        com_axes = np.asarray(profile.axes[row], dtype=float)
        com_frame = Rotation.from_quat(q / norm).as_matrix()
        ref_axes = np.asarray(ref.axes)
        alpha = float(orientation_error(ref_axes, ref.frame, com_axes, com_frame, orientation))
        valid = bool(profile.valid[row])
        if not valid:
            warnings.append(
                f"{path}, {where}: pressed during the warm-up (window not full at "
                f"{tr.t_end:g} s); scored with the warm-up's K = K_max I"
            )
        scores.append(
            TrialScore(
                file=file,
                participant=participant,
                trial=tr.trial,
                reference=ref.id,
                conditions=MappingProxyType(dict(ref.conditions)),
                t_start_s=tr.t_start,
                t_end_s=tr.t_end,
                trial_time_s=tr.t_end - tr.t_start,
                size_error_m=float(size_error(ref_axes, com_axes)),
                size_accuracy_pct=float(size_accuracy(ref_axes, com_axes)),
                orientation_error_deg=math.degrees(alpha),
                orientation_accuracy_pct=float(orientation_accuracy(alpha)),
                reference_axes_m=ref.axes,
                commanded_axes_m=tuple(float(v) for v in -np.sort(-com_axes)),  # type: ignore[arg-type]
                valid=valid,
            )
        )
    return scores, warnings


# --- input files ---------------------------------------------------------------------------


def participant_from_name(path: Path) -> str:
    """The participant a file name gives: the name without ``.h5``/``.hdf5`` and without a
    ``.profile``/``.session`` suffix (``P3.profile.h5`` -> ``P3``)."""
    name = path.name
    for suffix in (".h5", ".hdf5", ".HDF5", ".H5"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    for suffix in (".profile", ".session"):
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    return name


def _source_session_participant(profile: Profile, path: Path) -> tuple[str, Path] | None:
    """The participant of the profile's source session, if that session can be found."""
    cand = source_session(profile.info.source_file, profile.info.source_sha256, path)
    if cand is None:
        return None
    try:
        with SessionReader(cand) as reader:
            name = reader.info.participant
    except (InputError, OSError):
        return None
    return (name, cand) if name else None


@dataclass(frozen=True)
class LoadedInput:
    """An input file read for scoring: its profile (computed for a session) and who it is."""

    path: Path
    kind: str
    profile: Profile
    participant: str
    participant_from: str
    warnings: tuple[str, ...] = ()


def load_input(path: str | Path) -> LoadedInput:
    """Read a profile, or compute a session's profile with its own stored parameters.

    A session is computed into a temporary directory (removed afterwards), never next to
    the user's files. Its trials are checked first, so a session without any fails fast.

    Raises
    ------
    InputError
        for a missing or unreadable file, a file of another format, a session without
        trials, or anything ``compute`` refuses.
    """
    path = input_file(path, "a profile or session file")
    fmt = sniff_format(path)
    if fmt is None:
        raise InputError(path, "not an HDF5 file; expected a wiggle profile or session")
    if fmt == PROFILE_FORMAT:
        profile = read_profile(path)
        found = _source_session_participant(profile, path)
        if found is not None:
            return LoadedInput(path, "profile", profile, found[0], f"source session {found[1]}")
        return LoadedInput(path, "profile", profile, participant_from_name(path), "file stem")
    if fmt != SESSION_FORMAT:
        raise InputError(
            path,
            f"is a {fmt or 'non-wiggle HDF5'} file, expected a {PROFILE_FORMAT} or {SESSION_FORMAT}",
            "attribute format",
        )
    with SessionReader(path) as reader:
        participant = reader.info.participant
        has_trials = bool(trials_from_events(reader.events))
    if not has_trials:
        raise InputError(
            path, "has no trials (no trial ended with a press of button 1)", "group /events"
        )
    profile, warnings = profile_of_session(path)
    if participant:
        return LoadedInput(path, "session", profile, participant, "session attribute", warnings)
    return LoadedInput(path, "session", profile, participant_from_name(path), "file stem", warnings)


def _check_by(by: Sequence[str], scores: Sequence[TrialScore], source: Path | None) -> None:
    for name in by:
        for s in scores:
            if name not in s.conditions:
                known = ", ".join(sorted(s.conditions)) or "none"
                raise InputError(
                    source,
                    f"--by field {name!r} is not a condition field of the reference "
                    f"(its fields: {known})",
                    f"reference {s.reference!r}",
                )


def _without_sources_of_profiles(paths: list[Path]) -> tuple[list[Path], list[str]]:
    """Drop each session that is the source of a profile also given (same SHA-256): one
    demonstration counted twice would enter every test twice."""
    sources: dict[str, Path] = {}
    for p in paths:
        if p.is_file() and sniff_format(p) == PROFILE_FORMAT:
            # the validated reader: a damaged attribute is one error line naming it
            with open_hdf5(p) as f:
                sha = attr_str(f, "source_sha256", path=p)
            if sha:
                sources[sha] = p
    if not sources:
        return paths, []
    kept, warnings = [], []
    for p in paths:
        if p.is_file() and sniff_format(p) == SESSION_FORMAT:
            profile = sources.get(file_sha256(p))
            if profile is not None:
                warnings.append(f"{p}: is the source of {profile}, which is scored instead")
                continue
        kept.append(p)
    return kept, warnings


def score_files(
    paths: Sequence[str | Path],
    references: str | Path | ReferenceSet | None = None,
    orientation: OrientationMode = "symmetric",
    by: Sequence[str] | None = None,
) -> ScoreReport:
    """Score profiles and sessions, one participant per file, and summarize them.

    Parameters
    ----------
    paths : profile or session files.
    references : a reference-set TOML file (or a set) for every file; default: each file's
        own stored references.
    orientation : ``"symmetric"`` (default) or ``"paper"``.
    by : condition fields to group the summary and the tests by. Default: those of
        :data:`DEFAULT_BY` that every scored trial's reference has. Given explicitly, every
        field must be a condition field of every scored trial's reference.

    Returns
    -------
    ScoreReport, with warnings for references that cannot be demonstrated with a file's
    parameters (axes outside ``[sigma_min, sigma_max]``), trials pressed during warm-up,
    several files of one participant, and whatever ``compute`` warned about.

    Raises
    ------
    InputError
        one line naming the file and the item: no trials, a missing reference, a bad
        reference set, an unknown ``--by`` field, an unreadable file.
    """
    if orientation not in ("symmetric", "paper"):
        raise ValueError(f"orientation must be 'symmetric' or 'paper', got {orientation!r}")
    if not paths:
        raise ValueError("no input files")
    given: ReferenceSet | None = None
    given_path: Path | None = None
    if isinstance(references, ReferenceSet):
        given = references
    elif references is not None:
        given_path = Path(references)
        given = load_reference_set(given_path)

    trials: list[TrialScore] = []
    inputs: list[ScoredInput] = []
    paths, warnings = _without_sources_of_profiles([Path(p) for p in paths])
    for p in paths:
        loaded = load_input(p)
        warnings.extend(loaded.warnings)
        if given is not None:
            refs, refs_from = given, given_path
        else:
            refs = stored_references(loaded.profile, loaded.path)
            refs_from = loaded.path
            if refs is None:
                raise InputError(
                    loaded.path,
                    "has no stored reference set; give --references",
                    "group /references",
                )
        scores, w = score_profile(
            loaded.profile, refs, loaded.participant, orientation, loaded.path, refs_from
        )
        warnings.extend(w)
        warnings.extend(_demonstrable_warnings(loaded, refs, scores, refs_from))
        if by is not None:
            _check_by(by, scores, refs_from)
        trials.extend(scores)
        inputs.append(
            ScoredInput(
                loaded.path,
                loaded.kind,
                loaded.participant,
                loaded.participant_from,
                refs_from,
                len(scores),
            )
        )
    warnings.extend(_shared_participants(inputs))

    if by is None:
        factors = tuple(f for f in DEFAULT_BY if all(f in s.conditions for s in trials))
    else:
        factors = tuple(dict.fromkeys(by))
    obs = observations(trials, [i.path for i in inputs])
    return ScoreReport(
        trials=tuple(trials),
        summary=tuple(summarize(obs, factors, METRIC_NAMES)),
        tests=tuple(compare(obs, factors, METRIC_NAMES)),
        inputs=tuple(inputs),
        by=factors,
        orientation=orientation,
        warnings=tuple(dict.fromkeys(warnings)),
    )


def _demonstrable_warnings(
    loaded: LoadedInput,
    refs: ReferenceSet,
    scores: Sequence[TrialScore],
    refs_from: Path | None,
) -> list[str]:
    """check_demonstrable for the references the file's trials used, with its parameters."""
    params = Params.from_dict(
        loaded.profile.info.params, origin=f"{loaded.path} (stored)", path=loaded.path
    )
    used = {s.reference for s in scores}
    subset = ReferenceSet(tuple(r for r in refs if r.id in used), refs.name)
    where = str(refs_from) if refs_from is not None else "references"
    return [
        f"{where}: {w} with the parameters of {loaded.path}"
        for w in check_demonstrable(subset, params.method)
    ]


def _shared_participants(inputs: Sequence[ScoredInput]) -> list[str]:
    files: dict[str, list[Path]] = {}
    for i in inputs:
        files.setdefault(i.participant, []).append(i.path)
    return [
        f"participant {name!r} is in {len(ps)} files ({', '.join(map(str, ps))}); "
        "their trials are scored and paired as one participant's"
        for name, ps in files.items()
        if len(ps) > 1
    ]


def observations(
    trials: Sequence[TrialScore], files: Sequence[Path] | None = None
) -> list[Observation]:
    """The trials as :class:`~wiggle.study.statistics.Observation` s: unit = participant, order =
    (position of the file in ``files``, trial number)."""
    index = {p: k for k, p in enumerate(files or ())}
    return [
        Observation(
            unit=s.participant,
            conditions=s.conditions,
            values={m: s.metric(m) for m in METRIC_NAMES},
            order=(index.get(s.file, 0), s.trial),
        )
        for s in trials
    ]


# --- serialisation -------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """JSON-ready: NaN -> None (JSON has no NaN), numpy scalars -> Python."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def trial_row(s: TrialScore) -> dict[str, Any]:
    """A trial as a flat record: identity, condition fields, times, metrics, axes.

    A condition field named like one of the fixed columns is renamed ``condition_<name>``.
    """
    head: dict[str, Any] = {
        "file": str(s.file),
        "participant": s.participant,
        "trial": s.trial,
        "reference": s.reference,
    }
    tail: dict[str, Any] = {
        "t_start_s": s.t_start_s,
        "t_end_s": s.t_end_s,
        **{m: s.metric(m) for m in METRIC_NAMES},
        "ref_a1_m": s.reference_axes_m[0],
        "ref_a2_m": s.reference_axes_m[1],
        "ref_a3_m": s.reference_axes_m[2],
        "com_a1_m": s.commanded_axes_m[0],
        "com_a2_m": s.commanded_axes_m[1],
        "com_a3_m": s.commanded_axes_m[2],
        "valid": s.valid,
    }
    fixed = head.keys() | tail.keys()
    conditions = {(f"condition_{k}" if k in fixed else k): v for k, v in s.conditions.items()}
    return {**head, **conditions, **tail}


def summary_row(g: GroupSummary) -> dict[str, Any]:
    """A summary row: factor, level, metric, n, q1, median, q3."""
    return {
        "factor": g.factor,
        "level": g.level,
        "metric": g.metric,
        "n": g.n,
        "q1": g.q1,
        "median": g.median,
        "q3": g.q3,
    }


def result_row(r: TestResult) -> dict[str, Any]:
    """A test row: factor, levels, metric, test, n per level, statistic, p, unpaired."""
    return {
        "factor": r.factor,
        "level_a": r.level_a,
        "level_b": r.level_b,
        "metric": r.metric,
        "test": r.test,
        "n_a": r.n_a,
        "n_b": r.n_b,
        "statistic": r.statistic,
        "p_value": r.p_value,
        "unpaired": r.unpaired,
    }


def report_json(report: ScoreReport, summary_only: bool = False) -> str:
    """The report as JSON text.

    ``{"orientation", "by", "trials", "summary", "tests"}``; metric units are in the
    names (``_s``, ``_m``, ``_pct``, ``_deg``); NaN is written as ``null``. With
    ``summary_only`` the ``trials`` list is left out.
    """
    data: dict[str, Any] = {"orientation": report.orientation, "by": list(report.by)}
    if not summary_only:
        data["trials"] = [_plain_row(trial_row(s)) for s in report.trials]
    data["summary"] = [_plain_row(summary_row(g)) for g in report.summary]
    data["tests"] = [_plain_row(result_row(r)) for r in report.tests]
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def _plain_row(row: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _plain(v) for k, v in row.items()}


def report_csv(report: ScoreReport, summary_only: bool = False) -> str:
    """The report as CSV text.

    Default: one row per trial (:func:`trial_row`; the condition columns are the union of
    all trials' fields, blank where a reference lacks one). With ``summary_only``: one row
    per summary entry (:func:`summary_row`) with the factor's test for that metric joined
    on (``test, n_a, n_b, statistic, p_value, unpaired``; blank where there is no test, and
    repeated on both levels' rows). Floats are written with ``repr`` (round-trip exact).
    """
    buf = io.StringIO()
    if not summary_only:
        rows = [trial_row(s) for s in report.trials]
        header = list(dict.fromkeys(k for r in rows for k in r))
    else:
        tests = {(r.factor, r.metric): r for r in report.tests}
        test_cols = ("test", "n_a", "n_b", "statistic", "p_value", "unpaired")
        rows = []
        for g in report.summary:
            row = summary_row(g)
            t = tests.get((g.factor, g.metric))
            tr = result_row(t) if t is not None else {}
            row.update({c: tr.get(c, "") for c in test_cols})
            rows.append(row)
        header = ["factor", "level", "metric", "n", "q1", "median", "q3", *test_cols]
    writer = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _csv_value(r.get(k, "")) for k in header})
    return buf.getvalue()


def _csv_value(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    return value
