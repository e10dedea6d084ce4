"""What ``wiggle inspect`` shows: a structured description of any file the tool reads or writes."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.files.h5format import sniff_format
from wiggle.files.parameters import load_params
from wiggle.files.presets import resolve
from wiggle.files.profile import FORMAT as PROFILE_FORMAT
from wiggle.files.profile import read_profile
from wiggle.files.session import FORMAT as SESSION_FORMAT
from wiggle.files.session import SessionReader, Trial, trials_from_events
from wiggle.files.toml_file import read_toml
from wiggle.inspect import outputs as out


@dataclass(frozen=True)
class Description:
    """A file's description: its kind and format, labelled facts, parameters and trials.

    ``facts`` are (label, value) pairs with units in the value; ``params`` the resolved
    parameters stored in or given by the file.
    """

    path: Path
    kind: str
    format: str
    format_version: int | None
    facts: tuple[tuple[str, str], ...]
    params: dict[str, Any] | None = None
    trials: tuple[Trial, ...] = ()
    warnings: tuple[str, ...] = field(default_factory=tuple)
    #: A profile's history (see :mod:`wiggle.files.provenance`), oldest first.
    history: tuple[dict[str, Any], ...] = ()


def describe(path: str | Path) -> Description:
    """Describe any file wiggle reads or writes.

    Sessions and profiles (HDF5), parameter files and reference sets (TOML), session CSVs,
    exports (CSV tables, JSON, NPZ, ROS 1 ``.bag`` files and ROS 2 bag directories) with
    their ``.meta.json`` sidecars, and score reports (JSON, CSV).

    Raises
    ------
    InputError
        for a file that is none of these.
    """
    path = Path(path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return _bag(path)
        raise InputError(path, "is a directory, not a file (nor a ROS 2 bag: no metadata.yaml)")
    path = resolve(path)  # a preset's name, too
    if not path.exists():
        raise InputError(path, "no such file")
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return _bag(path)
    if suffix == ".json":
        return _json(path)
    if suffix == ".npz":
        return Description(
            path, "export", "npz", _export_version(path), tuple(out.describe_npz(path))
        )
    fmt = sniff_format(path)
    if fmt == SESSION_FORMAT:
        return _session(path)
    if fmt == PROFILE_FORMAT:
        return _profile(path)
    if fmt is not None:
        raise InputError(
            path, f"is a {fmt or 'non-wiggle'} HDF5 file, not one of wiggle's", "attribute format"
        )
    if path.suffix.lower() == ".toml":
        return _toml(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        raise InputError(path, "not a readable HDF5 file (empty, truncated or not HDF5)")
    return _csv(path)


def _span(t: np.ndarray) -> list[tuple[str, str]]:
    if len(t) == 0:
        return [("time span", "empty")]
    facts = [("time span", f"{t[0]:.3f} – {t[-1]:.3f} s ({t[-1] - t[0]:.3f} s)")]
    if len(t) > 1:
        facts.append(("measured rate", f"{1.0 / float(np.median(np.diff(t))):.4g} Hz"))
    return facts


def _device_summary(info: dict[str, Any]) -> str:
    """The device's model and its scalar facts (nested details stay in the file)."""
    parts = [str(info.get("model", "unknown model"))]
    for key, value in info.items():
        if key == "model" or isinstance(value, dict | list):
            continue
        parts.append(f"{key} {value:.4g}" if isinstance(value, float) else f"{key} {value}")
    return ", ".join(parts)


def _session(path: Path) -> Description:
    with SessionReader(path) as r:
        n = len(r)
        t = r.read(0, n, fields=()).t if n else np.zeros(0)  # not the (N, 3, 3) live K
        info = r.info
        facts = [
            ("samples", f"{n}"),
            *_span(t),
            ("nominal rate", f"{info.rate_hz:g} Hz"),
            ("source", info.source),
            ("participant", info.participant or "—"),
            ("seed", f"{info.seed}" if info.seed >= 0 else "—"),
            ("complete", "yes" if info.complete else "no (not closed cleanly)"),
            *([("stop reason", info.stop_reason)] if info.stop_reason else []),
            *(
                [("prior", f"{info.prior} ({info.prior_sha256[:12]}…), refined by button 2")]
                if info.prior
                else []
            ),
            ("live stiffness", "yes" if r.has("stiffness") else "no"),
            ("orientation", "yes" if r.has("ee_orientation") else "unknown (none recorded)"),
            ("events", f"{len(r.events)}"),
            ("references", f"{len(r.references.get('reference', []))}" if r.references else "—"),
            ("device", _device_summary(info.device_info)),
            ("created", info.created),
            ("software", info.software_version),
        ]
        return Description(
            path,
            "session",
            SESSION_FORMAT,
            info.format_version,
            tuple(facts),
            info.params,
            tuple(trials_from_events(r.events)),
            r.warnings,
        )


