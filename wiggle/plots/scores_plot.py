"""Box plots of scored trials per condition: the layout of the paper's Fig. 4 a/b.

One panel per metric (default: size accuracy, eq. 11, and orientation error, eqs. 12-13);
in each, one box per level of each factor (default: 1 vs 2 DoF, then horizontal vs vertical
plane), with every trial as a dot, and above each two-level factor a bracket with the
significance of its test from the report (Wilcoxon signed-rank where trials pair up, else
Mann-Whitney U; :mod:`wiggle.study.statistics`): ``*`` p <= 0.05, ``**`` p <= 0.01, ``***``
p <= 0.001, ``n.s.`` otherwise, as in Fig. 4.

Input: a scores JSON written by ``wiggle score --format json`` (its ``trials`` and
``tests``), or profiles and sessions scored on the fly with :func:`wiggle.study.scoring.score_files`.
Boxes: median line, box from Q1 to Q3 (``numpy.percentile``, linear, the same quartiles as
the report), whiskers to the furthest trial within 1.5 IQR.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np

from wiggle.errors import InputError
from wiggle.files.h5format import sniff_format
from wiggle.files.profile import FORMAT as PROFILE_FORMAT
from wiggle.files.session import FORMAT as SESSION_FORMAT
from wiggle.files.session import SessionReader, trials_from_events
from wiggle.plots.backend import (
    FigureSize,
    PlotResult,
    check_plot_output,
    new_figure,
    require_matplotlib,
    save_figure,
)
from wiggle.plots.style import FONT_SIZE
from wiggle.study.references import ReferenceSet
from wiggle.study.scoring import METRIC_NAMES, METRICS, ScoreReport, report_json, score_files
from wiggle.study.statistics import level_sort_key

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: Fig. 4 (a) and (b).
DEFAULT_METRICS = ("size_accuracy_pct", "orientation_error_deg")
#: Fig. 4 compares the commanded DoF and the plane.
DEFAULT_FACTORS = ("dof", "plane")

#: Box colours per factor, one per level (cycled).
_FACTOR_COLOURS = (
    ("#9ecae1", "#3182bd"),
    ("#fdae6b", "#e6550d"),
    ("#a1d99b", "#31a354"),
    ("#bcbddc", "#756bb1"),
)
_STARS = ((0.001, "***"), (0.01, "**"), (0.05, "*"))
_TEST_NAMES = {"wilcoxon": "Wilcoxon signed-rank (paired)", "mannwhitneyu": "Mann-Whitney U"}


def significance(p: float | None) -> str | None:
    """``***`` for p <= 0.001, ``**`` <= 0.01, ``*`` <= 0.05, ``n.s.`` above; None for no p."""
    if p is None or not math.isfinite(p):
        return None
    for limit, stars in _STARS:
        if p <= limit:
            return stars
    return "n.s."


@dataclass(frozen=True)
class ScoreData:
    """Scored trials and tests, in the JSON form of :func:`wiggle.study.scoring.report_json`.

    Attributes
    ----------
    trials : one flat row per trial (identity, condition fields, metrics; null = NaN).
    tests : one row per factor and metric (factor, level_a, level_b, metric, test, p_value, ...).
    source : where the scores came from (for titles and messages).
    path : the scores JSON, or None when scored on the fly.
    warnings : from scoring, one line each.
    """

    trials: tuple[Mapping[str, Any], ...]
    tests: tuple[Mapping[str, Any], ...]
    source: str
    path: Path | None = None
    warnings: tuple[str, ...] = ()

    def value(self, row: Mapping[str, Any], field: str) -> Any:
        """A trial's condition field (``report_json`` renames one that collides with a fixed
        column to ``condition_<name>``); None when the trial lacks it."""
        key = f"condition_{field}"
        return row[key] if key in row else row.get(field)

    def fields(self) -> list[str]:
        """The condition fields of the trials (everything but identity, times and metrics)."""
        fixed = {"file", "participant", "trial", "reference", "t_start_s", "t_end_s", "valid"}
        fixed |= set(METRIC_NAMES) | {f"{w}_a{i}_m" for w in ("ref", "com") for i in (1, 2, 3)}
        names = dict.fromkeys(k for r in self.trials for k in r if k not in fixed)
        return [n.removeprefix("condition_") for n in names]


def report_data(report: ScoreReport, source: str = "") -> ScoreData:
    """A :class:`~wiggle.study.scoring.ScoreReport` as :class:`ScoreData` (through its JSON form,
    so that a report and its saved JSON plot the same)."""
    data = json.loads(report_json(report))
    return ScoreData(
        tuple(data["trials"]), tuple(data["tests"]), source, None, tuple(report.warnings)
    )


def read_scores_json(path: str | Path) -> ScoreData:
    """Read a scores JSON written by ``wiggle score --format json``.

    Raises
    ------
    InputError
        for a file that is not such a JSON, or one without per-trial rows (``--summary-only``).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file" if not path.exists() else "is not a file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(path, "not a text file; expected a scores JSON") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg})", f"line {exc.lineno}") from None
    if not isinstance(data, dict) or ("summary" not in data and "trials" not in data):
        raise InputError(
            path, "not a scores JSON (expected the output of wiggle score --format json)"
        )
    if "trials" not in data:
        raise InputError(
            path,
            "has no per-trial rows (written with --summary-only?); box plots need the trials",
            "key trials",
        )
    trials, tests = data["trials"], data.get("tests", [])
    if not isinstance(trials, list) or not all(isinstance(r, dict) for r in trials):
        raise InputError(path, "must be a list of objects", "key trials")
    if not isinstance(tests, list) or not all(isinstance(r, dict) for r in tests):
        raise InputError(path, "must be a list of objects", "key tests")
    for k, row in enumerate(trials):
        for m in METRIC_NAMES:
            v = row.get(m)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
                raise InputError(path, f"{m} must be a number or null, got {v!r}", f"trials[{k}]")
    return ScoreData(tuple(trials), tuple(tests), path.name, path)


