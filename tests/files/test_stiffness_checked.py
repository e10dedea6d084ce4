"""No command takes or writes a K an operator must not feel: every reader of a profile checks
each K (symmetric, positive definite, inside the file's own bounds) in one place, and the
whole-profile writer refuses one."""

from __future__ import annotations

import dataclasses

import h5py
import numpy as np
import pytest
from conftest import assert_one_line_error, wiggle_session_csv

from wiggle.compute import compute_profile
from wiggle.errors import InputError
from wiggle.files.profile import read_profile, write_profile


@pytest.fixture
def profiles(tmp_path):
    good = tmp_path / "good.h5"
    compute_profile(wiggle_session_csv(tmp_path / "s.csv", n=300), good)
    bad = {}
    for name, k in (
        ("negative", np.diag([500.0, -20.0, 300.0])),  # a negative eigenvalue
        ("asymmetric", np.array([[500.0, 90.0, 0.0], [-90.0, 500.0, 0.0], [0.0, 0.0, 500.0]])),
        ("above", np.diag([500.0, 5000.0, 300.0])),  # above the file's K_max 1000 N/m
    ):
        path = tmp_path / f"{name}.h5"
        path.write_bytes(good.read_bytes())
        with h5py.File(path, "r+") as f:
            f["stiffness"][150] = k
        bad[name] = path
    return tmp_path, good, bad


@pytest.mark.parametrize("name", ["negative", "asymmetric", "above"])
def test_every_command_refuses_a_profile_with_a_k_it_must_not_feel(profiles, wiggle, name):
    d, good, bad = profiles
    path = bad[name]
    for args in (
        ("edit", path, "-o", d / "e.h5", "--trim", "0:2"),
        ("edit", path, "-o", d / "e.h5", "--smooth", "0.5"),  # was a LinAlgError traceback
        ("edit", good, "-o", d / "e.h5", "--splice", f"{path}@0.5:2.5"),
        ("record", "-o", d / "r.h5", "--fast", "--duration", "2", "--prior", path),
        ("export", path, "-o", d / "k.csv", "--format", "matrix"),
        ("compose", path, good, "-o", d / "c.h5"),
    ):
        res = wiggle(*args)
        assert_one_line_error(res, str(path), "dataset /stiffness, row 150")
    assert not [p.name for p in d.iterdir() if p.name in ("e.h5", "r.h5", "k.csv", "c.h5")]


def test_the_writer_refuses_a_k_it_must_not_feel(profiles, tmp_path):
    _, good, _ = profiles
    p = read_profile(good)
    k = p.stiffness.copy()
    k[10] = np.diag([500.0, -1.0, 300.0])
    with pytest.raises(InputError, match="not positive definite"):
        write_profile(tmp_path / "out.h5", dataclasses.replace(p, stiffness=k))
    assert not (tmp_path / "out.h5").exists()
