"""Descriptive and inferential statistics of scored trials: the layout of the paper's Table I.

Pure functions on plain data. An :class:`Observation` is one trial: the unit it belongs to
(the participant, who is the pairing unit), its condition fields (the reference's ``dof``,
``plane``, ``size``, ``angle_deg``, ``shape``, ``repetition``, ...), its metric values and an
order (presentation order, used to break ties when pairing).

- :func:`summarize`: for every level of every factor, n and the quartiles of every metric
  (``numpy.percentile``, linear interpolation: Q1 = 25th, median = 50th, Q3 = 75th
  percentile). Table I lists the accuracy rows with Q1 > Q3 (apparently the quartiles of
  the error, converted); here every metric's Q1 is its plain 25th percentile.
- :func:`compare`: for every factor with exactly two levels, a two-sided test per metric.
  The Wilcoxon signed-rank test (``scipy.stats.wilcoxon``) when the trials pair up, else
  the Mann-Whitney U test (``scipy.stats.mannwhitneyu``). See :func:`pair_observations` for
  the pairing; it is the same for every metric of a factor.

Only the ``scipy.stats`` defaults are used (Wilcoxon: ``zero_method="wilcox"``, zero
differences dropped, exact or normal-approximation p chosen by scipy; Mann-Whitney:
``method="auto"``), so anyone can reproduce a result by calling scipy on the same numbers.
"""

from __future__ import annotations

import math
import warnings
from collections import Counter, defaultdict
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

#: Use the Wilcoxon test only when at least this share of the smaller level's trials pair
#: up; otherwise the design is not a within-participant one for that factor (e.g. a factor
#: that varies between participants), and pairing would silently discard most trials.
PAIRED_MIN_SHARE = 0.5

#: The ``factor`` and ``level`` of the summary rows over all observations.
ALL = "all"

TestName = Literal["wilcoxon", "mannwhitneyu"]


class _Missing:
    """The value of a condition field an observation does not have (equal only to itself)."""

    def __repr__(self) -> str:
        return "<missing>"


MISSING: Any = _Missing()


@dataclass(frozen=True)
class Observation:
    """One trial as the statistics see it.

    Attributes
    ----------
    unit : the pairing unit (the participant); paired trials share it.
    conditions : condition fields (string, number or boolean values).
    values : metric name -> value (in the metric's unit).
    order : sort key of the trial's presentation (e.g. ``(file index, trial)``), used to
        pair trials in a fixed order.
    """

    unit: str
    conditions: Mapping[str, Any] = field(hash=False)
    values: Mapping[str, float] = field(hash=False)
    order: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Quartiles:
    """n and quartiles of a sample (NaN quartiles when n = 0)."""

    n: int
    q1: float
    median: float
    q3: float


@dataclass(frozen=True)
class GroupSummary:
    """Descriptive statistics of one metric at one level of one factor.

    Attributes
    ----------
    factor : the condition field (``"all"`` for the row over every trial).
    level : its value (``"all"`` for the row over every trial).
    metric : the metric's name.
    n : number of trials.
    q1, median, q3 : quartiles in the metric's unit.
    """

    factor: str
    level: Any
    metric: str
    n: int
    q1: float
    median: float
    q3: float


@dataclass(frozen=True)
class TestResult:
    """A two-sided test of equal medians between the two levels of a factor for one metric.

    Attributes
    ----------
    factor : the condition field.
    level_a, level_b : its two levels, in sorted order.
    metric : the metric's name.
    test : ``"wilcoxon"`` (signed-rank, paired) or ``"mannwhitneyu"`` (U, unpaired).
    n_a, n_b : trials used at each level (for ``wilcoxon`` both are the number of pairs,
        zero differences included).
    statistic : scipy's statistic: W = min(W+, W-) for Wilcoxon, U of level a for
        Mann-Whitney. NaN where scipy has no answer (see :func:`wilcoxon_test`).
    p_value : two-sided p, NaN when undefined.
    unpaired : trials left out because they had no partner (``wilcoxon`` only, else 0).
    """

    factor: str
    level_a: Any
    level_b: Any
    metric: str
    test: TestName
    n_a: int
    n_b: int
    statistic: float
    p_value: float
    unpaired: int = 0


