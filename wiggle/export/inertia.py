"""Read a 3x3 inertia (apparent Cartesian mass) matrix, kg, from a CSV or JSON file.

* CSV: three rows of three numbers, comma-separated; blank lines and ``#`` comments skipped.
* JSON: ``[[..], [..], [..]]`` or ``{"inertia": [[..], [..], [..]]}`` (row-major).

The matrix must be finite, symmetric (relative tolerance :data:`SYMMETRY_RTOL`) and positive
definite; it is returned symmetrised.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wiggle.errors import InputError

#: ``‖M − Mᵀ‖_F ≤ SYMMETRY_RTOL · ‖M‖_F``.
SYMMETRY_RTOL = 1e-9


def load_inertia(path: str | Path) -> np.ndarray:
    """The (3, 3) SPD inertia in ``path``, kg.

    Raises
    ------
    InputError
        for a missing or unreadable file, a wrong shape, non-numbers, or a matrix that is not
        symmetric positive definite.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a directory, not an inertia file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except UnicodeDecodeError:
        raise InputError(path, "not a text (CSV or JSON) file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    if path.suffix.lower() == ".json" or text.lstrip().startswith(("[", "{")):
        m = _from_json(path, text)
    else:
        m = _from_csv(path, text)
    if not np.all(np.isfinite(m)):
        raise InputError(path, "inertia has non-finite entries")
    if np.abs(m).max() > 1e4:  # before any arithmetic: such numbers overflow it
        raise InputError(
            path,
            f"inertia entry {np.abs(m).max():.3g} kg is outside the physical range (<= 10000 kg)",
        )
    norm = float(np.linalg.norm(m))
    if norm == 0 or float(np.linalg.norm(m - m.T)) > SYMMETRY_RTOL * norm:
        raise InputError(path, "inertia must be symmetric")
    m = 0.5 * (m + m.T)
    if np.abs(m).max() > 1e4:  # before the eigen-solver, which overflows on such numbers
        raise InputError(
            path,
            f"inertia entry {np.abs(m).max():.3g} kg is outside the physical range (<= 10000 kg)",
        )
    lam = np.linalg.eigvalsh(m)
    if lam[0] <= 0:
        raise InputError(
            path, f"inertia must be positive definite (smallest eigenvalue {lam[0]:.6g} kg)"
        )
    if lam[0] < 1e-3 or lam[-1] > 1e4:
        raise InputError(
            path,
            f"inertia eigenvalues {lam[0]:.3g}-{lam[-1]:.3g} kg are outside the physical range [0.001, 10000] kg",
        )
    return m


def _from_json(path: Path, text: str) -> np.ndarray:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON: {exc.msg}", f"line {exc.lineno}") from None
    if isinstance(data, dict):
        if "inertia" not in data:
            raise InputError(path, 'expected a 3x3 list or {"inertia": [[...], ...]}')
        data = data["inertia"]
    return _matrix(path, data, "key inertia")


def _from_csv(path: Path, text: str) -> np.ndarray:
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        try:
            rows.append([float(v) for v in body.split(",")])
        except ValueError:
            raise InputError(path, f"not numbers: {body!r}", f"line {lineno}") from None
        if len(rows[-1]) != 3:
            raise InputError(path, f"expected 3 values, got {len(rows[-1])}", f"line {lineno}")
    if len(rows) != 3:
        raise InputError(path, f"expected 3 rows of 3 numbers, got {len(rows)} rows")
    return np.array(rows, dtype=float)


def _matrix(path: Path, data: object, where: str) -> np.ndarray:
    try:
        m = np.array(data, dtype=float)
    except (TypeError, ValueError):
        raise InputError(path, "expected a 3x3 matrix of numbers", where) from None
    if m.shape != (3, 3):
        raise InputError(path, f"expected a 3x3 matrix, got shape {m.shape}", where)
    return m
