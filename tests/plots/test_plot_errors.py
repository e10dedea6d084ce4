"""``wiggle plot`` errors as a user meets them: each case runs in its own Python process with
the shared error path (:func:`wiggle_cli.console.run_main` around ``plot_app``), so the exit
status and stderr are the console script's. Bad input: exit 1 and one ``error:`` line naming
the file; usage errors: exit 2; nothing written. matplotlib missing is simulated by blocking
its import (``sys.modules["matplotlib"] = None``) before anything is loaded.

The processes are started together and awaited once (each spends about a second importing
numpy, scipy, h5py and typer; run one after another they would dominate the suite's time).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import FIG3_CSV, Result, assert_one_line_error

from wiggle.compute import compute_profile

RUN = (
    "import sys\n"
    "{prelude}"
    "from wiggle_cli.console import run_main\n"
    "from wiggle_cli.plot import plot_app\n"
    "sys.argv[0] = 'wiggle-plot'\n"
    "run_main(plot_app)\n"
)
BLOCK_MATPLOTLIB = "sys.modules['matplotlib'] = None  # import matplotlib -> ImportError\n"
HINT = 'pip install "wiggle[plot]"'

# name: (arguments, block matplotlib, expected exit status, needles of the error line)
CASES: dict[str, tuple[list[str], bool, int, tuple[str, ...]]] = {
    "no-matplotlib": (["profile", "fig3.h5", "-o", "out.png"], True, 1, (HINT, ".[plot]")),
    "no-matplotlib-scores": (["scores", "fig3.h5", "-o", "out.png"], True, 1, (HINT,)),
    "no-matplotlib-help": (["ellipsoids", "--help"], True, 0, ()),
    "bad-suffix": (["profile", "fig3.h5", "-o", "out.jpg"], False, 1, ("out.jpg", ".png, .svg")),
    "exists": (["profile", "fig3.h5", "-o", "existing.png"], False, 1, ("existing.png", "--force")),
    "no-trials": (["scores", "fig3.h5", "-o", "out.png"], False, 1, ("fig3.h5", "has no trials")),
    "summary-only": (["scores", "summary.json", "-o", "out.png"], False, 1, ("--summary-only",)),
    "not-a-profile": (["profile", str(FIG3_CSV), "-o", "out.png"], False, 1, ("fig3.csv",)),
    "no-session": (
        ["profile", "fig3.h5", "--session", "gone.h5", "-o", "out.png"],
        False,
        1,
        ("gone.h5", "no such file"),
    ),
    "every-too-small": (
        ["ellipsoids", "fig3.h5", "--every", "0.01", "-o", "out.png"],
        False,
        1,
        ("fig3.h5", "--every 0.01 s gives 1000 ellipsoids", "use --every 0.5"),
    ),
    "every-zero": (["ellipsoids", "fig3.h5", "--every", "0", "-o", "out.png"], False, 2, ()),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, tuple[Result, Path]]:
    """Every case run in its own directory (holding fig3.h5, summary.json, existing.png)."""
    base = tmp_path_factory.mktemp("plot-errors")
    profile = base / "fig3.h5"
    compute_profile(FIG3_CSV, profile)
    summary = {"orientation": "symmetric", "by": [], "summary": [], "tests": []}
    env = dict(os.environ, COLUMNS="250", NO_COLOR="1", TERM="dumb")
    procs = {}
    for name, (args, block, _code, _needles) in CASES.items():
        cwd = base / name
        cwd.mkdir()
        (cwd / "fig3.h5").symlink_to(profile)
        (cwd / "summary.json").write_text(json.dumps(summary))
        (cwd / "existing.png").write_bytes(b"keep me")
        code = RUN.format(prelude=BLOCK_MATPLOTLIB if block else "")
        procs[name] = (
            subprocess.Popen(
                [sys.executable, "-c", code, *args],
                cwd=cwd,
                env=env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            ),
            cwd,
        )
    done = {}
    for name, (proc, cwd) in procs.items():
        out, err = proc.communicate(timeout=120)
        done[name] = (Result(proc.returncode, out, err), cwd)
    return done


@pytest.mark.parametrize("name", list(CASES))
def test_error(results, name):
    res, cwd = results[name]
    _args, _block, code, needles = CASES[name]
    if code == 1:
        assert_one_line_error(res, *needles)
    else:
        assert res.returncode == code, (res.returncode, res.stdout, res.stderr)
        assert "Traceback" not in res.stderr
    # Nothing written: no output, no temporary file, the existing file untouched.
    assert sorted(p.name for p in cwd.iterdir()) == ["existing.png", "fig3.h5", "summary.json"]
    assert (cwd / "existing.png").read_bytes() == b"keep me"


def test_usage_error_names_the_option(results):
    res, _ = results["every-zero"]
    assert "--every" in res.stderr and "positive" in res.stderr


def test_help_works_without_matplotlib(results):
    res, _ = results["no-matplotlib-help"]
    assert "--every" in res.stdout and "--view" in res.stdout


def test_library_imports_without_matplotlib():
    """Importing the library, its plot package and the CLI never loads matplotlib."""
    code = (
        "import sys\n"
        "import wiggle.plots, wiggle_cli.plot, wiggle.study.scoring\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'mpl_toolkits')))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == "[]"
