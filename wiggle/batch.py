"""Many sessions at once: one profile per input, in parallel processes.

A failure in one input is reported by name and does not lose the others' results. An
interrupt (SIGINT or SIGTERM, to this process or to the whole process group as Ctrl-C sends
it) stops the batch at once: nothing is started after it, every running input is stopped
(SIGTERM: its temporary file is removed, its output never appears) and the interrupt goes
on to the caller, who has seen each finished input through ``on_done``.

One worker process per input, at most ``jobs`` at a time, not a ``ProcessPoolExecutor``:
the pool's workers take the next queued input after an interrupt, and its shutdown waits
for all of them, so an interrupted batch ran on for seconds and wrote every profile.
"""

from __future__ import annotations

import contextlib
import glob
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from types import FrameType

from wiggle.compute import ComputeSummary, compute_profile
from wiggle.errors import WiggleError
from wiggle.files.csv_import import Trajectory
from wiggle.files.output import defer_signal, held_signals
from wiggle.params import Params

PROFILE_SUFFIX = ".profile.h5"
#: How long a stopped worker gets to remove its temporary file before it is killed, s.
STOP_GRACE_S = 0.5
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


@dataclass(frozen=True)
class BatchResult:
    """One input's outcome: its summary, or the one-line error that stopped it.

    ``stopped_after_writing``: an interrupt stopped its worker after the profile was in
    place but before it reported (no summary then, and the profile is complete).
    """

    input: Path
    output: Path
    summary: ComputeSummary | None = None
    error: str | None = None
    stopped_after_writing: bool = False

    @property
    def written(self) -> bool:
        """Whether the profile is on disk under its final name."""
        return self.summary is not None or self.stopped_after_writing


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
            before = _identity(o)
            try:
                results[i] = _one(p, o, params, trajectory, units, force)
            except BaseException:  # an interrupt: after the rename, the profile is there
                if on_done and _identity(o) not in (None, before):
                    on_done(BatchResult(p, o, stopped_after_writing=True))
                raise
            if on_done:
                on_done(results[i])
    else:
        args = (params, trajectory, units, force)

        def finished(i: int, result: BatchResult) -> None:
            results[i] = result
            if on_done:
                on_done(result)

        _in_processes(list(zip(paths, outputs, strict=True)), args, jobs, finished)
    return [results[i] for i in range(len(paths))]


def _quiet_stop(signum: int, _frame: FrameType | None) -> None:
    """A worker's SIGINT/SIGTERM handler: leave by ``SystemExit`` (so ``finally`` clauses
    remove the temporary file) without a word; the parent says what happened, once."""
    if not defer_signal(signum):
        raise SystemExit(128 + signum)


def _worker(conn: Connection, input_path: Path, output: Path, args: tuple, parent: int) -> None:
    signal.signal(signal.SIGINT, _quiet_stop)
    signal.signal(signal.SIGTERM, _quiet_stop)
    _stop_with_parent(parent)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)
    try:
        conn.send(_one(input_path, output, *args))
    finally:
        conn.close()


def _stop_with_parent(parent: int) -> None:
    """SIGTERM this worker when the parent dies (Linux ``PR_SET_PDEATHSIG``): a killed
    ``wiggle compute`` must not leave workers writing profiles after it."""
    with contextlib.suppress(OSError, AttributeError):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)
    if os.getppid() != parent:  # it died before the request was made
        raise SystemExit(128 + signal.SIGTERM)


def _in_processes(
    work: list[tuple[Path, Path]],
    args: tuple,
    jobs: int,
    finished: Callable[[int, BatchResult], None],
) -> None:
    """``finished(index, result)`` for each ``work`` item as it ends, ``jobs`` processes at
    a time; on any exception (an interrupt) every running worker is stopped before it goes
    on."""
    # fork: a worker starts in milliseconds with everything imported (spawn re-imports
    # numpy, scipy and h5py, about a second each).
    context = multiprocessing.get_context("fork")
    queue = list(enumerate(work))[::-1]
    running: dict[Connection, tuple[int, multiprocessing.process.BaseProcess]] = {}
    #: Each running output's identity when its worker started: a worker stopped after its
    #: rename, before it reported, is known by a new file there.
    before: dict[int, tuple[int, int] | None] = {}
    try:
        while queue or running:
            while queue and len(running) < jobs:
                i, (input_path, output) = queue.pop()
                receive, send = context.Pipe(duplex=False)
                proc = context.Process(
                    target=_worker,
                    args=(send, input_path, output, args, os.getpid()),
                    daemon=True,
                )
                before[i] = _identity(output)
                # Blocked across the fork (the child inherits the mask) until the worker has
                # its own quiet handlers: this process's would print a second line.
                mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
                try:
                    proc.start()
                    running[receive] = (i, proc)
                finally:
                    signal.pthread_sigmask(signal.SIG_SETMASK, mask)
                send.close()
            for conn in wait(list(running)):
                # Held: an interrupt between the worker's report and the caller's record
                # of it would lose a profile that is on disk.
                with held_signals():
                    i, proc = running.pop(conn)
                    try:
                        result = conn.recv()
                    except EOFError:  # it died without a word (killed, out of memory)
                        result = None
                    conn.close()
                    proc.join()
                    if result is None:
                        input_path, output = work[i]
                        _remove_temporaries_of(output)
                        code = proc.exitcode or 0
                        how = (
                            f"killed by {signal.Signals(-code).name}"
                            if code < 0 and -code in signal.valid_signals()
                            else f"exit status {code}"
                        )
                        result = BatchResult(
                            input_path,
                            output,
                            error=f"{input_path}: its worker process ended ({how}); nothing "
                            "was written for it",
                        )
                    finished(i, result)
    finally:
        _stop_workers([(work[i][1], proc) for i, proc in running.values()])
        for conn, (i, _proc) in running.items():
            input_path, output = work[i]
            result = None
            if conn.poll():  # a report, or the end of a worker that sent none
                with contextlib.suppress(EOFError):
                    result = conn.recv()
            if result is None and _identity(output) not in (None, before[i]):
                result = BatchResult(input_path, output, stopped_after_writing=True)
            if result is not None:
                finished(i, result)
            conn.close()


def _identity(path: Path) -> tuple[int, int] | None:
    """(device, inode) of the file at ``path``, None when there is none."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_dev, st.st_ino


def _stop_workers(workers: list[tuple[Path, multiprocessing.process.BaseProcess]]) -> None:
    """SIGTERM each, then SIGKILL what is still there after :data:`STOP_GRACE_S`; a killed
    worker's temporary file (``.NAME.*.part`` beside its output) is removed here."""
    for _output, proc in workers:
        if proc.is_alive():
            proc.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for output, proc in workers:
        proc.join(max(0.0, deadline - time.monotonic()))
        if proc.exitcode is None:
            proc.kill()
            proc.join()
            _remove_temporaries_of(output)


def _remove_temporaries_of(output: Path) -> None:
    """A killed worker's temporary file (``.NAME.*.part`` beside its output)."""
    for tmp in output.parent.glob(f".{glob.escape(output.name)}.*.part"):
        tmp.unlink(missing_ok=True)
