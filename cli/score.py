"""``wiggle score``: trials vs their reference ellipsoids, summarized in the layout of Table I.

Output: on the terminal (``--format table``) the per-trial table, then the summary with the
tests (``--summary-only`` leaves out the trials). ``csv``: one row per trial; with
``--summary-only`` one row per (factor, level, metric) with that factor's test joined on.
``json``: ``{"orientation", "by", "trials", "summary", "tests"}`` (no ``trials`` with
``--summary-only``). csv/json go to standard output, or atomically to ``-o FILE``, whose
suffix gives the format when ``--format`` is not given. Warnings go to standard error, so
standard output stays machine-readable.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import typer
from rich.text import Text

from wiggle.files.output import atomic_output, check_output
from wiggle.study.scoring import (
    DEFAULT_BY,
    METRICS,
    ScoreReport,
    report_csv,
    report_json,
    score_files,
)
from wiggle.study.statistics import ALL, GroupSummary, TestResult
from wiggle_cli.console import out, warn
from wiggle_cli.tables import Table

FORMATS = ("table", "csv", "json")
ORIENTATION_MODES = ("symmetric", "paper")

#: How each metric's values are printed in the tables (the files keep full precision).
_VALUE_FORMAT = {
    "trial_time_s": "{:.2f}",
    "size_error_m": "{:.4f}",
    "size_accuracy_pct": "{:.2f}",
    "orientation_error_deg": "{:.2f}",
    "orientation_accuracy_pct": "{:.2f}",
}
#: Significance level marked with ``*``, as in Table I.
ALPHA = 0.05


def score(
    files: list[Path] = typer.Argument(
        ..., help="Profile or session .h5 files, one participant each.", show_default=False
    ),
    references: Path | None = typer.Option(
        None,
        "--references",
        help="Reference-set TOML or preset name for every file (default: each file's stored references).",
    ),
    orientation: str = typer.Option(
        "symmetric",
        "--orientation",
        help="Orientation error: symmetric (smallest rotation modulo the reference's "
        "symmetry) or paper (eqs. 12-13 as printed).",
    ),
    by: str | None = typer.Option(
        None,
        "--by",
        help=f"Comma-separated condition fields to summarize and test by "
        f"(default: those of {','.join(DEFAULT_BY)} that the references have).",
        show_default=False,
    ),
    fmt: str | None = typer.Option(
        None,
        "--format",
        help="table, csv or json (default: table; with -o, from its suffix).",
        show_default=False,
    ),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Write csv/json here (default: standard output)."
    ),
    summary_only: bool = typer.Option(
        False,
        "--summary-only",
        help="Leave out the per-trial rows: table and json show the summary and tests; "
        "csv has one row per factor level and metric, with its test.",
    ),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing output file."),
) -> None:
    """Score trials against their reference ellipsoids (paper III-C) and test conditions (Table I)."""
    if orientation not in ORIENTATION_MODES:
        raise typer.BadParameter(
            f"expected symmetric or paper, got {orientation!r}", param_hint="--orientation"
        )
    fmt = _resolve_format(fmt, output)
    fields = None if by is None else tuple(f.strip() for f in by.split(",") if f.strip())
    if fields is not None and len(set(fields)) != len(fields):
        raise typer.BadParameter(f"a field is named twice: {by!r}", param_hint="--by")
    if output is not None:
        # Before the work, not after it; a --references FILE is an input too (a preset is not).
        given = [Path(references)] if references and Path(references).is_file() else []
        check_output(output, force, inputs=[*files, *given])
    report = score_files(files, references, orientation, fields)  # type: ignore[arg-type]
    for w in report.warnings:
        warn(w)
    if fmt == "table":
        print_report(report, show_trials=not summary_only)
        return
    text = report_csv(report, summary_only) if fmt == "csv" else report_json(report, summary_only)
    if output is None:
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    with atomic_output(output, force) as tmp:
        tmp.write_bytes(text.encode("utf-8"))
    out.print(
        Text(
            f"wrote {output}: {len(report.trials)} trials of {len(report.inputs)} file{'' if len(report.inputs) == 1 else 's'}"
        ),
        soft_wrap=True,
    )


def _resolve_format(fmt: str | None, output: Path | None) -> str:
    if fmt is not None and fmt not in FORMATS:
        raise typer.BadParameter(f"expected table, csv or json, got {fmt!r}", param_hint="--format")
    if output is None:
        return fmt or "table"
    if fmt is None:
        suffix = output.suffix.lower().lstrip(".")
        if suffix in ("csv", "json"):
            return suffix
        raise typer.BadParameter(
            f"cannot tell the format from {output.name!r}; give --format csv or json",
            param_hint="--format",
        )
    if fmt == "table":
        raise typer.BadParameter("-o writes csv or json, not table", param_hint="--format")
    return fmt


# --- rendering -----------------------------------------------------------------------------


def _level_label(factor: str, level: Any) -> str:
    if factor == ALL:
        return "all"
    if factor == "dof" and isinstance(level, int | float) and not isinstance(level, bool):
        return f"{level:g} DoF"
    return f"{factor}={level}" if isinstance(level, int | float) else str(level)


def _value(metric: str, v: float) -> str:
    return "–" if not math.isfinite(v) else _VALUE_FORMAT.get(metric, "{:.4g}").format(v)


def _p_text(p: float) -> str:
    if not math.isfinite(p):
        return "p = –"
    star = "*" if p <= ALPHA else ""
    return f"p < 0.001{star}" if p < 0.001 else f"p = {p:.3f}{star}"


def _test_cells(r: TestResult) -> tuple[str, str, str]:
    """(statistic, p, n) lines of a test cell, as Table I's right-hand side."""
    letter = "W" if r.test == "wilcoxon" else "U"
    stat = "–" if not math.isfinite(r.statistic) else f"{r.statistic:g}"
    if r.test == "wilcoxon":
        n = f"n = {r.n_a} pairs" + (f" ({r.unpaired} unpaired)" if r.unpaired else "")
    else:
        n = f"n = {r.n_a} + {r.n_b}"
    return f"{letter} = {stat}", _p_text(r.p_value), n


