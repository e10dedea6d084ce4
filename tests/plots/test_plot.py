"""``wiggle plot`` (wiggle.plots and wiggle_cli.plot): every plot rendered from small inputs
(the bundled Fig. 3 example, a four-trial simulated study) to PNG, SVG and PDF, checked for
its pixel size, that it is not blank, and for what it says it drew; the fall-backs and the
usage errors through the typer sub-app."""

from __future__ import annotations

import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from conftest import FIG3_CSV
from typer.testing import CliRunner

from wiggle.compute import compute_profile
from wiggle.devices.sim import SimulatedOperator
from wiggle.errors import InputError, OutputExistsError
from wiggle.files.csv_import import Trajectory
from wiggle.files.parameters import load_params
from wiggle.files.profile import read_profile
from wiggle.plots import (
    FigureSize,
    find_perturbation,
    load_scores,
    parse_metrics,
    parse_trials,
    plot_ellipsoids,
    plot_profile,
    plot_scores,
    significance,
)
from wiggle.plots.ellipsoids import ellipsoid_mesh, nice_step, sample_rows
from wiggle.plots.scores_plot import ScoreData, scores_figure
from wiggle.plots.style import decimate, false_runs
from wiggle.recorder import Recorder, RecordOptions
from wiggle.study.references import ReferenceSet, icar2021_references
from wiggle.study.scoring import report_json, score_files
from wiggle_cli.plot import plot_app

SMALL = FigureSize(4.0, 2.5, 100.0)  # 400 x 250 px: quick to render, big enough to check
STUDY_IDS = (
    "1dof-h-cigar-large-000-r1",
    "1dof-v-cigar-large-000-r1",
    "2dof-h-oval-large-000-r1",
    "2dof-v-oval-large-000-r1",
)

runner = CliRunner()


# --- inputs --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """The Fig. 3 example's profile (fixed and moving trajectory) and a simulated study
    of one participant and four trials (1/2 DoF x horizontal/vertical), as session and
    profile, and its scores JSON."""
    d = tmp_path_factory.mktemp("plot-inputs")
    fig3 = d / "fig3.profile.h5"
    compute_profile(FIG3_CSV, fig3, load_params("default"))
    moving = d / "fig3-moving.profile.h5"
    line = Trajectory(np.array([0.0, 10.0]), np.array([[0.3, -0.6, 0.3], [0.6, 0.6, 0.5]]))
    compute_profile(FIG3_CSV, moving, load_params("default"), line)

    params = load_params("study-icar2021")
    by_id = icar2021_references(repetitions=1).by_id()
    refs = ReferenceSet(tuple(by_id[i] for i in STUDY_IDS), "icar2021")
    session = d / "P1.session.h5"
    options = RecordOptions(realtime=False, participant="P1", seed=1)
    Recorder(SimulatedOperator.from_params(params, 1), params, session, refs, options=options).run()
    study = d / "P1.profile.h5"
    compute_profile(session, study)
    scores = d / "scores.json"
    scores.write_text(report_json(score_files([study])))
    return {"fig3": fig3, "moving": moving, "session": session, "study": study, "scores": scores}


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", head[:8]
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def assert_picture(path: Path, size: FigureSize = SMALL) -> None:
    """A PNG of the figure's pixel size with real content: not one flat colour, many colours."""
    import matplotlib.image

    assert png_size(path) == size.pixels
    img = matplotlib.image.imread(path)
    assert img.shape[:2] == (size.pixels[1], size.pixels[0])
    assert float(img[..., :3].std()) > 0.02
    colours = np.unique((img[..., :3] * 255).astype(np.uint8).reshape(-1, 3), axis=0)
    assert len(colours) > 50, len(colours)


def no_part_files(directory: Path) -> None:
    assert not [p for p in directory.iterdir() if p.name.endswith(".part")]


# --- profile (Fig. 3) -----------------------------------------------------------------------


def test_profile_png_with_the_perturbation_of_the_source(files, tmp_path):
    out = tmp_path / "profile.png"
    r = plot_profile(files["fig3"], out, size=SMALL)
    assert r.warnings == () and r.format == "png"
    assert f"perturbation from {FIG3_CSV}" in r.description
    assert_picture(out)
    no_part_files(tmp_path)