def _is_scores_json(path: Path) -> bool:
    if path.suffix.lower() == ".json":
        return True
    try:
        with open(path, "rb") as f:
            head = f.read(64).lstrip()
    except OSError:
        return False
    return head.startswith(b"{")


def parse_metrics(spec: str) -> tuple[str, ...]:
    """Parse ``--metrics``: comma-separated metric names, or ``all``.

    Raises
    ------
    ValueError
        for an empty list or an unknown name.
    """
    if spec.strip() == "all":
        return METRIC_NAMES
    names = tuple(dict.fromkeys(m.strip() for m in spec.split(",") if m.strip()))
    if not names:
        raise ValueError("give at least one metric")
    for m in names:
        if m not in METRIC_NAMES:
            raise ValueError(f"unknown metric {m!r}; choose from {', '.join(METRIC_NAMES)} or all")
    return names


def check_score_inputs(
    inputs: Sequence[str | Path], references: str | Path | ReferenceSet | None = None
) -> bool:
    """Check the combination of inputs (before reading them).

    Returns
    -------
    True for one scores JSON, False for profiles and sessions.

    Raises
    ------
    ValueError
        for no inputs, a JSON among other inputs, or references given with a JSON.
    """
    paths = [Path(p) for p in inputs]
    if not paths:
        raise ValueError("no input files")
    jsons = [p for p in paths if p.is_file() and _is_scores_json(p)]
    if not jsons:
        return False
    if len(paths) > 1:
        raise ValueError(
            "give one scores JSON, or profile and session files, not a JSON among other files"
        )
    if references is not None:
        raise ValueError("--references applies to profiles and sessions, not to a scores JSON")
    return True


