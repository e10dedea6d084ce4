"""Parameter files: a TOML file or a shipped preset, by path or by name -> :class:`~wiggle.params.Params`.

The layout of the file and the meaning of each key are in :mod:`wiggle.params`, which
holds the dataclasses and their validation; this module only finds and reads the file.
"""

from __future__ import annotations

from pathlib import Path

from wiggle.files.presets import resolve
from wiggle.files.toml_file import read_toml
from wiggle.params import Params


def load_params(path: str | Path | None = None) -> Params:
    """Load and validate a parameter file or preset; ``None`` gives the ``default`` preset's values.

    Parameters
    ----------
    path : a TOML file, or the name of a shipped parameter preset (``"study-icar2021"``);
        an existing file wins over a preset of the same name.

    Raises
    ------
    InputError
        when the file cannot be read, is not TOML, or has an unknown or bad key; or when a
        bare name is no preset.
    """
    if path is None:
        return Params()
    path = resolve(path, "params")
    data = read_toml(path, "parameter file")
    return Params.from_dict(data, str(path), path)
