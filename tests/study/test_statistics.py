"""Statistics of scored trials (wiggle.study.statistics): every number equals numpy or scipy called
directly on the same values, with the pairing built independently here."""

from __future__ import annotations

import itertools
import math
import warnings
from collections import Counter

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from wiggle.study.statistics import (
    ALL,
    PAIRED_MIN_SHARE,
    Observation,
    compare,
    compare_levels,
    levels,
    mann_whitney_test,
    nested_fields,
    pair_observations,
    quartiles,
    summarize,
    wilcoxon_test,
)

METRICS = ("x", "y")


def obs(unit, order=0, x=0.0, y=0.0, **conditions):
    return Observation(unit, conditions, {"x": x, "y": y}, (order,))


# --- descriptive ---------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 50])
def test_quartiles_equal_numpy_percentile(n):
    v = np.random.default_rng(n).normal(size=n)
    q = quartiles(v)
    assert q.n == n
    assert [q.q1, q.median, q.q3] == list(np.percentile(v, [25, 50, 75]))


def test_quartiles_of_nothing_are_nan():
    q = quartiles([])
    assert q.n == 0 and all(math.isnan(v) for v in (q.q1, q.median, q.q3))


def test_summarize_rows_per_level():
    rng = np.random.default_rng(0)
    data = [
        obs("p", k, x=float(rng.normal()), y=float(rng.normal()), size=s, dof=d)
        for k, (s, d) in enumerate(itertools.product(["small", "large"], [1, 2, 2]))
    ]
    data.append(obs("p", 99, x=5.0, y=5.0, dof=3))  # no size: only in "all" and dof rows
    rows = summarize(data, ["dof", "size"], METRICS)
    assert [(r.factor, r.level) for r in rows[::2]] == [
        (ALL, ALL),
        ("dof", 1),
        ("dof", 2),
        ("dof", 3),
        ("size", "large"),
        ("size", "small"),
    ]
    for r in rows:
        vals = [
            o.values[r.metric]
            for o in data
            if r.factor == ALL or o.conditions.get(r.factor, None) == r.level
        ]
        assert r.n == len(vals)
        assert [r.q1, r.median, r.q3] == list(np.percentile(vals, [25, 50, 75]))


def test_levels_sort_numbers_before_strings_and_keep_booleans_apart():
    data = [obs("p", f=v) for v in ("b", 2, "a", 1.5, True, 1)]
    found = levels(data, "f")
    # True == 1 in Python: the types tell the two levels apart (sorted stably, as met)
    assert [(type(v), v) for v in found] == [
        (bool, True),
        (int, 1),
        (float, 1.5),
        (int, 2),
        (str, "a"),
        (str, "b"),
    ]
    assert levels(data, "missing") == []


# --- tests against scipy -------------------------------------------------------------------


def test_wilcoxon_and_mann_whitney_equal_scipy():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=23), rng.normal(0.4, size=23)
    w = scipy.stats.wilcoxon(x, y, alternative="two-sided")
    assert wilcoxon_test(x, y) == (float(w.statistic), float(w.pvalue))
    u = scipy.stats.mannwhitneyu(x, y[:17], alternative="two-sided")
    assert mann_whitney_test(x, y[:17]) == (float(u.statistic), float(u.pvalue))


def test_undefined_tests_are_nan():
    assert all(math.isnan(v) for v in wilcoxon_test([1.0], [1.0]))
    assert wilcoxon_test([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]) == (0.0, 1.0)  # as scipy says
    assert all(math.isnan(v) for v in wilcoxon_test([], []))
    assert all(math.isnan(v) for v in mann_whitney_test([], [1.0]))


def within_design(seed=0, participants=3, reps=2):
    """A within-participant design: every participant does every size x angle x rep, in a
    shuffled order."""
    rng = np.random.default_rng(seed)
    cells = list(itertools.product(["large", "small"], [0, 45, 90], range(1, reps + 1)))
    data = []
    for p in range(participants):
        for k in rng.permutation(len(cells)):
            size, angle, rep = cells[k]
            bias = 0.3 if size == "large" else 0.0
            data.append(
                obs(
                    f"P{p}",
                    len(data),
                    x=float(rng.normal(bias)),
                    y=float(rng.exponential()),
                    size=size,
                    angle_deg=angle,
                    repetition=rep,
                )
            )
    return data


