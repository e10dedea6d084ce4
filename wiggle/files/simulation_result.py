"""The result of ``wiggle simulate``: HDF5, format ``wiggle-simulation``.

Root attributes (beside those every wiggle file carries): ``source_file``, ``robot``,
``target``, ``hold_s``, ``probe_force_n``, ``tolerance``, ``worst_deviation``, ``ok``,
``damping`` (JSON), ``warnings`` (JSON list). One group per friction case,
``friction_off`` and ``friction_on``, with attributes ``tracking_max_m``, ``tracking_rms_m``
and these datasets (P probes, T trace samples; units in each dataset's ``units``):

=============================== ============ =========================================
name                            shape        what
=============================== ============ =========================================
probe_time                      (P,)         s from the profile's start
stiffness_commanded             (P, 3, 3)    K as executed at the probe time, N/m
principal_axes                  (P, 3, 3)    its principal axes (columns, ascending)
stiffness_frozen                (P, 3, 3)    realised K, command held, N/m
ratio_frozen                    (P, 3)       realised / commanded per principal axis
damping_ratio                   (P, 3)       ζ per principal axis (K frozen)
settling_time                   (P, 3)       2 % settling time per principal axis, s
apparent_mass                   (P, 3)       fitted apparent mass per axis, kg
mode_damping_ratio              (P, 3)       ζ of the least-damped closed-loop mode a
                                             push along each axis excites (NaN: friction)
mode_frequency                  (P, 3)       that mode's natural frequency, Hz
stiffness_playing               (P, 3, 3)    realised K while playing (NaN: not probed)
stiffness_playing_commanded     (P, 3, 3)    commanded K over the playing pushes, N/m
ratio_playing                   (P, 3)       realised / commanded while playing
torque_share                    (7,)         max |τ| / limit per joint
limit_margin                    (7,)         min distance to a joint limit, rad
trace_t, trace_position,        (T,), (T, 3) the unprobed run at 100 Hz: s, m, m,
trace_commanded, trace_q,       (T, 7)       rad, N m
trace_tau
=============================== ============ =========================================

Matrices row-major; base frame of the robot model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wiggle.errors import InputError
from wiggle.files.h5format import create_hdf5, dataset, open_wiggle_file, write_root_attrs
from wiggle.files.output import atomic_output

FORMAT = "wiggle-simulation"
FORMAT_VERSION = 1

#: Every dataset of a case group: (trailing shape, units).
CASE_DATASETS: dict[str, tuple[tuple[int, ...], str]] = {
    "probe_time": ((), "s"),
    "stiffness_commanded": ((3, 3), "N/m"),
    "principal_axes": ((3, 3), "1"),
    "stiffness_frozen": ((3, 3), "N/m"),
    "ratio_frozen": ((3,), "1"),
    "damping_ratio": ((3,), "1"),
    "settling_time": ((3,), "s"),
    "apparent_mass": ((3,), "kg"),
    "mode_damping_ratio": ((3,), "1"),
    "mode_frequency": ((3,), "Hz"),
    "stiffness_playing": ((3, 3), "N/m"),
    "stiffness_playing_commanded": ((3, 3), "N/m"),
    "ratio_playing": ((3,), "1"),
    "torque_share": ((), "1"),
    "limit_margin": ((), "rad"),
    "trace_t": ((), "s"),
    "trace_position": ((3,), "m"),
    "trace_commanded": ((3,), "m"),
    "trace_q": ((7,), "rad"),
    "trace_tau": ((7,), "N m"),
}
#: Datasets a result written before they existed lacks (read back as NaN).
LATER_DATASETS = ("mode_damping_ratio", "mode_frequency")
CASES = ("friction_off", "friction_on")
ATTRIBUTES = ("source_file", "robot", "target", "hold_s", "probe_force_n", "tolerance", "ok")
#: Root attributes held as JSON text.
JSON_ATTRIBUTES = ("damping", "warnings")


@dataclass(frozen=True)
class SimulationFile:
    """A result file read back: root attributes and, per case present, its arrays."""

    path: Path
    attrs: dict[str, object]
    cases: dict[str, dict[str, np.ndarray]]


def write_simulation_result(
    path: Path, attrs: dict[str, object], cases: dict[str, dict[str, np.ndarray]], force: bool
) -> None:
    """Write a result atomically; ``cases`` maps a name of :data:`CASES` to its datasets
    (every name of :data:`CASE_DATASETS`) plus ``tracking_max_m`` and ``tracking_rms_m``."""
    with atomic_output(path, force) as tmp, create_hdf5(tmp) as f:
        write_root_attrs(f, FORMAT, FORMAT_VERSION, {})
        for key, value in attrs.items():
            f.attrs[key] = json.dumps(value) if isinstance(value, dict | list | tuple) else value
        for name, data in cases.items():
            g = f.create_group(name)
            for key in ("tracking_max_m", "tracking_rms_m"):
                g.attrs[key] = float(data[key])
            for key, (_, units) in CASE_DATASETS.items():
                ds = g.create_dataset(key, data=np.asarray(data[key], dtype=float))
                ds.attrs["units"] = units


def read_simulation_result(path: str | Path) -> SimulationFile:
    """Read a result file.

    Raises
    ------
    InputError
        for a file that is not a readable simulation result, naming the dataset at fault.
    """
    path = Path(path)
    with open_wiggle_file(path, FORMAT, FORMAT_VERSION) as f:
        attrs = {k: f.attrs[k] for k in ATTRIBUTES if k in f.attrs}
        attrs = {k: v.decode() if isinstance(v, bytes) else v for k, v in attrs.items()}
        for key in JSON_ATTRIBUTES:
            raw = f.attrs.get(key)
            try:
                attrs[key] = json.loads(raw) if isinstance(raw, str | bytes) else None
            except ValueError:
                raise InputError(path, "is not JSON", f"attribute {key}") from None
        cases: dict[str, dict[str, np.ndarray]] = {}
        for name in CASES:
            if name not in f:
                continue
            data = {}
            for key, (tail, _) in CASE_DATASETS.items():
                if key in LATER_DATASETS and f"{name}/{key}" not in f:
                    data[key] = np.full((len(f[f"{name}/probe_time"]), *tail), np.nan)
                    continue
                data[key] = np.asarray(dataset(f, f"{name}/{key}", path, tail)[()], dtype=float)
            probes = {
                len(data[k])
                for k in CASE_DATASETS
                if not k.startswith(("trace", "torque", "limit"))
            }
            if len(probes) != 1:
                raise InputError(path, "probe datasets of different lengths", f"group /{name}")
            cases[name] = data
        if not cases:
            raise InputError(path, "holds no friction_off or friction_on group")
    return SimulationFile(path, attrs, cases)