def test_profile_of_a_study_marks_trials_and_warm_up(files, tmp_path):
    out = tmp_path / "study.png"
    r = plot_profile(files["study"], out, size=SMALL)
    assert r.warnings == ()
    assert "4 trials" in r.description and "P1.session.h5" in r.description
    assert_picture(out)


def test_profile_figure_content(files):
    """What the figure holds: three perturbation lines from the CSV, six stiffness lines,
    warm-up shaded until the window is full, one dotted line per trial end, units."""
    from wiggle.plots.profile_plot import profile_figure

    prof = read_profile(files["study"])
    pert, _ = find_perturbation(prof)
    fig = profile_figure(prof, pert, SMALL)
    top, bottom = fig.axes[:2]
    assert [line.get_label() for line in top.get_lines()][:3] == ["$p_x$", "$p_y$", "$p_z$"]
    labels = [line.get_label() for line in bottom.get_lines()]
    assert labels[:6] == ["$k_1$", "$k_2$", "$k_3$", "$K_{xx}$", "$K_{yy}$", "$K_{zz}$"]
    ends = [line for line in bottom.get_lines() if line.get_linestyle() == ":"]
    assert [line.get_xdata()[0] for line in ends] == [tr.t_end for tr in prof.trials]
    assert "[m]" in top.get_ylabel() and bottom.get_ylabel() == "stiffness [N/m]"
    assert bottom.get_xlabel() == "time [s]"
    (span,) = [p for p in bottom.patches if p.get_label().startswith("warm-up")]
    x0, x1 = span.get_x(), span.get_x() + span.get_width()
    first_valid = prof.t[np.argmax(prof.valid)]
    assert x0 == prof.t[0] and x1 == pytest.approx(first_valid)


def test_profile_without_its_session_shows_the_semi_axes(files, tmp_path):
    """The source session gone (or changed): the top panel falls back, and says why."""
    session = tmp_path / "gone.session.h5"
    shutil.copy(files["session"], session)
    prof = tmp_path / "gone.profile.h5"
    compute_profile(session, prof)
    session.unlink()
    r = plot_profile(prof, tmp_path / "a.png", size=SMALL)
    assert "top: compliance semi-axes" in r.description
    (w,) = r.warnings
    assert "not found" in w and "--session" in w
    assert_picture(tmp_path / "a.png")

    session.write_bytes(files["session"].read_bytes() + b"\0")  # same name, other bytes
    _, warnings = find_perturbation(read_profile(prof))
    assert "changed since the profile was computed" in warnings[0]


def test_profile_session_option_reads_another_session_and_warns(files, tmp_path):
    r = plot_profile(files["fig3"], tmp_path / "b.png", session=files["session"], size=SMALL)
    assert "perturbation from" in r.description and str(files["session"]) in r.description
    (w,) = r.warnings  # the spans overlap: only the hash is told
    assert "not the session this profile was computed from" in w


def test_profile_finds_a_relative_source_beside_the_profile(files, tmp_path, monkeypatch):
    """source_file is stored as given (relative here); found beside the profile from any
    working directory."""
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(files["session"], data / "rel.session.h5")
    monkeypatch.chdir(data)
    compute_profile(Path("rel.session.h5"), Path("rel.profile.h5"))
    assert read_profile("rel.profile.h5").info.source_file == "rel.session.h5"
    monkeypatch.chdir(tmp_path)
    r = plot_profile(data / "rel.profile.h5", "out.png", size=SMALL)
    assert r.warnings == ()
    assert r.description.endswith(f"perturbation from {data / 'rel.session.h5'}")


@pytest.mark.parametrize(("suffix", "magic"), [(".svg", b"<?xml"), (".pdf", b"%PDF-")])
def test_vector_formats(files, tmp_path, suffix, magic):
    out = tmp_path / f"profile{suffix}"
    r = plot_profile(files["fig3"], out, size=SMALL)
    assert r.format == suffix[1:]
    data = out.read_bytes()
    assert data.startswith(magic)
    if suffix == ".svg":
        assert b"<svg" in data[:2000]
    no_part_files(tmp_path)


