"""Shared fixtures: independent reference computations, sample sessions, the CLI runner.

The reference helpers here are written straight from DESIGN.md section 1 (eq. 2 as
``np.cov(bias=True)`` per window, eq. 3 as ``np.linalg.eigh``, eq. 5 corrected as an explicit
three-case function, eqs. 6-8 per eigenvalue). They deliberately share no code with
``wiggle`` so that a test comparing the two can fail.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run, so that the suite passes or fails
# for the code and not for the draw (a new draw once failed CI on an old bug).
# HYPOTHESIS_PROFILE=explore draws new examples, to look for new failures.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

# MuJoCo picks its OpenGL backend when first imported, and test modules import it before the
# library would choose: headless, that is EGL (Mesa's software one here), as the CLI chooses.
if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parent.parent
FIG3_CSV = REPO / "profiles" / "examples" / "fig3.csv"
PRESETS = sorted((REPO / "profiles").glob("*.toml")) + sorted(
    (REPO / "profiles" / "references").glob("*.toml")
)

# The paper's values (DESIGN.md section 1), written out here independently of wiggle.params.
PAPER = {
    "sigma_min": 0.0707,
    "sigma_max": 0.3,
    "k_min": 100.0,
    "k_max": 1000.0,
}


# --------------------------------------------------------------------------------------
# Independent reference implementation of the method
# --------------------------------------------------------------------------------------


def ref_gamma(sigma: float, smin: float, smax: float, kmin: float, kmax: float) -> float:
    """Eq. 5 corrected (small wiggles -> high stiffness), one value, three explicit cases."""
    if sigma <= smin:
        return kmax
    if sigma >= smax:
        return kmin
    return kmax - (kmax - kmin) * (sigma - smin) / (smax - smin)


@dataclass
class RefWindow:
    cov: np.ndarray  # (3, 3) population covariance of the window
    lam: np.ndarray  # (3,) eigenvalues, ascending
    q: np.ndarray  # (3, 3) eigenvectors (columns)
    sigma: np.ndarray  # (3,) sqrt(max(lam, 0)), ascending
    gamma: np.ndarray  # (3,) gamma(sigma), in eigh order
    k: np.ndarray  # (3, 3) Q diag(gamma) Q^T
    c: np.ndarray  # (3,) clip(sigma, smin, smax), descending


def ref_window(window: np.ndarray, smin, smax, kmin, kmax) -> RefWindow:
    """The method on one window of perturbations (L, 3), computed the plain way."""
    cov = np.cov(np.asarray(window, dtype=float).T, bias=True)
    lam, q = np.linalg.eigh(cov)
    sigma = np.sqrt(np.maximum(lam, 0.0))
    gamma = np.array([ref_gamma(s, smin, smax, kmin, kmax) for s in sigma])
    k = q @ np.diag(gamma) @ q.T
    c = np.sort(np.clip(sigma, smin, smax))[::-1]
    return RefWindow(cov, lam, q, sigma, gamma, k, c)


def ref_stiffness(p: np.ndarray, window: int, smin, smax, kmin, kmax) -> np.ndarray:
    """(N, 3, 3) K for every sample: K_max I during warm-up, else the window's K."""
    p = np.asarray(p, dtype=float)
    out = np.empty((len(p), 3, 3))
    for i in range(len(p)):
        if i < window - 1:
            out[i] = kmax * np.eye(3)
        else:
            out[i] = ref_window(p[i - window + 1 : i + 1], smin, smax, kmin, kmax).k
    return out


def ref_cov(p: np.ndarray, window: int) -> np.ndarray:
    """(N, 3, 3) per-window np.cov(bias=True), NaN during warm-up."""
    p = np.asarray(p, dtype=float)
    out = np.full((len(p), 3, 3), np.nan)
    for i in range(window - 1, len(p)):
        out[i] = np.cov(p[i - window + 1 : i + 1].T, bias=True)
    return out


def method_args(m) -> tuple[float, float, float, float]:
    """(sigma_min, sigma_max, k_min, k_max) of a MethodParams, for the ref_* helpers."""
    return (m.sigma_min_m, m.sigma_max_m, m.k_min_n_per_m, m.k_max_n_per_m)


# --------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------


def write_csv(path: Path, header: str, rows: np.ndarray | list, comments: tuple[str, ...] = ()):
    """A session CSV: optional comment lines, the header, one row per sample."""
    with open(path, "w") as f:
        for c in comments:
            f.write(f"# {c}\n")
        f.write(header + "\n")
        for r in rows:
            f.write(",".join(repr(float(v)) for v in r) + "\n")
    return path