def load_scores(
    inputs: Sequence[str | Path], references: str | Path | ReferenceSet | None = None
) -> ScoreData:
    """Scores from one scores JSON, or from profiles and sessions scored on the fly.

    Parameters
    ----------
    inputs : one ``.json`` written by ``wiggle score --format json``, or profile/session files.
    references : reference set for scoring profiles/sessions (default: each file's own).

    Raises
    ------
    ValueError
        see :func:`check_score_inputs`.
    InputError
        for input that cannot be read or scored (no trials, missing references, ...).
    """
    if check_score_inputs(inputs, references):
        return read_scores_json(inputs[0])
    paths = [Path(p) for p in inputs]
    for p in paths:
        _check_has_trials(p)
    report = score_files(paths, references)
    names = ", ".join(p.name for p in paths[:3])
    if len(paths) > 3:
        names += f" and {len(paths) - 3} more"
    return report_data(report, names)


def _check_has_trials(path: Path) -> None:
    """Fail early, with the error that matters, for a profile or session without trials
    (scoring would first ask for references the trials would need)."""
    fmt = sniff_format(path)
    if fmt == PROFILE_FORMAT:
        with h5py.File(path, "r") as f:
            n = len(f["trials/trial"]) if "trials/trial" in f else 0
        where = "group /trials"
    elif fmt == SESSION_FORMAT:
        with SessionReader(path) as reader:
            n = len(trials_from_events(reader.events))
        where = "group /events"
    else:
        return  # not ours to judge: scoring names what it is
    if n == 0:
        raise InputError(
            path, "has no trials to score (no trial ended with a press of button 1)", where
        )


def _factors(data: ScoreData, factors: Sequence[str] | None) -> list[str]:
    present = [
        f
        for f in (factors or DEFAULT_FACTORS)
        if any(data.value(r, f) is not None for r in data.trials)
    ]
    fields = ", ".join(data.fields()) or "none"
    where = data.path
    if factors is not None:
        missing = [f for f in factors if f not in present]
        if missing:
            raise InputError(
                where,
                f"no trial has the condition field {missing[0]!r} (their fields: {fields})",
                "--by",
            )
    if not present:
        raise InputError(
            where,
            f"the trials have none of the condition fields {', '.join(DEFAULT_FACTORS)}; "
            f"choose some with --by (their fields: {fields})",
        )
    return present


