"""Scoring (DESIGN section 5): hand-computed cases through crafted profile files, and a
simulated two-participant study whose Table I is checked against scipy and numpy directly.

The crafted profiles are written with :class:`wiggle.files.profile.ProfileWriter`, so every case
goes through the file format, the row lookup at the press and the metrics together.
"""

from __future__ import annotations

import atexit
import functools
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import scipy.stats
from scipy.spatial.transform import Rotation

from wiggle.compute import compute_profile
from wiggle.devices.sim import SimulatedOperator
from wiggle.errors import InputError
from wiggle.files.parameters import load_params
from wiggle.files.profile import ProfileInfo, ProfileWriter, read_profile
from wiggle.files.session import Trial
from wiggle.recorder import Recorder, RecordOptions
from wiggle.study.references import ReferenceSet, first_repetitions, icar2021_references
from wiggle.study.scoring import (
    METRIC_NAMES,
    load_input,
    participant_from_name,
    report_csv,
    report_json,
    score_files,
    score_profile,
    stored_references,
)

#: One worker records the study's sessions once for both study files (pytest -n auto
#: --dist loadgroup): about 20 s, not twice.
pytestmark = pytest.mark.xdist_group("study")

STUDY = load_params("study-icar2021")
RATE = 100.0


# --- crafted profiles ----------------------------------------------------------------------


def rot(axis: str, deg: float) -> np.ndarray:
    return Rotation.from_euler(axis, deg, degrees=True).as_matrix()


def write_profile(
    path: Path,
    t: np.ndarray,
    axes: np.ndarray,
    frames: np.ndarray,
    trials: list[Trial],
    references: dict | None,
    valid: np.ndarray | None = None,
    params=STUDY,
    source_file: str = "",
    source_sha256: str = "",
) -> Path:
    """A profile file with the given rows (t, descending axes, frames) and trials."""
    t = np.asarray(t, dtype=float)
    n = len(t)
    axes = np.broadcast_to(np.asarray(axes, dtype=float), (n, 3))
    frames = np.broadcast_to(np.asarray(frames, dtype=float), (n, 3, 3))
    info = ProfileInfo(
        source_file=source_file,
        source_sha256=source_sha256,
        rate_hz=RATE,
        window_samples=100,
        params=params.to_dict(),
    )
    writer = ProfileWriter(path, info)
    k = 500.0 * np.broadcast_to(np.eye(3), (n, 3, 3))  # not used by scoring
    writer.append(
        t=t,
        position=np.zeros((n, 3)),
        stiffness=k,
        axes=axes,
        rotation=Rotation.from_matrix(frames).as_quat(),
        valid=np.ones(n, dtype=bool) if valid is None else valid,
        haptic_stiffness=k,
    )
    writer.finish(trials, references)
    return path


def refs_dict(*entries: dict) -> dict:
    return {"name": "crafted", "reference": list(entries)}


CIGAR_H0 = {"id": "cigar", "axes": [0.46, 0.08, 0.08], "plane": "horizontal", "angle_deg": 0.0}
OVAL_V45 = {
    "id": "oval",
    "axes": [0.30, 0.15, 0.08],
    "plane": "vertical",
    "angle_deg": 45.0,
    "dof": 2,
}
TRIAX = {"id": "triax", "axes": [0.3, 0.2, 0.1], "rotation": [0.0, 0.0, 0.0, 1.0]}


def score_one(tmp_path, ref: dict, com_axes, com_frame, mode="symmetric", t_end=2.0):
    """Score one trial (0 .. t_end) of a constant profile against ``ref``."""
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    p = write_profile(
        tmp_path / "p.h5", t, com_axes, com_frame, [Trial(0, 0.0, t_end, ref["id"])], refs_dict(ref)
    )
    report = score_files([p], orientation=mode)
    (s,) = report.trials
    return s


def test_exact_match_scores_100_percent_and_0_degrees(tmp_path):
    from wiggle.study.references import plane_frame

    s = score_one(tmp_path, OVAL_V45, [0.30, 0.15, 0.08], plane_frame("vertical", 45.0))
    assert s.size_error_m == pytest.approx(0.0, abs=1e-15)
    assert s.size_accuracy_pct == pytest.approx(100.0)
    assert s.orientation_error_deg == pytest.approx(0.0, abs=1e-6)
    assert s.orientation_accuracy_pct == pytest.approx(100.0)
    assert s.conditions == {"plane": "vertical", "angle_deg": 45.0, "dof": 2}
    assert s.reference_axes_m == (0.30, 0.15, 0.08)