def quartiles(values: Sequence[float] | np.ndarray) -> Quartiles:
    """n, Q1, median and Q3 of ``values`` (``numpy.percentile``, linear interpolation).

    Parameters
    ----------
    values : (n,) sample, any unit; must be finite.

    Returns
    -------
    Quartiles in the unit of ``values``; NaN for an empty sample.
    """
    x = np.asarray(values, dtype=float).reshape(-1)
    if x.size == 0:
        return Quartiles(0, math.nan, math.nan, math.nan)
    q1, q2, q3 = np.percentile(x, [25.0, 50.0, 75.0])
    return Quartiles(int(x.size), float(q1), float(q2), float(q3))


def level_sort_key(value: Any) -> tuple[int, Any]:
    """Sort key that orders numbers (and booleans) numerically before strings."""
    if isinstance(value, int | float):
        return (0, float(value))
    return (1, str(value))


def levels(observations: Sequence[Observation], factor: str) -> list[Any]:
    """The distinct values of ``factor`` among the observations that have it, sorted
    (numbers numerically, then strings)."""
    found: dict[tuple[bool, Any], Any] = {}
    for o in observations:
        v = o.conditions.get(factor, MISSING)
        if v is not MISSING:
            # Keyed with the kind too: ``True == 1`` in Python, but they are different levels.
            found.setdefault((isinstance(v, bool), v), v)
    return sorted(found.values(), key=level_sort_key)


def nested_fields(
    a: Sequence[Observation], b: Sequence[Observation], factor: str
) -> frozenset[str]:
    """Condition fields nested in ``factor``: no value of theirs occurs at both levels.

    Such a field only relabels or subdivides the factor's levels (the study's ``condition``
    = "1dof-horizontal" names the dof and the plane; ``shape`` = cigar exists only at 1 DoF,
    oval and circle only at 2 DoF), so requiring it to be equal would leave no pairs. The
    factor itself is included. A field an observation lacks counts as the value "missing".
    """
    names = {k for o in (*a, *b) for k in o.conditions}
    nested = {factor}
    for name in names - {factor}:
        va = {_hashable(o.conditions.get(name, MISSING)) for o in a}
        vb = {_hashable(o.conditions.get(name, MISSING)) for o in b}
        if not va & vb:
            nested.add(name)
    return frozenset(nested)


def _hashable(value: Any) -> Hashable:
    return value if isinstance(value, Hashable) else repr(value)


def pair_observations(
    a: Sequence[Observation], b: Sequence[Observation], factor: str
) -> list[tuple[int, int]]:
    """Pair trials of level a with trials of level b, one to one.

    Two trials pair when they have the same unit (participant) and equal values of every
    other condition field (``angle_deg``, ``shape``, ``repetition``, ...), except the fields
    nested in the factor (:func:`nested_fields`). When a key matches several trials of one
    level, they are paired in order and the surplus is left unpaired. The order puts the
    trials of the level's most common nested cell first, then presentation order: in the
    study, the 2-DoF ovals at angle 0 pair with the 1-DoF cigars at angle 0 and the 2-DoF
    circles (also at angle 0, with no 1-DoF counterpart) are the ones left over.

    Parameters
    ----------
    a, b : the observations at the two levels.
    factor : the condition field being compared.

    Returns
    -------
    (index in a, index in b) pairs, sorted by the index in a.
    """
    nested = nested_fields(a, b, factor)
    names = sorted({k for o in (*a, *b) for k in o.conditions} - nested)
    inner = sorted(nested - {factor})

    def key(o: Observation) -> tuple[Any, ...]:
        return (o.unit, *(_hashable(o.conditions.get(k, MISSING)) for k in names))

    def grouped(rows: Sequence[Observation]) -> dict[tuple[Any, ...], list[int]]:
        def cell(o: Observation) -> tuple[Any, ...]:
            return tuple(_hashable(o.conditions.get(k, MISSING)) for k in inner)

        freq = Counter(cell(o) for o in rows)
        order = sorted(range(len(rows)), key=lambda i: (-freq[cell(rows[i])], rows[i].order, i))
        groups: dict[tuple[Any, ...], list[int]] = defaultdict(list)
        for i in order:
            groups[key(rows[i])].append(i)
        return groups

    ga, gb = grouped(a), grouped(b)
    pairs = [pair for k, ia in ga.items() for pair in zip(ia, gb.get(k, ()), strict=False)]
    return sorted(pairs)