def test_unknown_suffix_and_existing_output(files, tmp_path):
    with pytest.raises(InputError, match=r"\.jpg.*use \.png, \.svg or \.pdf"):
        plot_profile(files["fig3"], tmp_path / "a.jpg")
    with pytest.raises(InputError, match="no suffix"):
        plot_profile(files["fig3"], tmp_path / "a")
    out = tmp_path / "keep.png"
    out.write_bytes(b"mine")
    with pytest.raises(OutputExistsError):
        plot_profile(files["fig3"], out)
    assert out.read_bytes() == b"mine"
    plot_profile(files["fig3"], out, force=True, size=SMALL)
    assert_picture(out)
    assert list(tmp_path.iterdir()) == [out]


# --- ellipsoids -----------------------------------------------------------------------------


def test_ellipsoids_time_view_for_a_fixed_point(files, tmp_path):
    out = tmp_path / "e.png"
    r = plot_ellipsoids(files["fig3"], out, size=SMALL)
    assert r.description == "time view: 10 panels every 1 s"  # 9.99 s, one window apart
    assert_picture(out)


def test_ellipsoids_path_view_along_a_moving_trajectory(files, tmp_path):
    out = tmp_path / "e.png"
    r = plot_ellipsoids(files["moving"], out, every=2.0, size=SMALL)
    assert r.description.startswith("path view: 5 ellipsoids every 2 s, drawn at")
    assert_picture(out)
    r = plot_ellipsoids(files["moving"], out, every=2.0, scale=1.0, force=True, size=SMALL)
    assert r.description.endswith("true size")


def test_ellipsoids_trials_view_of_a_study(files, tmp_path):
    out = tmp_path / "e.png"
    r = plot_ellipsoids(files["study"], out, size=SMALL)
    assert r.description == "trials view: 4 of 4 trials" and r.warnings == ()
    assert_picture(out)
    r = plot_ellipsoids(files["study"], out, trials=(1, 3), force=True, size=SMALL)
    assert r.description == "trials view: 2 of 4 trials"
    with pytest.raises(InputError, match="has no trial 9"):
        plot_ellipsoids(files["study"], out, trials=(0, 9), force=True)
    with pytest.raises(InputError, match="has no trials"):
        plot_ellipsoids(files["fig3"], out, view="trials", force=True)


def test_ellipsoids_trials_view_shows_the_first_and_says_so(files, tmp_path, monkeypatch):
    from wiggle.plots import ellipsoids

    monkeypatch.setattr(ellipsoids, "DEFAULT_TRIALS", 2)
    monkeypatch.setattr(ellipsoids, "MAX_TRIALS", 3)
    r = plot_ellipsoids(files["study"], tmp_path / "e.png", size=SMALL)
    assert r.description == "trials view: 2 of 4 trials"
    (w,) = r.warnings
    assert "showing trials 0-1 of 4; choose others with --trials" in w
    with pytest.raises(InputError, match="4 trials selected; at most 3"):
        plot_ellipsoids(files["study"], tmp_path / "f.png", trials=(0, 1, 2, 3))


def test_ellipsoids_too_many_is_an_error_naming_a_spacing_that_works(files, tmp_path):
    with pytest.raises(InputError, match=r"more than the 24 the time view draws; use --every 0\.5"):
        plot_ellipsoids(files["fig3"], tmp_path / "e.png", every=0.1)
    with pytest.raises(ValueError, match="positive"):
        plot_ellipsoids(files["fig3"], tmp_path / "e.png", every=0.0)


def test_ellipsoid_mesh_is_the_ellipsoid():
    """Every mesh point satisfies sum((R^T (x - c))_i / a_i)^2 = 1."""
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    axes, centre = np.array([0.4, 0.2, 0.1]), np.array([1.0, 2.0, 3.0])
    x, y, z = ellipsoid_mesh(axes, rot, centre)
    local = (np.stack([x, y, z], axis=-1) - centre) @ rot
    assert np.allclose(((local / axes) ** 2).sum(axis=-1), 1.0)
    assert np.isclose(np.ptp(x), 0.4, atol=1e-2) and np.isclose(np.ptp(y), 0.8, atol=1e-2)


