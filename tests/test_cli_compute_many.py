"""``wiggle compute A B ... --out-dir DIR --jobs N``: one profile per input, in processes."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from wiggle.compute import compute_profile

ROOT = Path(__file__).resolve().parent.parent
WIGGLE = str(Path(sys.executable).parent / "wiggle")
FIG3 = ROOT / "profiles" / "examples" / "fig3.csv"


def _inputs(tmp_path: Path) -> list[Path]:
    a = tmp_path / "a.csv"
    shutil.copy(FIG3, a)
    b = tmp_path / "b.csv"
    lines = FIG3.read_text().splitlines()
    b.write_text("\n".join(lines[:3] + lines[3:503]) + "\n")  # first 5 s only
    bad = tmp_path / "broken.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"garbage" * 100)
    return [a, bad, b]


def test_many_inputs_in_parallel_keep_the_good_ones(tmp_path):
    inputs = _inputs(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    res = subprocess.run(
        [WIGGLE, "compute", *map(str, inputs), "--out-dir", str(out), "--jobs", "2"],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 1
    errors = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "broken.h5" in errors[0]
    assert sorted(p.name for p in out.iterdir()) == ["a.profile.h5", "b.profile.h5"]
    for name, src in (("a", inputs[0]), ("b", inputs[2])):
        single = tmp_path / f"{name}-single.h5"
        compute_profile(src, single)
        with h5py.File(out / f"{name}.profile.h5", "r") as f, h5py.File(single, "r") as g:
            np.testing.assert_array_equal(f["stiffness"][()], g["stiffness"][()])
            assert f["t"].shape == g["t"].shape


def test_existing_outputs_are_kept_without_force(tmp_path):
    inputs = _inputs(tmp_path)[:1]
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.profile.h5").write_bytes(b"keep me")
    res = subprocess.run(
        [WIGGLE, "compute", str(inputs[0]), "--out-dir", str(out)], capture_output=True, text=True
    )
    assert res.returncode == 1 and "--force" in res.stderr
    assert (out / "a.profile.h5").read_bytes() == b"keep me"


def test_usage_errors(tmp_path):
    a, _, b = _inputs(tmp_path)
    twin = tmp_path / "sub"
    twin.mkdir()
    shutil.copy(a, twin / "a.csv")
    out = tmp_path / "out"
    out.mkdir()
    cases = [
        [str(a), str(b), "-o", str(tmp_path / "x.h5")],  # -o with many inputs
        [str(a)],  # neither -o nor --out-dir
        [str(a), "-o", str(tmp_path / "x.h5"), "--out-dir", str(out)],  # both
        [str(a), str(twin / "a.csv"), "--out-dir", str(out)],  # two outputs of one name
        [str(a), "--out-dir", str(out), "--jobs", "0"],
    ]
    for args in cases:
        res = subprocess.run([WIGGLE, "compute", *args], capture_output=True, text=True)
        assert res.returncode == 2, (args, res.stderr)
    assert not any(out.iterdir())


def _long_inputs(tmp_path: Path, count: int) -> list[Path]:
    """``count`` copies of a 200 s, 1 kHz session CSV: about a second of work each."""
    n = 200_000
    t = np.arange(n) / 1000.0
    marker = np.random.default_rng(0).normal(0.0, 0.01, (n, 3))
    rows = np.column_stack([t, marker, np.zeros((n, 3))])
    first = tmp_path / "in0.csv"
    np.savetxt(
        first,
        rows,
        delimiter=",",
        fmt="%.6g",
        comments="",
        header="t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z",
    )
    inputs = [first]
    for i in range(1, count):
        inputs.append(tmp_path / f"in{i}.csv")
        shutil.copy(first, inputs[-1])
    return inputs


@pytest.mark.parametrize(
    ("sig", "to_group", "status"),
    [(signal.SIGINT, True, 130), (signal.SIGINT, False, 130), (signal.SIGTERM, False, 143)],
)
def test_an_interrupted_batch_stops_at_once(tmp_path, sig, to_group, status):
    # Ctrl-C signals the whole process group (the workers too); `kill` only the parent.
    inputs = _long_inputs(tmp_path, 6)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [WIGGLE, "compute", *map(str, inputs), "--out-dir", str(out), "--jobs", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while not (out.is_dir() and any(p.suffix == ".h5" for p in out.iterdir())):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    if to_group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == status, stderr
    lines = stderr.splitlines()
    assert sum("interrupted" in ln for ln in lines) == 1, stderr
    (said,) = [ln for ln in lines if ln.startswith("finished before the interrupt")]
    written = sorted(p.name for p in out.iterdir())  # temporaries (.part) included
    # What it says it finished is exactly what is there, and the batch did not run on.
    assert written == sorted(
        n.strip(" ,()") for n in said.split("(")[1].split(";")[0].split(",")
    ), stderr
    assert 1 <= len(written) < len(inputs)


def test_a_worker_that_dies_is_one_error_and_leaves_no_temporary(tmp_path, monkeypatch):
    import wiggle.batch as batch

    inputs = _inputs(tmp_path)
    inputs = [inputs[0], inputs[2]]
    real = batch._one

    def dies_on_b(input_path, output, *args):
        if input_path.name == "b.csv":
            temporary = output.with_name(f".{output.name}.abcd1234.part")
            temporary.write_bytes(b"half")  # as a worker killed mid-write leaves it
            os.kill(os.getpid(), signal.SIGKILL)
        return real(input_path, output, *args)

    monkeypatch.setattr(batch, "_one", dies_on_b)  # the forked workers inherit it
    out = tmp_path / "out"
    out.mkdir()
    results = batch.compute_many(inputs, out, jobs=2)
    assert results[0].written and results[0].error is None
    assert "killed by SIGKILL" in results[1].error and not results[1].written
    assert sorted(p.name for p in out.iterdir()) == ["a.profile.h5"]


def test_an_interrupt_after_the_rename_still_reports_the_profile(tmp_path, monkeypatch):
    import wiggle.batch as batch
    import wiggle.files.output as output_module

    inputs = _inputs(tmp_path)
    real_replace = os.replace

    def replace_then_interrupt(src, dst):
        real_replace(src, dst)
        if str(dst).endswith(".profile.h5"):
            raise KeyboardInterrupt  # as a signal right after the rename would

    monkeypatch.setattr(output_module.os, "replace", replace_then_interrupt)
    out = tmp_path / "out"
    out.mkdir()
    seen = []
    with pytest.raises(KeyboardInterrupt):
        batch.compute_many([inputs[0], inputs[2]], out, jobs=1, on_done=seen.append)
    assert [r.output.name for r in seen if r.written] == ["a.profile.h5"]
    assert sorted(p.name for p in out.iterdir()) == ["a.profile.h5"]
