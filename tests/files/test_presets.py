"""Presets by name: listing, resolution (a path wins), errors, ``wiggle presets``."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from conftest import REPO, assert_one_line_error

from wiggle.errors import InputError
from wiggle.files.parameters import load_params
from wiggle.files.presets import find_preset, list_presets, presets_root, resolve
from wiggle.study.references import across_conditions, first_repetitions, load_reference_set

SHIPPED = {
    "default": ("params", REPO / "profiles" / "default.toml"),
    "study-icar2021": ("params", REPO / "profiles" / "study-icar2021.toml"),
    "icar2021": ("references", REPO / "profiles" / "references" / "icar2021.toml"),
    "fig3": ("example", REPO / "profiles" / "examples" / "fig3.csv"),
    "panda": ("robot", REPO / "profiles" / "robots" / "panda.xml"),
}


def test_every_shipped_file_is_a_preset_with_a_summary():
    found = {p.name: p for p in list_presets()}
    assert set(found) == set(SHIPPED)
    for name, (kind, path) in SHIPPED.items():
        assert found[name].kind == kind
        assert found[name].path.read_bytes() == path.read_bytes()
        assert found[name].summary
    # Names are unique across kinds, so `wiggle presets show NAME` needs no kind.
    assert len(found) == len(list_presets())


def test_the_checkout_reads_its_own_profiles_folder():
    # Editable install: the one copy in the repository, not a second one.
    assert presets_root().resolve() == (REPO / "profiles").resolve()


def test_a_name_loads_the_same_values_as_the_file():
    assert (
        load_params("study-icar2021").to_dict()["method"]
        == load_params(SHIPPED["study-icar2021"][1]).to_dict()["method"]
    )
    by_name = load_reference_set("icar2021")
    by_path = load_reference_set(SHIPPED["icar2021"][1])
    assert [r.id for r in by_name.references] == [r.id for r in by_path.references]
    raw = tomllib.loads(SHIPPED["study-icar2021"][1].read_text())
    assert load_params("study-icar2021").method.sigma_max_m == raw["method"]["sigma_max_m"]


def test_an_existing_path_wins_over_a_preset_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("default").write_text("[method]\nrate_hz = 50.0\n")
    assert resolve("default", "params") == Path("default")
    assert load_params("default").method.rate_hz == 50.0


def test_kinds_do_not_mix():
    with pytest.raises(InputError, match=r"no reference-set preset named 'default'.*icar2021"):
        load_reference_set("default")
    with pytest.raises(InputError, match="no parameter preset named 'icar2021'"):
        load_params("icar2021")


def test_something_that_looks_like_a_path_stays_a_path(tmp_path):
    with pytest.raises(InputError, match=r"no such file$"):
        load_params(tmp_path / "missing.toml")
    assert resolve("dir/default", "params") == Path("dir/default")


def test_unknown_name_lists_the_names():
    with pytest.raises(InputError) as exc:
        find_preset("nope")
    assert (
        str(exc.value)
        == "no preset named 'nope' (there are: default, study-icar2021, icar2021, fig3, panda)"
    )


def test_cli_presets_lists_and_shows(wiggle, tmp_path):
    res = wiggle("presets", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].split()[:2] == ["kind", "name"]
    rows = {line.split()[1]: line.split()[0] for line in lines[1:]}
    assert rows == {
        "default": "parameters",
        "study-icar2021": "parameters",
        "icar2021": "references",
        "fig3": "example",
        "panda": "robot",
    }

    for name, (_, path) in SHIPPED.items():
        shown = wiggle("presets", "show", name, cwd=tmp_path)
        assert shown.returncode == 0
        assert shown.stdout == path.read_text(encoding="utf-8")

    assert_one_line_error(wiggle("presets", "show", "nope"), "'nope'", "default, study-icar2021")


def test_cli_options_take_names(wiggle, tmp_path):
    csv = SHIPPED["fig3"][1]
    res = wiggle("compute", csv, "-o", tmp_path / "p.h5", "--params", "study-icar2021")
    assert res.returncode == 0, res.stderr
    import h5py

    with h5py.File(tmp_path / "p.h5") as f:
        assert '"sigma_max_m": 0.5' in f.attrs["params"]
    bad = wiggle("compute", csv, "-o", tmp_path / "q.h5", "--params", "studyx")
    assert_one_line_error(
        bad, "studyx", "no parameter preset named 'studyx'", "default, study-icar2021"
    )
    assert not (tmp_path / "q.h5").exists()


def test_across_conditions_visits_every_condition_first():
    refs = first_repetitions(load_reference_set("icar2021"))
    conditions = [r.conditions["condition"] for r in refs.references]
    four = across_conditions(refs, 4)
    assert sorted(r.conditions["condition"] for r in four.references) == sorted(set(conditions))
    # Kept in the set's order, each the first of its condition.
    firsts = {}
    for r in refs.references:
        firsts.setdefault(r.conditions["condition"], r.id)
    assert [r.id for r in four.references] == [
        r.id for r in refs.references if r.id in set(firsts.values())
    ]
    assert len(across_conditions(refs, 6).references) == 6
    assert across_conditions(refs, 1000).references == refs.references


def test_inspect_takes_a_preset_name(wiggle, tmp_path):
    res = wiggle("inspect", "icar2021", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "reference set" in res.stdout and "144" in res.stdout
    assert_one_line_error(wiggle("inspect", "nope", cwd=tmp_path), "no preset named 'nope'")