def test_helpers():
    assert parse_trials("all") is None
    assert parse_trials("0-2, 5,1") == (0, 1, 2, 5)
    for bad in ("x", "3-1", "-1", ""):
        with pytest.raises(ValueError):
            parse_trials(bad)
    assert [nice_step(v) for v in (0.3, 1.0, 1.2, 2.2, 4.0, 7.0)] == [0.5, 1, 2, 2.5, 5, 10]
    t = np.arange(0.0, 10.0, 0.01)
    y = np.sin(2 * np.pi * 3 * t)
    td, yd = decimate(t, y, 400)
    assert len(td) <= 400 and yd.max() == y.max() and yd.min() == y.min()
    assert np.all(np.diff(td) > 0)
    assert false_runs(np.array([0, 0, 1, 1, 0, 1], dtype=bool)) == [(0, 2), (4, 5)]
    assert significance(0.0005) == "***" and significance(0.001) == "***"
    assert significance(0.01) == "**" and significance(0.05) == "*"
    assert significance(0.051) == "n.s." and significance(None) is None
    assert significance(float("nan")) is None
    assert parse_metrics("all")[0] == "trial_time_s"
    with pytest.raises(ValueError, match="unknown metric 'speed'"):
        parse_metrics("size_error_m,speed")


def test_sample_rows_start_at_the_first_sample(files):
    prof = read_profile(files["fig3"])
    rows = sample_rows(prof, 2.5)
    assert list(prof.t[rows]) == pytest.approx([0.0, 2.5, 5.0, 7.5])


# --- scores (Fig. 4) ------------------------------------------------------------------------