def test_exact_match_with_flipped_eigenvectors_is_still_exact(tmp_path):
    # Two eigenvector signs flipped (Rx(pi)): the same ellipsoid, in both modes.
    frame = rot("x", 180.0)
    for mode in ("symmetric", "paper"):
        s = score_one(tmp_path, TRIAX, [0.3, 0.2, 0.1], frame, mode)
        assert s.orientation_error_deg == pytest.approx(0.0, abs=1e-6), mode


def test_cigar_turned_about_its_long_axis_is_0_degrees(tmp_path):
    frame = rot("x", 60.0)  # the long axis (x) stays; the equal short axes turn
    s = score_one(tmp_path, CIGAR_H0, [0.46, 0.08, 0.08], frame)
    assert s.orientation_error_deg == pytest.approx(0.0, abs=1e-6)
    assert s.orientation_accuracy_pct == pytest.approx(100.0)
    # eqs. 12-13 as printed ignore the cigar's symmetry: 2 phi = the 60-degree turn
    p = score_one(tmp_path, CIGAR_H0, [0.46, 0.08, 0.08], frame, mode="paper")
    assert p.orientation_error_deg == pytest.approx(60.0)


def test_long_axis_tilted_30_degrees_scores_30(tmp_path):
    for mode in ("symmetric", "paper"):
        s = score_one(tmp_path, CIGAR_H0, [0.46, 0.08, 0.08], rot("z", 30.0), mode)
        assert s.orientation_error_deg == pytest.approx(30.0), mode
        assert s.orientation_accuracy_pct == pytest.approx(100.0 - 30.0 * 2.0 / 180.0 * 100.0)
        assert s.orientation_accuracy_pct == pytest.approx(66.6666667)


def test_paper_mode_folds_a_flipped_tilted_cigar_to_0(tmp_path):
    # The long axis tilted 10 degrees in-plane and pointing backwards: a half-turn about the
    # in-plane axis at 85 degrees. As printed, eq. 13 folds the 180-degree turn to 0.
    n = np.array([math.cos(math.radians(85.0)), math.sin(math.radians(85.0)), 0.0])
    frame = Rotation.from_rotvec(math.pi * n).as_matrix()
    s = score_one(tmp_path, CIGAR_H0, [0.46, 0.08, 0.08], frame)
    assert s.orientation_error_deg == pytest.approx(10.0)
    p = score_one(tmp_path, CIGAR_H0, [0.46, 0.08, 0.08], frame, mode="paper")
    assert p.orientation_error_deg == pytest.approx(0.0, abs=1e-6)


def test_size_metrics_by_hand(tmp_path):
    # ref [0.3, 0.15, 0.08], com [0.25, 0.20, 0.08]: |d| = 0.05, 0.05, 0
    from wiggle.study.references import plane_frame

    s = score_one(tmp_path, OVAL_V45, [0.25, 0.20, 0.08], plane_frame("vertical", 45.0))
    assert s.size_error_m == pytest.approx((0.05 + 0.05 + 0.0) / 3)
    assert s.size_accuracy_pct == pytest.approx(100.0 - (0.05 / 0.30 + 0.05 / 0.15 + 0.0) / 3 * 100)
    assert s.size_accuracy_pct == pytest.approx(83.3333333)
    assert s.commanded_axes_m == (0.25, 0.20, 0.08)


def test_accuracies_floor_at_0(tmp_path):
    # Three times every reference axis: 100 - 200 % -> 0 %. A cyclic permutation of a
    # triaxial reference's axes (120 degrees about the diagonal): 100 - 133 % -> 0 %.
    frame = (
        rot("z", 0.0)
        @ Rotation.from_rotvec(np.ones(3) / math.sqrt(3) * math.radians(120.0)).as_matrix()
    )
    s = score_one(tmp_path, TRIAX, [0.9, 0.6, 0.3], frame)
    assert s.size_error_m == pytest.approx((0.6 + 0.4 + 0.2) / 3)
    assert s.size_accuracy_pct == 0.0
    assert s.orientation_error_deg == pytest.approx(120.0)
    assert s.orientation_accuracy_pct == 0.0
    # eq. 13 folds 2 phi = 120 degrees to 180 - 120 = 60 degrees
    p = score_one(tmp_path, TRIAX, [0.9, 0.6, 0.3], frame, mode="paper")
    assert p.orientation_error_deg == pytest.approx(60.0)
    assert p.orientation_accuracy_pct == pytest.approx(100.0 / 3.0)


