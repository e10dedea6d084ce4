"""``wiggle inspect`` on what the other commands write: exports, sidecars, bags, score reports.

Each summary is checked against the file read independently (h5py, json, csv, numpy).
"""

from __future__ import annotations

import csv
import json
import re
import statistics

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error

#: Its tests share one recorded study (a module fixture): one worker runs them all (pytest
#: -n auto --dist loadgroup), so the study is recorded once, not once per worker.
pytestmark = pytest.mark.xdist_group("inspect-study")


def fact(output: str, label: str, value: str) -> bool:
    """Whether the table row ``label | value`` appears (any box-drawing between them)."""
    return re.search(rf"{re.escape(label)}[\s│|]+{re.escape(value)}", output) is not None


@pytest.fixture(scope="module")
def study(tmp_path_factory, wiggle):
    """A short simulated study with its profile, score reports and exports of each kind."""
    d = tmp_path_factory.mktemp("study")
    res = wiggle("demo", d, "--trials", "4", "--force", timeout=300)
    assert res.returncode == 0, res.stderr
    profile = d / "profile.h5"
    for args in (
        ("--format", "json", "-o", d / "scores.json"),
        ("--format", "csv", "-o", d / "scores.csv"),
        ("--format", "csv", "--summary-only", "-o", d / "summary.csv"),
    ):
        assert wiggle("score", profile, *args).returncode == 0
    for name, fmt in (("e.npz", "npz"), ("e.json", "json"), ("bag", "rosbag2")):
        r = wiggle(
            "export",
            profile,
            "-o",
            d / name,
            "--format",
            fmt,
            "--clamp",
            "--orientation",
            "1,0,0,0",
        )
        assert r.returncode == 0, r.stderr
    return d


def test_score_json(study, wiggle):
    data = json.loads((study / "scores.json").read_text())
    res = wiggle("inspect", study / "scores.json")
    assert res.returncode == 0, res.stderr
    o = res.stdout
    assert "score report" in o
    assert fact(o, "trials", str(len(data["trials"])))
    assert fact(o, "orientation", data["orientation"])
    median = statistics.median(t["size_accuracy_pct"] for t in data["trials"])
    assert fact(o, "median size_accuracy_pct", f"{median:.4g} %")
    assert fact(o, "tests", f"{len(data['tests'])} (")


def test_score_csvs(study, wiggle):
    with (study / "scores.csv").open() as f:
        trials = list(csv.DictReader(f))
    res = wiggle("inspect", study / "scores.csv")
    assert res.returncode == 0, res.stderr
    assert "per trial" in res.stdout
    assert fact(res.stdout, "trials", str(len(trials)))
    participants = {t["participant"] for t in trials}
    assert fact(
        res.stdout, "participants", f"{len(participants)} ({', '.join(sorted(participants))})"
    )

    with (study / "summary.csv").open() as f:
        rows = list(csv.DictReader(f))
    res = wiggle("inspect", study / "summary.csv")
    assert res.returncode == 0, res.stderr
    assert "summary" in res.stdout
    assert fact(res.stdout, "summary rows", str(len(rows)))
    factors = sorted({r["factor"] for r in rows} - {"all"})
    assert fact(res.stdout, "factors", ", ".join(factors))


def test_npz_and_its_sidecar(study, wiggle):
    with np.load(study / "e.npz") as z:
        n = len(z["t"])
        t0, t1 = z["t"][0], z["t"][-1]
        shape = "x".join(map(str, z["stiffness"].shape))
    res = wiggle("inspect", study / "e.npz")
    assert res.returncode == 0, res.stderr
    assert "export (npz v1)" in res.stdout
    assert fact(res.stdout, "samples", str(n))
    assert f"stiffness {shape}" in res.stdout
    assert fact(res.stdout, "time span", f"{t0:.6g} – {t1:.6g} s")

    meta = json.loads((study / "e.npz.meta.json").read_text())
    res = wiggle("inspect", study / "e.npz.meta.json")
    assert res.returncode == 0, res.stderr
    assert "export sidecar" in res.stdout
    assert fact(res.stdout, "target", meta["target"]["name"])
    assert fact(res.stdout, "checks", meta["checks"]["verdict"])
    assert fact(res.stdout, "output", f"{study / 'e.npz'} (present)")