def test_paired_factor_uses_wilcoxon_on_the_pairs():
    data = within_design()
    results = compare_levels(data, "size", METRICS)
    # the pairing, built here by brute force
    large = [o for o in data if o.conditions["size"] == "large"]
    small = [o for o in data if o.conditions["size"] == "small"]
    pairs = [
        (a, b)
        for a in large
        for b in small
        if a.unit == b.unit
        and a.conditions["angle_deg"] == b.conditions["angle_deg"]
        and a.conditions["repetition"] == b.conditions["repetition"]
    ]
    assert len(pairs) == len(large) == 18
    for r in results:
        ref = scipy.stats.wilcoxon(
            [a.values[r.metric] for a, _ in pairs], [b.values[r.metric] for _, b in pairs]
        )
        assert (r.test, r.level_a, r.level_b, r.n_a, r.n_b, r.unpaired) == (
            "wilcoxon",
            "large",
            "small",
            18,
            18,
            0,
        )
        assert (r.statistic, r.p_value) == (float(ref.statistic), float(ref.pvalue))


def test_between_participant_factor_uses_mann_whitney():
    rng = np.random.default_rng(2)
    data = [
        obs(f"P{p}", k, x=float(rng.normal()), y=float(rng.normal()), group=g, angle_deg=a)
        for k, (p, g, a) in enumerate(
            [(p, "A" if p < 3 else "B", a) for p in range(5) for a in (0, 90)]
        )
    ]
    results = compare_levels(data, "group", METRICS)
    for r in results:
        xa = [o.values[r.metric] for o in data if o.conditions["group"] == "A"]
        xb = [o.values[r.metric] for o in data if o.conditions["group"] == "B"]
        ref = scipy.stats.mannwhitneyu(xa, xb, alternative="two-sided")
        assert (r.test, r.n_a, r.n_b) == ("mannwhitneyu", 6, 4)
        assert (r.statistic, r.p_value) == (float(ref.statistic), float(ref.pvalue))


def test_few_pairs_fall_back_to_mann_whitney():
    # 2 of 6 trials at level b pair up (< PAIRED_MIN_SHARE): not a within design.
    data = [obs("P0", 0, x=1.0, f="a", k=1), obs("P0", 1, x=2.0, f="b", k=1)]
    data += [obs("P0", 2 + i, x=float(i), f="a", k=10 + i) for i in range(5)]
    data += [obs("P1", 9 + i, x=float(i) + 0.5, f="b", k=10 + i) for i in range(5)]
    assert len(pair_observations(*split(data, "f"), "f")) == 1 < PAIRED_MIN_SHARE * 6
    (r, _) = compare_levels(data, "f", METRICS)
    assert (r.test, r.n_a, r.n_b) == ("mannwhitneyu", 6, 6)


def split(data, factor):
    lv = levels(data, factor)
    return (
        [o for o in data if o.conditions[factor] == lv[0]],
        [o for o in data if o.conditions[factor] == lv[1]],
    )


def study_like(participant="P0"):
    """The study's structure at one repetition: 1-DoF cigars, 2-DoF ovals at the same angles,
    2-DoF circles at angle 0 only (they come first in presentation order, on purpose)."""
    data = []
    for plane in ("horizontal", "vertical"):
        for size in ("large", "small"):
            data.append(
                obs(participant, len(data), dof=2, shape="circle", plane=plane, size=size,
                    angle_deg=0.0, condition=f"2dof-{plane}", repetition=1)
            )  # fmt: skip
            for angle in (0.0, 90.0):
                for dof, shape in ((1, "cigar"), (2, "oval")):
                    data.append(
                        obs(participant, len(data), x=float(len(data)), dof=dof, shape=shape,
                            plane=plane, size=size, angle_deg=angle,
                            condition=f"{dof}dof-{plane}", repetition=1)
                    )  # fmt: skip
    return data


def test_fields_nested_in_a_factor_are_not_matched():
    data = study_like()
    one, two = split(data, "dof")
    assert nested_fields(one, two, "dof") == {"dof", "shape", "condition"}
    h, v = split(data, "plane")
    assert nested_fields(h, v, "plane") == {"plane", "condition"}
    large, small = split(data, "size")
    assert nested_fields(large, small, "size") == {"size"}


