"""``wiggle score`` through a local typer app around :func:`wiggle_cli.score.score`, run with
the shared error path (:func:`wiggle_cli.console.run_main`): formats, output files, and every
class of bad input as exit 1 with one ``error:`` line naming the file and the item."""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer
from conftest import REPO, Result, assert_one_line_error, make_samples
from test_scoring import CIGAR_H0, RATE, refs_dict, study_sessions, write_profile

from wiggle.files.session import Events, Session, SessionInfo, Trial, write_session
from wiggle.params import Params
from wiggle_cli import console
from wiggle_cli.score import score

#: One worker records the study's sessions once for both study files (pytest -n auto
#: --dist loadgroup): about 20 s, not twice.
pytestmark = pytest.mark.xdist_group("study")

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
app.command()(score)


@pytest.fixture
def run(monkeypatch, capsys):
    """Run ``score`` with arguments, as the console script would: -> Result."""
    monkeypatch.setattr(console.out, "_width", 250)  # wide tables, as on a wide terminal

    def call(*args) -> Result:
        monkeypatch.setattr(sys, "argv", ["wiggle-score", *map(str, args)])
        with pytest.raises(SystemExit) as exc:
            console.run_main(app)
        cap = capsys.readouterr()
        code = exc.value.code
        return Result(
            code if isinstance(code, int) else (0 if code is None else 1), cap.out, cap.err
        )

    return call


def profile(tmp_path, name="p.h5", trials=None, references="default", t_end=2.0):
    t = np.arange(0.0, 3.0, 1.0 / RATE)
    refs = refs_dict(CIGAR_H0) if references == "default" else references
    trials = [Trial(0, 0.0, t_end, "cigar")] if trials is None else trials
    return write_profile(tmp_path / name, t, [0.46, 0.08, 0.08], np.eye(3), trials, refs)


# --- the study -----------------------------------------------------------------------------


def test_table_shows_trials_summary_and_all_tests(run):
    res = run(*study_sessions())
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    assert "40 trials of 2 participants from 2 files; orientation error: symmetric" in res.stdout
    for header in ("1 DoF = 2 DoF", "horizontal = vertical", "large = small", "1 DoF (16)"):
        assert header in res.stdout
    assert res.stdout.count("W = ") == 15  # 3 factors x 5 metrics
    assert "n = 16 pairs (8 unpaired)" in res.stdout
    assert "P11" in res.stdout and "P12" in res.stdout  # the trials table
    assert "1dof-h-cigar-large-000-r1" in res.stdout


def test_summary_only_table_has_no_trials(run):
    res = run(*study_sessions(), "--summary-only")
    assert res.returncode == 0
    assert "1dof-h-cigar-large-000-r1" not in res.stdout
    assert "large = small" in res.stdout


def test_csv_to_stdout_is_the_trials(run):
    res = run(*study_sessions(), "--format", "csv")
    assert res.returncode == 0, res.stderr
    rows = list(csv.DictReader(io.StringIO(res.stdout)))
    assert len(rows) == 40
    assert {r["participant"] for r in rows} == {"P11", "P12"}
    assert {"dof", "plane", "size", "trial_time_s", "orientation_error_deg"} <= set(rows[0])


def test_json_file_written_atomically_and_not_overwritten(run, tmp_path):
    out = tmp_path / "score.json"
    res = run(*study_sessions(), "-o", out)
    assert res.returncode == 0, res.stderr
    data = json.loads(out.read_text())
    assert set(data) == {"orientation", "by", "trials", "summary", "tests"}
    assert {t["test"] for t in data["tests"]} == {"wilcoxon"}
    assert os.listdir(tmp_path) == ["score.json"]  # no temporary file left
    again = run(*study_sessions(), "-o", out)
    assert_one_line_error(again, str(out), "already exists")
    assert run(*study_sessions(), "-o", out, "--force", "--summary-only").returncode == 0
    assert "trials" not in json.loads(out.read_text())


def test_summary_only_csv_has_the_tests_joined(run, tmp_path):
    out = tmp_path / "s.csv"
    assert run(*study_sessions(), "-o", out, "--summary-only", "--by", "size").returncode == 0
    rows = list(csv.DictReader(out.open()))
    assert [r["factor"] for r in rows] == ["all"] * 5 + ["size"] * 10
    assert {r["test"] for r in rows if r["factor"] == "size"} == {"wilcoxon"}


def test_paper_orientation_disagrees_on_cigars(run):
    """Cigars' short axes are equal (sigma_min), so the commanded frame's short eigenvectors
    and the long one's sign are arbitrary: the symmetric error ignores them, eqs. 12-13 as
    printed do not, and err both ways (a turn about the long axis counts; a half-turn that
    flips the long axis folds to near 0)."""

    def cigar_errors(mode):
        res = run(*study_sessions(), "--format", "json", "--orientation", mode)
        assert res.returncode == 0, res.stderr
        data = json.loads(res.stdout)
        assert data["orientation"] == mode
        return np.array(
            [t["orientation_error_deg"] for t in data["trials"] if t["shape"] == "cigar"]
        )

    sym, paper = cigar_errors("symmetric"), cigar_errors("paper")
    assert np.all((0 <= paper) & (paper <= 90)) and np.all((0 <= sym) & (sym <= 90))
    assert np.any(paper > sym + 5.0) and np.any(paper < sym - 5.0)