def test_json_export_and_csv_export(study, wiggle):
    data = json.loads((study / "e.json").read_text())
    res = wiggle("inspect", study / "e.json")
    assert res.returncode == 0, res.stderr
    assert fact(res.stdout, "samples", str(len(data["t"])))
    csv_export = study / "profile-principal-1khz.csv"
    lines = csv_export.read_text().splitlines()
    res = wiggle("inspect", csv_export)
    assert res.returncode == 0, res.stderr
    assert "csv (principal)" in res.stdout
    assert fact(res.stdout, "samples", str(len(lines) - 1))
    t_last = float(lines[-1].split(",")[0])
    assert fact(res.stdout, "time span", f"0 – {t_last:.6g} s")


def test_ros2_bag_directory(study, wiggle):
    with h5py.File(study / "profile.h5") as f:
        n = len(f["t"])
        span = float(f["t"][-1] - f["t"][0])
    # the bag ends with its last sample held (export's --hold, 2 s by default)
    meta = json.loads((study / "bag" / "wiggle.meta.json").read_text())
    held = meta["hold"]["samples"]
    assert held > 0
    n += held
    span += held / meta["time"]["output_rate_hz"]
    res = wiggle("inspect", study / "bag")
    assert res.returncode == 0, res.stderr
    o = res.stdout
    assert "ROS 2 bag" in o
    assert fact(o, "topic /wiggle/equilibrium_pose", f"geometry_msgs/msg/PoseStamped, {n} messages")
    assert fact(o, "topic /wiggle/stiffness", f"std_msgs/msg/Float64MultiArray, {n} messages")
    assert fact(o, "messages", str(3 * n))
    assert f"({span:.3f} s)" in o
    assert fact(o, "storage", "sqlite3")


def test_ros1_bag(tmp_path, wiggle):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    Float64 = store.types["std_msgs/msg/Float64"]
    path = tmp_path / "x.bag"
    t0 = 1_765_000_000 * 10**9
    with Writer(path) as w:
        conn = w.add_connection("/k", Float64.__msgtype__, typestore=store)
        for i in range(5):
            w.write(
                conn,
                t0 + i * 10**8,
                store.serialize_ros1(Float64(data=float(i)), Float64.__msgtype__),
            )
    res = wiggle("inspect", path)
    assert res.returncode == 0, res.stderr
    assert "ROS 1 bag" in res.stdout
    assert fact(res.stdout, "topic /k", "std_msgs/msg/Float64, 5 messages")
    assert "(0.400 s)" in res.stdout and "2025-12-06T05:46:40" in res.stdout


def test_unknown_json_and_directory(tmp_path, wiggle):
    (tmp_path / "x.json").write_text('{"a": 1}')
    assert_one_line_error(wiggle("inspect", tmp_path / "x.json"), "x.json", "neither")
    (tmp_path / "bad.json").write_text("{")
    assert_one_line_error(wiggle("inspect", tmp_path / "bad.json"), "bad.json", "not valid JSON")
    (tmp_path / "d").mkdir()
    assert_one_line_error(wiggle("inspect", tmp_path / "d"), "is a directory", "metadata.yaml")
    (tmp_path / "z.npz").write_bytes(b"not a zip")
    assert_one_line_error(wiggle("inspect", tmp_path / "z.npz"), "z.npz", "NPZ")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    assert_one_line_error(wiggle("inspect", tmp_path / "other.npz"), "other.npz", "meta")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metadata.yaml").write_text("nonsense: [")
    assert_one_line_error(wiggle("inspect", tmp_path / "broken"), "broken", "ROS 2 bag")
