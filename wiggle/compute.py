"""``wiggle compute``: a session (HDF5 or CSV) -> a stiffness profile file.

The input is read in chunks of a whole number of windows, each with the window before it
prepended, so windows straddling chunk borders are computed exactly and memory does not
grow with the session's length.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wiggle.errors import InputError
from wiggle.files import provenance
from wiggle.files.csv_import import Trajectory
from wiggle.files.output import atomic_output, check_output
from wiggle.files.profile import (
    BackgroundAppender,
    Profile,
    ProfileInfo,
    ProfileWriter,
    read_profile,
)
from wiggle.files.provenance import FileHash, operation
from wiggle.files.session import Samples, Session, SessionReader, Trial, trials_from_events
from wiggle.files.session_input import open_session_input
from wiggle.method.haptics import haptic_stiffness
from wiggle.method.kernel import (
    PIECE_ROWS,
    BatchKernel,
    default_threads,
    piece_rows_for,
    piece_step,
)
from wiggle.method.stiffness import batch_rows, empty_batch
from wiggle.params import Params
from wiggle.refine import Prior, Refinement, overwrite_spans

#: Rows per chunk, rounded down to a whole number of the kernel's pieces (of windows, for
#: smaller chunks): four pieces of one kernel thread, two of several, while a chunk's
#: arrays, about 1 kB a row in all, stay near 70 MB (twice as long was 4% slower end to
#: end with 16k pieces).
CHUNK_SAMPLES = 1 << 16

ProgressCallback = Callable[[int, int], None]


@dataclass(frozen=True)
class ComputeSummary:
    """What ``compute`` made, for the report.

    Attributes
    ----------
    samples : N.
    duration_s : t[-1] - t[0].
    rate_hz : the input's sample rate.
    window_samples : L.
    valid_share : share of samples past warm-up, in [0, 1].
    diagonal_min_n_per_m, diagonal_max_n_per_m : (3,) range of K_xx, K_yy, K_zz over valid samples.
    principal_min_n_per_m, principal_max_n_per_m : range of the principal stiffnesses over valid samples.
    trials : number of trials carried over.
    warnings : things the user should know (one line each).
    """

    input: Path
    output: Path
    samples: int
    duration_s: float
    rate_hz: float
    window_samples: int
    valid_share: float
    diagonal_min_n_per_m: np.ndarray
    diagonal_max_n_per_m: np.ndarray
    principal_min_n_per_m: float
    principal_max_n_per_m: float
    trials: int
    params: Params
    warnings: tuple[str, ...]


#: What a profile may be named: it is HDF5 whatever it is called, so only HDF5's names.
PROFILE_SUFFIXES = (".h5", ".hdf5")


def compute_profile(
    input_path: str | Path,
    output_path: str | Path,
    params: Params | None = None,
    trajectory: Trajectory | None = None,
    units: str = "m",
    force: bool = False,
    progress: ProgressCallback | None = None,
    chunk_samples: int = CHUNK_SAMPLES,
) -> ComputeSummary:
    """Compute the stiffness profile of a session and write it to ``output_path``.

    Parameters
    ----------
    input_path : a session ``.h5`` or a session CSV.
    output_path : the profile file; never overwritten unless ``force``; written atomically.
    params : parameters; default the session's stored parameters (CSV: the defaults).
    trajectory : equilibrium trajectory; default the session's ``ee``.
    units : ``"m"`` or ``"mm"``, for CSV position columns.
    force : overwrite an existing output.
    progress : called with (samples done, samples total) after each chunk.
    chunk_samples : rows per chunk (rounded down to whole windows).

    Raises
    ------
    InputError, OutputExistsError
    """
    input_path, output_path = Path(input_path), Path(output_path)
    if output_path.suffix.lower() not in PROFILE_SUFFIXES:
        raise InputError(
            output_path,
            "a profile is an HDF5 file: name it .h5 (a table for a controller: "
            "`wiggle export PROFILE --format matrix -o FILE.csv`)",
        )
    check_output(output_path, force, inputs=(input_path, getattr(trajectory, "path", None)))
    source, params = open_session_input(input_path, params, units, trajectory)
    try:
        return _compute(
            source, input_path, output_path, params, trajectory, force, progress, chunk_samples
        )
    finally:
        if isinstance(source, SessionReader):
            source.close()


def _compute(
    source: Session | SessionReader,
    input_path: Path,
    output_path: Path,
    params: Params,
    trajectory: Trajectory | None,
    force: bool,
    progress: ProgressCallback | None,
    chunk_samples: int,
) -> ComputeSummary:
    """The stages, in order: read (rate and window), plan (threads, pieces, chunks), the
    provenance, then kernel, finish and write chunk by chunk, then the summary."""
    n = len(source)
    rate, rate_warnings = _sample_rate(source, input_path)
    window = _window_samples(params, rate, n, input_path)
    warnings = list(source.warnings) + rate_warnings
    plan = _ChunkPlan.for_input(n, window, chunk_samples)
    refinement = _refinement(source, input_path, window / rate, params)
    info = _profile_info(input_path, params, trajectory, refinement, rate, window)
    # The equilibrium orientation: the given trajectory's (a trajectory replaces the
    # session's path, orientation included), else the session's own; else unknown.
    if trajectory is not None:
        orientation_from = "trajectory" if trajectory.orientation is not None else None
    else:
        orientation_from = "session" if source.has("ee_orientation") else None
    finish = _Finish(params, trajectory, orientation_from, refinement)
    with atomic_output(output_path, force) as tmp:
        writer = ProfileWriter(tmp, info, orientation=orientation_from is not None, rows=n)
        t_first, t_last, trials = _kernel_and_write(
            source, input_path, writer, info, plan, params, orientation_from, finish, progress
        )
    if trajectory is not None and not trajectory.covers(t_first, t_last):
        warnings.append(
            f"{trajectory.path}: trajectory spans {trajectory.t[0]:g}-{trajectory.t[-1]:g} s, "
            f"the session {t_first:g}-{t_last:g} s; positions outside are held at the ends"
        )
    m = params.method
    if abs(rate - m.rate_hz) > 0.01 * m.rate_hz:
        warnings.append(
            f"{input_path}: sampled at {rate:.4g} Hz, parameters say {m.rate_hz:g} Hz; "
            f"the window is {m.window_s:g} s = {window} samples at the data's rate"
        )
    ranges = finish.ranges
    return ComputeSummary(
        input=input_path,
        output=output_path,
        samples=n,
        duration_s=t_last - t_first,
        rate_hz=rate,
        window_samples=window,
        valid_share=ranges.count / n,
        diagonal_min_n_per_m=ranges.diagonal_min,
        diagonal_max_n_per_m=ranges.diagonal_max,
        principal_min_n_per_m=ranges.gain_min,
        principal_max_n_per_m=ranges.gain_max,
        trials=len(trials),
        params=params,
        warnings=tuple(warnings),
    )


def _sample_rate(source: Session | SessionReader, input_path: Path) -> tuple[float, list[str]]:
    """The sample rate f_s (Hz) the window is measured in, and a warning where the stored
    ``rate_hz`` disagrees with the samples' own spacing.

    The window is T seconds of the data's own samples: a ``rate_hz`` attribute that
    disagrees would silently make a window of the wrong length, so the rate is measured
    (median spacing of the first 10k samples) and the stated one kept only within 1%.
    """
    n = len(source)
    stated = source.info.rate_hz
    head = source.read(0, min(n, 10_000), fields=()).t
    measured = 1.0 / float(np.median(np.diff(head))) if len(head) > 1 else stated
    warnings = []
    if stated > 0 and abs(measured - stated) <= 0.01 * stated:
        rate = stated  # they agree: the stated value, exactly
    else:
        rate = measured
        if stated > 0:
            warnings.append(
                f"{input_path}: the samples are {measured:.4g} Hz apart, the rate_hz attribute "
                f"says {stated:.4g} Hz; the window uses the measured {measured:.4g} Hz"
            )
    if not (rate > 0 and math.isfinite(rate)):
        raise InputError(
            input_path, f"sample rate must be positive, got {rate}", "dataset /samples/t"
        )
    return rate, warnings


def _window_samples(params: Params, rate: float, n: int, input_path: Path) -> int:
    """L = round(T f_s), checked: at least 3 samples, and no more than the session holds."""
    window = params.method.window_samples(rate)
    if window < 3:
        raise InputError(
            input_path,
            f"window of {params.method.window_s} s at {rate:g} Hz is {window} samples; at least 3 needed",
        )
    if n < window:
        raise InputError(
            input_path,
            f"{n} samples, fewer than one window ({window} samples = {params.method.window_s:g} s at {rate:g} Hz)",
        )
    return window


@dataclass(frozen=True)
class _ChunkPlan:
    """How the rows are cut: the kernel's threads, its pieces (rows) and the chunks (rows).

    ``spans`` are (start, stop, lead) row indices: each chunk is read with the ``lead``
    rows (one window) before it, so windows straddling chunk borders are computed exactly.
    """

    rows: int
    window: int
    threads: int
    piece_rows: int
    chunk_rows: int

    @classmethod
    def for_input(cls, n: int, window: int, chunk_samples: int) -> _ChunkPlan:
        def whole(step: int) -> int:
            """The chunk in whole pieces of ``step`` rows if it holds one, else whole windows."""
            unit = step if chunk_samples >= step else window
            return max(1, chunk_samples // unit) * unit

        # The kernel on the CPUs less one: one is left to the read-ahead, append and hash
        # threads, which beside the kernel need about a core's worth (0.38 CPU-s on 1e6
        # samples against the kernel's 0.3 s); on two cores a second kernel thread only made
        # every thread wait for the others (1e6 samples, medians of 12 interleaved runs:
        # 0.46-0.48 s end to end with one kernel thread, 0.49-0.51 s with two). At most one
        # thread per 32k-row piece of the chunk, the rule from before the piece depended on
        # the threads: with the default chunk, one thread however many CPUs (more threads on
        # more cores are not measured). Then chunks of whole pieces for that many threads.
        threads = default_threads(min(n, whole(piece_step(window, PIECE_ROWS)) + window), spare=1)
        step = piece_step(window, piece_rows_for(threads))
        return cls(n, window, threads, step, whole(step))

    @property
    def spans(self) -> list[tuple[int, int, int]]:
        n, chunk = self.rows, self.chunk_rows
        return [
            (start, min(start + chunk, n), self.window if start else 0)
            for start in range(0, n, chunk)
        ]


def _profile_info(
    input_path: Path,
    params: Params,
    trajectory: Trajectory | None,
    refinement: Refinement | None,
    rate: float,
    window: int,
) -> ProfileInfo:
    """The profile's root attributes and its history entry; the input's SHA-256 is filled in
    when the profile is finished (:func:`_with_input_hash`), hashed meanwhile in a thread."""
    sha256 = ""
    arguments: dict[str, Any] = {"params": params.origin, "window_samples": window}
    sources = [provenance.source(input_path, sha256)]
    if trajectory is not None:
        # A trajectory given in memory (library use) has no file to name or hash.
        arguments["trajectory"] = str(trajectory.path) if trajectory.path else "(in memory)"
        if trajectory.path is not None:
            sources.append(provenance.source(trajectory.path))
    if refinement is not None:
        prior = refinement.prior
        arguments["prior"] = str(prior.path)
        arguments["overwrite_spans_s"] = [
            [a, b if math.isfinite(b) else None] for a, b in refinement.spans
        ]
        arguments["blend_s"] = window / rate
        sources.append(provenance.source(prior.path, prior.sha256, prior.profile.info.history))
    return ProfileInfo(
        source_file=str(input_path),
        source_sha256=sha256,
        rate_hz=rate,
        window_samples=window,
        params=params.to_dict(),
        history=(operation("refine" if refinement else "compute", arguments, sources),),
    )


class _Finish:
    """A chunk's columns from the kernel's rows, called in the append thread (so this
    overlaps the next chunk's kernel): positions and orientations from the trajectory, the
    haptic stiffness, the blend with the prior, and the summary's ranges."""

    def __init__(
        self,
        params: Params,
        trajectory: Trajectory | None,
        orientation_from: str | None,
        refinement: Refinement | None,
    ) -> None:
        self.params, self.trajectory = params, trajectory
        self.orientation_from, self.refinement = orientation_from, refinement
        self.ranges = _ValidRanges()

    def __call__(self, rows: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        t, gains = rows["t"], rows.pop("gains")
        if self.trajectory is not None:
            rows["position"] = self.trajectory.at(t)
            if self.orientation_from == "trajectory":
                rows["orientation"] = self.trajectory.orientation_at(t)
        rows["haptic_stiffness"] = haptic_stiffness(
            rows["stiffness"], self.params.method, self.params.haptic
        )
        if self.refinement is not None:
            rows.update(self.refinement.apply(t, rows))
            gains = np.linalg.eigvalsh(rows["stiffness"])
        self.ranges.add(rows["stiffness"], gains, rows["valid"])
        return rows


def _kernel_and_write(
    source: Session | SessionReader,
    input_path: Path,
    writer: ProfileWriter,
    info: ProfileInfo,
    plan: _ChunkPlan,
    params: Params,
    orientation_from: str | None,
    finish: _Finish,
    progress: ProgressCallback | None,
) -> tuple[float, float, list[Trial]]:
    """Chunk by chunk: read (a thread ahead), the kernel (here), finish and append (the
    append thread); then the trials and the input's hash, and the profile finished.

    Returns (t_first, t_last, trials): the first and last sample times (s) and the trials.
    On any error every thread started here is stopped and the profile aborted.
    """
    n, window = plan.rows, plan.window
    # The input's hash is read in a thread of its own while the compute runs (hashlib
    # and file reads release the GIL); it is needed only when the profile is finished.
    hashing = FileHash(input_path)
    appends: BackgroundAppender | None = None
    reads: _ReadAhead | None = None
    kernel: BatchKernel | None = None
    t_first = t_last = 0.0
    try:
        appends = BackgroundAppender(writer, prepare=finish)
        kernel = BatchKernel(window, params.method, plan.threads, piece_rows=plan.piece_rows)
        fields = ("ee_orientation",) if orientation_from else ()
        spans = plan.spans

        def read(start: int, stop: int) -> tuple[Samples, np.ndarray]:
            # The perturbations too, in the read-ahead thread: off the kernel's path.
            samples = source.read(start, stop, fields=fields)
            return samples, samples.perturbation

        reads = _ReadAhead(read, spans)
        # Output buffers in a ring, reused chunk after chunk (no fresh pages): a chunk's
        # rows are in the append queue (2), being appended (1) or being computed (1).
        # No frames: the profile stores them as quaternions.
        ring = [
            empty_batch(min(n, plan.chunk_rows + window), frame=False)
            for _ in range(min(len(spans), 4))
        ]
        for k, ((start, stop, lead), (s, p)) in enumerate(zip(spans, reads, strict=True)):
            # The lead rows (the window before the chunk) are discarded: not computed.
            batch = kernel(
                p, batch_rows(ring[k % len(ring)], 0, stop - start + lead), from_row=lead
            )
            keep = slice(lead, None)
            t = s.t[keep]
            if start == 0:
                t_first = float(t[0])
            else:
                if float(t[0]) <= t_last:
                    raise InputError(input_path, "time not strictly increasing", f"row {start}")
            t_last = float(t[-1])
            rows = {
                "t": t,
                "stiffness": batch.stiffness[keep],
                "axes": batch.axes[keep],
                "rotation": batch.rotation[keep],
                "valid": batch.valid[keep],
                "covariance": batch.covariance[keep],
                "gains": batch.gains[keep],
            }
            if finish.trajectory is None:
                rows["position"] = s.ee[keep]
            if orientation_from == "session":
                rows["orientation"] = s.ee_orientation[keep]
            appends.put(**rows)
            if progress is not None:
                progress(stop, n)
        appends.close()
        trials = trials_from_events(source.events)
        sha256 = hashing.result()
        writer.finish(trials, source.references, _with_input_hash(info, input_path, sha256))
    except BaseException:
        hashing.cancel()
        if reads is not None:
            reads.stop()
        if appends is not None:
            appends.abort()
        writer.abort()
        raise
    finally:
        if kernel is not None:
            kernel.close()
    return t_first, t_last, trials


def profile_of_session(
    path: str | Path, params: Params | None = None
) -> tuple[Profile, tuple[str, ...]]:
    """A session's profile, computed in a temporary directory (removed afterwards), never
    next to the user's files; with the session's own stored parameters unless ``params``.

    Returns
    -------
    (profile, warnings): the profile names the session as its ``path``.
    """
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="wiggle-") as tmp:
        summary = compute_profile(path, Path(tmp) / "profile.h5", params)
        profile = read_profile(summary.output)
    # The temporary file is gone: errors must name the session.
    return dataclasses.replace(profile, path=path), summary.warnings


def _refinement(
    source: Session | SessionReader, input_path: Path, ramp_s: float, params: Params
) -> Refinement | None:
    """The blend with the prior of a session recorded with ``record --prior``, else None.

    The prior is looked for at its stored absolute path, then at the path it was given as
    (when relative) from the session's folder, then under its name beside the session (a
    moved folder); it must be the very file the session recorded (same SHA-256).
    """
    stored = source.info.prior
    if not stored:
        return None
    given = Path(source.info.prior_given) if source.info.prior_given else None
    candidates = [Path(stored)]
    if given is not None and not given.is_absolute():
        candidates.append(input_path.parent / given)
    candidates.append(input_path.parent / Path(stored).name)
    path = next((c for c in candidates if c.is_file()), Path(stored))
    prior = Prior.load(path, source.info.prior_sha256 or None)
    return Refinement(prior, overwrite_spans(source.events), ramp_s, params)


def _with_input_hash(info: ProfileInfo, input_path: Path, sha256: str) -> ProfileInfo:
    """``info`` with the input's hash filled in, in its attribute and its history source."""
    history = []
    for entry in info.history:
        sources = [
            {**src, "sha256": sha256}
            if src.get("path") == str(input_path) and not src.get("sha256")
            else src
            for src in entry.get("sources", [])
        ]
        history.append({**entry, "sources": sources})
    return dataclasses.replace(info, source_sha256=sha256, history=tuple(history))


class _ValidRanges:
    """Ranges over the valid rows seen so far, for the summary: K's diagonal (N/m) and the
    principal stiffnesses (N/m). Column by column with ``where=``: a reduction down a
    strided column costs a quarter of gathering the valid rows first."""

    def __init__(self) -> None:
        self.diagonal_min, self.diagonal_max = np.full(3, np.inf), np.full(3, -np.inf)
        self.gain_min, self.gain_max = np.inf, -np.inf
        self.count = 0

    def add(self, stiffness: np.ndarray, gains: np.ndarray, valid: np.ndarray) -> None:
        """Rows of K (M, 3, 3), their principal stiffnesses (M, 3) ascending, valid (M,)."""
        k9 = stiffness.reshape(len(stiffness), 9)
        for i in range(3):
            kii = k9[:, 4 * i]
            self.diagonal_min[i] = kii.min(where=valid, initial=self.diagonal_min[i])
            self.diagonal_max[i] = kii.max(where=valid, initial=self.diagonal_max[i])
        # Ascending: the least is in the first column, the greatest in the last.
        self.gain_min = float(gains[:, 0].min(where=valid, initial=self.gain_min))
        self.gain_max = float(gains[:, 2].max(where=valid, initial=self.gain_max))
        self.count += int(np.count_nonzero(valid))


class _ReadAhead:
    """Iterate ``read(start - lead, stop)`` over ``spans``, each chunk read in a thread while
    the caller computes the one before (h5py's reads overlap numpy's work, which releases
    the GIL). One chunk ahead at most; an error is raised where its chunk would come."""

    def __init__(self, read: Callable[[int, int], Any], spans: list[tuple[int, int, int]]) -> None:
        import queue
        import threading

        self._read, self._spans = read, spans
        self._queue: queue.Queue[tuple[Any, BaseException | None]] = queue.Queue(1)
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="session-read-ahead", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        for start, stop, lead in self._spans:
            if self._stopped.is_set():
                return
            try:
                item: tuple[Any, BaseException | None] = (
                    self._read(start - lead, stop),
                    None,
                )
            except BaseException as exc:  # raised in the caller's thread
                item = (None, exc)
            while not self._stopped.is_set():
                try:
                    self._queue.put(item, timeout=0.1)
                    break
                except Exception:  # full: the caller is still computing
                    continue
            if item[1] is not None:
                return

    def __iter__(self):  # type: ignore[no-untyped-def]
        for _ in self._spans:
            samples, error = self._queue.get()
            if error is not None:
                raise error
            yield samples

    def stop(self) -> None:
        """Stop reading ahead (after an error or an interrupt) and wait for the thread."""
        self._stopped.set()
        self._thread.join(timeout=5.0)
