"""CSV import of sessions and trajectories.

A CSV file has one header line, then one sample per line; lines starting with ``#`` and
blank lines are ignored. Session files use one of two column sets, plus an optional
``buttons`` column (integer bitmask, bit 0 = button 1 "done")::

    t, marker_x, marker_y, marker_z, ee_x, ee_y, ee_z    base frame, metres
    t, dev_x, dev_y, dev_z                              device deviation, device frame

``t`` is in seconds and strictly increasing. Device deviations are mapped into the base
frame with the parameters' device frame and scale (``x_m = x + s R d``); ``units="mm"``
reads positions in millimetres (raw OpenHaptics). Trajectory files have ``t, x, y, z``
(base frame, metres): the equilibrium point, interpolated linearly at sample times; and
optionally ``qx, qy, qz, qw``: the end-effector orientation, a quaternion (x, y, z, w) in
the base frame, slerped at sample times.
Any other content is an :class:`~wiggle.errors.InputError` naming the line.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wiggle.errors import InputError
from wiggle.files.session import Events, Samples, Session, SessionInfo, events_from_buttons
from wiggle.limits import MAX_POSITION_M, MAX_TIME_S
from wiggle.method.haptics import marker_from_device
from wiggle.method.rotations import continuous_quaternions, slerp
from wiggle.params import Params

BASE_COLUMNS = ("t", "marker_x", "marker_y", "marker_z", "ee_x", "ee_y", "ee_z")
DEVICE_COLUMNS = ("t", "dev_x", "dev_y", "dev_z")
TRAJECTORY_COLUMNS = ("t", "x", "y", "z")
TRAJECTORY_POSE_COLUMNS = (*TRAJECTORY_COLUMNS, "qx", "qy", "qz", "qw")
UNIT_SCALE = {"m": 1.0, "mm": 1e-3}
MM_SUSPICION_M = 1.0  # a device deviation beyond this, read as metres, is most likely millimetres
MM_SUSPICION_POSITION_M = 5.0  # likewise a base-frame position: beyond any robot's reach


@dataclass(frozen=True)
class Table:
    """Numeric columns of a CSV file, with the file line number of every row (1-based)."""

    columns: dict[str, np.ndarray]
    lines: np.ndarray
    header_line: int

    def __len__(self) -> int:
        return len(self.lines)


def read_table(
    path: str | Path, column_sets: tuple[tuple[str, ...], ...], optional: tuple[str, ...] = ()
) -> Table:
    """Read a numeric CSV whose header is exactly one of ``column_sets`` plus some of ``optional``.

    Raises
    ------
    InputError
        naming the line of an unknown or missing column, a non-numeric cell, a wrong number of
        cells, a NaN or Inf, or time that does not strictly increase.
    """
    path = Path(path)
    text = _read_text(path)
    # Lines end at "\n" (and "\r\n") only: str.splitlines also breaks at form feeds and
    # U+2028 inside a comment, and every later line number would be off.
    lines = [line.removesuffix("\r") for line in text.split("\n")]
    if lines and lines[-1] == "":
        lines.pop()
    header_idx = next(
        (i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")),
        None,
    )
    if header_idx is None:
        raise InputError(
            path,
            "no header line (empty file)" if not text.strip() else "no header line, only comments",
        )
    header = [c.strip() for c in lines[header_idx].split(",")]
    where = f"line {header_idx + 1}"
    first = lines[header_idx].strip()
    if len(header) == 1 and (
        (first.startswith("[") and first.endswith("]")) or re.match(r"^[A-Za-z_][\w.-]*\s*=", first)
    ):
        # "[method]" or "name = value": TOML (a parameter file or a reference set), not a table.
        raise InputError(
            path,
            "is a TOML file (parameters or references?), not a CSV session: give it with "
            "--params or --references, and the session as the input",
            where,
        )
    if len(set(header)) != len(header):
        raise InputError(path, f"duplicate column in header {header}", where)
    names = set(header) - set(optional)
    chosen = next((cs for cs in column_sets if names == set(cs)), None)
    if chosen is None:
        expected = " or ".join(", ".join(cs) for cs in column_sets)
        unknown = names - set().union(*map(set, column_sets))
        closest = min(column_sets, key=lambda cs: len(set(cs) ^ names))
        missing = set(closest) - names
        if unknown:
            problem = f"unknown column {sorted(unknown)[0]!r}"
        elif missing:
            problem = f"missing column {sorted(missing)[0]!r}"
        else:
            extra = ", ".join(sorted(names - set(closest)))
            problem = f"columns of two column sets mixed ({extra} beside {', '.join(closest)})"
        raise InputError(path, f"{problem}; expected columns {expected}", where)

    data_idx = [
        i
        for i in range(header_idx + 1, len(lines))
        if lines[i].strip() and not lines[i].lstrip().startswith("#")
    ]
    line_no = np.array(data_idx, dtype=np.int64) + 1
    width = len(header)
    if not data_idx:
        raise InputError(path, "no data rows after the header", where)
    try:
        values = np.loadtxt(
            io.StringIO("\n".join(lines[i] for i in data_idx)),
            delimiter=",",
            ndmin=2,
            dtype=np.float64,
        )
        if values.shape[1] != width:
            raise ValueError
    except ValueError:
        _locate_bad_cell(path, lines, data_idx, header)
        raise  # _locate_bad_cell always raises; this keeps type checkers content
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        col = header[int(np.argmax(~np.isfinite(values[r])))]
        raise InputError(path, f"NaN or Inf in column {col!r}", f"line {line_no[r]}")
    # Positions past a robot's reach, even in millimetres, are corrupt data or a unit mix-up.
    spatial = [k for k, c in enumerate(header) if c not in ("t", "buttons")]
    big = (np.abs(values[:, spatial]) > MAX_POSITION_M * 1e3).any(axis=1) if spatial else None
    if big is not None and big.any():
        r = int(np.argmax(big))
        k = spatial[int(np.argmax(np.abs(values[r, spatial]) > MAX_POSITION_M * 1e3))]
        raise InputError(
            path,
            f"{values[r, k]:.3g} in column {header[k]!r} is beyond any reach ({MAX_POSITION_M:g} m)",
            f"line {line_no[r]}",
        )
    columns = {name: values[:, k] for k, name in enumerate(header)}
    t = columns["t"]
    late = np.abs(t) > MAX_TIME_S
    if late.any():  # here, with the line, not after the work (as every reader does)
        r = int(np.argmax(late))
        raise InputError(
            path, f"time t = {t[r]:g} s is beyond the limit {MAX_TIME_S:g} s", f"line {line_no[r]}"
        )
    steps = np.diff(t) <= 0
    if steps.any():
        r = int(np.argmax(steps)) + 1
        raise InputError(
            path,
            f"time not strictly increasing (t = {t[r]:g} s after {t[r - 1]:g} s)",
            f"line {line_no[r]}",
        )
    return Table(columns, line_no, header_idx + 1)


def _check_reach(path: Path, table: Table, arrays: dict[str, np.ndarray]) -> None:
    """Refuse positions (m, after unit scaling) beyond :data:`MAX_POSITION_M`, naming the line."""
    for what, a in arrays.items():
        big = (np.abs(a) > MAX_POSITION_M).any(axis=1)
        if big.any():
            r = int(np.argmax(big))
            raise InputError(
                path,
                f"{what} position {np.abs(a[r]).max():.3g} m is beyond any reach "
                f"({MAX_POSITION_M:g} m; millimetres read as metres?)",
                f"line {table.lines[r]}",
            )


def _read_text(path: Path) -> str:
    if path.is_dir():
        raise InputError(path, "is a directory, not a CSV file")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read ({exc.strerror})") from None
    if b"\0" in raw[:4096]:
        raise InputError(path, "binary data, not a CSV text file")
    try:
        return raw.decode("utf-8-sig")  # -sig: spreadsheet programs start files with a BOM
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            path, "not UTF-8 text (binary data?), not a CSV file", f"line {line}"
        ) from None


def _locate_bad_cell(path: Path, lines: list[str], data_idx: list[int], header: list[str]) -> None:
    for i in data_idx:
        cells = lines[i].split(",")
        if len(cells) != len(header):
            raise InputError(
                path, f"expected {len(header)} values, got {len(cells)}", f"line {i + 1}"
            )
        for name, cell in zip(header, cells, strict=True):
            try:
                if "_" in cell:  # Python's float() takes "1_000"; numpy's parser does not
                    raise ValueError
                float(cell)
            except ValueError:
                raise InputError(
                    path, f"not a number in column {name!r}: {cell.strip()!r}", f"line {i + 1}"
                ) from None
    raise InputError(path, "could not parse the data rows")


def load_csv_session(
    path: str | Path, params: Params, units: str = "m", trajectory: Trajectory | None = None
) -> Session:
    """Import a session CSV (either column set, optional ``buttons``) into memory.

    Parameters
    ----------
    path : the CSV file.
    params : resolved parameters; the device frame and scale map ``dev_*`` columns.
    units : ``"m"`` or ``"mm"``, the unit of every position column.
    trajectory : the equilibrium point for the ``dev_*`` column set (default: the origin).

    Returns
    -------
    Session
        with ``warnings`` (e.g. positions that look like millimetres read as metres).
    """
    path = Path(path)
    if units not in UNIT_SCALE:
        raise InputError(path, f"unknown units {units!r} (expected m or mm)")
    scale = UNIT_SCALE[units]
    table = read_table(path, (BASE_COLUMNS, DEVICE_COLUMNS), optional=("buttons",))
    c = table.columns
    t = c["t"]
    rotation = params.device.rotation
    if "dev_x" in c:
        device = np.column_stack([c["dev_x"], c["dev_y"], c["dev_z"]]) * scale
        ee = trajectory.at(t) if trajectory is not None else np.zeros((len(t), 3))
        marker = marker_from_device(ee, device, params.device)
    else:
        marker = np.column_stack([c["marker_x"], c["marker_y"], c["marker_z"]]) * scale
        ee = np.column_stack([c["ee_x"], c["ee_y"], c["ee_z"]]) * scale
        device = (marker - ee) @ rotation / params.device.scale
    _check_reach(path, table, {"marker": marker, "end-effector": ee, "device": device})
    buttons = None
    if "buttons" in c:
        b = c["buttons"]
        bad = (b < 0) | (b != np.round(b)) | (b >= 2**32)
        if bad.any():
            r = int(np.argmax(bad))
            raise InputError(
                path,
                f"buttons must be a non-negative integer bitmask, got {b[r]:g}",
                f"line {table.lines[r]}",
            )
        buttons = b.astype(np.uint32)
    warnings = []
    if units == "m":
        worst = float(np.abs(device).max(initial=0.0))
        farthest = float(np.abs(ee).max(initial=0.0)) if "dev_x" not in c else 0.0
        if farthest > MM_SUSPICION_POSITION_M:
            warnings.append(
                f"{path}: end-effector positions up to {farthest:.3g} m look like millimetres "
                "read as metres; use --units mm"
            )
        elif worst > MM_SUSPICION_M:
            warnings.append(
                f"{path}: device deviations up to {worst:.3g} m look like millimetres read as metres; "
                "use --units mm"
            )
    rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else params.method.rate_hz
    info = SessionInfo(source=f"csv:{path.name}", rate_hz=rate, params=params.to_dict())
    events = events_from_buttons(t, buttons) if buttons is not None else None
    samples = Samples(t=t, marker=marker, ee=ee, device=device, buttons=buttons)
    return Session(samples, info, events or Events(), None, path, tuple(warnings))


@dataclass(frozen=True)
class Trajectory:
    """An equilibrium trajectory along which the stiffness is commanded.

    Attributes
    ----------
    t : (M,) s, strictly increasing.
    position : (M, 3) m, base frame.
    orientation : (M, 4) unit quaternions (x, y, z, w), base frame, sign-continuous; None
        when the file gives none (then the orientation is *unknown*, never identity).
    path : the file it was read from.
    """

    t: np.ndarray
    position: np.ndarray
    path: Path | None = None
    orientation: np.ndarray | None = None

    def at(self, t: np.ndarray) -> np.ndarray:
        """(N, 3) positions linearly interpolated at times ``t`` (held at the ends)."""
        return np.column_stack([np.interp(t, self.t, self.position[:, k]) for k in range(3)])

    def orientation_at(self, t: np.ndarray) -> np.ndarray | None:
        """(N, 4) orientations (x, y, z, w) slerped at times ``t`` (held at the ends), or None."""
        if self.orientation is None:
            return None
        return slerp(self.t, self.orientation, np.asarray(t, dtype=float))

    def covers(self, t0: float, t1: float) -> bool:
        """Whether the trajectory spans [t0, t1]."""
        return bool(self.t[0] <= t0 and self.t[-1] >= t1)


def load_trajectory(path: str | Path, units: str = "m") -> Trajectory:
    """Read a trajectory CSV: ``t, x, y, z`` or ``t, x, y, z, qx, qy, qz, qw``.

    Positions in the base frame, metres (millimetres with ``units="mm"``); the optional
    end-effector orientation a quaternion (x, y, z, w) in the base frame, normalised on read
    and made sign-continuous (``q`` and ``-q`` are the same rotation).

    Raises
    ------
    InputError
        naming the line of a bad cell, or of a quaternion of (near) zero norm.
    """
    path = Path(path)
    table = read_table(path, (TRAJECTORY_COLUMNS, TRAJECTORY_POSE_COLUMNS))
    c = table.columns
    position = np.column_stack([c["x"], c["y"], c["z"]]) * UNIT_SCALE.get(units, 1.0)
    _check_reach(path, table, {"trajectory": position})
    orientation = None
    if "qw" in c:
        q = np.column_stack([c["qx"], c["qy"], c["qz"], c["qw"]])
        norm = np.linalg.norm(q, axis=1)
        bad = norm < 1e-6
        if bad.any():
            r = int(np.argmax(bad))
            raise InputError(
                path,
                f"quaternion qx, qy, qz, qw has norm {norm[r]:.3g}; it must be a rotation",
                f"line {table.lines[r]}",
            )
        orientation = continuous_quaternions(q / norm[:, None])
    return Trajectory(c["t"], position, path, orientation)
