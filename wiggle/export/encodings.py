"""The file encodings of an export: three CSV tables, JSON and NPZ.

CSV (header line, then one row per sample; numbers written as the shortest decimal that
reads back to the same float64; conventions in the sidecar, not in the file):

* ``matrix``    ``t, x, y, z, k_xx, k_xy, k_xz, k_yx, …, k_zz, d_xx, …, d_zz`` — K and D
  row-major (``k_xy`` is row x, column y).
* ``principal`` ``t, x, y, z, qx, qy, qz, qw, k1, k2, k3, d1, d2, d3`` — the tracked
  principal frame as a quaternion (x, y, z, w) and the stiffness/damping along its columns
  (:mod:`wiggle.export.frames`): ``K = R diag(k) Rᵀ``.
* ``diagonal``  ``t, x, y, z, kx, ky, kz, dx, dy, dz`` — per-axis values in the base frame.

When the equilibrium orientation is known (the profile's, or ``--orientation``), every
table has ``ee_qx, ee_qy, ee_qz, ee_qw`` after ``x, y, z``: the end-effector orientation,
quaternion (x, y, z, w), base frame, sign-continuous; JSON and NPZ hold it as
``orientation (N, 4)``.

Units: t s, x y z m (equilibrium point, base frame), k N/m, d N·s/m.

JSON and NPZ hold the whole exported profile on the output grid: ``t (N,)``,
``position (N, 3)``, ``stiffness (N, 3, 3)``, ``damping (N, 3, 3)``, ``rotation (N, 4)``
(tracked principal frame, x y z w), ``principal_stiffness (N, 3)``,
``principal_damping (N, 3)``, ``valid (N,)``, ``haptic_stiffness (N, 3, 3)``, and with
``export --robot`` (target ``generic``) ``damping_6x6 (N, 6, 6)``: the full D₆ designed on the
arm's operational-space inertia, translation first (N·s/m, N·s/rad, N·m·s/m, N·m·s/rad),
for a controller that takes a full 6x6 damping (``damping`` stays the 3x3 for one whose
rotational block is fixed; :mod:`wiggle.export.damping`); JSON nests
matrices as lists of rows (row-major), NPZ stores arrays plus ``meta`` (the sidecar as a JSON
string). The source's compliance ``axes`` are not carried (a function of K and the
parameters; ``rotation`` here is the tracked frame, not the source's sorted one).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

AXES = "xyz"
MATRIX_COLUMNS = (
    ["t", "x", "y", "z"]
    + [f"k_{a}{b}" for a in AXES for b in AXES]
    + [f"d_{a}{b}" for a in AXES for b in AXES]
)
PRINCIPAL_COLUMNS = ["t", "x", "y", "z", "qx", "qy", "qz", "qw", "k1", "k2", "k3", "d1", "d2", "d3"]
DIAGONAL_COLUMNS = ["t", "x", "y", "z", "kx", "ky", "kz", "dx", "dy", "dz"]

CSV_FORMATS = ("matrix", "principal", "diagonal")
COLUMNS = {"matrix": MATRIX_COLUMNS, "principal": PRINCIPAL_COLUMNS, "diagonal": DIAGONAL_COLUMNS}
ORIENTATION_COLUMNS = ["ee_qx", "ee_qy", "ee_qz", "ee_qw"]


def with_orientation(columns: Sequence[str]) -> list[str]:
    """A table's columns with the orientation after ``t, x, y, z``."""
    return [*columns[:4], *ORIENTATION_COLUMNS, *columns[4:]]


def insert_orientation(rows: np.ndarray, orientation: np.ndarray | None) -> np.ndarray:
    """Rows of a table with the (N, 4) orientation after column 4, or as they are (None)."""
    if orientation is None:
        return rows
    return np.column_stack([rows[:, :4], orientation, rows[:, 4:]])


def matrix_table(t: np.ndarray, position: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N, 22) rows of the ``matrix`` encoding (K, D flattened row-major)."""
    n = len(t)
    return np.column_stack([t, position, k.reshape(n, 9), d.reshape(n, 9)])


def principal_table(
    t: np.ndarray, position: np.ndarray, quat: np.ndarray, k: np.ndarray, d: np.ndarray
) -> np.ndarray:
    """(N, 14) rows of the ``principal`` encoding; ``quat`` (N, 4) x y z w, ``k``, ``d`` (N, 3)."""
    return np.column_stack([t, position, quat, k, d])


def diagonal_table(t: np.ndarray, position: np.ndarray, k: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(N, 10) rows of the ``diagonal`` encoding from full (N, 3, 3) K and D."""
    return np.column_stack(
        [t, position, np.diagonal(k, axis1=1, axis2=2), np.diagonal(d, axis1=1, axis2=2)]
    )


def write_csv(path: Path, columns: Sequence[str], rows: np.ndarray) -> None:
    """Header line and rows; ``repr`` of each float (shortest round-trip decimal)."""
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(",".join(columns) + "\n")
        for row in rows.tolist():
            f.write(",".join(map(repr, row)) + "\n")


def profile_arrays(
    t: np.ndarray,
    position: np.ndarray,
    stiffness: np.ndarray,
    damping: np.ndarray,
    rotation: np.ndarray,
    principal_stiffness: np.ndarray,
    principal_damping: np.ndarray,
    valid: np.ndarray,
    haptic_stiffness: np.ndarray,
) -> dict[str, np.ndarray]:
    """The arrays the ``json`` and ``npz`` encodings hold (shapes in the module docstring)."""
    return {
        "t": t,
        "position": position,
        "stiffness": stiffness,
        "damping": damping,
        "rotation": rotation,
        "principal_stiffness": principal_stiffness,
        "principal_damping": principal_damping,
        "valid": valid.astype(bool),
        "haptic_stiffness": haptic_stiffness,
    }


def write_json(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """``{"meta": …, "t": […], "stiffness": [[[…]]], …}``; floats round-trip exactly."""
    doc: dict[str, Any] = {"meta": meta}
    doc.update({name: a.tolist() for name, a in arrays.items()})
    with open(path, "w", encoding="utf-8") as f:
        json.dump(doc, f, allow_nan=False)
        f.write("\n")


def write_npz(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Compressed NPZ of the arrays plus ``meta`` (a 0-d unicode array holding JSON)."""
    # through a file object: np.savez would append ".npz" to a temporary name
    with open(path, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
