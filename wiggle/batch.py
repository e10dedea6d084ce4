"""Many sessions at once: one profile per input, in parallel processes.

A failure in one input is reported by name and does not lose the others' results.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from wiggle.compute import ComputeSummary, compute_profile
from wiggle.errors import WiggleError
from wiggle.files.csv_import import Trajectory
from wiggle.params import Params

PROFILE_SUFFIX = ".profile.h5"


@dataclass(frozen=True)
class BatchResult:
    """One input's outcome: its summary, or the one-line error that stopped it."""

    input: Path
    output: Path
    summary: ComputeSummary | None = None
    error: str | None = None


def output_path(input_path: Path, out_dir: Path) -> Path:
    """Where the profile of ``input_path`` goes: ``out_dir/<stem>.profile.h5``."""
    return out_dir / (input_path.stem + PROFILE_SUFFIX)


def _one(
    input_path: Path,
    output: Path,
    params: Params | None,
    trajectory: Trajectory | None,
    units: str,
    force: bool,
) -> BatchResult:
    try:
        summary = compute_profile(input_path, output, params, trajectory, units, force)
    except WiggleError as exc:
        return BatchResult(input_path, output, error=str(exc))
    except OSError as exc:
        return BatchResult(
            input_path, output, error=f"{exc.filename or input_path}: {exc.strerror or exc}"
        )
    except Exception as exc:  # a bug must not lose the other inputs' results: report it by name
        return BatchResult(
            input_path, output, error=f"{input_path}: unexpected {type(exc).__name__}: {exc}"
        )
    return BatchResult(input_path, output, summary)


def compute_many(
    inputs: Sequence[str | Path],
    out_dir: str | Path,
    params: Params | None = None,
    trajectory: Trajectory | None = None,
    units: str = "m",
    force: bool = False,
    jobs: int | None = None,
    on_done: Callable[[BatchResult], None] | None = None,
) -> list[BatchResult]:
    """Compute one profile per input into ``out_dir``, ``jobs`` processes at a time.

    Parameters
    ----------
    inputs : session ``.h5`` or CSV files; their stems must be distinct.
    out_dir : existing directory for the profiles (``<stem>.profile.h5``).
    params, trajectory, units, force : as :func:`wiggle.compute.compute_profile`.
    jobs : worker processes (default: the number of CPUs, at most one per input).
    on_done : called in this process as each input finishes, in completion order.

    Returns
    -------
    list of BatchResult, in the order of ``inputs``.

    Raises
    ------
    ValueError
        for duplicate stems (two outputs of the same name) or a missing ``out_dir``.
    """
    paths = [Path(p) for p in inputs]
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ValueError(f"{out_dir}: output directory does not exist")
    outputs = [output_path(p, out_dir) for p in paths]
    seen: dict[Path, Path] = {}
    for p, o in zip(paths, outputs, strict=True):
        if o in seen:
            raise ValueError(f"{p} and {seen[o]} would both write {o}")
        seen[o] = p
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(paths)))
    results: dict[int, BatchResult] = {}
    if jobs == 1:
        for i, (p, o) in enumerate(zip(paths, outputs, strict=True)):
            results[i] = _one(p, o, params, trajectory, units, force)
            if on_done:
                on_done(results[i])
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {
                pool.submit(_one, p, o, params, trajectory, units, force): i
                for i, (p, o) in enumerate(zip(paths, outputs, strict=True))
            }
            for fut in as_completed(futures):
                i = futures[fut]
                results[i] = fut.result()
                if on_done:
                    on_done(results[i])
    return [results[i] for i in range(len(paths))]
