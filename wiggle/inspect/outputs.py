"""What ``wiggle inspect`` shows of the files wiggle writes for other programs.

Exports (CSV tables, JSON, NPZ, ROS bags) and their ``.meta.json`` sidecars, and the score
reports of ``wiggle score`` (JSON, per-trial CSV, summary CSV). Each ``describe_*`` returns
the facts as (label, value) pairs, units in the values; :mod:`wiggle.inspect.describe` picks the
describer from the file's suffix and content.
"""

from __future__ import annotations

import csv
import json
import statistics
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.export.encodings import COLUMNS as EXPORT_COLUMNS
from wiggle.export.encodings import with_orientation

Facts = list[tuple[str, str]]

EXPORT_FORMAT = "wiggle-export"
#: The first columns of the two score CSVs (per trial, ``--summary-only``).
SCORE_TRIAL_HEAD = ["file", "participant", "trial", "reference"]
SCORE_SUMMARY_HEAD = ["factor", "level", "metric", "n", "q1", "median", "q3"]
SCORE_KEYS = {"orientation", "by", "summary", "tests"}


def read_json(path: Path) -> Any:
    """Parse a JSON file, one-line errors naming it."""
    try:
        with path.open("rb") as f:
            return json.load(f)
    except UnicodeDecodeError:
        raise InputError(path, "not a text (JSON) file") from None
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON: {exc.msg}", f"line {exc.lineno}") from None


def json_kind(data: Any) -> str | None:
    """``"sidecar"``, ``"export"`` (a JSON export), ``"scores"`` or None for other JSON."""
    if not isinstance(data, dict):
        return None
    if data.get("format") == EXPORT_FORMAT:
        return "sidecar"
    meta = data.get("meta")
    if isinstance(meta, dict) and meta.get("format") == EXPORT_FORMAT:
        return "export"
    if SCORE_KEYS <= data.keys():
        return "scores"
    return None


def csv_kind(header: list[str]) -> str | None:
    """``"scores"``, ``"score summary"``, ``"export:<encoding>"`` or None, from a CSV header."""
    if header[: len(SCORE_TRIAL_HEAD)] == SCORE_TRIAL_HEAD:
        return "scores"
    if header[: len(SCORE_SUMMARY_HEAD)] == SCORE_SUMMARY_HEAD:
        return "score summary"
    for encoding, columns in EXPORT_COLUMNS.items():
        if header in (list(columns), with_orientation(columns)):
            return f"export:{encoding}"
    return None


# --- exports ------------------------------------------------------------------------------


def export_facts(meta: dict[str, Any]) -> Facts:
    """The facts of an export from its sidecar (the ``.meta.json``, or the ``meta`` inside)."""
    facts: Facts = [("encoding", str(meta.get("encoding", "—")))]
    time = _dict(meta.get("time"))
    samples = _dict(meta.get("samples"))
    if "count" in samples:
        facts.append(("samples", f"{samples['count']}"))
    if "t_start_s" in time and "t_end_s" in time:
        facts.append(("time span", f"{_num(time['t_start_s'])} – {_num(time['t_end_s'])} s"))
    if time.get("output_rate_hz") is not None:
        rate = f"{_num(time.get('source_rate_hz'))} Hz -> {_num(time['output_rate_hz'])} Hz"
        if time.get("time_scale") not in (None, 1, 1.0):
            rate += f" (time scale {_num(time['time_scale'])})"
        facts.append(("rate", rate))
    facts.append(("frame id", str(meta.get("frame_id", "—"))))
    damping = _dict(meta.get("damping"))
    if damping:
        facts.append(
            ("damping", f"{damping.get('model', '—')}, zeta {_num(damping.get('damping_ratio'))}")
        )
    target = _dict(meta.get("target"))
    if target:
        facts.append(("target", str(target.get("name", "—"))))
    checks = _dict(meta.get("checks"))
    if checks:
        verdict = str(checks.get("verdict", "—"))
        if checks.get("margin") is not None:
            verdict += f", margin {_num(checks['margin'])} (negative = stable)"
        facts.append(("checks", verdict))
    appr = _dict(meta.get("approach"))
    if appr:
        facts.append(
            (
                "approach",
                f"from {appr.get('from', '—')}: {_num(appr.get('distance_m'))} m in "
                f"{_num(appr.get('duration_s'))} s, peak {_num(appr.get('peak_speed_m_per_s'))} "
                f"m/s, pull at most {_num(appr.get('force_bound_n'))} N",
            )
        )
    hold = _dict(meta.get("hold"))
    if hold:
        facts.append(("hold", f"the last pose and K for {_num(hold.get('duration_s'))} s"))
    for key in ("source_file", "source"):
        if isinstance(meta.get(key), str):
            facts.append((key.replace("_", " "), meta[key]))
    return facts