# --- usage errors (typer's, exit 2) --------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ("--orientation", "quaternion"),
        ("--format", "xml"),
        ("--format", "table", "-o", "x.csv"),
        ("-o", "x.txt"),
    ],
)
def test_usage_errors(run, tmp_path, args):
    res = run(profile(tmp_path), *args)
    assert res.returncode == 2, res


# --- bad input: exit 1, one line naming the file and the item ------------------------------


def test_profile_without_trials(run, tmp_path):
    p = profile(tmp_path, trials=[])
    assert_one_line_error(run(p), str(p), "group /trials", "no trials")


def test_session_without_trials(run, tmp_path):
    s = tmp_path / "s.h5"
    info = SessionInfo(source="sim", rate_hz=100.0, participant="P1")
    write_session(s, Session(make_samples(with_optional=False), info, Events()), Params())
    assert_one_line_error(run(s), str(s), "group /events", "no trials")
    assert sorted(os.listdir(tmp_path)) == ["s.h5"]


def test_trial_reference_missing_from_stored_set(run, tmp_path):
    p = profile(tmp_path, trials=[Trial(0, 0, 1, "cigar"), Trial(1, 1, 2, "ghost")])
    assert_one_line_error(run(p), str(p), "trial 1", "'ghost'", "not in the reference set")


def test_trial_reference_missing_from_given_set(run, tmp_path):
    p = profile(tmp_path)
    refs = tmp_path / "refs.toml"
    refs.write_text('[[reference]]\nid = "other"\naxes = [0.3, 0.2, 0.1]\nplane = "vertical"\n')
    assert_one_line_error(run(p, "--references", refs), str(p), "trial 0", "'cigar'", str(refs))


def test_trial_without_reference(run, tmp_path):
    p = profile(tmp_path, trials=[Trial(0, 0, 1, "")])
    assert_one_line_error(run(p), str(p), "trial 0", "no reference")


@pytest.mark.parametrize(
    ("entry", "needle"),
    [
        ({"axes": [0.46, 0.0, 0.08], "plane": "horizontal"}, "positive"),
        ({"axes": [0.46, 0.08, 0.08], "rotation": [0.0, 0.0, 0.0, 2.0]}, "unit norm"),
    ],
)
def test_bad_stored_references(run, tmp_path, entry, needle):
    p = profile(tmp_path, references=refs_dict({"id": "cigar", **entry}))
    assert_one_line_error(run(p), str(p), "group /references", "reference 1", "'cigar'", needle)


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ('axes = [0.46, -0.1, 0.08]\nplane = "horizontal"\n', "positive"),
        ("axes = [0.46, 0.08, 0.08]\nrotation = [0.1, 0.0, 0.0, 1.0]\n", "unit norm"),
    ],
)
def test_bad_given_references(run, tmp_path, body, needle):
    refs = tmp_path / "refs.toml"
    refs.write_text('[[reference]]\nid = "cigar"\n' + body)
    res = run(profile(tmp_path), "--references", refs)
    assert_one_line_error(res, str(refs), "reference 1", "'cigar'", needle)


def test_unknown_by_field(run, tmp_path):
    p = profile(tmp_path)
    assert_one_line_error(run(p, "--by", "plane,colour"), str(p), "'colour'", "--by")


def test_not_a_wiggle_file(run, tmp_path):
    f = tmp_path / "notes.h5"
    f.write_text("hello")
    assert_one_line_error(run(f), str(f), "not an HDF5 file")
    assert_one_line_error(run(tmp_path / "none.h5"), "none.h5", "no such file")


def test_trial_ending_after_the_profile(run, tmp_path):
    p = profile(tmp_path, t_end=7.5)
    assert_one_line_error(run(p), str(p), "trial 0", "after the last sample")


def test_undemonstrable_reference_warns_and_scores(run, tmp_path):
    big = {"id": "cigar", "axes": [0.7, 0.08, 0.08], "plane": "horizontal"}
    res = run(profile(tmp_path, references=refs_dict(big)))
    assert res.returncode == 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning:") and "sigma_max" in lines[0]


def test_real_process_exit_status(tmp_path):
    """The same error path in a process of its own: exit status 1, one line, no traceback."""
    p = profile(tmp_path, trials=[])
    code = (
        "import typer\n"
        "from wiggle_cli.console import run_main\n"
        "from wiggle_cli.score import score\n"
        "app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)\n"
        "app.command()(score)\n"
        "run_main(app)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(p)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=dict(os.environ, COLUMNS="250", NO_COLOR="1"),
        timeout=120,
    )
    assert_one_line_error(Result(proc.returncode, proc.stdout, proc.stderr), str(p), "no trials")


def test_profiles_named_by_stem_without_their_sessions(run, tmp_path):
    a = profile(tmp_path, "P1.profile.h5")
    b = profile(tmp_path, "P2.profile.h5")
    res = run(a, b, "--format", "json")
    trials = json.loads(res.stdout)["trials"]
    assert [t["participant"] for t in trials] == ["P1", "P2"]
    data = json.loads(res.stdout)
    assert data["by"] == ["plane"]  # the study factors these references have
    assert data["tests"] == []  # one level: nothing to compare
    assert Path(trials[0]["file"]) == a
