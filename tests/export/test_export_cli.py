"""``wiggle export`` as a command: refusals (exit 1, one ``error:`` line, nothing written),
``--clamp``, targets, ``--check-only``, overwriting, option errors. Exit codes and error lines
are checked in a subprocess through ``wiggle_cli.console.run_main``; the rest in-process."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest
import scipy.linalg
from conftest import FIG3_CSV
from test_export_support import (
    invoke,
    rot_z,
    run_cli,
    smooth_profile,
    step_profile,
    write_profile,
)

from wiggle.compute import compute_profile
from wiggle.export.damping import damping_scalar_mass
from wiggle.export.stability import kronander_billard
from wiggle.files.profile import read_profile
from wiggle.params import Params


def one_error_line(proc, *needles):
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ")
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def step(tmp_path_factory):
    return step_profile(tmp_path_factory.mktemp("step") / "step.h5")


@pytest.fixture(scope="module")
def stiff(tmp_path_factory):
    """Up to 4000 N/m along x, with parameters allowing it (K_max = 5000 N/m)."""
    n = 50
    t = np.arange(n) / 100.0
    g = np.column_stack([np.linspace(2000.0, 4000.0, n), np.full(n, 500.0), np.full(n, 300.0)])
    k = np.einsum("nj,ij->nij", g, np.eye(3))
    params = Params().with_method(k_max_n_per_m=5000.0)
    return write_profile(tmp_path_factory.mktemp("stiff") / "stiff.h5", t, k, params=params)


def test_stiffness_jump_refused_with_spans_and_nothing_written(step, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    proc = run_cli(step, "-o", out / "k.csv", "--format", "matrix")
    line = one_error_line(proc, str(step), "refused, nothing written", "stability", "0.990-1.000 s")
    assert "--clamp" in line
    assert os.listdir(out) == []


def test_clamp_makes_the_jump_exportable_and_reports_the_change(step, tmp_path):
    out = tmp_path / "k.csv"
    res = invoke(step, "-o", out, "--format", "matrix", "--clamp")
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "k.csv.meta.json").read_text())
    clamp = meta["clamp"]
    assert clamp["eigenvalue_clamp"]["samples"] == 0
    limited = clamp["rate_limit"]
    assert limited["samples"] > 0 and 0 < limited["max_change_n_per_m"] <= 800.0
    assert limited["spans_s"][0][0] == pytest.approx(1.0)
    assert f"{limited['samples']} samples, largest change" in res.output
    # read back: the exported K, D satisfy the condition, and differ where reported
    with open(out, newline="") as f:
        rows = np.array(list(csv.reader(f))[1:], dtype=float)
    t, k, d = rows[:, 0], rows[:, 4:13].reshape(-1, 3, 3), rows[:, 13:22].reshape(-1, 3, 3)
    assert kronander_billard(t, k, d).stable
    np.testing.assert_allclose(d, damping_scalar_mass(k, 1.0, 1.0), rtol=1e-10)
    original = np.where(t < 1.0 - 1e-9, 200.0, 1000.0)
    changed = np.abs(k[:, 0, 0] - original) > 0
    assert changed.sum() == limited["samples"]
    assert np.abs(k[:, 0, 0] - original).max() == pytest.approx(limited["max_change_n_per_m"])
    assert meta["checks"]["verdict"] == "pass" and meta["checks"]["margin"] < 0


def test_target_bounds_refused_then_clamped(stiff, tmp_path):
    proc = run_cli(stiff, "-o", tmp_path / "k.csv", "--format", "matrix", "--target", "mayr")
    one_error_line(proc, "bounds mayr [0, 1500] N/m", "above 1500", "--clamp")
    assert list(tmp_path.iterdir()) == []
    assert (
        invoke(
            stiff, "-o", tmp_path / "kuka.csv", "--format", "matrix", "--target", "kuka"
        ).exit_code
        == 0
    )
    res = invoke(
        stiff, "-o", tmp_path / "f.csv", "--format", "diagonal", "--target", "kuka", "--clamp"
    )
    assert res.exit_code == 0, res.output
    res = invoke(
        stiff,
        *("-o", tmp_path / "m.csv", "--format", "diagonal", "--target", "mayr", "--clamp"),
        *("--filter-time-constant", "0"),  # the clamp's own count, no start-up ramp
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "m.csv.meta.json").read_text())
    ec = meta["clamp"]["eigenvalue_clamp"]
    assert ec["max_change_n_per_m"] == pytest.approx(2500.0)  # 4000 down to 1500
    assert ec["samples"] == 50  # 2000..4000: every sample is above 1500
    with open(tmp_path / "m.csv", newline="") as f:
        rows = np.array(list(csv.reader(f))[1:], dtype=float)
    assert rows[:, 4].max() == pytest.approx(1500.0)


def test_fzi_takes_diagonal_stiffness_only(tmp_path):
    n = 20
    t = np.arange(n) / 100.0
    r = rot_z(0.5)
    src = write_profile(
        tmp_path / "rot.h5", t, np.stack([r @ np.diag([200.0, 500.0, 800.0]) @ r.T] * n)
    )
    res = invoke(src, "-o", tmp_path / "m.csv", "--format", "matrix", "--target", "fzi")
    assert res.exit_code == 1 and "diagonal stiffness only" in str(res.exception)
    assert not (tmp_path / "m.csv").exists()
    res = invoke(
        src, "-o", tmp_path / "d.csv", "--format", "diagonal", "--target", "fzi", "--diagonal-only"
    )
    assert res.exit_code == 0, res.output


def test_kuka_refuses_a_damping_ratio_above_one(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=50)
    res = invoke(
        src, "--check-only", "--format", "principal", "--target", "kuka", "--damping-ratio", "1.5"
    )
    assert res.exit_code == 1
    assert "damping ratio kuka [0.1, 1]" in res.output


def test_check_only_writes_nothing_and_prints_verdict(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=80)
    before = sorted(os.listdir(tmp_path))
    proc = run_cli(
        src, "--check-only", "--format", "matrix", "-o", tmp_path / "x.csv", "--rate", "1000"
    )
    assert proc.returncode == 0, proc.stderr
    assert "verdict" in proc.stdout and "pass, margin -" in proc.stdout
    assert sorted(os.listdir(tmp_path)) == before
    res = invoke(
        tmp_path / "s.h5", "--check-only", "--format", "rosbag2", "--orientation", "1,0,0,0"
    )
    assert res.exit_code == 0 and sorted(os.listdir(tmp_path)) == before


def test_check_only_of_a_failing_profile_exits_1(step, tmp_path):
    proc = run_cli(step, "--check-only", "--format", "principal")
    one_error_line(proc, "checks failed", "stability", "0.990-1.000 s")
    assert "FAILED" in proc.stdout and "verdict" in proc.stdout


def test_existing_output_is_not_overwritten_without_force(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=40)
    out = tmp_path / "k.csv"
    out.write_text("keep me\n")
    proc = run_cli(src, "-o", out, "--format", "matrix")
    one_error_line(proc, str(out), "already exists", "--force")
    assert out.read_text() == "keep me\n"
    assert not (tmp_path / "k.csv.meta.json").exists()
    assert invoke(src, "-o", out, "--format", "matrix", "--force").exit_code == 0
    assert out.read_text().startswith("t,x,y,z,k_xx")
    # the bag directory likewise
    bag = tmp_path / "bag"
    assert invoke(src, "-o", bag, "--format", "rosbag2", "--orientation", "1,0,0,0").exit_code == 0
    first = (bag / "wiggle.meta.json").read_text()
    res = invoke(src, "-o", bag, "--format", "rosbag2", "--orientation", "1,0,0,0")
    assert res.exit_code == 1 and "already exists" in str(res.exception)
    assert (
        invoke(
            src,
            "-o",
            bag,
            "--format",
            "rosbag2",
            "--orientation",
            "1,0,0,0",
            "--force",
            "--frame-id",
            "map",
        ).exit_code
        == 0
    )
    assert (
        json.loads((bag / "wiggle.meta.json").read_text())["frame_id"]
        == "map"
        != json.loads(first)["frame_id"]
    )
    leftovers = [p for p in os.listdir(tmp_path) if p.startswith(".")]
    assert leftovers == []


def test_option_errors(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=40)
    inertia = tmp_path / "m.csv"
    inertia.write_text("1,0,0\n0,2,0\n0,0,3\n")
    res = invoke(
        src, "-o", tmp_path / "k.csv", "--format", "matrix", "--mass", "2", "--inertia", inertia
    )
    assert res.exit_code == 2
    res = invoke(src, "-o", tmp_path / "k.csv", "--format", "matrix", "--rate", "-5")
    assert res.exit_code == 2
    assert invoke(src, "--format", "matrix").exit_code == 2  # neither -o nor --check-only
    bad = tmp_path / "bad.json"
    bad.write_text("[[1, 2, 0], [2, 1, 0], [0, 0, 1]]")  # symmetric, not positive definite
    proc = run_cli(src, "-o", tmp_path / "k.csv", "--format", "matrix", "--inertia", bad)
    one_error_line(proc, str(bad), "positive definite")
    assert not (tmp_path / "k.csv").exists()


def test_inertia_file_gives_double_diagonalisation_damping(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=40)
    inertia = tmp_path / "m.json"
    inertia.write_text(json.dumps({"inertia": [[2.0, 0.3, 0.0], [0.3, 1.5, 0.1], [0.0, 0.1, 1.0]]}))
    res = invoke(
        src,
        "-o",
        tmp_path / "k.json",
        "--format",
        "json",
        "--inertia",
        inertia,
        "--damping-ratio",
        "0.7",
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "k.json").read_text())
    assert doc["meta"]["damping"]["model"].startswith("double diagonalisation")
    m = np.array(doc["meta"]["damping"]["inertia_kg"])
    k, d = np.array(doc["stiffness"]), np.array(doc["damping"])
    lam, v = scipy.linalg.eigh(k[-1], m)
    q = np.linalg.inv(v)
    np.testing.assert_allclose(d[-1], q.T @ np.diag(1.4 * np.sqrt(lam)) @ q, rtol=1e-9)


def test_valid_only_drops_the_warm_up_and_time_scale_slows_down(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=100)  # 10 warm-up samples
    out = tmp_path / "v.csv"
    res = invoke(src, "-o", out, "--format", "matrix", "--valid-only", "--time-scale", "2")
    assert res.exit_code == 0, res.output
    with open(out, newline="") as f:
        rows = np.array(list(csv.reader(f))[1:], dtype=float)
    assert len(rows) == 90
    np.testing.assert_allclose(rows[:, 0], 2.0 * np.arange(10, 100) / 100.0)
    meta = json.loads((tmp_path / "v.csv.meta.json").read_text())
    assert meta["time"]["time_scale"] == 2.0 and meta["time"]["output_rate_hz"] == pytest.approx(
        50.0
    )
    assert meta["samples"]["warmup_samples"] == 0


def test_fig3_end_to_end_passes_for_mayr(tmp_path):
    prof = tmp_path / "fig3.h5"
    compute_profile(FIG3_CSV, prof)
    res = invoke(
        prof,
        "-o",
        tmp_path / "fig3.csv",
        "--format",
        "diagonal",
        "--target",
        "mayr",
        "--rate",
        "500",
    )
    # Mayr's controller starts at 200 N/m and filters up to the warm-up's K_max: the
    # executed K rises faster than its damping allows, refused with the way out named.
    assert res.exit_code == 1 and "--ramp-in" in str(res.exception), res.output
    assert "as executed" in str(res.exception)
    res = invoke(
        prof,
        "-o",
        tmp_path / "fig3.csv",
        "--format",
        "diagonal",
        "--target",
        "mayr",
        *("--rate", "500", "--ramp-in", "1"),
    )
    assert res.exit_code == 0, res.output
    meta = json.loads((tmp_path / "fig3.csv.meta.json").read_text())
    assert meta["checks"]["verdict"] == "pass"
    # 1 s at 500 Hz before the profile's first sample, from 200 N/m to its first K
    assert meta["ramp_in"]["samples"] == 500 and meta["ramp_in"]["from_stiffness_n_per_m"] == 200
    assert meta["executed"]["initial_state"]["stiffness_n_per_m"] == 200.0
    with open(tmp_path / "fig3.csv", newline="") as f:
        rows = np.array(list(csv.reader(f))[1:], dtype=float)
    first = read_profile(prof)
    np.testing.assert_allclose(rows[0, 0], first.t[0] - 1.0, atol=1e-12)
    np.testing.assert_allclose(rows[0, 4:7], 200.0)  # kx, ky, kz at the ramp's start
    np.testing.assert_allclose(rows[500, 4:7], np.diagonal(first.stiffness[0]), rtol=1e-12)
    steps = np.diff(rows[:501, 4])
    np.testing.assert_allclose(steps, steps[0], rtol=1e-9)  # linear
    assert meta["samples"]["warmup_samples"] > 0  # warm-up kept by default
    assert meta["time"]["output_rate_hz"] == 500.0
    assert "usually runs" not in res.output  # 500 Hz is mayr's update_frequency


def one_usage_line(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


@pytest.mark.parametrize(
    ("name", "fmt", "needles"),
    [
        ("x.csv", "npz", ("npz writes .npz", "x.csv")),
        ("x.npz", "matrix", ("matrix writes .csv", "x.npz")),
        ("x.json", "rosbag2", ("rosbag2 writes a directory",)),
        ("bag", "json", ("json writes .json", "no suffix", "rosbag2 would")),
        ("x.h5", "principal", ("principal writes .csv",)),
    ],
)
def test_suffix_contradicting_format_is_a_usage_error(tmp_path, name, fmt, needles):
    src = smooth_profile(tmp_path / "s.h5", n=40)
    proc = run_cli(src, "-o", tmp_path / name, "--format", fmt)
    one_usage_line(proc, "--format", *needles)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.h5"]


@pytest.mark.parametrize(
    ("name", "fmt"), [("k.json", "json"), ("k.npz", "npz"), ("kbag", "rosbag2")]
)
def test_format_follows_from_the_suffix(tmp_path, name, fmt):
    src = smooth_profile(tmp_path / "s.h5", n=40)
    res = invoke(src, "-o", tmp_path / name, "--orientation", "1,0,0,0")
    assert res.exit_code == 0, res.output
    sidecar = tmp_path / ("kbag/wiggle.meta.json" if fmt == "rosbag2" else name + ".meta.json")
    assert json.loads(sidecar.read_text())["encoding"] == fmt


def test_no_format_and_an_ambiguous_suffix(tmp_path):
    src = smooth_profile(tmp_path / "s.h5", n=40)
    one_usage_line(run_cli(src, "-o", tmp_path / "k.csv"), "matrix, principal, diagonal")
    one_usage_line(run_cli(src, "-o", tmp_path / "k.txt"), "no format writes .txt")
    one_usage_line(run_cli(src, "--check-only"), "give the format")
    # A suffix wiggle does not know is the user's business when the format is given.
    assert invoke(src, "-o", tmp_path / "k.txt", "--format", "matrix").exit_code == 0
    assert (tmp_path / "k.txt").read_text().startswith("t,x,y,z,k_xx")