def _profile(path: Path) -> Description:
    p = read_profile(path)
    valid = p.valid
    facts = [("samples", f"{len(p)}"), *_span(p.t)]
    facts += [
        ("rate", f"{p.info.rate_hz:g} Hz"),
        ("window", f"{p.info.window_samples} samples"),
        ("valid", f"{valid.mean() * 100:.1f} %" if len(p) else "—"),
        ("orientation", "yes" if p.orientation is not None else "unknown (none recorded)"),
        (
            "covariance",
            "yes" if p.covariance is not None else "no (older format: compose from its session)",
        ),
    ]
    if valid.any():
        diag = np.diagonal(p.stiffness[valid], axis1=1, axis2=2)
        for k, axis in enumerate("xyz"):
            facts.append(
                (f"K_{axis}{axis}", f"{diag[:, k].min():.1f} – {diag[:, k].max():.1f} N/m")
            )
        facts.append(
            ("long semi-axis", f"{p.axes[valid, 0].min():.4f} – {p.axes[valid, 0].max():.4f} m")
        )
    facts += [
        ("trials", f"{len(p.trials)}"),
        ("source", p.info.source_file),
        ("source sha256", p.info.source_sha256[:16] + "…"),
        ("created", p.info.created),
        ("software", p.info.software_version),
    ]
    return Description(
        path,
        "profile",
        PROFILE_FORMAT,
        p.info.format_version,
        tuple(facts),
        p.info.params,
        p.trials,
        history=p.info.history,
    )


def _toml(path: Path) -> Description:
    data = read_toml(path, "parameter file or reference set")
    if "reference" in data:
        from wiggle.study.references import load_reference_set

        refs = load_reference_set(path)
        conditions = sorted({k for r in refs.references for k in r.conditions})
        facts = [
            ("references", f"{len(refs.references)}"),
            ("name", refs.name or "—"),
            ("condition fields", ", ".join(conditions) or "—"),
            (
                "long axes",
                f"{min(r.axes[0] for r in refs.references):.3f} – {max(r.axes[0] for r in refs.references):.3f} m",
            ),
        ]
        return Description(path, "reference set", "wiggle-references (TOML)", None, tuple(facts))
    params = load_params(path)
    m = params.method
    facts = [
        ("window", f"{m.window_s:g} s = {m.window_samples()} samples at {m.rate_hz:g} Hz"),
        ("sigma range", f"{m.sigma_min_m:g} – {m.sigma_max_m:g} m"),
        ("stiffness range", f"{m.k_min_n_per_m:g} – {m.k_max_n_per_m:g} N/m"),
        ("device scale", f"{params.device.scale:.4g} (marker m per device m)"),
    ]
    return Description(
        path, "parameters", "wiggle-params (TOML)", None, tuple(facts), params.to_dict()
    )


def _bag(path: Path) -> Description:
    kind, facts = out.describe_bag(path)
    return Description(path, "export", kind, None, tuple(facts))


def _json(path: Path) -> Description:
    data = out.read_json(path)
    kind = out.json_kind(data)
    if kind == "sidecar":
        facts = out.describe_sidecar(path, data)
        return Description(path, "export sidecar", out.EXPORT_FORMAT, _version(data), tuple(facts))
    if kind == "export":
        facts = out.describe_json_export(path, data)
        return Description(path, "export", "json", _version(data["meta"]), tuple(facts))
    if kind == "scores":
        facts = out.describe_scores_json(path, data)
        return Description(path, "score report", "wiggle score (JSON)", None, tuple(facts))
    raise InputError(
        path, "a JSON file that is neither a wiggle score report nor an export sidecar"
    )


def _version(meta: dict[str, Any]) -> int | None:
    v = meta.get("format_version")
    return v if isinstance(v, int) and not isinstance(v, bool) else None


def _export_version(path: Path) -> int | None:
    sidecar = path.with_name(path.name + ".meta.json")
    if sidecar.is_file():
        try:
            return _version(out.read_json(sidecar))
        except (InputError, AttributeError):
            return None
    return None


def _csv(path: Path) -> Description:
    from wiggle.files.csv_import import load_csv_session

    kind = out.csv_kind(_csv_header(path))
    if kind in ("scores", "score summary"):
        facts = out.describe_scores_csv(path, kind)
        what = "per trial" if kind == "scores" else "summary"
        return Description(path, "score report", f"wiggle score (CSV, {what})", None, tuple(facts))
    if kind is not None and kind.startswith("export:"):
        encoding = kind.split(":", 1)[1]
        facts = out.describe_export_csv(path, encoding)
        return Description(path, "export", f"csv ({encoding})", _export_version(path), tuple(facts))

    s = load_csv_session(path, load_params(None))
    facts = [("samples", f"{len(s)}"), *_span(s.samples.t)]
    facts.append(("buttons", "yes" if s.samples.buttons is not None else "no"))
    return Description(
        path,
        "session CSV",
        "csv",
        None,
        tuple(facts),
        None,
        tuple(trials_from_events(s.events)),
        s.warnings,
    )


def _csv_header(path: Path) -> list[str]:
    """The first line that is not a ``#`` comment, split at commas (empty if unreadable)."""
    try:
        with path.open(encoding="utf-8-sig") as f:
            for line in f:
                if line.strip() and not line.startswith("#"):
                    return [c.strip() for c in line.strip().split(",")]
    except (OSError, UnicodeDecodeError):
        pass  # the session-CSV reader gives the one-line error
    return []
