"""Reference sets: loading, validation, the TOML writer, the ICAR 2021 protocol and its CLI."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import typer
from conftest import REPO
from typer.testing import CliRunner

from wiggle.errors import InputError, OutputExistsError
from wiggle.files.parameters import load_params
from wiggle.params import MethodParams
from wiggle.study.references import (
    Reference,
    ReferenceSet,
    check_demonstrable,
    dump_reference_set,
    icar2021_references,
    load_reference_set,
    plane_frame,
    reference_set_from_dict,
)
from wiggle_cli.references import references as references_command

SHIPPED = REPO / "profiles" / "references" / "icar2021.toml"
S2 = 1 / math.sqrt(2)


def assert_same_set(a: ReferenceSet, b: ReferenceSet, atol: float = 0.0) -> None:
    assert a == b  # name, ids, axes, conditions (frames are compared below)
    for ra, rb in zip(a.references, b.references, strict=True):
        np.testing.assert_allclose(ra.frame, rb.frame, rtol=0, atol=atol)


# --- plane frames --------------------------------------------------------------------------


def test_plane_frames_by_hand():
    np.testing.assert_allclose(plane_frame("horizontal", 45.0)[:, 0], [S2, S2, 0], atol=1e-15)
    np.testing.assert_allclose(plane_frame("horizontal", 45.0)[:, 2], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(plane_frame("vertical", 0.0), [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    np.testing.assert_allclose(plane_frame("vertical", 90.0)[:, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(plane_frame("vertical", 90.0)[:, 1], [0, -1, 0], atol=1e-15)
    for plane in ("horizontal", "vertical"):
        for angle in (0.0, 45.0, 90.0, 135.0):
            assert np.linalg.det(plane_frame(plane, angle)) == pytest.approx(1.0)


# --- the ICAR 2021 protocol ----------------------------------------------------------------


def test_icar2021_counts_and_condition_order():
    refs = icar2021_references()
    assert refs.name == "icar2021" and len(refs) == 144
    conditions = [r.conditions["condition"] for r in refs]
    # conditions in the study's order, each one contiguous block
    assert list(dict.fromkeys(conditions)) == [
        "1dof-horizontal",
        "1dof-vertical",
        "2dof-horizontal",
        "2dof-vertical",
    ]
    assert Counter(conditions) == {
        "1dof-horizontal": 32,
        "1dof-vertical": 32,
        "2dof-horizontal": 40,
        "2dof-vertical": 40,
    }
    assert conditions == sorted(conditions)
    shapes = Counter(
        (r.conditions["condition"], r.conditions["shape"], r.conditions["size"]) for r in refs
    )
    for plane in ("horizontal", "vertical"):
        for size in ("large", "small"):
            assert shapes[(f"1dof-{plane}", "cigar", size)] == 16  # 4 angles x 4 repetitions
            assert shapes[(f"2dof-{plane}", "oval", size)] == 16
            assert shapes[(f"2dof-{plane}", "circle", size)] == 4
    # every size x angle x repetition exactly once per condition
    keys = Counter(
        (
            r.conditions["condition"],
            r.conditions["shape"],
            r.conditions["size"],
            r.conditions["angle_deg"],
            r.conditions["repetition"],
        )
        for r in refs
    )
    assert set(keys.values()) == {1}
    assert len({r.id for r in refs}) == 144
    assert len(icar2021_references(repetitions=1)) == 36


def test_icar2021_fields_and_ids():
    for r in icar2021_references():
        c = r.conditions
        assert set(c) == {"dof", "plane", "size", "angle_deg", "shape", "condition", "repetition"}
        assert c["dof"] in (1, 2) and c["plane"] in ("horizontal", "vertical")
        assert c["condition"] == f"{c['dof']}dof-{c['plane']}"
        assert c["shape"] == ("cigar" if c["dof"] == 1 else c["shape"])
        assert c["shape"] in (("cigar",) if c["dof"] == 1 else ("oval", "circle"))
        assert c["angle_deg"] in ((0.0,) if c["shape"] == "circle" else (0.0, 45.0, 90.0, 135.0))
        assert c["repetition"] in (1, 2, 3, 4)
        expected = f"{c['dof']}dof-{c['plane'][0]}-{c['shape']}-{c['size']}-{int(c['angle_deg']):03d}-r{c['repetition']}"
        assert r.id == expected
    assert "2dof-v-oval-large-045-r3" in icar2021_references().by_id()


def test_icar2021_axes():
    for r in icar2021_references():
        c = r.conditions
        long_axis = {"large": 0.46, "small": 0.25}[c["size"]]
        second = {"cigar": 0.08, "oval": long_axis / 2, "circle": long_axis}[c["shape"]]
        assert r.axes == (long_axis, second, 0.08)
    assert icar2021_references(sigma_min_m=0.05).references[0].axes[2] == 0.05


def test_icar2021_frames_by_hand():
    by_id = icar2021_references().by_id()
    np.testing.assert_allclose(
        by_id["1dof-h-cigar-large-045-r1"].frame[:, 0], [S2, S2, 0], atol=1e-15
    )
    np.testing.assert_allclose(
        by_id["1dof-v-cigar-small-090-r2"].frame[:, 0], [0, 0, 1], atol=1e-15
    )
    np.testing.assert_allclose(
        by_id["1dof-h-cigar-small-000-r1"].frame[:, 0], [1, 0, 0], atol=1e-15
    )
    np.testing.assert_allclose(
        by_id["1dof-v-cigar-large-000-r1"].frame[:, 0], [0, 1, 0], atol=1e-15
    )
    oval = by_id["2dof-h-oval-large-135-r4"].frame
    np.testing.assert_allclose(oval[:, 0], [-S2, S2, 0], atol=1e-15)
    np.testing.assert_allclose(oval[:, 1], [-S2, -S2, 0], atol=1e-15)
    np.testing.assert_allclose(oval[:, 2], [0, 0, 1], atol=1e-15)
    circle = by_id["2dof-v-circle-small-000-r3"].frame
    np.testing.assert_allclose(circle[:, 2], [1, 0, 0], atol=1e-15)  # vertical plane's normal
    for r in by_id.values():
        in_plane = {"horizontal": 2, "vertical": 0}[r.conditions["plane"]]
        # the two long axes lie in the condition's plane, the short one along its normal
        assert abs(r.frame[in_plane, 0]) < 1e-15 and abs(r.frame[in_plane, 1]) < 1e-15
        assert np.linalg.det(r.frame) == pytest.approx(1.0)


def test_icar2021_shuffle_is_deterministic_by_seed():
    ids = [r.id for r in icar2021_references(seed=0)]
    assert ids == [r.id for r in icar2021_references(seed=0)]
    other = [r.id for r in icar2021_references(seed=1)]
    assert other != ids and sorted(other) == sorted(ids)
    # shuffled within each condition only: the blocks differ in order, not in content
    for lo, hi in ((0, 32), (32, 64), (64, 104), (104, 144)):
        assert ids[lo:hi] != other[lo:hi] and set(ids[lo:hi]) == set(other[lo:hi])
    assert ids != sorted(ids)  # actually shuffled


def test_icar2021_rejects_bad_arguments():
    with pytest.raises(ValueError, match="repetitions"):
        icar2021_references(repetitions=0)
    with pytest.raises(ValueError, match="seed"):
        icar2021_references(seed=-1)
    with pytest.raises(ValueError, match="sigma_min_m"):
        icar2021_references(sigma_min_m=0.13)


def test_icar2021_is_demonstrable_with_the_study_preset_only():
    refs = icar2021_references()
    study = load_params(REPO / "profiles" / "study-icar2021.toml").method
    assert check_demonstrable(refs, study) == []
    warnings = check_demonstrable(refs, MethodParams())  # the paper's sigma_max = 0.3
    assert len(warnings) == 1
    assert "72 of 144 references" in warnings[0] and "0.46 m" in warnings[0]
    assert "above sigma_max = 0.3 m" in warnings[0] and "\n" not in warnings[0]
    low = check_demonstrable(refs, MethodParams(sigma_min_m=0.09, sigma_max_m=0.5))
    assert len(low) == 1 and "144 of 144" in low[0] and "below sigma_min = 0.09 m" in low[0]


# --- the shipped file and the writer -------------------------------------------------------


def run_cli(*args: str):
    app = typer.Typer()
    app.command()(references_command)
    return CliRunner().invoke(app, list(args))


def test_shipped_file_is_the_generators_output(tmp_path):
    out = tmp_path / "icar2021.toml"
    result = run_cli("icar2021", "-o", str(out))
    assert result.exit_code == 0, result.output
    assert SHIPPED.read_bytes() == out.read_bytes(), (
        "profiles/references/icar2021.toml is stale: regenerate it with "
        "`wiggle references icar2021 -o profiles/references/icar2021.toml --force`"
    )
    assert_same_set(load_reference_set(SHIPPED), icar2021_references())


def test_dump_round_trips_exactly_and_is_deterministic(tmp_path):
    refs = icar2021_references(seed=5)
    text = dump_reference_set(refs)
    assert text == dump_reference_set(icar2021_references(seed=5))
    path = tmp_path / "r.toml"
    path.write_text(text, encoding="utf-8")
    back = load_reference_set(path)
    assert_same_set(back, refs)  # plane + angle_deg: the very same frames
    assert dump_reference_set(back) == text
    header = text.split("\n[[reference]]")[0]
    assert "metres" in header and "(x, y, z, w)" in header and "SI" in header


def _tricky_set() -> ReferenceSet:
    rng = np.random.default_rng(11)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return reference_set_from_dict(
        {
            "name": 'odd "name"',
            "reference": [
                # given short axis first: stored long axis first, frame permuted
                {"id": "free", "axes": [0.1, 0.3, 0.2], "rotation": list(q), "weight": 1e-300},
                {
                    "id": "labels",
                    "axes": [1 / 3, 0.1, math.pi / 30],
                    "rotation": [0.0, 0.0, 0.0, 1.0],
                    "plane": "vertical",  # a label: no angle_deg next to the rotation
                    "note": 'quote " back\\slash\nnewline \x7f ünï',
                    "with space": True,
                    "n": -3,
                },
                {"id": "plane-only", "axes": [0.3, 0.2, 0.1], "plane": "horizontal"},
            ],
        }
    )


def test_dump_round_trips_rotations_and_odd_values(tmp_path):
    refs = _tricky_set()
    free = refs.by_id()["free"]
    assert free.axes == (0.3, 0.2, 0.1)
    text = dump_reference_set(refs, comment="line one\nline two")
    assert "# line one\n# line two\n" in text
    path = tmp_path / "r.toml"
    path.write_text(text, encoding="utf-8")
    back = load_reference_set(path)
    assert_same_set(back, refs, atol=1e-15)
    for a, b in zip(back.references, refs.references, strict=True):
        np.testing.assert_allclose(a.rotation, b.rotation, rtol=0, atol=1e-15)
    assert "rotation" not in text.split('id = "plane-only"')[1]


def test_to_dict_round_trips_through_json():
    for refs in (icar2021_references(), _tricky_set()):
        data = json.loads(json.dumps(refs.to_dict()))
        assert all("rotation" in e for e in data["reference"])  # stored data is self-contained
        assert_same_set(reference_set_from_dict(data), refs, atol=1e-15)


def test_reference_frames_are_read_only():
    ref = icar2021_references().references[0]
    with pytest.raises(ValueError):
        ref.frame[0, 0] = 2.0
    frame = np.eye(3)
    r = Reference("x", (0.3, 0.2, 0.1), frame)
    frame[0, 0] = 5.0
    assert r.frame[0, 0] == 1.0


# --- validation ----------------------------------------------------------------------------

GOOD = 'id = "a"\naxes = [0.46, 0.08, 0.08]\nplane = "horizontal"\nangle_deg = 45.0\n'


def load_text(tmp_path: Path, body: str) -> ReferenceSet:
    path = tmp_path / "refs.toml"
    path.write_text(body, encoding="utf-8")
    return load_reference_set(path)


@pytest.mark.parametrize(
    ("entries", "message"),
    [
        (
            ['id = "a"\naxes = [0.46, 0.0, 0.08]\nplane = "horizontal"'],
            r"reference 1 \(id 'a'\): axes must be positive",
        ),
        (
            ['id = "a"\naxes = [0.46, -0.1, 0.08]\nrotation = [0.0, 0.0, 0.0, 1.0]'],
            "axes must be positive",
        ),
        (['id = "a"\naxes = [0.46, 0.08]\nplane = "horizontal"'], "axes must be three numbers"),
        (
            ['id = "a"\naxes = ["0.46", 0.08, 0.08]\nplane = "horizontal"'],
            "axes must be three numbers",
        ),
        (
            ['id = "a"\naxes = [0.46, 0.08, 0.08]\nrotation = [0.0, 0.0, 0.5, 0.5]'],
            r"reference 1 \(id 'a'\), key rotation: quaternion must have unit norm",
        ),
        (
            ['id = "a"\naxes = [0.46, 0.08, 0.08]\nrotation = [0.0, 0.0, 1.0]'],
            "must be a quaternion",
        ),
        (
            ['id = "a"\naxes = [0.46, 0.08, 0.08]\nplane = "sagittal"'],
            r"\(id 'a'\): unknown plane 'sagittal'",
        ),
        (
            ['id = "a"\naxes = [0.46, 0.08, 0.08]\nplane = 3\nrotation = [0.0, 0.0, 0.0, 1.0]'],
            "unknown plane 3",
        ),
        (
            [GOOD, 'id = "b"\n' + GOOD.split("\n", 1)[1], GOOD],
            r"reference 3 \(id 'a'\): duplicate id \(also used by reference 1\)",
        ),
        ([GOOD, GOOD.split("\n", 1)[1]], r"reference 2: needs a non-empty string id, got None"),
        (['id = ""\n' + GOOD.split("\n", 1)[1]], "needs a non-empty string id"),
        (
            [GOOD + "rotation = [0.0, 0.0, 0.0, 1.0]"],
            r"\(id 'a'\): rotation and plane \+ angle_deg describe different orientations",
        ),
        (['id = "a"\naxes = [0.46, 0.08, 0.08]'], "needs an orientation"),
        (
            ['id = "a"\naxes = [0.08, 0.46, 0.08]\nplane = "horizontal"'],
            "list the axes long axis first",
        ),
        ([GOOD.replace("45.0", '"45"')], "angle_deg must be a number"),
        (
            [GOOD + "extra = { x = 1 }"],
            "condition field 'extra' must be a string, a finite number or a boolean",
        ),
        ([GOOD + "when = 2021-07-06"], "condition field 'when'"),
    ],
)
def test_invalid_sets_are_one_line_errors_naming_file_and_reference(tmp_path, entries, message):
    body = "".join(f"[[reference]]\n{e}\n" for e in entries)
    with pytest.raises(InputError, match=message) as info:
        load_text(tmp_path, body)
    text = str(info.value)
    assert text.startswith(str(tmp_path / "refs.toml") + ", reference ")
    assert "\n" not in text


def test_rotation_agreeing_with_plane_and_angle_is_accepted(tmp_path):
    q = [0.0, 0.0, math.sin(math.pi / 8), math.cos(math.pi / 8)]  # 45 degrees about z
    refs = load_text(tmp_path, f"[[reference]]\n{GOOD}rotation = {q}\n")
    np.testing.assert_allclose(
        refs.references[0].frame, plane_frame("horizontal", 45.0), atol=1e-15
    )
    # a cigar turned about its own long axis is still the same ellipsoid
    q_spin = [math.sin(math.pi / 8), 0.0, 0.0, math.cos(math.pi / 8)]
    cigar = 'id = "c"\naxes = [0.46, 0.08, 0.08]\nplane = "horizontal"\nangle_deg = 0.0\n'
    refs = load_text(tmp_path, f"[[reference]]\n{cigar}rotation = {q_spin}\n")
    np.testing.assert_array_equal(refs.references[0].frame, np.eye(3))


def test_file_level_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_reference_set(tmp_path / "missing.toml")
    with pytest.raises(InputError, match="is a directory"):
        load_reference_set(tmp_path)
    with pytest.raises(InputError, match="not valid TOML"):
        load_text(tmp_path, "[[reference]\n")
    with pytest.raises(InputError, match=r"no \[\[reference\]\] entries"):
        load_text(tmp_path, 'name = "x"\n')
    with pytest.raises(InputError, match="unknown top-level key 'references'"):
        load_text(tmp_path, f"[[references]]\n{GOOD}")
    with pytest.raises(InputError, match="name must be a string"):
        load_text(tmp_path, f"name = 3\n[[reference]]\n{GOOD}")
    with pytest.raises(InputError, match="reference 1: must be a table"):
        reference_set_from_dict({"reference": [3]})


def test_dump_refuses_what_it_cannot_read_back():
    bad = Reference("x", (0.3, 0.2, 0.1), np.eye(3), {"plane": "vertical", "angle_deg": 0.0})
    with pytest.raises(ValueError, match="contradict"):
        dump_reference_set(ReferenceSet((bad,)))
    odd = Reference("y", (0.3, 0.2, 0.1), np.eye(3), {"nested": {"a": 1}})
    with pytest.raises(ValueError, match="TOML value"):
        dump_reference_set(ReferenceSet((odd,)))


# --- the command ---------------------------------------------------------------------------


def test_cli_writes_refuses_overwrite_and_forces(tmp_path):
    out = tmp_path / "refs.toml"
    result = run_cli("icar2021", "-o", str(out), "--repetitions", "2", "--seed", "7")
    assert result.exit_code == 0, result.output
    assert result.output.count("\n") == 1 and "72 references" in result.output
    assert_same_set(load_reference_set(out), icar2021_references(repetitions=2, seed=7))
    assert "--repetitions 2 --seed 7" in out.read_text(encoding="utf-8")

    before = out.read_bytes()
    result = run_cli("icar2021", "-o", str(out))
    assert isinstance(result.exception, OutputExistsError)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["refs.toml"]  # no temporary left behind

    result = run_cli("icar2021", "-o", str(out), "--force")
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == SHIPPED.read_bytes()


def test_cli_rejects_unknown_protocols_and_bad_options(tmp_path):
    out = tmp_path / "refs.toml"
    result = run_cli("icar2022", "-o", str(out))
    assert result.exit_code == 2
    assert "unknown protocol 'icar2022'" in result.output and not out.exists()
    assert run_cli("icar2021", "-o", str(out), "--repetitions", "0").exit_code == 2
    assert run_cli("icar2021").exit_code == 2  # --output is required
    assert not out.exists()
