"""Replay of a recorded CSV as a device (``--source csv:PATH``).

The file is one of the session CSV column sets of :mod:`wiggle.files.csv_import` (DESIGN.md
section 4), parsed by :func:`~wiggle.files.csv_import.load_csv_session` so that a bad file fails
with the same one-line error as ``wiggle compute``:

- ``t, dev_x, dev_y, dev_z`` — the device deviation as recorded;
- ``t, marker_x, ..., ee_z`` — the device deviation derived as ``compute`` does,
  ``d = R^T (x_m - x) / s`` with the parameters' device frame and scale;

plus an optional ``buttons`` column. ``read(t)`` returns the row at or just before loop time
``t`` measured from the file's first time stamp (zero-order hold), so a file recorded at any
rate replays at the loop's rate; :meth:`CsvReplaySource.finished` tells the recorder when
the file is exhausted. Whether to pace the replay in real time is the recorder's business.
The replayed person cannot react: the feedback force and the view are ignored.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from wiggle.devices.base import DeviceSample, OperatorView
from wiggle.files.csv_import import load_csv_session
from wiggle.params import Params

#: Loop times within this of a row's time stamp count as reaching it (s): ``t_i - t_0`` of
#: a text file and ``k / rate`` of the loop differ by rounding.
TIME_TOLERANCE_S = 1e-6


class CsvReplaySource:
    """A recorded CSV session played back as a clocked device.

    Parameters
    ----------
    path : the CSV file.
    params : resolved parameters: the device frame and scale derive the device deviation of
        a base-frame (marker/ee) file.
    units : ``"m"`` or ``"mm"``, the unit of every position column.

    Raises
    ------
    InputError
        naming the file and line, for anything :func:`~wiggle.files.csv_import.load_csv_session`
        rejects.
    """

    clocked = True

    def __init__(self, path: str | Path, params: Params, units: str = "m") -> None:
        self.path = Path(path)
        session = load_csv_session(self.path, params, units=units)
        samples = session.samples
        self.name = f"csv:{self.path.name}"
        self.units = units
        #: Warnings of the import (e.g. positions that look like millimetres read as metres).
        self.warnings: tuple[str, ...] = session.warnings
        self._t_file = np.asarray(samples.t, dtype=np.float64)
        self._t = self._t_file - self._t_file[0]
        assert samples.device is not None  # load_csv_session always derives it
        self._device = np.asarray(samples.device, dtype=np.float64)
        self._ee = np.asarray(samples.ee, dtype=np.float64)
        n = len(self._t)
        self._buttons = (
            np.zeros(n, dtype=np.int64)
            if samples.buttons is None
            else np.asarray(samples.buttons, dtype=np.int64)
        )
        self.has_buttons = samples.buttons is not None
        self.column_set = "device" if "dev_x" in _header_names(self.path) else "marker/ee"
        self._force = np.zeros(3)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last row, s."""
        return float(self._t[-1])

    @property
    def rows(self) -> int:
        """Number of data rows."""
        return len(self._t)

    def index_at(self, t: float) -> int:
        """Row shown at loop time ``t`` s: the last one at or before it (the first before 0)."""
        i = int(np.searchsorted(self._t, float(t) + TIME_TOLERANCE_S, side="right")) - 1
        return max(i, 0)

    def finished(self, t: float) -> bool:
        """True once loop time ``t`` s is past the last row (the recorder stops then)."""
        return float(t) > self.duration_s + TIME_TOLERANCE_S

    def ee_at(self, t: float) -> np.ndarray:
        """(3,) end-effector position of the row at loop time ``t``, m, base frame (zeros for
        a ``dev_*`` file, which has none)."""
        return self._ee[self.index_at(t)].copy()

    # ---------------------------------------------------------------- the protocol

    def start(self) -> None:
        """Nothing to open: the file was read when the source was made."""

    def stop(self) -> None:
        """Nothing to release. Safe to call twice."""
        self._force = np.zeros(3)

    def read(self, t: float) -> DeviceSample:
        """The row at or just before loop time ``t`` s (held after the last row).

        Returns
        -------
        DeviceSample
            device deviation (3,) m in the device frame, the row's buttons, ``seq`` = row
            index, ``t_device`` = the row's own time stamp in the file (s).
        """
        i = self.index_at(t)
        return DeviceSample(
            self._device[i].copy(), int(self._buttons[i]), i, float(self._t_file[i])
        )

    def send_force(self, force: np.ndarray) -> None:
        """Ignored: a recording cannot be pushed."""
        self._force = np.asarray(force, dtype=np.float64)

    def observe(self, view: OperatorView) -> None:
        """Ignored: a recording cannot react."""

    def device_info(self) -> dict[str, Any]:
        """The replayed file and its extent, for the session's ``device_info``."""
        return {
            "model": "csv replay",
            "file": str(self.path),
            "columns": self.column_set,
            "units": self.units,
            "rows": self.rows,
            "duration_s": self.duration_s,
            "buttons": self.has_buttons,
        }


def _header_names(path: Path) -> set[str]:
    """Column names of an already validated CSV's header line."""
    with open(path, encoding="utf-8") as f:
        for line in f:
            if line.strip() and not line.lstrip().startswith("#"):
                return {c.strip() for c in line.split(",")}
    return set()