def wiggle_session_csv(path: Path, n: int = 350, seed: int = 1, rate: float = 100.0) -> Path:
    """A base-frame session CSV with a random wiggle of ~0.15 m std around a moving point."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    ee = np.column_stack([0.5 + 0.01 * t, 0.1 * np.sin(t), 0.4 + 0 * t])
    p = rng.normal(scale=[0.2, 0.1, 0.03], size=(n, 3))
    marker = ee - p
    return write_csv(
        path,
        "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
        np.column_stack([t, marker, ee]),
        comments=("test session",),
    )


def make_samples(n: int = 300, seed: int = 0, rate: float = 100.0, with_optional: bool = True):
    """Samples with every field filled with distinctive non-zero values."""
    from wiggle.files.session import Samples

    rng = np.random.default_rng(seed)
    t = 2.0 + np.arange(n) / rate
    ee = np.column_stack([0.5 + 0.001 * np.arange(n), np.full(n, -0.2), np.full(n, 0.3)])
    marker = ee - rng.normal(scale=0.12, size=(n, 3))
    if not with_optional:
        return Samples(t=t, marker=marker, ee=ee)
    buttons = np.zeros(n, dtype=np.uint32)
    buttons[n // 3 : n // 3 + 5] = 1
    buttons[2 * n // 3 : 2 * n // 3 + 5] = 3
    buttons[n // 2] = 2
    return Samples(
        t=t,
        marker=marker,
        ee=ee,
        device=rng.normal(scale=0.01, size=(n, 3)),
        buttons=buttons,
        stiffness=rng.uniform(100, 1000, size=(n, 3, 3)),
        force=rng.normal(scale=0.3, size=(n, 3)),
    )


@pytest.fixture
def session_file(tmp_path):
    """A complete session .h5 (300 samples, every field, two trials, a reference set)."""
    from wiggle.files.session import Session, SessionInfo, events_from_buttons, write_session
    from wiggle.params import Params

    samples = make_samples()
    events = events_from_buttons(samples.t, samples.buttons)
    info = SessionInfo(source="sim", rate_hz=100.0, participant="P07", seed=42)
    refs = {"name": "t", "reference": [{"id": "r1", "axes": [0.2, 0.1, 0.08]}]}
    path = tmp_path / "session.h5"
    write_session(path, Session(samples, info, events, refs), Params())
    return path


# --------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------


def wiggle_executable() -> str:
    exe = Path(sys.executable).parent / "wiggle"
    if exe.exists():
        return str(exe)
    found = shutil.which("wiggle")
    if found is None:
        pytest.skip("the wiggle console script is not installed")
    return found


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture(scope="session")
def wiggle():
    """Run the real ``wiggle`` console script: ``wiggle(*args, cwd=..., limit=...) -> Result``;
    ``limit``: a file-size limit for the command, bytes (RLIMIT_FSIZE: a full disk)."""
    exe = wiggle_executable()
    env = dict(os.environ, COLUMNS="250", NO_COLOR="1", TERM="dumb")

    def run(*args, cwd=None, timeout: float = 120, limit: int | None = None) -> Result:
        def set_limit() -> None:
            import resource

            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        proc = subprocess.run(
            [exe, *map(str, args)],
            capture_output=True,
            text=True,
            cwd=cwd,
            env=env,
            timeout=timeout,
            preexec_fn=set_limit if limit is not None else None,
        )
        return Result(proc.returncode, proc.stdout, proc.stderr)

    return run


def assert_one_line_error(res: Result, *needles: str) -> str:
    """Exit 1, exactly one stderr line ``error: ...`` containing every needle, no traceback."""
    assert res.returncode == 1, (res.returncode, res.stdout, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith("error: "), line
    for n in needles:
        assert n in line, (n, line)
    return line


def fig3_sigma() -> float:
    """sigma for 600 N/m by eq. 5 corrected, from the paper's values."""
    return PAPER["sigma_min"] + (PAPER["k_max"] - 600.0) / (PAPER["k_max"] - PAPER["k_min"]) * (
        PAPER["sigma_max"] - PAPER["sigma_min"]
    )


assert math.isclose(fig3_sigma(), 0.172611, abs_tol=1e-6)


#: Tests that take minutes alone: started first, so that with ``pytest -n auto`` one worker
#: runs them while the others share the rest, instead of the suite waiting for them at its end.
LONGEST_FIRST = ("tests/test_readme.py::test_the_examples_run_in_order_in_one_directory",)


def pytest_collection_modifyitems(config, items):
    first = [item for item in items if item.nodeid in LONGEST_FIRST]
    if first:
        items[:] = first + [item for item in items if item.nodeid not in LONGEST_FIRST]