def scores_figure(
    data: ScoreData,
    metrics: Sequence[str] = DEFAULT_METRICS,
    factors: Sequence[str] | None = None,
    size: FigureSize | None = None,
) -> tuple[Figure, str, tuple[str, ...]]:
    """Draw the box plots (see the module docstring).

    Parameters
    ----------
    data : the scores.
    metrics : metric names (:data:`wiggle.study.scoring.METRIC_NAMES`), one panel each.
    factors : condition fields, one group of boxes each (default: those of
        :data:`DEFAULT_FACTORS` that the trials have).
    size : figure size.

    Returns
    -------
    (figure, one-line description, warnings).

    Raises
    ------
    ValueError
        for an unknown metric.
    InputError
        for scores without trials, or factors the trials do not have.
    """
    unknown = [m for m in metrics if m not in METRIC_NAMES]
    if unknown or not metrics:
        raise ValueError(
            f"unknown metric {unknown[0]!r}; choose from {', '.join(METRIC_NAMES)}"
            if unknown
            else "no metrics"
        )
    if not data.trials:
        raise InputError(data.path, "has no trials to plot", "key trials" if data.path else None)
    require_matplotlib()
    chosen = _factors(data, factors)
    info = {m.name: m for m in METRICS}
    tests = {(t.get("factor"), t.get("metric")): t for t in data.tests}
    warnings: list[str] = []
    levels = {f: _levels(data, f) for f in chosen}
    untested = [
        f for f in chosen if len(levels[f]) == 2 and any((f, m) not in tests for m in metrics)
    ]
    if untested:
        warnings.append(
            f"{data.source}: no test for {', '.join(untested)} in the scores; "
            "no significance shown there (score with --by including it)"
        )

    size = size or FigureSize()
    fig = new_figure(size)
    # Fig. 4 has its panels side by side; beyond three metrics they wrap into rows.
    ncols = len(metrics) if len(metrics) <= 3 else 3
    nrows = math.ceil(len(metrics) / ncols)
    grid = fig.subplots(nrows, ncols, squeeze=False)
    axes = list(grid.flat)
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    n_boxes = sum(len(lv) for lv in levels.values())
    crowded = n_boxes * ncols > 12
    rng = np.random.default_rng(0)  # fixed jitter: regenerated figures are identical
    used_tests: set[str] = set()
    for panel, (ax, metric) in enumerate(zip(axes, metrics, strict=False)):
        pos = 0.0
        ticks, labels, spans = [], [], []
        top = -math.inf
        bottom = math.inf
        brackets = []
        for fi, factor in enumerate(chosen):
            lv = levels[factor]
            colours = _FACTOR_COLOURS[fi % len(_FACTOR_COLOURS)]
            start = pos
            positions = {}
            for li, level in enumerate(lv):
                values = np.array(
                    [
                        float(r[metric])
                        for r in data.trials
                        if _same(data.value(r, factor), level) and r.get(metric) is not None
                    ]
                )
                positions[li] = pos
                ticks.append(pos)
                sep = " (" if crowded else "\nn = "
                labels.append(
                    f"{_level_label(factor, level)}{sep}{len(values)}{')' if crowded else ''}"
                )
                if len(values):
                    box = ax.boxplot(
                        values,
                        positions=[pos],
                        widths=0.6,
                        patch_artist=True,
                        showfliers=False,
                        medianprops={"color": "black", "lw": 1.2},
                        whiskerprops={"lw": 0.8},
                        capprops={"lw": 0.8},
                    )
                    for patch in box["boxes"]:
                        patch.set_facecolor(colours[li % len(colours)])
                        patch.set_alpha(0.75)
                    jitter = rng.uniform(-0.16, 0.16, len(values))
                    ax.scatter(pos + jitter, values, s=7, color="0.15", alpha=0.55, lw=0, zorder=3)
                    top, bottom = max(top, values.max()), min(bottom, values.min())
                pos += 1.0
            spans.append((factor, start, pos - 1.0))
            test = tests.get((factor, metric))
            if len(lv) == 2 and test is not None:
                mark = significance(test.get("p_value"))
                if mark is not None:
                    brackets.append((positions[0], positions[1], mark))
                    used_tests.add(str(test.get("test")))
            pos += 0.6  # a gap between factors
        if not math.isfinite(top):
            top, bottom = 1.0, 0.0
        span = max(top - bottom, 1e-9)
        y = top + 0.07 * span
        for a, b, mark in brackets:
            h = 0.025 * span
            ax.plot([a, a, b, b], [y, y + h, y + h, y], color="black", lw=0.8)
            ax.text((a + b) / 2.0, y + h, mark, ha="center", va="bottom", fontsize=FONT_SIZE)
        ax.set_ylim(bottom - 0.06 * span, top + (0.22 if brackets else 0.08) * span)
        ax.set_xlim(-0.6, pos - 1.0)
        ax.set_xticks(ticks, labels, fontsize=FONT_SIZE - (1.5 if crowded else 1))
        if crowded:
            ax.tick_params(axis="x", labelrotation=35)
            for lab in ax.get_xticklabels():
                lab.set_horizontalalignment("right")
                lab.set_rotation_mode("anchor")
        for factor, a, b in spans:
            ax.annotate(
                factor,
                ((a + b) / 2.0, 0.0),
                xycoords=("data", "axes fraction"),
                xytext=(0, -52 if crowded else -26),
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=FONT_SIZE - 1,
                color="0.4",
            )
        mi = info[metric]
        ax.set_ylabel(f"{mi.label} [{mi.unit}]", fontsize=FONT_SIZE)
        ax.set_title(f"({chr(ord('a') + panel)}) {mi.label}", fontsize=FONT_SIZE + 0.5, loc="left")
        ax.tick_params(axis="y", labelsize=FONT_SIZE - 1)
        ax.grid(True, axis="y", lw=0.4, alpha=0.5)
    names = " / ".join(_TEST_NAMES.get(t, t) for t in sorted(used_tests)) or "no tests"
    fig.suptitle(
        f"scores of {len(data.trials)} trials ({data.source}) by {', '.join(chosen)}",
        fontsize=FONT_SIZE + 1,
    )
    fig.text(
        0.5,
        0.0,
        f"{names}, two-sided:  * p ≤ 0.05,  ** p ≤ 0.01,  *** p ≤ 0.001,  n.s. p > 0.05;  "
        "boxes Q1-Q3 with median, whiskers 1.5 IQR, dots: trials",
        ha="center",
        va="bottom",
        fontsize=FONT_SIZE - 1.5,
        color="0.3",
    )
    fig.get_layout_engine().set(rect=(0.0, 0.04, 1.0, 0.96))
    desc = f"{len(metrics)} metrics x {', '.join(chosen)} from {len(data.trials)} trials"
    return fig, desc, tuple(warnings)