def print_report(report: ScoreReport, show_trials: bool = True) -> None:
    """The per-trial table (unless ``show_trials`` is False), then the Table I layout."""
    participants = len({s.participant for s in report.trials})
    out.print(
        Text(
            f"{len(report.trials)} trials of {participants} participant"
            f"{'s' if participants != 1 else ''} from {len(report.inputs)} file"
            f"{'s' if len(report.inputs) != 1 else ''}; orientation error: {report.orientation}"
        ),
        soft_wrap=True,
    )
    if show_trials:
        out.print(trial_table(report))
    out.print(summary_table(report))


def trial_table(report: ScoreReport) -> Table:
    """One row per trial: who, which reference, its factor levels, the five metrics."""
    table = Table(title="trials", title_justify="left")
    for col in ("participant", "trial", "reference", *report.by):
        table.add_column(col)
    for m in METRICS:
        table.add_column(f"{m.label} [{m.unit}]", justify="right")
    warm_up = any(not s.valid for s in report.trials)
    if warm_up:
        table.add_column("note")
    for s in report.trials:
        cells = [s.participant, str(s.trial), s.reference]
        cells += [str(s.conditions.get(f, "")) for f in report.by]
        cells += [_value(m.name, s.metric(m.name)) for m in METRICS]
        if warm_up:
            cells.append("" if s.valid else "pressed in warm-up")
        table.add_row(*(Text(c) for c in cells))
    return table


def summary_table(report: ScoreReport) -> Table:
    """Table I: per metric the median, Q1 and Q3 of each level, and each factor's test."""
    groups: dict[tuple[str, Any], dict[str, GroupSummary]] = {}
    for g in report.summary:
        groups.setdefault((g.factor, g.level), {})[g.metric] = g
    tests = {(r.factor, r.metric): r for r in report.tests}
    tested = list(dict.fromkeys(r.factor for r in report.tests))

    table = Table(
        title="descriptive statistics (left) and tests (right)",
        title_justify="left",
        caption="Q1, Q2 (median), Q3 of each group; W: Wilcoxon signed-rank (paired), "
        f"U: Mann-Whitney U; two-sided; * p <= {ALPHA}",
        caption_justify="left",
    )
    table.add_column("metric")
    table.add_column("")
    for (factor, level), metrics in groups.items():
        n = next(iter(metrics.values())).n
        table.add_column(f"{_level_label(factor, level)} ({n})", justify="right")
    for factor in tested:
        a, b = next((r.level_a, r.level_b) for r in report.tests if r.factor == factor)
        table.add_column(f"{_level_label(factor, a)} = {_level_label(factor, b)}")
    for m in METRICS:
        label = f"{m.label} [{m.unit}]"
        cells = {"Q2": [], "Q1": [], "Q3": []}
        for metrics in groups.values():
            g = metrics[m.name]
            cells["Q2"].append(_value(m.name, g.median))
            cells["Q1"].append(_value(m.name, g.q1))
            cells["Q3"].append(_value(m.name, g.q3))
        for factor in tested:
            stat, p, n = _test_cells(tests[(factor, m.name)])
            cells["Q2"].append(stat)
            cells["Q1"].append(p)
            cells["Q3"].append(n)
        for k, (q, values) in enumerate(cells.items()):
            table.add_row(
                Text(label if k == 0 else ""),
                q,
                *(Text(v) for v in values),
                end_section=k == 2,
            )
    return table


def condition_table(report: ScoreReport) -> Table:
    """A narrow per-condition summary: median [Q1 – Q3] of each metric per level, and p."""
    table = Table(title="per condition: median [Q1 – Q3]", title_justify="left")
    table.add_column("condition")
    table.add_column("n", justify="right")
    for m in METRICS:
        table.add_column(f"{m.label} [{m.unit}]", justify="right")
    rows: dict[tuple[str, Any], dict[str, GroupSummary]] = {}
    for g in report.summary:
        rows.setdefault((g.factor, g.level), {})[g.metric] = g
    for (factor, level), metrics in rows.items():
        n = next(iter(metrics.values())).n
        cells = [
            f"{_value(m.name, metrics[m.name].median)} [{_value(m.name, metrics[m.name].q1)} – "
            f"{_value(m.name, metrics[m.name].q3)}]"
            if m.name in metrics
            else "–"
            for m in METRICS
        ]
        table.add_row(_level_label(factor, level), str(n), *cells)
    for factor in dict.fromkeys(r.factor for r in report.tests):
        tests = {r.metric: r for r in report.tests if r.factor == factor}
        a, b = next(iter(tests.values())).level_a, next(iter(tests.values())).level_b
        cells = [_p_text(tests[m.name].p_value) if m.name in tests else "–" for m in METRICS]
        table.add_row(
            f"{_level_label(factor, a)} = {_level_label(factor, b)}", "", *cells, style="dim"
        )
    return table