def describe_sidecar(path: Path, meta: dict[str, Any]) -> Facts:
    """An export's ``OUT.meta.json``: the export's facts and whether ``OUT`` is there."""
    facts = export_facts(meta)
    # OUT.meta.json sits beside OUT; a bag's wiggle.meta.json sits inside the bag.
    if path.name == "wiggle.meta.json":
        output = path.parent
    else:
        output = path.with_name(path.name.removesuffix(".meta.json"))
    facts.append(("output", f"{output} ({'present' if output.exists() else 'missing'})"))
    return facts


def describe_json_export(path: Path, data: dict[str, Any]) -> Facts:
    """A ``--format json`` export: its arrays' lengths and the ``meta`` it carries."""
    facts = export_facts(data["meta"])
    arrays = [k for k in data if k != "meta"]
    facts.append(("arrays", ", ".join(f"{k} ({_len(data[k])})" for k in arrays) or "—"))
    return facts


def describe_npz(path: Path) -> Facts:
    """A ``--format npz`` export: arrays and shapes, and the ``meta`` sidecar inside."""
    try:
        with np.load(path, allow_pickle=False) as z:
            shapes = {k: z[k].shape for k in z.files if k != "meta"}
            meta_raw = z["meta"].item() if "meta" in z.files else None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(path, f"not a readable NPZ file ({exc})") from None
    facts: Facts = []
    if isinstance(meta_raw, str):
        try:
            meta = json.loads(meta_raw)
        except json.JSONDecodeError:
            meta = None
        if isinstance(meta, dict) and meta.get("format") == EXPORT_FORMAT:
            facts += export_facts(meta)
        else:
            raise InputError(path, "its meta array is not a wiggle export sidecar", "array meta")
    else:
        raise InputError(path, "an NPZ file without wiggle's meta array", "array meta")
    facts.append(
        ("arrays", ", ".join(f"{k} {'x'.join(map(str, s)) or 'scalar'}" for k, s in shapes.items()))
    )
    return facts


def describe_export_csv(path: Path, encoding: str) -> Facts:
    """An export CSV table: rows, time span, and the sidecar beside it."""
    first, last, rows = None, None, 0
    with path.open(encoding="utf-8") as f:
        width = len(next(f).split(","))
        for line in f:
            if line.strip():
                rows += 1
                last = line
                if first is None:
                    first = line
    facts: Facts = [
        ("encoding", encoding),
        ("columns", str(width)),
        ("samples", f"{rows}"),
    ]
    if width > len(EXPORT_COLUMNS[encoding]):
        facts.append(("orientation", "yes (ee_qx, ee_qy, ee_qz, ee_qw)"))
    if first is not None and last is not None:
        try:
            t0, t1 = float(first.split(",", 1)[0]), float(last.split(",", 1)[0])
            facts.append(("time span", f"{t0:.6g} – {t1:.6g} s"))
        except ValueError:
            raise InputError(path, "time column t is not numeric", "column t") from None
    sidecar = path.with_name(path.name + ".meta.json")
    facts.append(("sidecar", str(sidecar) if sidecar.exists() else "— (not beside the file)"))
    return facts