def test_cigars_pair_with_ovals_and_circles_are_left_over():
    data = study_like("P0") + study_like("P1")
    one, two = split(data, "dof")
    pairs = pair_observations(one, two, "dof")
    assert len(pairs) == len(one) == 16
    for i, j in pairs:
        a, b = one[i], two[j]
        assert b.conditions["shape"] == "oval"
        assert a.unit == b.unit
        for k in ("plane", "size", "angle_deg", "repetition"):
            assert a.conditions[k] == b.conditions[k]
    (r, _) = compare_levels(data, "dof", METRICS)
    assert (r.test, r.n_a, r.unpaired) == ("wilcoxon", 16, 8)


def test_only_two_level_factors_are_tested():
    data = [obs("P0", k, x=float(k), f=k % 3, g="one") for k in range(12)]
    assert compare(data, ["f", "g"], METRICS) == []


# --- property: any within design with one trial per cell ------------------------------------


@settings(max_examples=60, deadline=None)
@given(
    participants=st.integers(1, 4),
    angles=st.integers(1, 4),
    drop=st.sets(st.integers(0, 31), max_size=6),
    seed=st.integers(0, 2**32 - 1),
)
def test_paired_results_equal_scipy_on_brute_force_pairs(participants, angles, drop, seed):
    rng = np.random.default_rng(seed)
    cells = list(itertools.product(range(participants), ("h", "v"), range(angles)))
    data = [
        obs(f"P{p}", k, x=float(rng.normal()), y=float(rng.integers(0, 3)), plane=pl, angle_deg=a)
        for k, (p, pl, a) in enumerate(cells)
        if k not in drop
    ]
    if len(levels(data, "plane")) != 2:
        assert compare_levels(data, "plane", METRICS) == []
        return
    h = [o for o in data if o.conditions["plane"] == "h"]
    v = [o for o in data if o.conditions["plane"] == "v"]
    # The documented rule: a field none of whose values occurs at both levels is nested in
    # the factor and not matched (here that only happens when trials were dropped).
    crossed = bool({o.conditions["angle_deg"] for o in h} & {o.conditions["angle_deg"] for o in v})
    pairs = []
    for p in range(participants):
        ha = [o for o in h if o.unit == f"P{p}"]
        va = [o for o in v if o.unit == f"P{p}"]
        if crossed:
            angle = {o.conditions["angle_deg"]: o for o in va}
            pairs += [
                (a, angle[a.conditions["angle_deg"]])
                for a in ha
                if a.conditions["angle_deg"] in angle
            ]
        else:  # most common angle first, then presentation order

            def first(rows, level):
                freq = Counter(o.conditions["angle_deg"] for o in level)
                return sorted(rows, key=lambda o: (-freq[o.conditions["angle_deg"]], o.order))

            pairs += list(zip(first(ha, h), first(va, v), strict=False))
    for r in compare_levels(data, "plane", METRICS):
        if pairs and len(pairs) >= PAIRED_MIN_SHARE * min(len(h), len(v)):
            x = [a.values[r.metric] for a, _ in pairs]
            y = [b.values[r.metric] for _, b in pairs]
            assert (r.test, r.n_a, r.unpaired) == (
                "wilcoxon",
                len(pairs),
                len(data) - 2 * len(pairs),
            )
            expected = wilcoxon_reference(x, y)
        else:
            x = [o.values[r.metric] for o in h]
            y = [o.values[r.metric] for o in v]
            assert (r.test, r.n_a, r.n_b) == ("mannwhitneyu", len(h), len(v))
            res = scipy.stats.mannwhitneyu(x, y, alternative="two-sided")
            expected = (float(res.statistic), float(res.pvalue))
        np.testing.assert_equal((r.statistic, r.p_value), expected)


def wilcoxon_reference(x, y):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-zero differences
        try:
            res = scipy.stats.wilcoxon(x, y, alternative="two-sided")
        except ValueError:  # a single zero difference: no answer
            return (math.nan, math.nan)
    return (float(res.statistic), float(res.pvalue))
