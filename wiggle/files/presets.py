"""The presets that ship with wiggle, found by name.

The repository keeps them in its top-level ``profiles/`` folder; an installed copy has the
same files inside the package as ``wiggle.profiles``, read with :mod:`importlib.resources`,
so a preset name works from any directory:

- parameter sets: ``profiles/*.toml`` (``default``, ``study-icar2021``);
- reference sets: ``profiles/references/*.toml`` (``icar2021``);
- example sessions: ``profiles/examples/*.csv`` (``fig3``);
- robot models: ``profiles/robots/*.xml`` (``panda``), MJCF for ``wiggle simulate``.

A preset's name is its file name without the suffix. Where a command takes a file it also
takes a preset name of the right kind; an existing path always wins over a name.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Literal

from wiggle.errors import InputError

Kind = Literal["params", "references", "example", "robot"]

#: Each kind's folder below the presets' root and its files' suffix.
_LAYOUT: dict[str, tuple[str, str]] = {
    "params": ("", ".toml"),
    "references": ("references", ".toml"),
    "example": ("examples", ".csv"),
    "robot": ("robots", ".xml"),
}

#: What each shipped file is, for ``wiggle presets``. A file that is missing here is still a
#: preset; its first comment line stands in.
_SUMMARIES: dict[str, str] = {
    "default": "the paper's method values (100 Hz, 1 s window), force feedback for a Touch",
    "study-icar2021": "the ICAR 2021 user study: sigma 0.08-0.5 m, for the icar2021 references",
    "icar2021": "the study's 144 reference ellipsoids: 1/2 DoF x horizontal/vertical, 4 repetitions",
    "fig3": "Fig. 3 input: a 1 Hz wiggle along x from 4.5 s, 600 N/m expected; 10 s at 100 Hz",
    "panda": "Franka Emika Panda for wiggle simulate: Franka's DH table and limits, Gaz et al. inertials",
}


@dataclass(frozen=True)
class Preset:
    """One shipped file.

    Attributes
    ----------
    name : the file name without suffix, what ``--params`` / ``--references`` accept.
    kind : ``"params"``, ``"references"``, ``"example"`` or ``"robot"``.
    path : where the file is (inside the installed package, or the checkout's ``profiles/``).
    summary : one line saying what it is.
    """

    name: str
    kind: Kind
    path: Path
    summary: str


def presets_root() -> Path:
    """The folder the presets are read from (``wiggle/profiles`` once installed)."""
    # Installed from a wheel or in editable mode, the package is on disk: a plain Path.
    return Path(str(resources.files("wiggle.profiles")))


def list_presets(kind: Kind | None = None) -> list[Preset]:
    """Every shipped preset (of one ``kind``), in the order params, references, examples, robots."""
    found = []
    root = presets_root()
    for k, (folder, suffix) in _LAYOUT.items():
        if kind is not None and k != kind:
            continue
        for path in sorted((root / folder).glob(f"*{suffix}")):
            summary = _SUMMARIES.get(path.stem) or _first_comment(path)
            found.append(Preset(path.stem, k, path, summary))  # type: ignore[arg-type]
    return found


def find_preset(name: str, kind: Kind | None = None) -> Preset:
    """The preset called ``name`` (of ``kind``, if given).

    Raises
    ------
    InputError
        naming the presets there are, when none is called ``name``.
    """
    candidates = list_presets(kind)
    for preset in candidates:
        if preset.name == name:
            return preset
    what = "preset" if kind is None else f"{_KIND_NAMES[kind]} preset"
    names = ", ".join(p.name for p in candidates)
    raise InputError(None, f"no {what} named {name!r} (there are: {names})")


def preset_of(path: str | Path) -> Preset | None:
    """The shipped preset that is the file ``path``, or None (a file of the user's)."""
    try:
        target = Path(path).resolve()
    except (OSError, RuntimeError):
        return None
    return next((p for p in list_presets() if p.path.resolve() == target), None)


def resolve(spec: str | Path, kind: Kind | None = None) -> Path:
    """The file ``spec`` names: an existing path, else the preset of that name (and kind).

    A ``spec`` that is neither an existing file nor a preset name is returned as a path when
    it looks like one (a folder or a suffix in it), so the reader says "no such file".

    Raises
    ------
    InputError
        when ``spec`` looks like a bare name and no preset (of ``kind``) has it.
    """
    path = Path(spec)
    text = str(spec)
    bare = not ("/" in text or "\\" in text or path.suffix)
    # A folder of that name in the working directory does not hide the preset (a preset is a
    # file; ``./default/`` next to the user's data must not stop ``--params default``).
    if path.exists() and not (bare and path.is_dir()):
        return path
    if not bare:
        return path
    try:
        return find_preset(text, kind).path
    except InputError as exc:
        raise InputError(path, f"no such file, and {exc.detail}") from None


_KIND_NAMES = {
    "params": "parameter",
    "references": "reference-set",
    "example": "example",
    "robot": "robot-model",
}


def _first_comment(path: Path) -> str:
    try:
        with path.open(encoding="utf-8") as f:
            for line in f:
                if line.startswith("#"):
                    return line.lstrip("#").strip()
    except OSError:
        pass
    return ""