def describe_bag(path: Path) -> tuple[str, Facts]:
    """A ROS 2 bag directory or a ROS 1 ``.bag``: topics, types, counts, time span."""
    from rosbags.rosbag1 import Reader as Reader1
    from rosbags.rosbag2 import Reader as Reader2

    ros2 = path.is_dir()
    try:
        with (Reader2 if ros2 else Reader1)(path) as bag:
            conns = [(c.topic, c.msgtype, c.msgcount) for c in bag.connections]
            start, end, count = bag.start_time, bag.end_time, bag.message_count
    except Exception as exc:  # rosbags' reader errors share no base class across versions
        raise InputError(path, f"not a readable ROS {'2' if ros2 else '1'} bag ({exc})") from None
    facts: Facts = [("messages", f"{count}")]
    if count:
        facts.append(
            ("time span", f"{_stamp(start)} – {_stamp(end)} ({(end - start) / 1e9:.3f} s)")
        )
    if ros2:
        suffixes = {f.suffix for f in path.iterdir()}
        storage = [
            name for suffix, name in ((".db3", "sqlite3"), (".mcap", "mcap")) if suffix in suffixes
        ]
        facts.append(("storage", ", ".join(storage) or "—"))
    for topic, msgtype, n in sorted(conns):
        facts.append((f"topic {topic}", f"{msgtype}, {n} messages"))
    sidecar = path / "wiggle.meta.json" if ros2 else path.with_name(path.name + ".meta.json")
    if sidecar.is_file():
        meta = read_json(sidecar)
        if json_kind(meta) == "sidecar":
            facts += [f for f in export_facts(meta) if f[0] not in ("samples", "time span")]
    return ("ROS 2 bag" if ros2 else "ROS 1 bag"), facts


# --- score reports ------------------------------------------------------------------------


def describe_scores_json(path: Path, data: dict[str, Any]) -> Facts:
    """A ``wiggle score --format json`` report."""
    trials = data.get("trials")
    facts: Facts = [
        ("orientation", str(data.get("orientation"))),
        ("by", ", ".join(map(str, data.get("by") or [])) or "—"),
    ]
    if isinstance(trials, list):
        facts += _trial_facts(t for t in trials if isinstance(t, dict))
    else:
        facts.append(("trials", "— (summary only)"))
    facts += _summary_facts(data.get("summary"), data.get("tests"))
    return facts


def describe_scores_csv(path: Path, kind: str) -> Facts:
    """A ``wiggle score --format csv`` report: per trial, or ``--summary-only``."""
    with path.open(encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(f))
    if kind == "scores":
        return _trial_facts(rows)
    tests = [r for r in rows if r.get("test")]
    return _summary_facts(rows, tests)


def _trial_facts(trials: Iterable[dict[str, Any]]) -> Facts:
    trials = list(trials)
    participants = sorted({str(t.get("participant", "")) for t in trials})
    files = {str(t.get("file", "")) for t in trials}
    facts: Facts = [
        ("trials", f"{len(trials)}"),
        (
            "participants",
            f"{len(participants)} ({', '.join(participants[:8])}{', …' if len(participants) > 8 else ''})",
        ),
        ("files", f"{len(files)}"),
        ("references", f"{len({str(t.get('reference')) for t in trials})} distinct"),
    ]
    for metric, unit in (
        ("size_accuracy_pct", "%"),
        ("orientation_error_deg", "deg"),
        ("trial_time_s", "s"),
    ):
        values = [v for v in (_float(t.get(metric)) for t in trials) if v is not None]
        if values:
            facts.append((f"median {metric}", f"{statistics.median(values):.4g} {unit}"))
    return facts


def _summary_facts(summary: Any, tests: Any) -> Facts:
    summary = summary if isinstance(summary, list) else []
    tests = tests if isinstance(tests, list) else []
    factors = sorted({str(r.get("factor")) for r in summary if isinstance(r, dict)} - {"all"})
    metrics = sorted({str(r.get("metric")) for r in summary if isinstance(r, dict)})
    significant = [
        r for r in tests if isinstance(r, dict) and (_float(r.get("p_value")) or 1.0) <= 0.05
    ]
    return [
        ("summary rows", f"{len(summary)}"),
        ("factors", ", ".join(factors) or "—"),
        ("metrics", ", ".join(metrics) or "—"),
        ("tests", f"{len(tests)} ({len(significant)} with p <= 0.05)"),
    ]


# --- small conversions --------------------------------------------------------------------


def _dict(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _num(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, int | float) and not isinstance(value, bool) else "—"


def _float(value: Any) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if x == x else None


def _len(value: Any) -> str:
    return str(len(value)) if isinstance(value, list) else "scalar"


def _stamp(ns: int) -> str:
    """A bag time (ns since the epoch) as ISO 8601 UTC, or seconds for stamps near 0."""
    from datetime import UTC, datetime

    if ns < 1e9 * 86400 * 365:  # before 1971: a relative clock, not wall time
        return f"{ns / 1e9:.3f} s"
    return datetime.fromtimestamp(ns / 1e9, UTC).isoformat(timespec="milliseconds")