def _levels(data: ScoreData, factor: str) -> list[Any]:
    """The distinct values of a factor among the trials, sorted as wiggle.study.statistics sorts
    them (numbers numerically, then strings)."""
    found: dict[tuple[bool, Any], Any] = {}
    for r in data.trials:
        v = data.value(r, factor)
        if v is not None:
            # Keyed with the kind too: ``True == 1`` in Python, but they are different levels.
            found.setdefault((isinstance(v, bool), v), v)
    return sorted(found.values(), key=level_sort_key)


def _same(value: Any, level: Any) -> bool:
    # ``True == 1`` in Python: a boolean level is not a number's (as wiggle.study.statistics).
    return value == level and isinstance(value, bool) == isinstance(level, bool)


def _level_label(factor: str, level: Any) -> str:
    if factor == "dof" and isinstance(level, int | float) and not isinstance(level, bool):
        return f"{level:g} DoF"
    if isinstance(level, float) and level.is_integer():
        return f"{level:g}"
    return str(level)


def plot_scores(
    inputs: Sequence[str | Path],
    output: str | Path,
    references: str | Path | ReferenceSet | None = None,
    metrics: Sequence[str] = DEFAULT_METRICS,
    factors: Sequence[str] | None = None,
    force: bool = False,
    size: FigureSize | None = None,
) -> PlotResult:
    """Draw the Fig. 4 box plots of scores and write them to ``output``.

    Parameters
    ----------
    inputs : one scores JSON, or profiles and sessions (see :func:`load_scores`).
    output : ``.png``, ``.svg`` or ``.pdf`` (by suffix).
    references : reference set for scoring profiles and sessions.
    metrics : metric names, one panel each (default Fig. 4 a/b).
    factors : condition fields to group by (default ``dof``, ``plane``).
    force : overwrite an existing output.
    size : figure size (default 8 x 5 in at 100 dpi).

    Returns
    -------
    PlotResult, with scoring's warnings and missing tests.

    Raises
    ------
    ValueError, InputError, OutputExistsError, PlotDependencyError
    """
    unknown = [m for m in metrics if m not in METRIC_NAMES]
    if unknown:
        raise ValueError(f"unknown metric {unknown[0]!r}; choose from {', '.join(METRIC_NAMES)}")
    check_plot_output(output, force)
    require_matplotlib()
    data = load_scores(inputs, references)
    fig, desc, warnings = scores_figure(data, metrics, factors, size)
    fmt = save_figure(fig, output, force)
    return PlotResult(Path(output), fmt, size or FigureSize(), desc, (*data.warnings, *warnings))