def test_trial_time_is_end_minus_start(tmp_path):
    t = np.arange(0.0, 6.0, 1.0 / RATE)
    trials = [
        Trial(0, 0.0, 1.25, "cigar"),
        Trial(1, 1.25, 3.5, "cigar"),
        Trial(2, 3.5, 5.99, "cigar"),
    ]
    p = write_profile(
        tmp_path / "p.h5", t, [0.46, 0.08, 0.08], np.eye(3), trials, refs_dict(CIGAR_H0)
    )
    report = score_files([p])
    assert [s.trial for s in report.trials] == [0, 1, 2]
    np.testing.assert_allclose([s.trial_time_s for s in report.trials], [1.25, 2.25, 2.49])
    assert [s.t_end_s for s in report.trials] == [1.25, 3.5, 5.99]


def test_demonstrated_ellipsoid_is_taken_at_the_press(tmp_path):
    """Rows before the press, at it and after it differ; only the press row may count."""
    t = np.arange(0.0, 4.0, 1.0 / RATE)
    n = len(t)
    i_press = 200  # t = 2.00 s
    axes = np.tile([0.20, 0.08, 0.08], (n, 1))  # before: 0.26 too short
    axes[i_press] = [0.46, 0.08, 0.08]  # at the press: exact
    axes[i_press + 1 :] = [0.10, 0.08, 0.08]  # after: far off
    frames = np.broadcast_to(rot("z", 45.0), (n, 3, 3)).copy()  # before: 45 degrees off
    frames[i_press] = np.eye(3)
    frames[i_press + 1 :] = rot("z", 80.0)
    trials = [Trial(0, 0.0, float(t[i_press]), "cigar"), Trial(1, 2.0, 2.005, "cigar")]
    p = write_profile(tmp_path / "p.h5", t, axes, frames, trials, refs_dict(CIGAR_H0))
    at, between = score_files([p]).trials
    # at the press sample itself
    assert at.size_accuracy_pct == pytest.approx(100.0)
    assert at.orientation_error_deg == pytest.approx(0.0, abs=1e-6)
    # a press between samples: the last row with t <= t_end, still the press row
    assert between.size_accuracy_pct == pytest.approx(100.0)
    assert between.orientation_error_deg == pytest.approx(0.0, abs=1e-6)


def test_press_during_warm_up_warns(tmp_path):
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    valid = t >= 0.99
    p = write_profile(
        tmp_path / "p.h5",
        t,
        [0.46, 0.08, 0.08],
        np.eye(3),
        [Trial(0, 0.0, 0.5, "cigar"), Trial(1, 0.5, 2.0, "cigar")],
        refs_dict(CIGAR_H0),
        valid=valid,
    )
    report = score_files([p])
    assert [s.valid for s in report.trials] == [False, True]
    assert any("trial 0" in w and "warm-up" in w for w in report.warnings)


def test_references_given_override_the_stored_ones(tmp_path):
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    p = write_profile(
        tmp_path / "p.h5", t, [0.46, 0.08, 0.08], np.eye(3), [Trial(0, 0, 2, "cigar")], None
    )
    with pytest.raises(InputError, match="no stored reference set"):
        score_files([p])
    toml = tmp_path / "refs.toml"
    toml.write_text(
        '[[reference]]\nid = "cigar"\naxes = [0.46, 0.08, 0.08]\nplane = "horizontal"\n'
        "angle_deg = 30.0\n"
    )
    (s,) = score_files([p], references=toml).trials
    assert s.orientation_error_deg == pytest.approx(30.0)
    assert score_files([p], references=toml).inputs[0].references_from == toml


def test_demonstrability_warning_names_the_references(tmp_path):
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    big = {"id": "big", "axes": [0.7, 0.08, 0.08], "plane": "horizontal", "angle_deg": 0.0}
    p = write_profile(
        tmp_path / "p.h5", t, [0.5, 0.08, 0.08], np.eye(3), [Trial(0, 0, 2, "big")], refs_dict(big)
    )
    report = score_files([p])
    assert len(report.trials) == 1
    (w,) = [w for w in report.warnings if "sigma_max" in w]
    assert str(p) in w and "'big'" in w


def test_score_profile_in_memory_matches_files(tmp_path):
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    p = write_profile(
        tmp_path / "p.h5",
        t,
        [0.4, 0.1, 0.08],
        rot("z", 10.0),
        [Trial(0, 0, 2, "cigar")],
        refs_dict(CIGAR_H0),
    )
    prof = read_profile(p)
    scores, warnings = score_profile(prof, stored_references(prof), "X")
    assert warnings == []
    assert scores[0].participant == "X"
    assert scores[0].orientation_error_deg == pytest.approx(10.0)
    (from_file,) = score_files([p]).trials
    assert from_file.participant == "p"  # the file stem: no source session
    assert [scores[0].metric(m) for m in METRIC_NAMES] == [
        from_file.metric(m) for m in METRIC_NAMES
    ]


