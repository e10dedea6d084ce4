"""The tool as users install it: a wheel in a fresh venv, run from a directory of its own.

The wheel is built from a copy of the checkout (build isolation, as ``pip install .`` does)
and installed with ``--no-deps`` into a venv that does not see the repository. Its
dependencies come from this test environment's site-packages through ``PYTHONPATH``: that
folder holds the third-party packages but no ``wiggle`` (the editable install there is a
``.pth`` hook, which ``PYTHONPATH`` entries do not run), so every ``wiggle`` module and
preset the commands load must come from the wheel.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SKIP = {".git", ".venv", "build", "dist", "__pycache__", ".pytest_cache", ".hypothesis"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src") / "wiggle"
    shutil.copytree(
        REPO,
        src,
        ignore=lambda _d, names: [n for n in names if n in SKIP or n.endswith(".egg-info")],
    )
    out = tmp_path_factory.mktemp("wheel")
    res = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    (built,) = out.glob("wiggle-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A fresh venv with only the wheel installed, and the environment to run it in."""
    env_dir = tmp_path_factory.mktemp("venv") / "v"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--no-deps",
            "-q",
            str(wheel),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env["PYTHONPATH"] = sysconfig.get_paths()["purelib"]
    env["COLUMNS"] = "200"
    return env_dir, env


def _run(installed, args, cwd, timeout=300):
    _, env = installed
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_wheel_holds_every_module_and_preset(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    wanted = [p.relative_to(REPO).as_posix() for p in (REPO / "wiggle").rglob("*.py")]
    wanted += [
        f"wiggle_cli/{p.relative_to(REPO / 'cli').as_posix()}" for p in (REPO / "cli").rglob("*.py")
    ]
    wanted += [
        f"wiggle/profiles/{p.relative_to(REPO / 'profiles').as_posix()}"
        for p in (REPO / "profiles").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    ]
    missing = [w for w in wanted if w not in names]
    assert not missing, missing
    assert not [n for n in names if n.startswith("cli/")], "no top-level cli package"
    # the licence the metadata names ships with it, the same text as the repository's
    (license_file,) = [n for n in names if n.endswith(".dist-info/licenses/LICENSE")]
    text = zipfile.ZipFile(wheel).read(license_file).decode()
    assert text == (REPO / "LICENSE").read_text() and text.startswith("MIT License")
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    assert "License-Expression: MIT" in zipfile.ZipFile(wheel).read(metadata).decode()


def test_installed_wheel_runs_from_any_directory(installed, tmp_path):
    env_dir, _ = installed
    wiggle = str(env_dir / "bin" / "wiggle")
    where = _run(
        installed,
        [
            str(env_dir / "bin" / "python"),
            "-c",
            "import wiggle, wiggle_cli; print(wiggle.__file__)",
        ],
        tmp_path,
    )
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(env_dir), where.stdout

    version = _run(installed, [wiggle, "--version"], tmp_path)
    assert version.returncode == 0, version.stderr
    from wiggle import __version__

    assert version.stdout.strip() == f"wiggle {__version__}"

    listing = _run(installed, [wiggle, "presets"], tmp_path)
    assert listing.returncode == 0, listing.stderr
    for name in ("default", "study-icar2021", "icar2021", "fig3"):
        assert f" {name} " in listing.stdout, listing.stdout

    shown = _run(installed, [wiggle, "presets", "show", "study-icar2021"], tmp_path)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout == (REPO / "profiles" / "study-icar2021.toml").read_text(encoding="utf-8")

    demo = _run(installed, [wiggle, "demo", "d", "--force", "--trials", "4"], tmp_path)
    assert demo.returncode == 0, demo.stdout[-2000:] + demo.stderr[-2000:]
    for name in ("references.toml", "session.h5", "profile.h5", "profile-principal-1khz.csv"):
        assert (tmp_path / "d" / name).stat().st_size > 0, name
    # The demo's parameters are the installed preset, read from inside the package.
    import h5py

    with h5py.File(tmp_path / "d" / "session.h5", "r") as f:
        origin = f.attrs["params"]
    assert str(env_dir) in origin and "study-icar2021.toml" in origin

    # The README's path for an installed copy: the example session out of the presets.
    example = _run(installed, [wiggle, "presets", "show", "fig3"], tmp_path)
    (tmp_path / "fig3.csv").write_text(example.stdout, encoding="utf-8")
    computed = _run(
        installed, [wiggle, "compute", "fig3.csv", "-o", "fig3.h5", "--params", "default"], tmp_path
    )
    assert computed.returncode == 0, computed.stderr
    assert (tmp_path / "fig3.h5").stat().st_size > 0