def wilcoxon_test(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Two-sided Wilcoxon signed-rank test of paired samples, ``scipy.stats.wilcoxon(x, y)``.

    Returns
    -------
    (W, p) as scipy gives them (for all-zero differences scipy gives W = 0, p = 1); both
    NaN where scipy has no answer (no pairs, or a single pair with zero difference).
    """
    import scipy.stats

    if len(x) == 0:
        return math.nan, math.nan
    with warnings.catch_warnings():
        # scipy warns about all-zero differences (and still answers W = 0, p = 1).
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            res = scipy.stats.wilcoxon(x, y, alternative="two-sided")
        except ValueError:  # too few non-zero differences for scipy
            return math.nan, math.nan
    return float(res.statistic), float(res.pvalue)


def mann_whitney_test(x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """Two-sided Mann-Whitney U test, ``scipy.stats.mannwhitneyu(x, y)``.

    Returns
    -------
    (U of x, p), both NaN when a sample is empty.
    """
    import scipy.stats

    if len(x) == 0 or len(y) == 0:
        return math.nan, math.nan
    res = scipy.stats.mannwhitneyu(x, y, alternative="two-sided")
    return float(res.statistic), float(res.pvalue)


def summarize(
    observations: Sequence[Observation], factors: Sequence[str], metrics: Sequence[str]
) -> list[GroupSummary]:
    """n and quartiles of every metric, over all observations and per level of each factor.

    Parameters
    ----------
    observations : the trials.
    factors : condition fields to group by, in output order.
    metrics : metric names (keys of ``Observation.values``), in output order.

    Returns
    -------
    The rows over all observations (factor and level ``"all"``) first, then for each factor
    each level (sorted) and each metric. Observations without a factor's field are left out
    of that factor's rows.
    """
    rows = [_describe(ALL, ALL, m, observations) for m in metrics]
    for factor in factors:
        for level in levels(observations, factor):
            group = [o for o in observations if _at(o, factor, level)]
            rows.extend(_describe(factor, level, m, group) for m in metrics)
    return rows


def _at(o: Observation, factor: str, level: Any) -> bool:
    v = o.conditions.get(factor, MISSING)
    # ``True == 1`` in Python: compare the kind too, so a boolean level is not a number's.
    return v is not MISSING and v == level and isinstance(v, bool) == isinstance(level, bool)


def _describe(factor: str, level: Any, metric: str, group: Sequence[Observation]) -> GroupSummary:
    q = quartiles([o.values[metric] for o in group])
    return GroupSummary(factor, level, metric, q.n, q.q1, q.median, q.q3)


def compare_levels(
    observations: Sequence[Observation], factor: str, metrics: Sequence[str]
) -> list[TestResult]:
    """The test of each metric between the two levels of ``factor``.

    Wilcoxon signed-rank on the pairs of :func:`pair_observations` when they cover at least
    :data:`PAIRED_MIN_SHARE` of the smaller level's trials; otherwise Mann-Whitney U on all
    trials of both levels.

    Returns
    -------
    One result per metric, or an empty list when ``factor`` does not have exactly two levels.
    """
    lv = levels(observations, factor)
    if len(lv) != 2:
        return []
    a = [o for o in observations if _at(o, factor, lv[0])]
    b = [o for o in observations if _at(o, factor, lv[1])]
    pairs = pair_observations(a, b, factor)
    paired = bool(pairs) and len(pairs) >= PAIRED_MIN_SHARE * min(len(a), len(b))
    results = []
    for m in metrics:
        if paired:
            x = [a[i].values[m] for i, _ in pairs]
            y = [b[j].values[m] for _, j in pairs]
            stat, p = wilcoxon_test(x, y)
            unpaired = len(a) + len(b) - 2 * len(pairs)
            results.append(
                TestResult(
                    factor, lv[0], lv[1], m, "wilcoxon", len(pairs), len(pairs), stat, p, unpaired
                )
            )
        else:
            x = [o.values[m] for o in a]
            y = [o.values[m] for o in b]
            stat, p = mann_whitney_test(x, y)
            results.append(
                TestResult(factor, lv[0], lv[1], m, "mannwhitneyu", len(a), len(b), stat, p)
            )
    return results


def compare(
    observations: Sequence[Observation], factors: Sequence[str], metrics: Sequence[str]
) -> list[TestResult]:
    """:func:`compare_levels` for every factor (factors without two levels give nothing)."""
    return [r for f in factors for r in compare_levels(observations, f, metrics)]