@pytest.mark.parametrize(
    ("name", "expected"),
    [("P3.profile.h5", "P3"), ("P3.h5", "P3"), ("sub-01.session.h5", "sub-01"), ("x.hdf5", "x")],
)
def test_participant_from_name(name, expected):
    assert participant_from_name(Path(name)) == expected


# --- the simulated study ------------------------------------------------------------------

SEEDS = (11, 12)


def study_references() -> ReferenceSet:
    """Each distinct reference of the study once, at angles 0 and 90: 8 cigars, 8 ovals and 4
    circles, two levels of every factor (dof, plane, size)."""
    refs = first_repetitions(icar2021_references())
    kept = tuple(r for r in refs if r.conditions["angle_deg"] in (0.0, 90.0))
    return ReferenceSet(kept, refs.name)


@functools.cache
def study_sessions() -> tuple[Path, ...]:
    """Two participants' sessions recorded with the simulated operator (cached: the CLI tests
    use them too). About 8 s each."""
    directory = Path(tempfile.mkdtemp(prefix="wiggle-test-study-"))
    atexit.register(shutil.rmtree, directory, ignore_errors=True)
    paths = []
    for seed in SEEDS:
        path = directory / f"session-{seed}.h5"
        options = RecordOptions(realtime=False, participant=f"P{seed}", seed=seed)
        source = SimulatedOperator.from_params(STUDY, seed=seed)
        summary = Recorder(source, STUDY, path, study_references(), options=options).run()
        assert summary.trials_completed == len(study_references())
        paths.append(path)
    return tuple(paths)


@pytest.fixture(scope="module")
def study():
    return score_files(list(study_sessions()))


def independent_pairs(trials, factor):
    """Pairs built straight from the protocol: same participant, same values of every
    factor-independent field. For dof the study's shape and condition fields are nested
    (cigar vs oval, and circles have no 1-DoF counterpart), for plane the condition field."""
    nested = {"dof": {"shape", "condition"}, "plane": {"condition"}, "size": set()}[factor]
    levels = sorted({s.conditions[factor] for s in trials}, key=str)

    def kept(s):  # the circles have no 1-DoF counterpart
        return factor != "dof" or s.conditions["shape"] != "circle"

    a = [s for s in trials if s.conditions[factor] == levels[0] and kept(s)]
    b = [s for s in trials if s.conditions[factor] == levels[1] and kept(s)]

    def key(s):
        c = {k: v for k, v in s.conditions.items() if k != factor and k not in nested}
        return (s.participant, tuple(sorted(c.items())))

    by_key = {key(s): s for s in b}
    assert len(by_key) == len(b)  # one partner per key: no order rule involved
    return [(s, by_key[key(s)]) for s in a if key(s) in by_key]


def test_study_has_the_full_table(study):
    assert study.by == ("dof", "plane", "size")
    assert len(study.trials) == 2 * 20
    assert {i.participant for i in study.inputs} == {"P11", "P12"}
    assert all(
        i.kind == "session" and i.participant_from == "session attribute" for i in study.inputs
    )
    tests = {(r.factor, r.metric): r for r in study.tests}
    assert set(tests) == {(f, m) for f in ("dof", "plane", "size") for m in METRIC_NAMES}
    assert all(r.test == "wilcoxon" for r in study.tests)
    # pairs: 8 cigars with 8 ovals per participant (the 4 circles unpaired); 10 + 10 for plane
    # and size
    for factor, pairs, unpaired in (("dof", 16, 8), ("plane", 20, 0), ("size", 20, 0)):
        r = tests[(factor, "trial_time_s")]
        assert (r.n_a, r.n_b, r.unpaired) == (pairs, pairs, unpaired), factor
    levels = {(g.factor, g.level) for g in study.summary}
    assert levels == {
        ("all", "all"),
        ("dof", 1),
        ("dof", 2),
        ("plane", "horizontal"),
        ("plane", "vertical"),
        ("size", "large"),
        ("size", "small"),
    }


