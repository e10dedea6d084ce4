"""Output readable at 80 columns: numbers are never cut (tables fold their text and wrap
like a page instead of eliding), paths and presets are shown as a user names them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

WIGGLE = str(Path(sys.executable).parent / "wiggle")


def run(*args, cwd=None, columns=80):
    env = dict(os.environ, COLUMNS=str(columns), NO_COLOR="1", TERM="dumb")
    return subprocess.run(
        [WIGGLE, *map(str, args)], capture_output=True, text=True, env=env, cwd=cwd, timeout=300
    )


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    d = tmp_path_factory.mktemp("narrow")
    res = run(
        "record", "-o", d / "s.h5", "--fast", "--references", "icar2021",
        "--params", "study-icar2021", "--duration", "40",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    res = run("compute", d / "s.h5", "-o", d / "p.h5", "--params", "study-icar2021")
    assert res.returncode == 0, res.stderr
    return d, res.stdout


def test_score_at_80_columns_cuts_no_number(study):
    d, _ = study
    res = run("score", d / "p.h5")
    assert res.returncode == 0, res.stderr
    assert "…" not in res.stdout
    assert max(len(line) for line in res.stdout.splitlines()) <= 80
    # every figure of the machine-readable report is in the text, whole
    wide = run("score", d / "p.h5", "--format", "csv")
    assert wide.returncode == 0, wide.stderr
    header, *rows = [line.split(",") for line in wide.stdout.strip().splitlines()]
    column = header.index("size_accuracy_pct")
    text = res.stdout.replace("│", " ")
    for row in rows:
        assert f"{float(row[column]):.2f}" in text


def test_a_preset_is_named_not_its_installed_path(study):
    _, stdout = study
    flat = " ".join(stdout.replace("│", " ").split())
    assert "preset study-icar2021" in flat and "site-packages" not in stdout
