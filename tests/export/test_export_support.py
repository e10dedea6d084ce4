"""Helpers shared by the export tests: crafted profiles and a local ``export`` app.

The module holds no tests; its name matches ``test_export*`` only to stay within the files the
export work owns.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import typer
from typer.testing import CliRunner

from wiggle.files.profile import ProfileInfo, ProfileWriter
from wiggle.params import Params


def rot_z(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def write_profile(
    path: Path,
    t: np.ndarray,
    stiffness: np.ndarray,
    position: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    params: Params | None = None,
    rate_hz: float | None = None,
) -> Path:
    """A profile file holding exactly the given samples (axes/rotation are placeholders)."""
    n = len(t)
    if position is None:
        position = np.column_stack([0.5 + 0.01 * t, 0.1 * np.sin(t), 0.4 + 0.0 * t])
    if valid is None:
        valid = np.ones(n, dtype=bool)
    params = params or Params()
    rate = (
        rate_hz if rate_hz is not None else (1.0 / float(np.median(np.diff(t))) if n > 1 else 100.0)
    )
    info = ProfileInfo(
        source_file="crafted.csv",
        source_sha256="0" * 64,
        rate_hz=rate,
        window_samples=params.method.window_samples(),
        params=params.to_dict(),
    )
    w = ProfileWriter(path, info)
    w.append(
        t=np.asarray(t, dtype=float),
        position=np.asarray(position, dtype=float),
        stiffness=np.asarray(stiffness, dtype=float),
        axes=np.full((n, 3), 0.1),
        rotation=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        valid=np.asarray(valid, dtype=bool),
        haptic_stiffness=np.asarray(stiffness, dtype=float) / 100.0,
    )
    w.finish([], None)
    return path


def smooth_profile(path: Path, n: int = 300, rate: float = 100.0, seed: int = 0) -> Path:
    """A slowly varying, fully anisotropic, rotating profile within [100, 1000] N/m, with a
    warm-up prefix of K_max I (like ``compute`` makes)."""
    t = np.arange(n) / rate
    k = np.empty((n, 3, 3))
    warm = n // 10
    for i, ti in enumerate(t):
        r = rot_z(0.6 * ti) @ rot_x(0.3 * ti)
        g = np.array([300 + 100 * np.sin(ti), 550 + 80 * np.cos(0.7 * ti), 900.0])
        k[i] = r @ np.diag(g) @ r.T
    k[:warm] = 1000.0 * np.eye(3)
    valid = np.arange(n) >= warm
    return write_profile(path, t, k, valid=valid, rate_hz=rate)


def step_profile(path: Path, n: int = 200, rate: float = 100.0, t_step: float = 1.0) -> Path:
    """Isotropic 200 N/m, jumping to 1000 N/m at ``t_step``: breaks the stability condition."""
    t = np.arange(n) / rate
    g = np.where(t < t_step - 1e-9, 200.0, 1000.0)
    k = g[:, None, None] * np.eye(3)
    return write_profile(path, t, k, rate_hz=rate)


def export_app() -> typer.Typer:
    """A local typer app whose only command is ``export``."""
    from wiggle_cli.export import export

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    app.command()(export)
    return app


def invoke(*args: object):
    """Run the local app in-process; returns the CliRunner result."""
    runner = CliRunner()
    return runner.invoke(export_app(), [str(a) for a in args], env={"COLUMNS": "200"})


APP_SCRIPT = """
import typer
from wiggle_cli.console import run_main
from wiggle_cli.export import export
app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
app.command()(export)
run_main(app)
"""


def run_cli(*args: object, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run the local app in a subprocess through ``wiggle_cli.console.run_main``."""
    env = dict(os.environ, COLUMNS="200", NO_COLOR="1", TERM="dumb")
    return subprocess.run(
        [sys.executable, "-c", APP_SCRIPT, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=120,
    )