@pytest.mark.parametrize("factor", ["dof", "plane", "size"])
def test_study_tests_equal_scipy_on_independent_pairs(study, factor):
    pairs = independent_pairs(study.trials, factor)
    for m in METRIC_NAMES:
        (r,) = [r for r in study.tests if r.factor == factor and r.metric == m]
        x = [a.metric(m) for a, _ in pairs]
        y = [b.metric(m) for _, b in pairs]
        ref = scipy.stats.wilcoxon(x, y, alternative="two-sided")
        assert r.n_a == len(pairs)
        assert r.statistic == pytest.approx(float(ref.statistic), rel=1e-12)
        assert r.p_value == pytest.approx(float(ref.pvalue), rel=1e-12)


def test_study_quartiles_equal_numpy_percentile(study):
    for g in study.summary:
        values = [
            s.metric(g.metric)
            for s in study.trials
            if g.factor == "all" or s.conditions[g.factor] == g.level
        ]
        assert g.n == len(values)
        np.testing.assert_allclose(
            [g.q1, g.median, g.q3], np.percentile(values, [25, 50, 75]), rtol=1e-12
        )


def test_study_metrics_are_plausible(study):
    for s in study.trials:
        assert 0 < s.trial_time_s <= 25.0
        assert 0 <= s.size_accuracy_pct <= 100 and 0 <= s.orientation_accuracy_pct <= 100
        assert 0 <= s.orientation_error_deg <= 90.0  # cigars, ovals, circles: two equal or 90
        assert s.valid
    assert not study.warnings


def test_study_json_and_csv_carry_everything(study):
    import csv
    import io
    import json

    data = json.loads(report_json(study))
    assert set(data) == {"orientation", "by", "trials", "summary", "tests"}
    assert len(data["trials"]) == 40 and len(data["tests"]) == 15
    assert data["trials"][0]["participant"] == "P11"
    rows = list(csv.DictReader(io.StringIO(report_csv(study))))
    assert len(rows) == 40
    assert float(rows[3]["size_error_m"]) == study.trials[3].size_error_m  # repr: exact
    summary = list(csv.DictReader(io.StringIO(report_csv(study, summary_only=True))))
    assert len(summary) == 7 * len(METRIC_NAMES)
    dof = [r for r in summary if r["factor"] == "dof" and r["metric"] == "trial_time_s"]
    assert [r["test"] for r in dof] == ["wilcoxon", "wilcoxon"]
    assert all(r["test"] == "" for r in summary if r["factor"] == "all")
    assert "trials" not in json.loads(report_json(study, summary_only=True))


def test_profile_takes_the_participant_of_its_source_session(tmp_path):
    session = study_sessions()[0]
    copy = tmp_path / "s.h5"
    shutil.copy(session, copy)
    profile = tmp_path / "elsewhere.profile.h5"
    compute_profile(copy, profile)
    loaded = load_input(profile)
    assert (loaded.participant, loaded.participant_from) == ("P11", f"source session {copy}")
    # profile and session score the same
    a, b = score_files([profile]).trials, score_files([copy]).trials
    assert [s.size_error_m for s in a] == [s.size_error_m for s in b]
    # without its session (or with another file under its name): the file stem
    copy.unlink()
    assert load_input(profile).participant == "elsewhere"
    shutil.copy(study_sessions()[1], copy)
    assert load_input(profile).participant_from == "file stem"


def test_session_is_computed_off_the_users_directory(tmp_path):
    session = tmp_path / "s.h5"
    shutil.copy(study_sessions()[0], session)
    score_files([session])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


def test_same_participant_in_two_files_warns(tmp_path):
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    shutil.copy(study_sessions()[0], a)
    shutil.copy(study_sessions()[0], b)
    report = score_files([a, b], by=["size"])
    assert any("'P11' is in 2 files" in w for w in report.warnings)
    assert report.by == ("size",)


def test_a_session_and_its_profile_count_once(tmp_path):
    """A profile and the session it came from are one demonstration, scored once."""
    from wiggle.devices.sim import SimulatedOperator
    from wiggle.files.parameters import load_params as _load
    from wiggle.recorder import Recorder, RecordOptions
    from wiggle.study.references import ReferenceSet as _RS
    from wiggle.study.references import icar2021_references as _gen

    params = _load("study-icar2021")
    refs = _gen(repetitions=1)
    refs = _RS(refs.references[:3], refs.name)
    session = tmp_path / "p01.h5"
    Recorder(
        SimulatedOperator.from_params(params, seed=4),
        params,
        session,
        refs,
        options=RecordOptions(realtime=False, participant="p01"),
    ).run()
    profile = tmp_path / "p01.profile.h5"
    compute_profile(session, profile)
    both = score_files([session, profile])
    alone = score_files([profile])
    assert len(both.trials) == len(alone.trials) == 3
    assert any("is the source of" in w for w in both.warnings)