def test_scores_from_profiles_and_from_their_json_agree(files, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    ra = plot_scores([files["study"]], a, size=SMALL)
    rb = plot_scores([files["scores"]], b, size=SMALL)
    assert ra.description == rb.description == "2 metrics x dof, plane from 4 trials"
    assert_picture(a)
    assert_picture(b)
    from_profile, from_json = load_scores([files["study"]]), load_scores([files["scores"]])
    assert from_profile.trials == from_json.trials and from_profile.tests == from_json.tests


def test_scores_from_a_session_scored_on_the_fly(files, tmp_path):
    r = plot_scores([files["session"]], tmp_path / "s.pdf", metrics=("trial_time_s",))
    assert r.format == "pdf" and (tmp_path / "s.pdf").read_bytes().startswith(b"%PDF-")


def crafted(p_dof: float, p_plane: float) -> ScoreData:
    rng = np.random.default_rng(3)
    trials = []
    for dof in (1, 2):
        for plane in ("horizontal", "vertical"):
            for _ in range(6):
                trials.append(
                    {
                        "dof": dof,
                        "plane": plane,
                        "size_accuracy_pct": float(rng.uniform(80, 100) - 10 * dof),
                        "orientation_error_deg": float(rng.uniform(0, 20)),
                    }
                )
    trials[0]["orientation_error_deg"] = None  # NaN in the JSON: left out of its box
    tests = [
        {"factor": f, "metric": m, "test": "wilcoxon", "p_value": p}
        for f, p in (("dof", p_dof), ("plane", p_plane))
        for m in ("size_accuracy_pct", "orientation_error_deg")
    ]
    return ScoreData(tuple(trials), tuple(tests), "crafted")


def marks(ax) -> list[str]:
    """The significance marks above the brackets of a panel."""
    return [t.get_text() for t in ax.texts if t.get_text() in ("*", "**", "***", "n.s.")]


def test_scores_figure_has_stars_counts_and_labels():
    fig, _, warnings = scores_figure(crafted(0.0004, 0.3), size=SMALL)
    assert warnings == ()
    a, b = fig.axes[:2]
    assert marks(a) == ["***", "n.s."]
    assert [t.get_text() for t in a.texts][2:] == ["dof", "plane"]  # the factor names
    assert a.get_ylabel() == "size accuracy [%]" and b.get_ylabel() == "orientation error [deg]"
    assert a.get_title(loc="left") == "(a) size accuracy"
    ticks = [t.get_text() for t in b.get_xticklabels()]
    assert ticks == ["1 DoF\nn = 11", "2 DoF\nn = 12", "horizontal\nn = 11", "vertical\nn = 12"]
    fig, _, _ = scores_figure(crafted(0.004, 0.03), size=SMALL)
    assert marks(fig.axes[0]) == ["**", "*"]


def test_scores_factor_without_test_warns_and_missing_factor_fails():
    data = crafted(0.01, 0.01)
    data = ScoreData(data.trials, tuple(t for t in data.tests if t["factor"] != "plane"), "x")
    fig, _, warnings = scores_figure(data, size=SMALL)
    assert "no test for plane" in warnings[0]
    assert marks(fig.axes[0]) == ["**"]
    with pytest.raises(InputError, match="no trial has the condition field 'size'"):
        scores_figure(data, factors=("dof", "size"))
    no_fields = ScoreData(({"size_accuracy_pct": 90.0, "orientation_error_deg": 2.0},), (), "y")
    with pytest.raises(InputError, match="choose some with --by"):
        scores_figure(no_fields)


def test_scores_json_errors(files, tmp_path):
    summary_only = tmp_path / "summary.json"
    data = json.loads(files["scores"].read_text())
    del data["trials"]
    summary_only.write_text(json.dumps(data))
    with pytest.raises(InputError, match="--summary-only"):
        plot_scores([summary_only], tmp_path / "x.png")
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({**data, "trials": []}))
    with pytest.raises(InputError, match="has no trials to plot"):
        plot_scores([empty], tmp_path / "x.png")
    broken = tmp_path / "broken.json"
    broken.write_text("{\n  'trials': ")
    with pytest.raises(InputError, match="not valid JSON"):
        plot_scores([broken], tmp_path / "x.png")
    with pytest.raises(InputError, match="has no trials"):
        plot_scores([files["fig3"]], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


# --- the typer sub-app ----------------------------------------------------------------------


def test_cli_each_sub_command_writes_and_reports(files, tmp_path):
    cases = {
        "profile": ["profile", files["study"]],
        "ellipsoids": ["ellipsoids", files["fig3"], "--every", "5"],
        "scores": ["scores", files["scores"], "--by", "dof"],
    }
    for name, args in cases.items():
        out = tmp_path / f"{name}.png"
        res = runner.invoke(plot_app, [*map(str, args), "-o", str(out), "--size", "4x2.5"])
        assert res.exit_code == 0, (name, res.output, res.exception)
        assert f"wrote {out} (png, 400 x 250 px)" in " ".join(res.output.split())
        assert_picture(out)
    res = runner.invoke(plot_app, ["profile", str(files["fig3"]), "-o", str(tmp_path / "p.png")])
    assert res.exit_code == 0 and png_size(tmp_path / "p.png") == (800, 500)  # the default


def test_cli_existing_output_needs_force(files, tmp_path):
    out = tmp_path / "p.png"
    out.write_bytes(b"mine")
    res = runner.invoke(plot_app, ["profile", str(files["fig3"]), "-o", str(out)])
    assert res.exit_code == 1 and isinstance(res.exception, OutputExistsError)
    assert out.read_bytes() == b"mine"
    res = runner.invoke(
        plot_app, ["profile", str(files["fig3"]), "-o", str(out), "--force", "--dpi", "50"]
    )
    assert res.exit_code == 0 and png_size(out) == (400, 250)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["ellipsoids", "{fig3}", "--every", "0"], "--every"),
        (["ellipsoids", "{fig3}", "--every", "-2"], "--every"),
        (["ellipsoids", "{fig3}", "--scale", "0"], "--scale"),
        (["ellipsoids", "{fig3}", "--view", "side"], "--view"),
        (["ellipsoids", "{study}", "--trials", "2-1"], "--trials"),
        (["profile", "{fig3}", "--size", "8by5"], "--size"),
        (["profile", "{fig3}", "--dpi", "0"], "--dpi"),
        (["scores", "{scores}", "--metrics", "speed"], "--metrics"),
        (["scores", "{scores}", "{study}"], "one scores JSON"),
        (["scores", "{scores}", "--references", "{fig3}"], "--references"),
    ],
)
def test_cli_usage_errors_exit_2(files, tmp_path, args, needle):
    out = tmp_path / "x.png"
    argv = [a.format(**{k: str(v) for k, v in files.items()}) for a in args]
    res = runner.invoke(plot_app, [*argv, "-o", str(out)])
    assert res.exit_code == 2, (res.output, res.exception)
    assert needle in res.output
    assert not out.exists()
