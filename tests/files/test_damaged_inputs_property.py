"""Property: damaged and extreme inputs either work, with all-finite outputs, or fail with
one of wiggle's own errors (what the CLI prints as its one ``error:`` line) — never another
exception, never an output file left behind, never the input changed.

Hypothesis builds session CSVs by damaging a good one (cells replaced by NaN, Inf, huge,
tiny or garbage values; rows dropped, duplicated or swapped; bytes inserted) and parameter
files with extreme values. Bounded: a few dozen examples, no deadline surprises.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import h5py
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wiggle.compute import compute_profile
from wiggle.errors import WiggleError
from wiggle.files.parameters import load_params

HEADER = "t,marker_x,marker_y,marker_z,ee_x,ee_y,ee_z"


def good_rows(n: int = 220) -> list[list[str]]:
    rows = []
    for i in range(n):
        t = i / 100.0
        rows.append(
            [f"{t:.2f}", f"{0.5 + 0.05 * math.sin(7 * t):.6f}", "0.0", "0.4", "0.5", "0.0", "0.4"]
        )
    return rows


CELLS = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "1e-320", "0", "", "x", "1_0", "٣"]),
    st.floats(allow_nan=True, allow_infinity=True, width=64).map(repr),
)

EDITS = st.lists(
    st.one_of(
        st.tuples(st.just("cell"), st.integers(0, 219), st.integers(0, 6), CELLS),
        st.tuples(st.just("drop"), st.integers(0, 219), st.just(0), st.just("")),
        st.tuples(st.just("dup"), st.integers(0, 219), st.just(0), st.just("")),
        st.tuples(st.just("swap"), st.integers(0, 218), st.just(0), st.just("")),
        st.tuples(st.just("bytes"), st.integers(0, 219), st.just(0), st.text(max_size=5)),
    ),
    min_size=1,
    max_size=4,
)


def damaged_csv(edits) -> str:
    rows = good_rows()
    extra: dict[int, str] = {}
    for kind, r, c, value in edits:
        r = min(r, len(rows) - 1)
        if kind == "cell":
            rows[r][c] = value
        elif kind == "drop" and len(rows) > 1:
            rows.pop(r)
        elif kind == "dup":
            rows.insert(r, list(rows[r]))
        elif kind == "swap" and r + 1 < len(rows):
            rows[r], rows[r + 1] = rows[r + 1], rows[r]
        elif kind == "bytes":
            extra[r] = value
    lines = [HEADER] + [",".join(row) + extra.get(k, "") for k, row in enumerate(rows)]
    return "\n".join(lines) + "\n"


def assert_contract(src: Path, out: Path, params=None) -> None:
    before = src.read_bytes()
    try:
        compute_profile(src, out, params)
    except WiggleError as exc:
        assert "\n" not in str(exc), str(exc)  # the CLI prints it as one line
        assert not out.exists()
    else:
        with h5py.File(out) as f:
            for name in ("t", "position", "stiffness", "axes", "rotation", "haptic_stiffness"):
                assert np.all(np.isfinite(f[name][()])), name
    assert src.read_bytes() == before
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".part")]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(EDITS)
def test_damaged_session_csv(edits):
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "s.csv"
        src.write_text(damaged_csv(edits), encoding="utf-8")
        assert_contract(src, Path(d) / "p.h5")


KEYS = {
    "method": [
        "rate_hz",
        "window_s",
        "sigma_min_m",
        "sigma_max_m",
        "k_min_n_per_m",
        "k_max_n_per_m",
    ],
    "haptic": ["max_deviation_m", "force_min_n", "force_max_n", "force_limit_n", "force_ramp_s"],
}
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from(['"x"', "true", "[1, 2]", "{}"]),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(st.sampled_from(sorted(KEYS)), st.integers(0, 5), VALUES), min_size=1, max_size=4
    )
)
def test_extreme_parameter_files(entries):
    tables: dict[str, dict[str, str]] = {}
    for section, k, value in entries:
        key = KEYS[section][k % len(KEYS[section])]
        text = (
            value
            if isinstance(value, str)
            else (repr(value) if isinstance(value, int) else _toml_float(value))
        )
        tables.setdefault(section, {})[key] = text
    body = "".join(
        f"[{section}]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items())
        for section, keys in tables.items()
    )
    with tempfile.TemporaryDirectory() as d:
        toml = Path(d) / "p.toml"
        toml.write_text(body)
        try:
            params = load_params(toml)
        except WiggleError as exc:
            assert "\n" not in str(exc)
            return
        src = Path(d) / "s.csv"
        src.write_text("\n".join([HEADER] + [",".join(r) for r in good_rows()]) + "\n")
        assert_contract(src, Path(d) / "p.h5", params)


def _toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)
