"""Property: damaged HDF5 sessions and profiles, given to every command that reads them,
either work, with every output present and all-finite, or fail with one ``error:`` line —
never a traceback, a hang, a file left behind or an input changed (issue 15, item 7).

A good session and its profile come from ``wiggle demo --trials 2`` once per module.
Hypothesis damages copies of them:

* structured damage, written with h5py: root (and reference-set) attributes replaced by
  values of an unexpected type (text, non-UTF-8 bytes, huge integers, arrays, NaN) or
  deleted; values inside the stored parameters' JSON made extreme; datasets replaced by
  ones of the wrong dtype, shape or length, or deleted; NaN, Inf and ±1e308 written into
  random rows; time made non-increasing; events and trials of unequal lengths;
* byte-level damage: the file truncated at a random offset, random bytes flipped.

Two levels. In-process, many examples, structured damage only (a damaged file that crashed
HDF5 itself would take the test run with it): the library functions behind ``inspect``,
``compute``, ``score``, ``export``, ``plot`` and ``view`` raise nothing but
:class:`~wiggle.errors.WiggleError` and emit no Python warning. As subprocesses, fewer
examples, both kinds of damage: the real ``wiggle`` console script, its exit status, its
one stderr line, its temporary files (``TMPDIR`` is a directory of the test's own) and a
bound on its answer.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wiggle.errors import WiggleError

WIGGLE = str(Path(sys.executable).parent / "wiggle")
#: Wall-clock bound on one command's answer: generous for a shared, noisy machine (a damaged
#: file used to make HDF5 wait for minutes).
BOUND_S = 20.0
#: Commands run side by side in the subprocess tests (the machine has two cores).
PARALLEL = 2
ENV = dict(os.environ, COLUMNS="250", NO_COLOR="1", TERM="dumb")


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> dict[str, Path]:
    """A study session of two trials and its profile (which names the session as source)."""
    d = tmp_path_factory.mktemp("good") / "demo"
    res = subprocess.run(
        [WIGGLE, "demo", str(d), "--trials", "2"],
        capture_output=True,
        text=True,
        timeout=180,
        env=ENV,
    )
    assert res.returncode == 0, res.stderr
    files = {"session": d / "session.h5", "profile": d / "profile.h5"}
    digests = {k: sha256(p) for k, p in files.items()}
    yield files
    # read (the profile's source session) by many commands, written by none
    assert {k: sha256(p) for k, p in files.items()} == digests


# --------------------------------------------------------------------------------------
# Damage
# --------------------------------------------------------------------------------------

SESSION_DATASETS = (
    "samples/t",
    "samples/device",
    "samples/marker",
    "samples/ee",
    "samples/buttons",
    "samples/stiffness",
    "samples/force",
    "events/t",
    "events/kind",
    "events/trial",
    "events/reference",
)
SESSION_GROUPS = ("samples", "events", "references")
SESSION_TIMES = ("samples/t", "events/t")
#: Root attributes every wiggle file has (h5format.write_root_attrs).
ROOT_ATTRS = (
    "format",
    "format_version",
    "software_version",
    "created",
    "params",
    "conventions",
)
SESSION_ATTRS = (
    *ROOT_ATTRS,
    "source",
    "rate_hz",
    "participant",
    "seed",
    "device_info",
    "complete",
    "stop_reason",
    "references:set",
)
PROFILE_DATASETS = (
    "t",
    "position",
    "stiffness",
    "axes",
    "rotation",
    "valid",
    "haptic_stiffness",
    "covariance",
    "orientation",
    "trials/trial",
    "trials/t_start",
    "trials/t_end",
    "trials/reference",
)
PROFILE_GROUPS = ("trials", "references")
PROFILE_TIMES = ("t", "trials/t_start", "trials/t_end")
PROFILE_ATTRS = (
    *ROOT_ATTRS,
    "source_file",
    "source_sha256",
    "rate_hz",
    "window_samples",
    "history",
    "references:set",
)
PARAM_KEYS = (
    ("method", "rate_hz"),
    ("method", "window_s"),
    ("method", "sigma_min_m"),
    ("method", "sigma_max_m"),
    ("method", "k_min_n_per_m"),
    ("method", "k_max_n_per_m"),
    ("haptic", "max_deviation_m"),
    ("haptic", "force_min_n"),
    ("haptic", "force_max_n"),
    ("haptic", "force_limit_n"),
    ("haptic", "force_ramp_s"),
    ("device", "frame"),
    ("device", "scale"),
    ("method", None),  # the whole table
    ("device", None),
)

DELETE = "<delete>"
BAD_UTF8_VLEN = "<non-UTF-8 bytes in a UTF-8 string>"
ATTR_VALUES = st.one_of(
    st.sampled_from(
        [
            DELETE,
            BAD_UTF8_VLEN,
            "one",
            "",
            "[1, 2]",
            "null",
            "{}",
            '{"method": 5}',
            '{"reference": [{"id": "r", "axes": [1e308, 0, -1]}]}',
            '{"name": "x", "reference": "r"}',
            "/",
            "/dev/zero",
            np.bytes_(b"\xff\xfe"),
            np.bytes_(b"caf\xe9"),
            np.int64(2**63 - 1),
            np.int64(-(2**63)),
            np.uint64(2**64 - 1),
            np.int64(0),
            np.int64(-1),
            np.float64("nan"),
            np.float64("inf"),
            np.float64(-1e308),
            np.float64(1e-320),
            np.float64(2.5),
            np.bool_(True),
            np.bool_(False),
            np.arange(3),
            np.zeros((2, 2)),
            np.array([b"a", b"b"]),
            np.zeros(0),
        ]
    ),
    # (h5py cannot store a NUL in a string attribute)
    st.text(
        alphabet=st.characters(exclude_categories=("Cs",), exclude_characters="\x00"), max_size=8
    ),
)
PARAM_VALUES = st.one_of(
    st.sampled_from(
        [math.nan, math.inf, -math.inf, 1e308, -1.0, 0.0, 1e-320, 10**400, 1e9, "x", None, True]
    ),
    st.sampled_from([[1, 2], {}, [0.0, 0.0, 0.0, 0.0], [math.nan, 0.0, 0.0, 1.0], "auto"]),
    st.floats(),
)
BAD_NUMBERS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, 1e30, -0.0)
REPLACEMENTS = (
    "bytes",
    "vlen-str",
    "complex",
    "int8",
    "bool",
    "float32",
    "compound",
    "first-column",
    "extra-dim",
    "transposed",
    "scalar",
    "empty",
    "group",
)
TIME_EDITS = ("equal", "back", "swap", "reverse", "huge")


def structured_ops(kind: str) -> st.SearchStrategy[list[tuple[Any, ...]]]:
    session = kind == "session"
    datasets = SESSION_DATASETS if session else PROFILE_DATASETS
    # (the session's events of a wrong type or shape, and a short /events/reference: see
    # test_event_datasets_of_the_wrong_type_shape_or_length)
    shaped = tuple(d for d in datasets if not d.startswith("events/"))
    lengths = tuple(d for d in datasets if d != "events/reference")
    groups = SESSION_GROUPS if session else PROFILE_GROUPS
    times = SESSION_TIMES if session else PROFILE_TIMES
    attrs = SESSION_ATTRS if session else PROFILE_ATTRS
    op = st.one_of(
        st.tuples(st.just("attr"), st.sampled_from(attrs), ATTR_VALUES),
        st.tuples(st.just("param"), st.sampled_from(PARAM_KEYS), PARAM_VALUES),
        st.tuples(st.just("replace"), st.sampled_from(shaped), st.sampled_from(REPLACEMENTS)),
        st.tuples(
            st.just("inject"),
            st.sampled_from(datasets),
            st.floats(0, 1),
            st.integers(0, 8),
            st.sampled_from(BAD_NUMBERS),
        ),
        st.tuples(
            st.just("time"), st.sampled_from(times), st.floats(0, 1), st.sampled_from(TIME_EDITS)
        ),
        st.tuples(st.just("delete"), st.sampled_from(datasets + groups)),
        st.tuples(st.just("length"), st.sampled_from(lengths), st.integers(-5, 5).filter(bool)),
    )
    return st.lists(op, min_size=1, max_size=3)


BYTE_OPS = st.one_of(
    st.tuples(st.just("truncate"), st.floats(0, 0.999)),
    st.tuples(
        st.just("flip"),
        st.lists(
            st.tuples(st.one_of(st.integers(0, 4095), st.floats(0, 1)), st.integers(1, 255)),
            min_size=1,
            max_size=8,
        ),
    ),
)


def damaged_copy(src: Path, dst: Path, ops) -> Path:
    """Copy ``src`` to ``dst`` and apply ``ops`` (structured ones first, then byte ones)."""
    shutil.copyfile(src, dst)
    structured = [op for op in ops if op[0] not in ("truncate", "flip")]
    if structured:
        with h5py.File(dst, "r+") as f:
            for op in structured:
                _apply(f, op)
    for op in ops:
        if op[0] == "truncate":
            size = dst.stat().st_size
            with dst.open("r+b") as fh:
                fh.truncate(int(op[1] * size))
        elif op[0] == "flip":
            data = bytearray(dst.read_bytes())
            for where, mask in op[1]:
                if data:
                    i = where if isinstance(where, int) else int(where * len(data))
                    data[min(i, len(data) - 1)] ^= mask
            dst.write_bytes(bytes(data))
    return dst


def _apply(f: h5py.File, op: tuple[Any, ...]) -> None:
    kind = op[0]
    if kind == "attr":
        _, name, value = op
        obj: Any = f
        if ":" in name:
            group, name = name.split(":")
            if not isinstance(f.get(group), h5py.Group):
                return
            obj = f[group]
        if value is DELETE or (isinstance(value, str) and value == DELETE):
            if name in obj.attrs:
                del obj.attrs[name]
        elif isinstance(value, str) and value == BAD_UTF8_VLEN:
            obj.attrs.create(name, b"\xff\xfeabc", dtype=h5py.string_dtype("utf-8"))
        else:
            obj.attrs[name] = value
    elif kind == "param":
        _, (section, key), value = op
        try:
            params = json.loads(f.attrs.get("params", "{}"))
        except (TypeError, ValueError):
            return
        if not isinstance(params, dict):
            return
        if key is None:
            params[section] = value
        elif isinstance(params.get(section), dict):
            params[section][key] = value
        f.attrs["params"] = json.dumps(params)
    elif kind == "delete":
        if op[1] in f:
            del f[op[1]]
    else:
        name = op[1]
        ds = f.get(name)
        if not isinstance(ds, h5py.Dataset) or ds.ndim == 0:
            return
        data = ds[()]
        if kind == "replace":
            _replace(f, name, data, op[2])
        elif kind == "inject":
            _inject(ds, data, op[2], op[3], op[4])
        elif kind == "time":
            _edit_time(ds, data, op[2], op[3])
        elif kind == "length":
            k = op[2]
            if k < 0:
                new = data[: max(len(data) + k, 0)]
            elif len(data):
                new = np.concatenate([data, np.repeat(data[-1:], k, axis=0)])
            else:
                new = data
            del f[name]
            f.create_dataset(name, data=new)


def _replace(f: h5py.File, name: str, data: np.ndarray, how: str) -> None:
    n = len(data)
    del f[name]
    if how == "group":
        f.create_group(name)
        return
    if how == "scalar":
        f.create_dataset(name, data=1.0)
        return
    if how == "empty":
        f.create_dataset(name, data=np.zeros((0, *data.shape[1:]), dtype=data.dtype))
        return
    if how == "bytes":
        new: np.ndarray = np.full(data.shape, b"x", dtype="S8")
    elif how == "vlen-str":
        new = np.array(["ü"] * n, dtype=h5py.string_dtype())
    elif how == "compound":
        new = np.zeros(n, dtype=[("a", "f8"), ("b", "i4")])
    elif how == "first-column":
        new = (
            data.reshape(n, int(np.prod(data.shape[1:])))[:, 0] if data.ndim > 1 else data[:, None]
        )
    elif how == "extra-dim":
        new = data[..., None]
    elif how == "transposed":
        new = data.T if data.ndim > 1 else data[None, :]
    else:
        dtype = {"complex": "c16", "int8": "i1", "bool": "?", "float32": "f4"}[how]
        try:
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # complex -> real
                new = data.astype(dtype)
        except (TypeError, ValueError):
            new = np.zeros(data.shape, dtype=dtype)
    f.create_dataset(name, data=new)


def _inject(ds: h5py.Dataset, data: np.ndarray, where: float, col: int, value: float) -> None:
    n = len(data)
    if n == 0:
        return
    flat = data.reshape(n, -1).copy()
    r, c = min(int(where * n), n - 1), col % flat.shape[1]
    k = data.dtype.kind
    if k == "f":
        flat[r, c] = value
    elif k in "iu":
        info = np.iinfo(data.dtype)
        flat[r, c] = info.min if value < 0 else info.max if abs(value) > 1 or value != value else 0
    elif k == "b":
        flat[r, c] = not flat[r, c]
    elif k == "S":
        flat[r, c] = (b"\xff\xfe", b"", b"trial_end", b"trial_start")[col % 4]
    else:
        return
    ds[...] = flat.reshape(data.shape)


def _edit_time(ds: h5py.Dataset, data: np.ndarray, where: float, how: str) -> None:
    n = len(data)
    if n < 2 or data.dtype.kind != "f":
        return
    t = data.astype(float).copy()
    r = min(max(int(where * n), 1), n - 1)
    if how == "equal":
        t[r] = t[r - 1]
    elif how == "back":
        t[r] = t[r - 1] - 1.0
    elif how == "swap":
        t[r - 1], t[r] = t[r], t[r - 1]
    elif how == "reverse":
        t = t[::-1].copy()
    else:
        t[r] = 1e300
    ds[...] = t


# --------------------------------------------------------------------------------------
# Outputs: present and all-finite
# --------------------------------------------------------------------------------------


def _json_constant(name: str) -> float:
    raise AssertionError(f"non-standard JSON constant {name}")


def _walk_json(value: Any, where: str) -> None:
    if isinstance(value, float):
        assert math.isfinite(value), where
    elif isinstance(value, dict):
        for k, v in value.items():
            _walk_json(v, f"{where}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _walk_json(v, f"{where}[{i}]")


def assert_finite_file(path: Path) -> None:
    """A written output is whole and holds no NaN or Inf."""
    name = path.name
    assert path.stat().st_size > 0, name
    if name.endswith(".h5"):
        with h5py.File(path, "r") as f:

            def check(item_name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fc":
                    assert np.all(np.isfinite(obj[()])), (name, item_name)

            f.visititems(check)
    elif name.endswith(".json"):
        _walk_json(json.loads(path.read_text(), parse_constant=_json_constant), name)
    elif name.endswith(".npz"):
        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                a = z[key]
                if a.dtype.kind in "fc":
                    assert np.all(np.isfinite(a)), (name, key)
    elif name.endswith(".csv"):
        for number, line in enumerate(path.read_text().splitlines()[1:], 2):
            if line.startswith("#"):
                continue
            for cell in line.split(","):
                try:
                    value = float(cell)
                except ValueError:
                    continue
                assert math.isfinite(value), (name, number, line)
    elif name.endswith(".png"):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name


# --------------------------------------------------------------------------------------
# Library level: in-process, structured damage, many examples
# --------------------------------------------------------------------------------------


def _library_calls(kind: str) -> dict[str, tuple[Callable[[Path, Path], Any], tuple[str, ...]]]:
    """name -> (call(input, output directory), the files a success writes there)."""
    from wiggle.compute import compute_profile
    from wiggle.export import ExportOptions, export_profile
    from wiggle.inspect.describe import describe
    from wiggle.plots import plot_ellipsoids, plot_profile
    from wiggle.study.scoring import report_json, score_files
    from wiggle.viewer.replay import view_files

    def score(src: Path, out: Path) -> None:
        (out / "s.json").write_text(report_json(score_files([src])))

    common = {
        "inspect": (lambda src, out: describe(src), ()),
        "score": (score, ("s.json",)),
        "view": (lambda src, out: view_files([src], out / "v.rrd"), ("v.rrd",)),
    }
    if kind == "session":
        return common | {
            "compute": (lambda src, out: compute_profile(src, out / "p.h5"), ("p.h5",)),
        }
    return common | {
        "export-json": (
            lambda src, out: export_profile(src, out / "e.json", ExportOptions(format="json")),
            ("e.json", "e.json.meta.json"),
        ),
        "export-franka": (
            lambda src, out: export_profile(
                src,
                out / "d.csv",
                ExportOptions(format="diagonal", target="franka", clamp=True),
            ),
            ("d.csv", "d.csv.meta.json"),
        ),
        "export-npz": (
            lambda src, out: export_profile(
                src, out / "e.npz", ExportOptions(format="npz", rate_hz=1000.0)
            ),
            ("e.npz", "e.npz.meta.json"),
        ),
        "plot-profile": (lambda src, out: plot_profile(src, out / "a.png"), ("a.png",)),
        "plot-ellipsoids": (lambda src, out: plot_ellipsoids(src, out / "b.png"), ("b.png",)),
    }


def library_contract(kind: str, src: Path, names: list[str], work: Path) -> None:
    calls = _library_calls(kind)
    before = sha256(src)
    for name in names:
        call, expected = calls[name]
        out = work / name
        out.mkdir()
        with warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"):
            warnings.simplefilter("always")
            try:
                call(src, out)
            except WiggleError as exc:
                message = str(exc)
                assert message and "\n" not in message, (name, message)
                left = sorted(p.name for p in out.iterdir())
                assert left == [], (name, message, left)  # nothing left, no .part
            else:
                assert sorted(p.name for p in out.iterdir()) == sorted(expected), name
                for p in out.iterdir():
                    assert_finite_file(p)
        # what the terminal would show besides the one line (the CLI turns numpy's
        # floating-point warnings off; any other warning would be printed)
        noisy = [w for w in caught if issubclass(w.category, UserWarning | RuntimeWarning)]
        assert not noisy, (name, [str(w.message) for w in noisy])
        assert sha256(src) == before, name


def _library_property(kind: str, good: dict[str, Path], ops, names) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        (work / "in").mkdir()
        src = damaged_copy(good[kind], work / "in" / f"{kind}.h5", ops)
        library_contract(kind, src, names, work)


LIBRARY_SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@LIBRARY_SETTINGS
@given(
    ops=structured_ops("session"),
    names=st.just(["inspect", "compute", "score"])
    | st.just(["inspect", "compute", "score", "view"]),
)
def test_damaged_sessions_in_process(good, ops, names):
    _library_property("session", good, ops, names)


@LIBRARY_SETTINGS
@given(
    ops=structured_ops("profile"),
    extra=st.sampled_from(["export-npz", "plot-profile", "plot-ellipsoids", "view", None]),
)
def test_damaged_profiles_in_process(good, ops, extra):
    names = ["inspect", "score", "export-json", "export-franka"] + ([extra] if extra else [])
    _library_property("profile", good, ops, names)


#: A value of each wrong kind: an array, a string, a NaN, a boolean, an extreme integer.
WRONG_KINDS = (np.arange(3), "one", np.float64("nan"), np.bool_(True), np.int64(2**63 - 1))


@pytest.mark.parametrize("kind", ["session", "profile"])
def test_every_root_attribute_of_a_wrong_kind_is_one_line(good, kind):
    """Every attribute the readers read, with a value of each wrong kind, deterministically
    (the property tests above sample them; a session's ``complete`` as an array once
    slipped through them as a traceback)."""
    attrs = SESSION_ATTRS if kind == "session" else PROFILE_ATTRS
    names = ["inspect", "compute", "score"] if kind == "session" else ["inspect", "score"]
    for attr in attrs:
        for value in WRONG_KINDS:
            _library_property(kind, good, [("attr", attr, value)], names)


# --------------------------------------------------------------------------------------
# Command level: the real console script, structured and byte-level damage
# --------------------------------------------------------------------------------------

#: name -> (arguments after ``wiggle`` given the input and the output directory, outputs)
SESSION_COMMANDS: dict[str, tuple[Callable[[Path, Path], list[str]], tuple[str, ...]]] = {
    "inspect": (lambda s, o: ["inspect", s], ()),
    "compute": (lambda s, o: ["compute", s, "-o", o / "p.h5"], ("p.h5",)),
    "score": (lambda s, o: ["score", s, "-o", o / "s.json"], ("s.json",)),
    "view": (lambda s, o: ["view", s, "-o", o / "v.rrd"], ("v.rrd",)),
}
PROFILE_COMMANDS: dict[str, tuple[Callable[[Path, Path], list[str]], tuple[str, ...]]] = {
    "inspect": (lambda p, o: ["inspect", p], ()),
    "score": (lambda p, o: ["score", p, "-o", o / "s.json"], ("s.json",)),
    "export-json": (
        lambda p, o: ["export", p, "-o", o / "e.json", "--format", "json"],
        ("e.json", "e.json.meta.json"),
    ),
    "export-franka": (
        lambda p, o: [
            "export",
            p,
            "-o",
            o / "d.csv",
            "--format",
            "diagonal",
            "--target",
            "franka",
            "--clamp",
        ],
        ("d.csv", "d.csv.meta.json"),
    ),
    "export-npz": (
        lambda p, o: ["export", p, "-o", o / "e.npz", "--rate", "1000"],
        ("e.npz", "e.npz.meta.json"),
    ),
    "plot-profile": (lambda p, o: ["plot", "profile", p, "-o", o / "a.png"], ("a.png",)),
    "plot-ellipsoids": (lambda p, o: ["plot", "ellipsoids", p, "-o", o / "b.png"], ("b.png",)),
    "view": (lambda p, o: ["view", p, "-o", o / "v.rrd"], ("v.rrd",)),
}


def run_command(
    args: list[Any], tmpdir: Path, bound: float = BOUND_S
) -> tuple[subprocess.CompletedProcess | None, float]:
    """Run ``wiggle *args``; (its result, or None when it gave no answer within ``bound``
    and was killed, and the time it took)."""
    start = time.monotonic()
    try:
        res = subprocess.run(
            [WIGGLE, *map(str, args)],
            capture_output=True,
            timeout=bound,  # then SIGKILL: a command stuck inside HDF5 ignores SIGTERM
            env=dict(ENV, TMPDIR=str(tmpdir)),
            stdin=subprocess.DEVNULL,
        )
    except subprocess.TimeoutExpired:
        return None, time.monotonic() - start
    # (a damaged string attribute can reach standard output as it is: not always UTF-8)
    res.stdout = res.stdout.decode("utf-8", "replace")
    res.stderr = res.stderr.decode("utf-8", "replace")
    return res, time.monotonic() - start


def global_heap_headers(data: bytes) -> set[int]:
    """Byte offsets of the headers of every global heap collection and of its objects (the
    variable-length strings' store), by the HDF5 format specification (III.E): "GCOL",
    version, 3 reserved, collection size (8); each object: index (2), reference count (2),
    reserved (4), size (8), data padded to 8 bytes; index 0 is the free space."""
    headers: set[int] = set()
    start = data.find(b"GCOL")
    while start >= 0:
        size = int.from_bytes(data[start + 8 : start + 16], "little")
        headers.update(range(start, start + 16))
        p = start + 16
        while p + 16 <= min(start + size, len(data)):
            headers.update(range(p, p + 16))
            index = int.from_bytes(data[p : p + 2], "little")
            length = int.from_bytes(data[p + 8 : p + 16], "little")
            if index == 0:
                break
            p += 16 + (length + 7) // 8 * 8
        start = data.find(b"GCOL", start + 4)
    return headers


def assert_command_contract(
    name: str, args: list[Any], res: subprocess.CompletedProcess, out: Path, expected
) -> None:
    what = f"{name}: wiggle {' '.join(map(str, args))}\nexit {res.returncode}\n{res.stderr}"
    assert "Traceback" not in res.stderr, what
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    left = sorted(p.name for p in out.iterdir())
    if res.returncode == 0:
        # warnings are fine, each one line of its own; nothing else (no Python warnings)
        assert all(line.startswith("warning: ") for line in lines), what
        assert left == sorted(expected), (what, left)
        for p in out.iterdir():
            assert_finite_file(p)
    else:
        assert res.returncode in (1, 2), what  # not a crash (-11), not a kill
        assert len(lines) == 1 and lines[0].startswith("error: "), what
        assert left == [], (what, left)  # no output, no .part


def command_property(kind: str, good: dict[str, Path], ops, names: list[str]) -> None:
    commands = SESSION_COMMANDS if kind == "session" else PROFILE_COMMANDS
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        (work / "in").mkdir()
        src = damaged_copy(good[kind], work / "in" / f"{kind}.h5", ops)
        before = sha256(src)
        jobs = []
        for name in names:
            make_args, expected = commands[name]
            out, tmp = work / f"out-{name}", work / f"tmp-{name}"
            out.mkdir()
            tmp.mkdir()
            jobs.append((name, make_args(src, out), out, tmp, expected))
        with ThreadPoolExecutor(PARALLEL) as pool:
            results = list(pool.map(lambda job: run_command(job[1], job[3]), jobs))
        for (name, args, out, tmp, expected), (res, elapsed) in zip(jobs, results, strict=True):
            assert res is not None, f"wiggle {' '.join(map(str, args))}: no answer in {BOUND_S:g} s"
            assert_command_contract(name, args, res, out, expected)
            assert elapsed < BOUND_S, (name, elapsed)
            # temporary directories (score and view compute a session in one) are removed
            assert list(tmp.iterdir()) == [], (name, list(tmp.iterdir()))
        assert sha256(src) == before
        assert sorted(p.name for p in (work / "in").iterdir()) == [src.name]


COMMAND_SETTINGS = settings(
    # Each example is a whole `wiggle` process (about 1.5 s); the library tests above run
    # 60 examples of the same damage in-process.
    max_examples=6,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


def _commands(kind: str, size: int) -> st.SearchStrategy[list[str]]:
    names = sorted(SESSION_COMMANDS if kind == "session" else PROFILE_COMMANDS)
    return st.lists(st.sampled_from(names), min_size=size, max_size=size, unique=True)


def _damage(kind: str) -> st.SearchStrategy[list[tuple[Any, ...]]]:
    return st.one_of(structured_ops(kind), st.lists(BYTE_OPS, min_size=1, max_size=2))


@COMMAND_SETTINGS
@given(ops=_damage("session"), names=_commands("session", 2))
def test_damaged_sessions_on_the_command_line(good, ops, names):
    command_property("session", good, ops, names)


@COMMAND_SETTINGS
@given(ops=_damage("profile"), names=_commands("profile", 2))
def test_damaged_profiles_on_the_command_line(good, ops, names):
    command_property("profile", good, ops, names)


@pytest.mark.parametrize("kind", ["session", "profile"])
def test_the_damage_is_real(good, tmp_path, kind):
    """The test's own damage reaches the reader: a NaN row is refused, naming its place."""
    from wiggle.inspect.describe import describe

    name = "samples/marker" if kind == "session" else "position"
    bad = damaged_copy(good[kind], tmp_path / f"{kind}.h5", [("inject", name, 0.5, 1, math.nan)])
    with pytest.raises(WiggleError, match=f"/{name}, row"):
        describe(bad)
    res, _ = run_command(["inspect", bad], tmp_path)
    assert res is not None and res.returncode == 1 and f"/{name}, row" in res.stderr


@pytest.mark.parametrize(
    "op",
    [
        ("replace", "events/t", "scalar"),  # IndexError: tuple index out of range
        ("replace", "events/trial", "transposed"),  # TypeError in trials_from_events
        ("replace", "events/kind", "scalar"),  # IndexError
        ("length", "events/reference", -1),  # ValueError: zip() argument 4 is shorter
        ("replace", "events/t", "complex"),  # ComplexWarning, imaginary part dropped
    ],
)
def test_event_datasets_of_the_wrong_type_shape_or_length(good, tmp_path, op):
    (tmp_path / "in").mkdir()
    src = damaged_copy(good["session"], tmp_path / "in" / "session.h5", [op])
    library_contract("session", src, ["inspect", "compute"], tmp_path)


def _root_object_header(data: bytes) -> int:
    """The root group's object header address in a version 2 or 3 superblock (what a
    session has: ``libver="latest"``): signature (8), version, size of offsets W, size of
    lengths, flags, then base, extension, end-of-file and root addresses (W each)."""
    assert data[:8] == b"\x89HDF\r\n\x1a\n" and data[8] in (2, 3)
    width = data[9]
    at = 12 + 3 * width
    return int.from_bytes(data[at : at + width], "little")


def test_a_damaged_object_header_is_one_error_line(good, tmp_path):
    """h5py raises KeyError for an object header that fails its checksum (it was a
    traceback from sniff_format)."""
    data = bytearray(good["session"].read_bytes())
    data[_root_object_header(data) + 6] ^= 0xFF  # inside the header: its checksum fails
    bad = tmp_path / "in" / "session.h5"
    bad.parent.mkdir()
    bad.write_bytes(bytes(data))
    res, _ = run_command(["inspect", bad], tmp_path)
    assert res is not None and "Traceback" not in res.stderr, res.stderr
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1 and len(lines) == 1 and lines[0].startswith("error: ")


@pytest.mark.parametrize("group", ["events", "references"])
def test_a_damaged_group_header_is_one_error_line(good, tmp_path, group):
    with h5py.File(good["session"], "r") as f:
        at = h5py.h5o.get_info(f[group].id).addr
    data = bytearray(good["session"].read_bytes())
    data[at + 6] ^= 0xFF  # inside the header: its checksum fails
    bad = tmp_path / "session.h5"
    bad.write_bytes(bytes(data))
    res, _ = run_command(["inspect", bad], tmp_path)
    assert res is not None and "Traceback" not in res.stderr, res.stderr
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1 and len(lines) == 1 and lines[0].startswith("error: ")


def test_a_damaged_global_heap_is_answered_at_once(good, tmp_path):
    data = bytearray(good["session"].read_bytes())
    free = max(global_heap_headers(bytes(data)) & set(range(data.find(b"GCOL"), len(data))))
    # the last header is the free-space object's; its size field is its last 8 bytes
    data[free - 7] ^= 0xFF
    bad = tmp_path / "session.h5"
    bad.write_bytes(bytes(data))
    res, _ = run_command(["inspect", bad], tmp_path, bound=5.0)
    assert res is not None, "no answer within 5 s"
    assert res.returncode == 1 and "Traceback" not in res.stderr
